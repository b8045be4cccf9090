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
//                          (W_F16) two f16 per word, element 2i in the low half
//   3 bias     array<f32>  [Cout]  (read only when flags & 1; input 0 bound as a dummy otherwise)
//   4 out      array<f32>  output rows [out_row0, out_row0 + out_rows) of [k·H, k·W, Cout]:
//                          element (oy, ox, co) at off_o + ((oy − out_row0)·k·W + ox)·Cout + co
// `ny` = ⌈out_rows / k⌉ bounds the input rows one phase row i reads in the chunk.
// Entry points: conv_transpose2d_cpu (lavapipe tuning, broadcast), conv_transpose2d_gpu (tiles).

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
@group(0) @binding(2) var<storage, read> w: array<u32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

override W_F16: bool = false;

fn load_w(i: u32) -> f32 {
    if (W_F16) {
        let pair = unpack2x16float(w[i >> 1u]);
        return select(pair.x, pair.y, (i & 1u) == 1u);
    }
    return bitcast<f32>(w[i]);
}

// Four consecutive weights starting at element i (all in range).
fn load_w4(i: u32) -> vec4<f32> {
    if (W_F16) {
        if ((i & 1u) == 0u) {
            let j = i >> 1u;
            return vec4<f32>(unpack2x16float(w[j]), unpack2x16float(w[j + 1u]));
        }
        return vec4<f32>(load_w(i), load_w(i + 1u), load_w(i + 2u), load_w(i + 3u));
    }
    return bitcast<vec4<f32>>(vec4<u32>(w[i], w[i + 1u], w[i + 2u], w[i + 3u]));
}

// The input rows [ylo, yhi] whose phase-i output row k·y + i falls in the chunk; yhi < ylo when
// none does (a chunk of fewer than k rows).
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

// ---- CPU-device (lavapipe) tuning: broadcast kernel ------------------------------------------
// A workgroup is 8 lanes along the output channels and owns one phase (i, j), 8 consecutive
// input pixels of it and a band of 128 output channels; lane l holds 8 pixels × 4 vec4 at
// channels band·128 + j'·32 + l·4, so weight loads are contiguous across lanes and every lane
// reads the same input value.
const CPU_PIX: u32 = 8u;
const CPU_BAND: u32 = 128u;

fn band(row: u32, c0: u32, full: bool) -> mat4x4<f32> {
    let i = row * p.cout + c0;
    if (full) {
        return mat4x4<f32>(load_w4(i), load_w4(i + 32u), load_w4(i + 64u), load_w4(i + 96u));
    }
    var m = mat4x4<f32>();
    for (var j = 0u; j < 4u; j++) {
        for (var e = 0u; e < 4u; e++) {
            if (c0 + j * 32u + e < p.cout) {
                m[j][e] = load_w(i + j * 32u + e);
            }
        }
    }
    return m;
}

@compute @workgroup_size(8)
fn conv_transpose2d_cpu(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lane: u32) {
    let phases = p.k * p.k;
    let blocks = (p.ny * p.w + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + CPU_BAND - 1u) / CPU_BAND;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * phases * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let phase = (flat / blocks) % phases;
    let c0 = (flat / (blocks * phases)) * CPU_BAND + lane * 4u;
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
    let full = c0 + 3u * 32u + 4u <= p.cout;
    var base: array<u32, 8>;
    for (var e = 0u; e < 8u; e++) {
        let px = pixel(min(q0 + e, nv - 1u), yr.x);
        base[e] = p.off_x + ((px.x - p.in_row0) * p.w + px.y) * p.cin;
    }
    var acc: array<array<vec4<f32>, 4>, 8>;
    for (var e = 0u; e < 8u; e++) {
        for (var j = 0u; j < 4u; j++) {
            acc[e][j] = vec4<f32>(0.0);
        }
    }
    let wrow = phase * p.cin;
    for (var ci = 0u; ci < p.cin; ci++) {
        let b = band(wrow + ci, c0, full);
        for (var e = 0u; e < 8u; e++) {
            let av = vec4<f32>(x[base[e] + ci]);
            acc[e][0] = fma(av, b[0], acc[e][0]);
            acc[e][1] = fma(av, b[1], acc[e][1]);
            acc[e][2] = fma(av, b[2], acc[e][2]);
            acc[e][3] = fma(av, b[3], acc[e][3]);
        }
    }
    for (var e = 0u; e < 8u; e++) {
        let q = q0 + e;
        if (q >= nv) {
            break;
        }
        let px = pixel(q, yr.x);
        for (var j = 0u; j < 4u; j++) {
            for (var l = 0u; l < 4u; l++) {
                let c = c0 + j * 32u + l;
                if (c < p.cout) {
                    store(px.x, px.y, pi, pj, c, acc[e][j][l]);
                }
            }
        }
    }
}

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
