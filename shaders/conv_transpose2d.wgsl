// conv_transpose2d.wgsl — transposed convolution with kernel = stride = k, no padding (the DPT
// head's act_postprocess upsamplers, k ∈ {2, 4}): each input pixel fills its own k×k block,
//   out[k·y + i, k·x + j, co] = bias[co] + Σ_ci x[y, x, ci] · W[i, j, ci, co],
// so every phase (i, j) is a matmul [pixels, Cin] × [Cin, Cout] scattered to a strided lattice.
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  input map, channels-last [H, W, Cin]; a window of rows starting at global
//                          row in_row0: element (y, x, ci) at off_x + ((y − in_row0)·W + x)·Cin + ci
//   2 w        array<u32>  weight [k·k·Cin, Cout], element (i, j, ci, co) at ((i·k + j)·Cin + ci)·Cout
//                          + co (PyTorch's [Cin, Cout, k, k] rearranged at load): f32 bits, or
//                          (W_F16) two f16 per word (weights.wgsl)
//   3 bias     array<f32>  [Cout]  (read only when flags & 1; input 0 bound as a dummy otherwise)
//   4 out      array<f32>  output rows [out_row0, out_row0 + out_rows) of [k·H, k·W, Cout]:
//                          element (oy, ox, co) at off_o + ((oy − out_row0)·k·W + ox)·Cout + co
//   5 (unused) input 0 again, so the weight views sit at 6 and 7 as in matmul
//   6, 7       the weight buffer's vector views (weights.wgsl; W_VEC when Cout % 4 == 0)
// `ny` = ⌈out_rows / k⌉ bounds the input rows one phase row i reads in the chunk.
// Entry points: conv_transpose2d_lavapipe and conv_transpose2d_lavapipe_wide (lavapipe tuning, broadcast;
// _wide when Cout % 256 == 0), conv_transpose2d_gpu (tiles; ignores bindings 5 to 7).

struct Params {
    h: u32,
    w: u32,
    cin: u32,
    cout: u32,
    k: u32,
    out_row0: u32,
    out_rows: u32,
    in_row0: u32,
    off_x: u32,
    off_o: u32,
    flags: u32,
    ny: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn phase_rows(i: u32) -> vec2<i32> {
    let k = i32(p.k);
    let a = i32(p.out_row0) - i32(i);
    let ylo = select(0, (a + k - 1) / k, a > 0);
    let b = i32(p.out_row0 + p.out_rows) - 1 - i32(i);
    let yhi = select(-1, b / k, b >= 0);
    return vec2<i32>(ylo, yhi);
}

// Input pixel number q of a phase (row-major over rows ylo.. and all W columns) → (y, x).
fn pixel(q: u32, ylo: i32) -> vec2<u32> {
    return vec2<u32>(u32(ylo) + q / p.w, q % p.w);
}

fn store(y: u32, xx: u32, i: u32, j: u32, co: u32, acc: f32) {
    var v = acc;
    if ((p.flags & 1u) != 0u) {
        v += bias[co];
    }
    let oy = p.k * y + i;
    let ox = p.k * xx + j;
    out[p.off_o + ((oy - p.out_row0) * p.k * p.w + ox) * p.cout + co] = v;
}

// ---- CPU-device (lavapipe) tuning: broadcast kernels -----------------------------------------
// A workgroup is 8 lanes along the output channels and owns one phase (i, j), 16 consecutive
// input pixels of it and a band of 32·J output channels (conv_transpose2d_lavapipe: J = 4,
// conv_transpose2d_lavapipe_wide: J = 8, for Cout % 256 == 0); lane l holds 16 pixels × J vec4 at
// channels band·32J + j'·32 + l·4, so weight loads are contiguous across lanes and every lane
// reads the same input value. As in conv2d.wgsl: named accumulators (no indexed local arrays),
// each loaded weight vec4 reused by 16 pixels, clamped weight indices for a ragged last band.
// The two kernels are the same code unrolled for J = 4 and J = 8, generated from one template
// (shaders/conv_transpose2d_lavapipe.wgsl.in, tools/gen_conv_lavapipe.py): edit the template, not this block.

const CPU_PIX: u32 = 16u;

// Weights are read with weights.wgsl's load_wc (clamped indices for a ragged last band).

// Element offset of input pixel q of a phase in the x window.
fn pixel_base(q: u32, ylo: i32) -> u32 {
    let px = pixel(q, ylo);
    return p.off_x + ((px.x - p.in_row0) * p.w + px.y) * p.cin;
}

fn store4(y: u32, xx: u32, i: u32, j: u32, c: u32, v: vec4<f32>) {
    for (var e = 0u; e < 4u; e++) {
        if (c + e < p.cout) {
            store(y, xx, i, j, c + e, v[e]);
        }
    }
}

// ---- begin generated: tools/gen_conv_lavapipe.py conv_transpose2d_lavapipe.wgsl.in conv_transpose2d_lavapipe=4 conv_transpose2d_lavapipe_wide=8 (do not edit by hand) ----
@compute @workgroup_size(8)
fn conv_transpose2d_lavapipe(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lane: u32) {
    let phases = p.k * p.k;
    let blocks = (p.ny * p.w + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + 128u - 1u) / 128u;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * phases * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let phase = (flat / blocks) % phases;
    let cb = (flat / (blocks * phases)) * 128u;
    let c0 = cb + lane * 4u;
    let pi = phase / p.k;
    let pj = phase % p.k;
    let yr = phase_rows(pi);
    if (yr.y < yr.x) {
        return;
    }
    let nv = u32(yr.y - yr.x + 1) * p.w;
    if (q0 >= nv) {
        return;
    }
    let wend = p.k * p.k * p.cin * p.cout;
    // Input pixel offsets; the last block repeats its last pixel.
    let b_0 = pixel_base(min(q0 + 0u, nv - 1u), yr.x);
    let b_1 = pixel_base(min(q0 + 1u, nv - 1u), yr.x);
    let b_2 = pixel_base(min(q0 + 2u, nv - 1u), yr.x);
    let b_3 = pixel_base(min(q0 + 3u, nv - 1u), yr.x);
    let b_4 = pixel_base(min(q0 + 4u, nv - 1u), yr.x);
    let b_5 = pixel_base(min(q0 + 5u, nv - 1u), yr.x);
    let b_6 = pixel_base(min(q0 + 6u, nv - 1u), yr.x);
    let b_7 = pixel_base(min(q0 + 7u, nv - 1u), yr.x);
    let b_8 = pixel_base(min(q0 + 8u, nv - 1u), yr.x);
    let b_9 = pixel_base(min(q0 + 9u, nv - 1u), yr.x);
    let b_10 = pixel_base(min(q0 + 10u, nv - 1u), yr.x);
    let b_11 = pixel_base(min(q0 + 11u, nv - 1u), yr.x);
    let b_12 = pixel_base(min(q0 + 12u, nv - 1u), yr.x);
    let b_13 = pixel_base(min(q0 + 13u, nv - 1u), yr.x);
    let b_14 = pixel_base(min(q0 + 14u, nv - 1u), yr.x);
    let b_15 = pixel_base(min(q0 + 15u, nv - 1u), yr.x);
    var acc0_0 = vec4<f32>(0.0); var acc0_1 = vec4<f32>(0.0); var acc0_2 = vec4<f32>(0.0); var acc0_3 = vec4<f32>(0.0);
    var acc1_0 = vec4<f32>(0.0); var acc1_1 = vec4<f32>(0.0); var acc1_2 = vec4<f32>(0.0); var acc1_3 = vec4<f32>(0.0);
    var acc2_0 = vec4<f32>(0.0); var acc2_1 = vec4<f32>(0.0); var acc2_2 = vec4<f32>(0.0); var acc2_3 = vec4<f32>(0.0);
    var acc3_0 = vec4<f32>(0.0); var acc3_1 = vec4<f32>(0.0); var acc3_2 = vec4<f32>(0.0); var acc3_3 = vec4<f32>(0.0);
    var acc4_0 = vec4<f32>(0.0); var acc4_1 = vec4<f32>(0.0); var acc4_2 = vec4<f32>(0.0); var acc4_3 = vec4<f32>(0.0);
    var acc5_0 = vec4<f32>(0.0); var acc5_1 = vec4<f32>(0.0); var acc5_2 = vec4<f32>(0.0); var acc5_3 = vec4<f32>(0.0);
    var acc6_0 = vec4<f32>(0.0); var acc6_1 = vec4<f32>(0.0); var acc6_2 = vec4<f32>(0.0); var acc6_3 = vec4<f32>(0.0);
    var acc7_0 = vec4<f32>(0.0); var acc7_1 = vec4<f32>(0.0); var acc7_2 = vec4<f32>(0.0); var acc7_3 = vec4<f32>(0.0);
    var acc8_0 = vec4<f32>(0.0); var acc8_1 = vec4<f32>(0.0); var acc8_2 = vec4<f32>(0.0); var acc8_3 = vec4<f32>(0.0);
    var acc9_0 = vec4<f32>(0.0); var acc9_1 = vec4<f32>(0.0); var acc9_2 = vec4<f32>(0.0); var acc9_3 = vec4<f32>(0.0);
    var acc10_0 = vec4<f32>(0.0); var acc10_1 = vec4<f32>(0.0); var acc10_2 = vec4<f32>(0.0); var acc10_3 = vec4<f32>(0.0);
    var acc11_0 = vec4<f32>(0.0); var acc11_1 = vec4<f32>(0.0); var acc11_2 = vec4<f32>(0.0); var acc11_3 = vec4<f32>(0.0);
    var acc12_0 = vec4<f32>(0.0); var acc12_1 = vec4<f32>(0.0); var acc12_2 = vec4<f32>(0.0); var acc12_3 = vec4<f32>(0.0);
    var acc13_0 = vec4<f32>(0.0); var acc13_1 = vec4<f32>(0.0); var acc13_2 = vec4<f32>(0.0); var acc13_3 = vec4<f32>(0.0);
    var acc14_0 = vec4<f32>(0.0); var acc14_1 = vec4<f32>(0.0); var acc14_2 = vec4<f32>(0.0); var acc14_3 = vec4<f32>(0.0);
    var acc15_0 = vec4<f32>(0.0); var acc15_1 = vec4<f32>(0.0); var acc15_2 = vec4<f32>(0.0); var acc15_3 = vec4<f32>(0.0);
    let wrow = phase * p.cin;
    for (var ci = 0u; ci < p.cin; ci++) {
        let wr = (wrow + ci) * p.cout + c0;
        let w0 = load_wc(wr + 0u, wend);
        let w1 = load_wc(wr + 32u, wend);
        let w2 = load_wc(wr + 64u, wend);
        let w3 = load_wc(wr + 96u, wend);
        let a0 = vec4<f32>(x[b_0 + ci]);
        acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3);
        let a1 = vec4<f32>(x[b_1 + ci]);
        acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3);
        let a2 = vec4<f32>(x[b_2 + ci]);
        acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3);
        let a3 = vec4<f32>(x[b_3 + ci]);
        acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3);
        let a4 = vec4<f32>(x[b_4 + ci]);
        acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3);
        let a5 = vec4<f32>(x[b_5 + ci]);
        acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3);
        let a6 = vec4<f32>(x[b_6 + ci]);
        acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3);
        let a7 = vec4<f32>(x[b_7 + ci]);
        acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3);
        let a8 = vec4<f32>(x[b_8 + ci]);
        acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3);
        let a9 = vec4<f32>(x[b_9 + ci]);
        acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3);
        let a10 = vec4<f32>(x[b_10 + ci]);
        acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3);
        let a11 = vec4<f32>(x[b_11 + ci]);
        acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3);
        let a12 = vec4<f32>(x[b_12 + ci]);
        acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3);
        let a13 = vec4<f32>(x[b_13 + ci]);
        acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3);
        let a14 = vec4<f32>(x[b_14 + ci]);
        acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3);
        let a15 = vec4<f32>(x[b_15 + ci]);
        acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3);
    }
    if (q0 + 0u < nv) {
        let px = pixel(q0 + 0u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc0_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc0_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc0_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc0_3);
    }
    if (q0 + 1u < nv) {
        let px = pixel(q0 + 1u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc1_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc1_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc1_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc1_3);
    }
    if (q0 + 2u < nv) {
        let px = pixel(q0 + 2u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc2_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc2_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc2_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc2_3);
    }
    if (q0 + 3u < nv) {
        let px = pixel(q0 + 3u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc3_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc3_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc3_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc3_3);
    }
    if (q0 + 4u < nv) {
        let px = pixel(q0 + 4u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc4_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc4_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc4_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc4_3);
    }
    if (q0 + 5u < nv) {
        let px = pixel(q0 + 5u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc5_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc5_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc5_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc5_3);
    }
    if (q0 + 6u < nv) {
        let px = pixel(q0 + 6u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc6_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc6_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc6_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc6_3);
    }
    if (q0 + 7u < nv) {
        let px = pixel(q0 + 7u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc7_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc7_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc7_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc7_3);
    }
    if (q0 + 8u < nv) {
        let px = pixel(q0 + 8u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc8_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc8_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc8_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc8_3);
    }
    if (q0 + 9u < nv) {
        let px = pixel(q0 + 9u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc9_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc9_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc9_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc9_3);
    }
    if (q0 + 10u < nv) {
        let px = pixel(q0 + 10u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc10_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc10_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc10_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc10_3);
    }
    if (q0 + 11u < nv) {
        let px = pixel(q0 + 11u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc11_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc11_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc11_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc11_3);
    }
    if (q0 + 12u < nv) {
        let px = pixel(q0 + 12u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc12_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc12_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc12_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc12_3);
    }
    if (q0 + 13u < nv) {
        let px = pixel(q0 + 13u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc13_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc13_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc13_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc13_3);
    }
    if (q0 + 14u < nv) {
        let px = pixel(q0 + 14u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc14_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc14_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc14_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc14_3);
    }
    if (q0 + 15u < nv) {
        let px = pixel(q0 + 15u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc15_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc15_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc15_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc15_3);
    }
}

@compute @workgroup_size(8)
fn conv_transpose2d_lavapipe_wide(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lane: u32) {
    let phases = p.k * p.k;
    let blocks = (p.ny * p.w + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + 256u - 1u) / 256u;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * phases * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let phase = (flat / blocks) % phases;
    let cb = (flat / (blocks * phases)) * 256u;
    let c0 = cb + lane * 4u;
    let pi = phase / p.k;
    let pj = phase % p.k;
    let yr = phase_rows(pi);
    if (yr.y < yr.x) {
        return;
    }
    let nv = u32(yr.y - yr.x + 1) * p.w;
    if (q0 >= nv) {
        return;
    }
    let wend = p.k * p.k * p.cin * p.cout;
    // Input pixel offsets; the last block repeats its last pixel.
    let b_0 = pixel_base(min(q0 + 0u, nv - 1u), yr.x);
    let b_1 = pixel_base(min(q0 + 1u, nv - 1u), yr.x);
    let b_2 = pixel_base(min(q0 + 2u, nv - 1u), yr.x);
    let b_3 = pixel_base(min(q0 + 3u, nv - 1u), yr.x);
    let b_4 = pixel_base(min(q0 + 4u, nv - 1u), yr.x);
    let b_5 = pixel_base(min(q0 + 5u, nv - 1u), yr.x);
    let b_6 = pixel_base(min(q0 + 6u, nv - 1u), yr.x);
    let b_7 = pixel_base(min(q0 + 7u, nv - 1u), yr.x);
    let b_8 = pixel_base(min(q0 + 8u, nv - 1u), yr.x);
    let b_9 = pixel_base(min(q0 + 9u, nv - 1u), yr.x);
    let b_10 = pixel_base(min(q0 + 10u, nv - 1u), yr.x);
    let b_11 = pixel_base(min(q0 + 11u, nv - 1u), yr.x);
    let b_12 = pixel_base(min(q0 + 12u, nv - 1u), yr.x);
    let b_13 = pixel_base(min(q0 + 13u, nv - 1u), yr.x);
    let b_14 = pixel_base(min(q0 + 14u, nv - 1u), yr.x);
    let b_15 = pixel_base(min(q0 + 15u, nv - 1u), yr.x);
    var acc0_0 = vec4<f32>(0.0); var acc0_1 = vec4<f32>(0.0); var acc0_2 = vec4<f32>(0.0); var acc0_3 = vec4<f32>(0.0); var acc0_4 = vec4<f32>(0.0); var acc0_5 = vec4<f32>(0.0); var acc0_6 = vec4<f32>(0.0); var acc0_7 = vec4<f32>(0.0);
    var acc1_0 = vec4<f32>(0.0); var acc1_1 = vec4<f32>(0.0); var acc1_2 = vec4<f32>(0.0); var acc1_3 = vec4<f32>(0.0); var acc1_4 = vec4<f32>(0.0); var acc1_5 = vec4<f32>(0.0); var acc1_6 = vec4<f32>(0.0); var acc1_7 = vec4<f32>(0.0);
    var acc2_0 = vec4<f32>(0.0); var acc2_1 = vec4<f32>(0.0); var acc2_2 = vec4<f32>(0.0); var acc2_3 = vec4<f32>(0.0); var acc2_4 = vec4<f32>(0.0); var acc2_5 = vec4<f32>(0.0); var acc2_6 = vec4<f32>(0.0); var acc2_7 = vec4<f32>(0.0);
    var acc3_0 = vec4<f32>(0.0); var acc3_1 = vec4<f32>(0.0); var acc3_2 = vec4<f32>(0.0); var acc3_3 = vec4<f32>(0.0); var acc3_4 = vec4<f32>(0.0); var acc3_5 = vec4<f32>(0.0); var acc3_6 = vec4<f32>(0.0); var acc3_7 = vec4<f32>(0.0);
    var acc4_0 = vec4<f32>(0.0); var acc4_1 = vec4<f32>(0.0); var acc4_2 = vec4<f32>(0.0); var acc4_3 = vec4<f32>(0.0); var acc4_4 = vec4<f32>(0.0); var acc4_5 = vec4<f32>(0.0); var acc4_6 = vec4<f32>(0.0); var acc4_7 = vec4<f32>(0.0);
    var acc5_0 = vec4<f32>(0.0); var acc5_1 = vec4<f32>(0.0); var acc5_2 = vec4<f32>(0.0); var acc5_3 = vec4<f32>(0.0); var acc5_4 = vec4<f32>(0.0); var acc5_5 = vec4<f32>(0.0); var acc5_6 = vec4<f32>(0.0); var acc5_7 = vec4<f32>(0.0);
    var acc6_0 = vec4<f32>(0.0); var acc6_1 = vec4<f32>(0.0); var acc6_2 = vec4<f32>(0.0); var acc6_3 = vec4<f32>(0.0); var acc6_4 = vec4<f32>(0.0); var acc6_5 = vec4<f32>(0.0); var acc6_6 = vec4<f32>(0.0); var acc6_7 = vec4<f32>(0.0);
    var acc7_0 = vec4<f32>(0.0); var acc7_1 = vec4<f32>(0.0); var acc7_2 = vec4<f32>(0.0); var acc7_3 = vec4<f32>(0.0); var acc7_4 = vec4<f32>(0.0); var acc7_5 = vec4<f32>(0.0); var acc7_6 = vec4<f32>(0.0); var acc7_7 = vec4<f32>(0.0);
    var acc8_0 = vec4<f32>(0.0); var acc8_1 = vec4<f32>(0.0); var acc8_2 = vec4<f32>(0.0); var acc8_3 = vec4<f32>(0.0); var acc8_4 = vec4<f32>(0.0); var acc8_5 = vec4<f32>(0.0); var acc8_6 = vec4<f32>(0.0); var acc8_7 = vec4<f32>(0.0);
    var acc9_0 = vec4<f32>(0.0); var acc9_1 = vec4<f32>(0.0); var acc9_2 = vec4<f32>(0.0); var acc9_3 = vec4<f32>(0.0); var acc9_4 = vec4<f32>(0.0); var acc9_5 = vec4<f32>(0.0); var acc9_6 = vec4<f32>(0.0); var acc9_7 = vec4<f32>(0.0);
    var acc10_0 = vec4<f32>(0.0); var acc10_1 = vec4<f32>(0.0); var acc10_2 = vec4<f32>(0.0); var acc10_3 = vec4<f32>(0.0); var acc10_4 = vec4<f32>(0.0); var acc10_5 = vec4<f32>(0.0); var acc10_6 = vec4<f32>(0.0); var acc10_7 = vec4<f32>(0.0);
    var acc11_0 = vec4<f32>(0.0); var acc11_1 = vec4<f32>(0.0); var acc11_2 = vec4<f32>(0.0); var acc11_3 = vec4<f32>(0.0); var acc11_4 = vec4<f32>(0.0); var acc11_5 = vec4<f32>(0.0); var acc11_6 = vec4<f32>(0.0); var acc11_7 = vec4<f32>(0.0);
    var acc12_0 = vec4<f32>(0.0); var acc12_1 = vec4<f32>(0.0); var acc12_2 = vec4<f32>(0.0); var acc12_3 = vec4<f32>(0.0); var acc12_4 = vec4<f32>(0.0); var acc12_5 = vec4<f32>(0.0); var acc12_6 = vec4<f32>(0.0); var acc12_7 = vec4<f32>(0.0);
    var acc13_0 = vec4<f32>(0.0); var acc13_1 = vec4<f32>(0.0); var acc13_2 = vec4<f32>(0.0); var acc13_3 = vec4<f32>(0.0); var acc13_4 = vec4<f32>(0.0); var acc13_5 = vec4<f32>(0.0); var acc13_6 = vec4<f32>(0.0); var acc13_7 = vec4<f32>(0.0);
    var acc14_0 = vec4<f32>(0.0); var acc14_1 = vec4<f32>(0.0); var acc14_2 = vec4<f32>(0.0); var acc14_3 = vec4<f32>(0.0); var acc14_4 = vec4<f32>(0.0); var acc14_5 = vec4<f32>(0.0); var acc14_6 = vec4<f32>(0.0); var acc14_7 = vec4<f32>(0.0);
    var acc15_0 = vec4<f32>(0.0); var acc15_1 = vec4<f32>(0.0); var acc15_2 = vec4<f32>(0.0); var acc15_3 = vec4<f32>(0.0); var acc15_4 = vec4<f32>(0.0); var acc15_5 = vec4<f32>(0.0); var acc15_6 = vec4<f32>(0.0); var acc15_7 = vec4<f32>(0.0);
    let wrow = phase * p.cin;
    for (var ci = 0u; ci < p.cin; ci++) {
        let wr = (wrow + ci) * p.cout + c0;
        let w0 = load_wc(wr + 0u, wend);
        let w1 = load_wc(wr + 32u, wend);
        let w2 = load_wc(wr + 64u, wend);
        let w3 = load_wc(wr + 96u, wend);
        let w4 = load_wc(wr + 128u, wend);
        let w5 = load_wc(wr + 160u, wend);
        let w6 = load_wc(wr + 192u, wend);
        let w7 = load_wc(wr + 224u, wend);
        let a0 = vec4<f32>(x[b_0 + ci]);
        acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3); acc0_4 = fma(a0, w4, acc0_4); acc0_5 = fma(a0, w5, acc0_5); acc0_6 = fma(a0, w6, acc0_6); acc0_7 = fma(a0, w7, acc0_7);
        let a1 = vec4<f32>(x[b_1 + ci]);
        acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3); acc1_4 = fma(a1, w4, acc1_4); acc1_5 = fma(a1, w5, acc1_5); acc1_6 = fma(a1, w6, acc1_6); acc1_7 = fma(a1, w7, acc1_7);
        let a2 = vec4<f32>(x[b_2 + ci]);
        acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3); acc2_4 = fma(a2, w4, acc2_4); acc2_5 = fma(a2, w5, acc2_5); acc2_6 = fma(a2, w6, acc2_6); acc2_7 = fma(a2, w7, acc2_7);
        let a3 = vec4<f32>(x[b_3 + ci]);
        acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3); acc3_4 = fma(a3, w4, acc3_4); acc3_5 = fma(a3, w5, acc3_5); acc3_6 = fma(a3, w6, acc3_6); acc3_7 = fma(a3, w7, acc3_7);
        let a4 = vec4<f32>(x[b_4 + ci]);
        acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3); acc4_4 = fma(a4, w4, acc4_4); acc4_5 = fma(a4, w5, acc4_5); acc4_6 = fma(a4, w6, acc4_6); acc4_7 = fma(a4, w7, acc4_7);
        let a5 = vec4<f32>(x[b_5 + ci]);
        acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3); acc5_4 = fma(a5, w4, acc5_4); acc5_5 = fma(a5, w5, acc5_5); acc5_6 = fma(a5, w6, acc5_6); acc5_7 = fma(a5, w7, acc5_7);
        let a6 = vec4<f32>(x[b_6 + ci]);
        acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3); acc6_4 = fma(a6, w4, acc6_4); acc6_5 = fma(a6, w5, acc6_5); acc6_6 = fma(a6, w6, acc6_6); acc6_7 = fma(a6, w7, acc6_7);
        let a7 = vec4<f32>(x[b_7 + ci]);
        acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3); acc7_4 = fma(a7, w4, acc7_4); acc7_5 = fma(a7, w5, acc7_5); acc7_6 = fma(a7, w6, acc7_6); acc7_7 = fma(a7, w7, acc7_7);
        let a8 = vec4<f32>(x[b_8 + ci]);
        acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3); acc8_4 = fma(a8, w4, acc8_4); acc8_5 = fma(a8, w5, acc8_5); acc8_6 = fma(a8, w6, acc8_6); acc8_7 = fma(a8, w7, acc8_7);
        let a9 = vec4<f32>(x[b_9 + ci]);
        acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3); acc9_4 = fma(a9, w4, acc9_4); acc9_5 = fma(a9, w5, acc9_5); acc9_6 = fma(a9, w6, acc9_6); acc9_7 = fma(a9, w7, acc9_7);
        let a10 = vec4<f32>(x[b_10 + ci]);
        acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3); acc10_4 = fma(a10, w4, acc10_4); acc10_5 = fma(a10, w5, acc10_5); acc10_6 = fma(a10, w6, acc10_6); acc10_7 = fma(a10, w7, acc10_7);
        let a11 = vec4<f32>(x[b_11 + ci]);
        acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3); acc11_4 = fma(a11, w4, acc11_4); acc11_5 = fma(a11, w5, acc11_5); acc11_6 = fma(a11, w6, acc11_6); acc11_7 = fma(a11, w7, acc11_7);
        let a12 = vec4<f32>(x[b_12 + ci]);
        acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3); acc12_4 = fma(a12, w4, acc12_4); acc12_5 = fma(a12, w5, acc12_5); acc12_6 = fma(a12, w6, acc12_6); acc12_7 = fma(a12, w7, acc12_7);
        let a13 = vec4<f32>(x[b_13 + ci]);
        acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3); acc13_4 = fma(a13, w4, acc13_4); acc13_5 = fma(a13, w5, acc13_5); acc13_6 = fma(a13, w6, acc13_6); acc13_7 = fma(a13, w7, acc13_7);
        let a14 = vec4<f32>(x[b_14 + ci]);
        acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3); acc14_4 = fma(a14, w4, acc14_4); acc14_5 = fma(a14, w5, acc14_5); acc14_6 = fma(a14, w6, acc14_6); acc14_7 = fma(a14, w7, acc14_7);
        let a15 = vec4<f32>(x[b_15 + ci]);
        acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3); acc15_4 = fma(a15, w4, acc15_4); acc15_5 = fma(a15, w5, acc15_5); acc15_6 = fma(a15, w6, acc15_6); acc15_7 = fma(a15, w7, acc15_7);
    }
    if (q0 + 0u < nv) {
        let px = pixel(q0 + 0u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc0_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc0_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc0_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc0_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc0_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc0_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc0_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc0_7);
    }
    if (q0 + 1u < nv) {
        let px = pixel(q0 + 1u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc1_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc1_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc1_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc1_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc1_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc1_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc1_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc1_7);
    }
    if (q0 + 2u < nv) {
        let px = pixel(q0 + 2u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc2_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc2_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc2_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc2_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc2_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc2_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc2_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc2_7);
    }
    if (q0 + 3u < nv) {
        let px = pixel(q0 + 3u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc3_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc3_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc3_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc3_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc3_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc3_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc3_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc3_7);
    }
    if (q0 + 4u < nv) {
        let px = pixel(q0 + 4u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc4_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc4_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc4_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc4_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc4_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc4_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc4_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc4_7);
    }
    if (q0 + 5u < nv) {
        let px = pixel(q0 + 5u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc5_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc5_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc5_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc5_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc5_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc5_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc5_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc5_7);
    }
    if (q0 + 6u < nv) {
        let px = pixel(q0 + 6u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc6_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc6_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc6_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc6_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc6_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc6_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc6_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc6_7);
    }
    if (q0 + 7u < nv) {
        let px = pixel(q0 + 7u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc7_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc7_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc7_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc7_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc7_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc7_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc7_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc7_7);
    }
    if (q0 + 8u < nv) {
        let px = pixel(q0 + 8u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc8_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc8_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc8_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc8_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc8_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc8_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc8_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc8_7);
    }
    if (q0 + 9u < nv) {
        let px = pixel(q0 + 9u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc9_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc9_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc9_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc9_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc9_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc9_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc9_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc9_7);
    }
    if (q0 + 10u < nv) {
        let px = pixel(q0 + 10u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc10_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc10_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc10_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc10_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc10_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc10_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc10_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc10_7);
    }
    if (q0 + 11u < nv) {
        let px = pixel(q0 + 11u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc11_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc11_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc11_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc11_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc11_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc11_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc11_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc11_7);
    }
    if (q0 + 12u < nv) {
        let px = pixel(q0 + 12u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc12_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc12_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc12_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc12_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc12_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc12_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc12_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc12_7);
    }
    if (q0 + 13u < nv) {
        let px = pixel(q0 + 13u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc13_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc13_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc13_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc13_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc13_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc13_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc13_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc13_7);
    }
    if (q0 + 14u < nv) {
        let px = pixel(q0 + 14u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc14_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc14_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc14_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc14_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc14_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc14_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc14_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc14_7);
    }
    if (q0 + 15u < nv) {
        let px = pixel(q0 + 15u, yr.x);
        store4(px.x, px.y, pi, pj, c0 + 0u, acc15_0);
        store4(px.x, px.y, pi, pj, c0 + 32u, acc15_1);
        store4(px.x, px.y, pi, pj, c0 + 64u, acc15_2);
        store4(px.x, px.y, pi, pj, c0 + 96u, acc15_3);
        store4(px.x, px.y, pi, pj, c0 + 128u, acc15_4);
        store4(px.x, px.y, pi, pj, c0 + 160u, acc15_5);
        store4(px.x, px.y, pi, pj, c0 + 192u, acc15_6);
        store4(px.x, px.y, pi, pj, c0 + 224u, acc15_7);
    }
}
// ---- end generated ----

// ---- GPU tuning: per phase, 64 input pixels × 64 channels per workgroup, 16×16 threads of
// 4×4 outputs, Cin in steps of 16 through shared memory ---------------------------------------
const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [TK][TM]
var<workgroup> tile_b: array<f32, 1024>; // [TK][TN]

@compute @workgroup_size(16, 16)
fn conv_transpose2d_gpu(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_id) lid: vec3<u32>) {
    let phases = p.k * p.k;
    let row_tiles = (p.ny * p.w + TM - 1u) / TM;
    let col_tiles = (p.cout + TN - 1u) / TN;
    let flat = flat_workgroup(wid, nwg);
    // Every early return below depends on the workgroup id only, so barriers stay uniform.
    if (flat >= row_tiles * phases * col_tiles) {
        return;
    }
    let r0 = (flat % row_tiles) * TM;
    let phase = (flat / row_tiles) % phases;
    let c0 = (flat / (row_tiles * phases)) * TN;
    let pi = phase / p.k;
    let pj = phase % p.k;
    let yr = phase_rows(pi);
    if (yr.y < yr.x) {
        return;
    }
    let nv = u32(yr.y - yr.x + 1) * p.w;
    if (r0 >= nv) {
        return;
    }
    let tid = lid.y * 16u + lid.x;
    let ak = tid % TK;
    let bc = tid % TN;
    var abase: array<u32, 4>;
    var pix_ok: array<bool, 4>;
    for (var e = 0u; e < 4u; e++) {
        let ar = tid / TK + e * 16u;
        pix_ok[e] = r0 + ar < nv;
        let px = pixel(min(r0 + ar, nv - 1u), yr.x);
        abase[e] = p.off_x + ((px.x - p.in_row0) * p.w + px.y) * p.cin;
    }
    var acc: array<array<f32, 4>, 4>;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = 0.0;
        }
    }
    let wrow = phase * p.cin;
    for (var k0 = 0u; k0 < p.cin; k0 += TK) {
        for (var e = 0u; e < 4u; e++) {
            let ar = tid / TK + e * 16u;
            var av = 0.0;
            if (pix_ok[e] && k0 + ak < p.cin) {
                av = x[abase[e] + k0 + ak];
            }
            tile_a[ak * TM + ar] = av;
            let bk = tid / TN + e * 4u;
            var bv = 0.0;
            if (k0 + bk < p.cin && c0 + bc < p.cout) {
                bv = load_w((wrow + k0 + bk) * p.cout + c0 + bc);
            }
            tile_b[bk * TN + bc] = bv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = tile_a[kk * TM + lid.y * 4u + i];
                bv[i] = tile_b[kk * TN + lid.x * 4u + i];
            }
            for (var i = 0u; i < 4u; i++) {
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] = fma(av[i], bv[j], acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        let q = r0 + lid.y * 4u + i;
        if (q >= nv) {
            break;
        }
        let px = pixel(q, yr.x);
        for (var j = 0u; j < 4u; j++) {
            let c = c0 + lid.x * 4u + j;
            if (c < p.cout) {
                store(px.x, px.y, pi, pj, c, acc[i][j]);
            }
        }
    }
}
