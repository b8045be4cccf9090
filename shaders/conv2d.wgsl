// conv2d.wgsl — out[Ho, Wo, Cout] = bias + conv2d(x[H, W, Cin], W; kernel k, stride s, zero pad p),
// the 3×3 / k×k convolutions of the DPT head and (k = s = 16, p = 0) the patch embeddings.
// Ho = (H + 2p − k)/s + 1, Wo likewise; input pixel of output (oy, ox) and tap (ky, kx) is
// (oy·s − p + ky, ox·s − p + kx), zero outside [0, H) × [0, W).
//
// Compiled with common.wgsl, weights.wgsl and conv2d_common.wgsl prepended (Params, bias, out,
// store()). Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  input map, channels-last [H, W, Cin]; a window of rows starting at global
//                          row in_row0: element (iy, ix, ci) at off_x + ((iy − in_row0)·W + ix)·Cin + ci
//   2 w        array<u32>  weight [k·k·Cin, Cout] (matmul-like), element (ky, kx, ci, co) at
//                          ((ky·k + kx)·Cin + ci)·Cout + co: f32 bits, or (W_F16) two f16 per word,
//                          element 2i in the low half
//   3 bias     array<f32>  [Cout]  (read only when flags & 1; input 0 bound as a dummy otherwise)
//   4 out      array<f32>  output pixels [pix0, pix0 + npix) of the flat pixel index q = oy·Wo + ox,
//                          channels-last: element (q, co) at off_o + (q − pix0)·Cout + co
//   5 (unused) input 0 again, so the weight views sit at 6 and 7 as in matmul
//   6, 7       the weight buffer's vector views (weights.wgsl; W_VEC when Cout % 4 == 0)
// Entry points: conv2d_lavapipe and conv2d_lavapipe_wide (lavapipe tuning, broadcast; _wide when
// Cout % 256 == 0), conv2d_gpu (shared-memory tiles; ignores bindings 5 to 7).

@group(0) @binding(1) var<storage, read> x: array<f32>;

// ---- CPU-device (lavapipe) tuning: the no-shared-memory "broadcast" kernels ------------------
// A workgroup is 8 lanes along the output channels; it owns 16 consecutive output pixels (flat
// index, so small Wo wastes nothing) × a band of 32·J channels: lane l holds 16 pixels × J vec4
// at channels band·32J + j·32 + l·4 (j < J), so each j is one contiguous weight load across the
// lanes, and every lane reads the same input value (pixels come from the workgroup id only).
// conv2d_lavapipe has J = 4 (128 channels), conv2d_lavapipe_wide J = 8 (256 channels, for Cout % 256 == 0).
// On llvmpipe every storage load is a loop over the lanes with a bounds check each (a vec4 load:
// one such loop for four values), which costs far more than an FMA; so each weight vec4 feeds 16
// pixels and each input value 4·J channels. The 16·J accumulators and the per-pixel offsets are
// named variables, not arrays (indexed local arrays land in scratch memory). Channels past Cout
// (a ragged last band) read clamped weight indices and are never stored, so no lane branches.
// Per kernel row ky, when the 16 pixels' whole k-wide input run is inside the map (always when
// p = 0, e.g. the patch embedding), the (kx, ci) taps are one contiguous run of k·Cin values in
// both x and W; border blocks take a per-tap path with zero padding. Workgroups walk down the
// pixel blocks of one channel band before moving on, which keeps that band of W in cache.
// The two kernels are the same code unrolled for J = 4 and J = 8, generated from one template
// (shaders/conv2d_lavapipe.wgsl.in, tools/gen_conv_lavapipe.py): edit the template, not this block.

const CPU_PIX: u32 = 16u;

// Weights are read with weights.wgsl's load_wc (clamped indices for a ragged last band).

fn store4(q: u32, c: u32, v: vec4<f32>) {
    for (var e = 0u; e < 4u; e++) {
        if (c + e < p.cout) {
            store(q, c + e, v[e]);
        }
    }
}

// ---- begin generated: tools/gen_conv_lavapipe.py conv2d_lavapipe.wgsl.in conv2d_lavapipe=4 conv2d_lavapipe_wide=8 (do not edit by hand) ----
@compute @workgroup_size(8)
fn conv2d_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lane: u32) {
    let blocks = (p.npix + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + 128u - 1u) / 128u;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let cb = (flat / blocks) * 128u;
    let c0 = cb + lane * 4u;
    let wend = p.k * p.k * p.cin * p.cout;
    let k = p.k;
    let h = i32(p.h);
    let wi = i32(p.w);
    let kc = k * p.cin;
    let row_len = p.w * p.cin;
    let pad = i32(p.pad);
    // Input origin (top-left tap) of each pixel; the last block repeats its last pixel.
    let q_0 = p.pix0 + min(q0 + 0u, p.npix - 1u);
    let q_1 = p.pix0 + min(q0 + 1u, p.npix - 1u);
    let q_2 = p.pix0 + min(q0 + 2u, p.npix - 1u);
    let q_3 = p.pix0 + min(q0 + 3u, p.npix - 1u);
    let q_4 = p.pix0 + min(q0 + 4u, p.npix - 1u);
    let q_5 = p.pix0 + min(q0 + 5u, p.npix - 1u);
    let q_6 = p.pix0 + min(q0 + 6u, p.npix - 1u);
    let q_7 = p.pix0 + min(q0 + 7u, p.npix - 1u);
    let q_8 = p.pix0 + min(q0 + 8u, p.npix - 1u);
    let q_9 = p.pix0 + min(q0 + 9u, p.npix - 1u);
    let q_10 = p.pix0 + min(q0 + 10u, p.npix - 1u);
    let q_11 = p.pix0 + min(q0 + 11u, p.npix - 1u);
    let q_12 = p.pix0 + min(q0 + 12u, p.npix - 1u);
    let q_13 = p.pix0 + min(q0 + 13u, p.npix - 1u);
    let q_14 = p.pix0 + min(q0 + 14u, p.npix - 1u);
    let q_15 = p.pix0 + min(q0 + 15u, p.npix - 1u);
    let iy0_0 = i32((q_0 / p.wo) * p.stride) - pad;
    let iy0_1 = i32((q_1 / p.wo) * p.stride) - pad;
    let iy0_2 = i32((q_2 / p.wo) * p.stride) - pad;
    let iy0_3 = i32((q_3 / p.wo) * p.stride) - pad;
    let iy0_4 = i32((q_4 / p.wo) * p.stride) - pad;
    let iy0_5 = i32((q_5 / p.wo) * p.stride) - pad;
    let iy0_6 = i32((q_6 / p.wo) * p.stride) - pad;
    let iy0_7 = i32((q_7 / p.wo) * p.stride) - pad;
    let iy0_8 = i32((q_8 / p.wo) * p.stride) - pad;
    let iy0_9 = i32((q_9 / p.wo) * p.stride) - pad;
    let iy0_10 = i32((q_10 / p.wo) * p.stride) - pad;
    let iy0_11 = i32((q_11 / p.wo) * p.stride) - pad;
    let iy0_12 = i32((q_12 / p.wo) * p.stride) - pad;
    let iy0_13 = i32((q_13 / p.wo) * p.stride) - pad;
    let iy0_14 = i32((q_14 / p.wo) * p.stride) - pad;
    let iy0_15 = i32((q_15 / p.wo) * p.stride) - pad;
    let ix0_0 = i32((q_0 % p.wo) * p.stride) - pad;
    let ix0_1 = i32((q_1 % p.wo) * p.stride) - pad;
    let ix0_2 = i32((q_2 % p.wo) * p.stride) - pad;
    let ix0_3 = i32((q_3 % p.wo) * p.stride) - pad;
    let ix0_4 = i32((q_4 % p.wo) * p.stride) - pad;
    let ix0_5 = i32((q_5 % p.wo) * p.stride) - pad;
    let ix0_6 = i32((q_6 % p.wo) * p.stride) - pad;
    let ix0_7 = i32((q_7 % p.wo) * p.stride) - pad;
    let ix0_8 = i32((q_8 % p.wo) * p.stride) - pad;
    let ix0_9 = i32((q_9 % p.wo) * p.stride) - pad;
    let ix0_10 = i32((q_10 % p.wo) * p.stride) - pad;
    let ix0_11 = i32((q_11 % p.wo) * p.stride) - pad;
    let ix0_12 = i32((q_12 % p.wo) * p.stride) - pad;
    let ix0_13 = i32((q_13 % p.wo) * p.stride) - pad;
    let ix0_14 = i32((q_14 % p.wo) * p.stride) - pad;
    let ix0_15 = i32((q_15 % p.wo) * p.stride) - pad;
    // Every pixel's k-wide column run inside the map (always when p = 0).
    let cols_in = ix0_0 >= 0 && ix0_0 + i32(k) <= wi &&
        ix0_1 >= 0 && ix0_1 + i32(k) <= wi &&
        ix0_2 >= 0 && ix0_2 + i32(k) <= wi &&
        ix0_3 >= 0 && ix0_3 + i32(k) <= wi &&
        ix0_4 >= 0 && ix0_4 + i32(k) <= wi &&
        ix0_5 >= 0 && ix0_5 + i32(k) <= wi &&
        ix0_6 >= 0 && ix0_6 + i32(k) <= wi &&
        ix0_7 >= 0 && ix0_7 + i32(k) <= wi &&
        ix0_8 >= 0 && ix0_8 + i32(k) <= wi &&
        ix0_9 >= 0 && ix0_9 + i32(k) <= wi &&
        ix0_10 >= 0 && ix0_10 + i32(k) <= wi &&
        ix0_11 >= 0 && ix0_11 + i32(k) <= wi &&
        ix0_12 >= 0 && ix0_12 + i32(k) <= wi &&
        ix0_13 >= 0 && ix0_13 + i32(k) <= wi &&
        ix0_14 >= 0 && ix0_14 + i32(k) <= wi &&
        ix0_15 >= 0 && ix0_15 + i32(k) <= wi;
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
    for (var ky = 0u; ky < k; ky++) {
        let iy_0 = iy0_0 + i32(ky);
        let iy_1 = iy0_1 + i32(ky);
        let iy_2 = iy0_2 + i32(ky);
        let iy_3 = iy0_3 + i32(ky);
        let iy_4 = iy0_4 + i32(ky);
        let iy_5 = iy0_5 + i32(ky);
        let iy_6 = iy0_6 + i32(ky);
        let iy_7 = iy0_7 + i32(ky);
        let iy_8 = iy0_8 + i32(ky);
        let iy_9 = iy0_9 + i32(ky);
        let iy_10 = iy0_10 + i32(ky);
        let iy_11 = iy0_11 + i32(ky);
        let iy_12 = iy0_12 + i32(ky);
        let iy_13 = iy0_13 + i32(ky);
        let iy_14 = iy0_14 + i32(ky);
        let iy_15 = iy0_15 + i32(ky);
        let rok_0 = iy_0 >= 0 && iy_0 < h;
        let rok_1 = iy_1 >= 0 && iy_1 < h;
        let rok_2 = iy_2 >= 0 && iy_2 < h;
        let rok_3 = iy_3 >= 0 && iy_3 < h;
        let rok_4 = iy_4 >= 0 && iy_4 < h;
        let rok_5 = iy_5 >= 0 && iy_5 < h;
        let rok_6 = iy_6 >= 0 && iy_6 < h;
        let rok_7 = iy_7 >= 0 && iy_7 < h;
        let rok_8 = iy_8 >= 0 && iy_8 < h;
        let rok_9 = iy_9 >= 0 && iy_9 < h;
        let rok_10 = iy_10 >= 0 && iy_10 < h;
        let rok_11 = iy_11 >= 0 && iy_11 < h;
        let rok_12 = iy_12 >= 0 && iy_12 < h;
        let rok_13 = iy_13 >= 0 && iy_13 < h;
        let rok_14 = iy_14 >= 0 && iy_14 < h;
        let rok_15 = iy_15 >= 0 && iy_15 < h;
        // Row starts in the window; rows outside the map point at its first row (read, then zeroed).
        let rb_0 = p.off_x + (u32(select(i32(p.in_row0), iy_0, rok_0)) - p.in_row0) * row_len;
        let rb_1 = p.off_x + (u32(select(i32(p.in_row0), iy_1, rok_1)) - p.in_row0) * row_len;
        let rb_2 = p.off_x + (u32(select(i32(p.in_row0), iy_2, rok_2)) - p.in_row0) * row_len;
        let rb_3 = p.off_x + (u32(select(i32(p.in_row0), iy_3, rok_3)) - p.in_row0) * row_len;
        let rb_4 = p.off_x + (u32(select(i32(p.in_row0), iy_4, rok_4)) - p.in_row0) * row_len;
        let rb_5 = p.off_x + (u32(select(i32(p.in_row0), iy_5, rok_5)) - p.in_row0) * row_len;
        let rb_6 = p.off_x + (u32(select(i32(p.in_row0), iy_6, rok_6)) - p.in_row0) * row_len;
        let rb_7 = p.off_x + (u32(select(i32(p.in_row0), iy_7, rok_7)) - p.in_row0) * row_len;
        let rb_8 = p.off_x + (u32(select(i32(p.in_row0), iy_8, rok_8)) - p.in_row0) * row_len;
        let rb_9 = p.off_x + (u32(select(i32(p.in_row0), iy_9, rok_9)) - p.in_row0) * row_len;
        let rb_10 = p.off_x + (u32(select(i32(p.in_row0), iy_10, rok_10)) - p.in_row0) * row_len;
        let rb_11 = p.off_x + (u32(select(i32(p.in_row0), iy_11, rok_11)) - p.in_row0) * row_len;
        let rb_12 = p.off_x + (u32(select(i32(p.in_row0), iy_12, rok_12)) - p.in_row0) * row_len;
        let rb_13 = p.off_x + (u32(select(i32(p.in_row0), iy_13, rok_13)) - p.in_row0) * row_len;
        let rb_14 = p.off_x + (u32(select(i32(p.in_row0), iy_14, rok_14)) - p.in_row0) * row_len;
        let rb_15 = p.off_x + (u32(select(i32(p.in_row0), iy_15, rok_15)) - p.in_row0) * row_len;
        let wrow = ky * kc;
        if (cols_in && rok_0 && rok_1 && rok_2 && rok_3 && rok_4 && rok_5 && rok_6 && rok_7 && rok_8 && rok_9 && rok_10 && rok_11 && rok_12 && rok_13 && rok_14 && rok_15) {
            // The k·Cin taps of this kernel row are contiguous in x and in W.
            let b_0 = rb_0 + u32(ix0_0) * p.cin;
            let b_1 = rb_1 + u32(ix0_1) * p.cin;
            let b_2 = rb_2 + u32(ix0_2) * p.cin;
            let b_3 = rb_3 + u32(ix0_3) * p.cin;
            let b_4 = rb_4 + u32(ix0_4) * p.cin;
            let b_5 = rb_5 + u32(ix0_5) * p.cin;
            let b_6 = rb_6 + u32(ix0_6) * p.cin;
            let b_7 = rb_7 + u32(ix0_7) * p.cin;
            let b_8 = rb_8 + u32(ix0_8) * p.cin;
            let b_9 = rb_9 + u32(ix0_9) * p.cin;
            let b_10 = rb_10 + u32(ix0_10) * p.cin;
            let b_11 = rb_11 + u32(ix0_11) * p.cin;
            let b_12 = rb_12 + u32(ix0_12) * p.cin;
            let b_13 = rb_13 + u32(ix0_13) * p.cin;
            let b_14 = rb_14 + u32(ix0_14) * p.cin;
            let b_15 = rb_15 + u32(ix0_15) * p.cin;
            for (var t = 0u; t < kc; t++) {
                let wr = (wrow + t) * p.cout + c0;
                let w0 = load_wc(wr + 0u, wend);
                let w1 = load_wc(wr + 32u, wend);
                let w2 = load_wc(wr + 64u, wend);
                let w3 = load_wc(wr + 96u, wend);
                let a0 = vec4<f32>(x[b_0 + t]);
                acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3);
                let a1 = vec4<f32>(x[b_1 + t]);
                acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3);
                let a2 = vec4<f32>(x[b_2 + t]);
                acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3);
                let a3 = vec4<f32>(x[b_3 + t]);
                acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3);
                let a4 = vec4<f32>(x[b_4 + t]);
                acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3);
                let a5 = vec4<f32>(x[b_5 + t]);
                acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3);
                let a6 = vec4<f32>(x[b_6 + t]);
                acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3);
                let a7 = vec4<f32>(x[b_7 + t]);
                acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3);
                let a8 = vec4<f32>(x[b_8 + t]);
                acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3);
                let a9 = vec4<f32>(x[b_9 + t]);
                acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3);
                let a10 = vec4<f32>(x[b_10 + t]);
                acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3);
                let a11 = vec4<f32>(x[b_11 + t]);
                acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3);
                let a12 = vec4<f32>(x[b_12 + t]);
                acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3);
                let a13 = vec4<f32>(x[b_13 + t]);
                acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3);
                let a14 = vec4<f32>(x[b_14 + t]);
                acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3);
                let a15 = vec4<f32>(x[b_15 + t]);
                acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3);
            }
        } else {
            // Border block: tap by tap, zero outside the map.
            for (var kx = 0u; kx < k; kx++) {
                let ix_0 = ix0_0 + i32(kx);
                let ix_1 = ix0_1 + i32(kx);
                let ix_2 = ix0_2 + i32(kx);
                let ix_3 = ix0_3 + i32(kx);
                let ix_4 = ix0_4 + i32(kx);
                let ix_5 = ix0_5 + i32(kx);
                let ix_6 = ix0_6 + i32(kx);
                let ix_7 = ix0_7 + i32(kx);
                let ix_8 = ix0_8 + i32(kx);
                let ix_9 = ix0_9 + i32(kx);
                let ix_10 = ix0_10 + i32(kx);
                let ix_11 = ix0_11 + i32(kx);
                let ix_12 = ix0_12 + i32(kx);
                let ix_13 = ix0_13 + i32(kx);
                let ix_14 = ix0_14 + i32(kx);
                let ix_15 = ix0_15 + i32(kx);
                let ok_0 = rok_0 && ix_0 >= 0 && ix_0 < wi;
                let ok_1 = rok_1 && ix_1 >= 0 && ix_1 < wi;
                let ok_2 = rok_2 && ix_2 >= 0 && ix_2 < wi;
                let ok_3 = rok_3 && ix_3 >= 0 && ix_3 < wi;
                let ok_4 = rok_4 && ix_4 >= 0 && ix_4 < wi;
                let ok_5 = rok_5 && ix_5 >= 0 && ix_5 < wi;
                let ok_6 = rok_6 && ix_6 >= 0 && ix_6 < wi;
                let ok_7 = rok_7 && ix_7 >= 0 && ix_7 < wi;
                let ok_8 = rok_8 && ix_8 >= 0 && ix_8 < wi;
                let ok_9 = rok_9 && ix_9 >= 0 && ix_9 < wi;
                let ok_10 = rok_10 && ix_10 >= 0 && ix_10 < wi;
                let ok_11 = rok_11 && ix_11 >= 0 && ix_11 < wi;
                let ok_12 = rok_12 && ix_12 >= 0 && ix_12 < wi;
                let ok_13 = rok_13 && ix_13 >= 0 && ix_13 < wi;
                let ok_14 = rok_14 && ix_14 >= 0 && ix_14 < wi;
                let ok_15 = rok_15 && ix_15 >= 0 && ix_15 < wi;
                let b_0 = rb_0 + select(0u, u32(ix_0) * p.cin, ok_0);
                let b_1 = rb_1 + select(0u, u32(ix_1) * p.cin, ok_1);
                let b_2 = rb_2 + select(0u, u32(ix_2) * p.cin, ok_2);
                let b_3 = rb_3 + select(0u, u32(ix_3) * p.cin, ok_3);
                let b_4 = rb_4 + select(0u, u32(ix_4) * p.cin, ok_4);
                let b_5 = rb_5 + select(0u, u32(ix_5) * p.cin, ok_5);
                let b_6 = rb_6 + select(0u, u32(ix_6) * p.cin, ok_6);
                let b_7 = rb_7 + select(0u, u32(ix_7) * p.cin, ok_7);
                let b_8 = rb_8 + select(0u, u32(ix_8) * p.cin, ok_8);
                let b_9 = rb_9 + select(0u, u32(ix_9) * p.cin, ok_9);
                let b_10 = rb_10 + select(0u, u32(ix_10) * p.cin, ok_10);
                let b_11 = rb_11 + select(0u, u32(ix_11) * p.cin, ok_11);
                let b_12 = rb_12 + select(0u, u32(ix_12) * p.cin, ok_12);
                let b_13 = rb_13 + select(0u, u32(ix_13) * p.cin, ok_13);
                let b_14 = rb_14 + select(0u, u32(ix_14) * p.cin, ok_14);
                let b_15 = rb_15 + select(0u, u32(ix_15) * p.cin, ok_15);
                let trow = wrow + kx * p.cin;
                for (var ci = 0u; ci < p.cin; ci++) {
                    let wr = (trow + ci) * p.cout + c0;
                    let w0 = load_wc(wr + 0u, wend);
                    let w1 = load_wc(wr + 32u, wend);
                    let w2 = load_wc(wr + 64u, wend);
                    let w3 = load_wc(wr + 96u, wend);
                    let a0 = vec4<f32>(select(0.0, x[b_0 + ci], ok_0));
                    acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3);
                    let a1 = vec4<f32>(select(0.0, x[b_1 + ci], ok_1));
                    acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3);
                    let a2 = vec4<f32>(select(0.0, x[b_2 + ci], ok_2));
                    acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3);
                    let a3 = vec4<f32>(select(0.0, x[b_3 + ci], ok_3));
                    acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3);
                    let a4 = vec4<f32>(select(0.0, x[b_4 + ci], ok_4));
                    acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3);
                    let a5 = vec4<f32>(select(0.0, x[b_5 + ci], ok_5));
                    acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3);
                    let a6 = vec4<f32>(select(0.0, x[b_6 + ci], ok_6));
                    acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3);
                    let a7 = vec4<f32>(select(0.0, x[b_7 + ci], ok_7));
                    acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3);
                    let a8 = vec4<f32>(select(0.0, x[b_8 + ci], ok_8));
                    acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3);
                    let a9 = vec4<f32>(select(0.0, x[b_9 + ci], ok_9));
                    acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3);
                    let a10 = vec4<f32>(select(0.0, x[b_10 + ci], ok_10));
                    acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3);
                    let a11 = vec4<f32>(select(0.0, x[b_11 + ci], ok_11));
                    acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3);
                    let a12 = vec4<f32>(select(0.0, x[b_12 + ci], ok_12));
                    acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3);
                    let a13 = vec4<f32>(select(0.0, x[b_13 + ci], ok_13));
                    acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3);
                    let a14 = vec4<f32>(select(0.0, x[b_14 + ci], ok_14));
                    acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3);
                    let a15 = vec4<f32>(select(0.0, x[b_15 + ci], ok_15));
                    acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3);
                }
            }
        }
    }
    if (q0 + 0u < p.npix) {
        store4(q0 + 0u, c0 + 0u, acc0_0);
        store4(q0 + 0u, c0 + 32u, acc0_1);
        store4(q0 + 0u, c0 + 64u, acc0_2);
        store4(q0 + 0u, c0 + 96u, acc0_3);
    }
    if (q0 + 1u < p.npix) {
        store4(q0 + 1u, c0 + 0u, acc1_0);
        store4(q0 + 1u, c0 + 32u, acc1_1);
        store4(q0 + 1u, c0 + 64u, acc1_2);
        store4(q0 + 1u, c0 + 96u, acc1_3);
    }
    if (q0 + 2u < p.npix) {
        store4(q0 + 2u, c0 + 0u, acc2_0);
        store4(q0 + 2u, c0 + 32u, acc2_1);
        store4(q0 + 2u, c0 + 64u, acc2_2);
        store4(q0 + 2u, c0 + 96u, acc2_3);
    }
    if (q0 + 3u < p.npix) {
        store4(q0 + 3u, c0 + 0u, acc3_0);
        store4(q0 + 3u, c0 + 32u, acc3_1);
        store4(q0 + 3u, c0 + 64u, acc3_2);
        store4(q0 + 3u, c0 + 96u, acc3_3);
    }
    if (q0 + 4u < p.npix) {
        store4(q0 + 4u, c0 + 0u, acc4_0);
        store4(q0 + 4u, c0 + 32u, acc4_1);
        store4(q0 + 4u, c0 + 64u, acc4_2);
        store4(q0 + 4u, c0 + 96u, acc4_3);
    }
    if (q0 + 5u < p.npix) {
        store4(q0 + 5u, c0 + 0u, acc5_0);
        store4(q0 + 5u, c0 + 32u, acc5_1);
        store4(q0 + 5u, c0 + 64u, acc5_2);
        store4(q0 + 5u, c0 + 96u, acc5_3);
    }
    if (q0 + 6u < p.npix) {
        store4(q0 + 6u, c0 + 0u, acc6_0);
        store4(q0 + 6u, c0 + 32u, acc6_1);
        store4(q0 + 6u, c0 + 64u, acc6_2);
        store4(q0 + 6u, c0 + 96u, acc6_3);
    }
    if (q0 + 7u < p.npix) {
        store4(q0 + 7u, c0 + 0u, acc7_0);
        store4(q0 + 7u, c0 + 32u, acc7_1);
        store4(q0 + 7u, c0 + 64u, acc7_2);
        store4(q0 + 7u, c0 + 96u, acc7_3);
    }
    if (q0 + 8u < p.npix) {
        store4(q0 + 8u, c0 + 0u, acc8_0);
        store4(q0 + 8u, c0 + 32u, acc8_1);
        store4(q0 + 8u, c0 + 64u, acc8_2);
        store4(q0 + 8u, c0 + 96u, acc8_3);
    }
    if (q0 + 9u < p.npix) {
        store4(q0 + 9u, c0 + 0u, acc9_0);
        store4(q0 + 9u, c0 + 32u, acc9_1);
        store4(q0 + 9u, c0 + 64u, acc9_2);
        store4(q0 + 9u, c0 + 96u, acc9_3);
    }
    if (q0 + 10u < p.npix) {
        store4(q0 + 10u, c0 + 0u, acc10_0);
        store4(q0 + 10u, c0 + 32u, acc10_1);
        store4(q0 + 10u, c0 + 64u, acc10_2);
        store4(q0 + 10u, c0 + 96u, acc10_3);
    }
    if (q0 + 11u < p.npix) {
        store4(q0 + 11u, c0 + 0u, acc11_0);
        store4(q0 + 11u, c0 + 32u, acc11_1);
        store4(q0 + 11u, c0 + 64u, acc11_2);
        store4(q0 + 11u, c0 + 96u, acc11_3);
    }
    if (q0 + 12u < p.npix) {
        store4(q0 + 12u, c0 + 0u, acc12_0);
        store4(q0 + 12u, c0 + 32u, acc12_1);
        store4(q0 + 12u, c0 + 64u, acc12_2);
        store4(q0 + 12u, c0 + 96u, acc12_3);
    }
    if (q0 + 13u < p.npix) {
        store4(q0 + 13u, c0 + 0u, acc13_0);
        store4(q0 + 13u, c0 + 32u, acc13_1);
        store4(q0 + 13u, c0 + 64u, acc13_2);
        store4(q0 + 13u, c0 + 96u, acc13_3);
    }
    if (q0 + 14u < p.npix) {
        store4(q0 + 14u, c0 + 0u, acc14_0);
        store4(q0 + 14u, c0 + 32u, acc14_1);
        store4(q0 + 14u, c0 + 64u, acc14_2);
        store4(q0 + 14u, c0 + 96u, acc14_3);
    }
    if (q0 + 15u < p.npix) {
        store4(q0 + 15u, c0 + 0u, acc15_0);
        store4(q0 + 15u, c0 + 32u, acc15_1);
        store4(q0 + 15u, c0 + 64u, acc15_2);
        store4(q0 + 15u, c0 + 96u, acc15_3);
    }
}

@compute @workgroup_size(8)
fn conv2d_lavapipe_wide(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lane: u32) {
    let blocks = (p.npix + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + 256u - 1u) / 256u;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let cb = (flat / blocks) * 256u;
    let c0 = cb + lane * 4u;
    let wend = p.k * p.k * p.cin * p.cout;
    let k = p.k;
    let h = i32(p.h);
    let wi = i32(p.w);
    let kc = k * p.cin;
    let row_len = p.w * p.cin;
    let pad = i32(p.pad);
    // Input origin (top-left tap) of each pixel; the last block repeats its last pixel.
    let q_0 = p.pix0 + min(q0 + 0u, p.npix - 1u);
    let q_1 = p.pix0 + min(q0 + 1u, p.npix - 1u);
    let q_2 = p.pix0 + min(q0 + 2u, p.npix - 1u);
    let q_3 = p.pix0 + min(q0 + 3u, p.npix - 1u);
    let q_4 = p.pix0 + min(q0 + 4u, p.npix - 1u);
    let q_5 = p.pix0 + min(q0 + 5u, p.npix - 1u);
    let q_6 = p.pix0 + min(q0 + 6u, p.npix - 1u);
    let q_7 = p.pix0 + min(q0 + 7u, p.npix - 1u);
    let q_8 = p.pix0 + min(q0 + 8u, p.npix - 1u);
    let q_9 = p.pix0 + min(q0 + 9u, p.npix - 1u);
    let q_10 = p.pix0 + min(q0 + 10u, p.npix - 1u);
    let q_11 = p.pix0 + min(q0 + 11u, p.npix - 1u);
    let q_12 = p.pix0 + min(q0 + 12u, p.npix - 1u);
    let q_13 = p.pix0 + min(q0 + 13u, p.npix - 1u);
    let q_14 = p.pix0 + min(q0 + 14u, p.npix - 1u);
    let q_15 = p.pix0 + min(q0 + 15u, p.npix - 1u);
    let iy0_0 = i32((q_0 / p.wo) * p.stride) - pad;
    let iy0_1 = i32((q_1 / p.wo) * p.stride) - pad;
    let iy0_2 = i32((q_2 / p.wo) * p.stride) - pad;
    let iy0_3 = i32((q_3 / p.wo) * p.stride) - pad;
    let iy0_4 = i32((q_4 / p.wo) * p.stride) - pad;
    let iy0_5 = i32((q_5 / p.wo) * p.stride) - pad;
    let iy0_6 = i32((q_6 / p.wo) * p.stride) - pad;
    let iy0_7 = i32((q_7 / p.wo) * p.stride) - pad;
    let iy0_8 = i32((q_8 / p.wo) * p.stride) - pad;
    let iy0_9 = i32((q_9 / p.wo) * p.stride) - pad;
    let iy0_10 = i32((q_10 / p.wo) * p.stride) - pad;
    let iy0_11 = i32((q_11 / p.wo) * p.stride) - pad;
    let iy0_12 = i32((q_12 / p.wo) * p.stride) - pad;
    let iy0_13 = i32((q_13 / p.wo) * p.stride) - pad;
    let iy0_14 = i32((q_14 / p.wo) * p.stride) - pad;
    let iy0_15 = i32((q_15 / p.wo) * p.stride) - pad;
    let ix0_0 = i32((q_0 % p.wo) * p.stride) - pad;
    let ix0_1 = i32((q_1 % p.wo) * p.stride) - pad;
    let ix0_2 = i32((q_2 % p.wo) * p.stride) - pad;
    let ix0_3 = i32((q_3 % p.wo) * p.stride) - pad;
    let ix0_4 = i32((q_4 % p.wo) * p.stride) - pad;
    let ix0_5 = i32((q_5 % p.wo) * p.stride) - pad;
    let ix0_6 = i32((q_6 % p.wo) * p.stride) - pad;
    let ix0_7 = i32((q_7 % p.wo) * p.stride) - pad;
    let ix0_8 = i32((q_8 % p.wo) * p.stride) - pad;
    let ix0_9 = i32((q_9 % p.wo) * p.stride) - pad;
    let ix0_10 = i32((q_10 % p.wo) * p.stride) - pad;
    let ix0_11 = i32((q_11 % p.wo) * p.stride) - pad;
    let ix0_12 = i32((q_12 % p.wo) * p.stride) - pad;
    let ix0_13 = i32((q_13 % p.wo) * p.stride) - pad;
    let ix0_14 = i32((q_14 % p.wo) * p.stride) - pad;
    let ix0_15 = i32((q_15 % p.wo) * p.stride) - pad;
    // Every pixel's k-wide column run inside the map (always when p = 0).
    let cols_in = ix0_0 >= 0 && ix0_0 + i32(k) <= wi &&
        ix0_1 >= 0 && ix0_1 + i32(k) <= wi &&
        ix0_2 >= 0 && ix0_2 + i32(k) <= wi &&
        ix0_3 >= 0 && ix0_3 + i32(k) <= wi &&
        ix0_4 >= 0 && ix0_4 + i32(k) <= wi &&
        ix0_5 >= 0 && ix0_5 + i32(k) <= wi &&
        ix0_6 >= 0 && ix0_6 + i32(k) <= wi &&
        ix0_7 >= 0 && ix0_7 + i32(k) <= wi &&
        ix0_8 >= 0 && ix0_8 + i32(k) <= wi &&
        ix0_9 >= 0 && ix0_9 + i32(k) <= wi &&
        ix0_10 >= 0 && ix0_10 + i32(k) <= wi &&
        ix0_11 >= 0 && ix0_11 + i32(k) <= wi &&
        ix0_12 >= 0 && ix0_12 + i32(k) <= wi &&
        ix0_13 >= 0 && ix0_13 + i32(k) <= wi &&
        ix0_14 >= 0 && ix0_14 + i32(k) <= wi &&
        ix0_15 >= 0 && ix0_15 + i32(k) <= wi;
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
    for (var ky = 0u; ky < k; ky++) {
        let iy_0 = iy0_0 + i32(ky);
        let iy_1 = iy0_1 + i32(ky);
        let iy_2 = iy0_2 + i32(ky);
        let iy_3 = iy0_3 + i32(ky);
        let iy_4 = iy0_4 + i32(ky);
        let iy_5 = iy0_5 + i32(ky);
        let iy_6 = iy0_6 + i32(ky);
        let iy_7 = iy0_7 + i32(ky);
        let iy_8 = iy0_8 + i32(ky);
        let iy_9 = iy0_9 + i32(ky);
        let iy_10 = iy0_10 + i32(ky);
        let iy_11 = iy0_11 + i32(ky);
        let iy_12 = iy0_12 + i32(ky);
        let iy_13 = iy0_13 + i32(ky);
        let iy_14 = iy0_14 + i32(ky);
        let iy_15 = iy0_15 + i32(ky);
        let rok_0 = iy_0 >= 0 && iy_0 < h;
        let rok_1 = iy_1 >= 0 && iy_1 < h;
        let rok_2 = iy_2 >= 0 && iy_2 < h;
        let rok_3 = iy_3 >= 0 && iy_3 < h;
        let rok_4 = iy_4 >= 0 && iy_4 < h;
        let rok_5 = iy_5 >= 0 && iy_5 < h;
        let rok_6 = iy_6 >= 0 && iy_6 < h;
        let rok_7 = iy_7 >= 0 && iy_7 < h;
        let rok_8 = iy_8 >= 0 && iy_8 < h;
        let rok_9 = iy_9 >= 0 && iy_9 < h;
        let rok_10 = iy_10 >= 0 && iy_10 < h;
        let rok_11 = iy_11 >= 0 && iy_11 < h;
        let rok_12 = iy_12 >= 0 && iy_12 < h;
        let rok_13 = iy_13 >= 0 && iy_13 < h;
        let rok_14 = iy_14 >= 0 && iy_14 < h;
        let rok_15 = iy_15 >= 0 && iy_15 < h;
        // Row starts in the window; rows outside the map point at its first row (read, then zeroed).
        let rb_0 = p.off_x + (u32(select(i32(p.in_row0), iy_0, rok_0)) - p.in_row0) * row_len;
        let rb_1 = p.off_x + (u32(select(i32(p.in_row0), iy_1, rok_1)) - p.in_row0) * row_len;
        let rb_2 = p.off_x + (u32(select(i32(p.in_row0), iy_2, rok_2)) - p.in_row0) * row_len;
        let rb_3 = p.off_x + (u32(select(i32(p.in_row0), iy_3, rok_3)) - p.in_row0) * row_len;
        let rb_4 = p.off_x + (u32(select(i32(p.in_row0), iy_4, rok_4)) - p.in_row0) * row_len;
        let rb_5 = p.off_x + (u32(select(i32(p.in_row0), iy_5, rok_5)) - p.in_row0) * row_len;
        let rb_6 = p.off_x + (u32(select(i32(p.in_row0), iy_6, rok_6)) - p.in_row0) * row_len;
        let rb_7 = p.off_x + (u32(select(i32(p.in_row0), iy_7, rok_7)) - p.in_row0) * row_len;
        let rb_8 = p.off_x + (u32(select(i32(p.in_row0), iy_8, rok_8)) - p.in_row0) * row_len;
        let rb_9 = p.off_x + (u32(select(i32(p.in_row0), iy_9, rok_9)) - p.in_row0) * row_len;
        let rb_10 = p.off_x + (u32(select(i32(p.in_row0), iy_10, rok_10)) - p.in_row0) * row_len;
        let rb_11 = p.off_x + (u32(select(i32(p.in_row0), iy_11, rok_11)) - p.in_row0) * row_len;
        let rb_12 = p.off_x + (u32(select(i32(p.in_row0), iy_12, rok_12)) - p.in_row0) * row_len;
        let rb_13 = p.off_x + (u32(select(i32(p.in_row0), iy_13, rok_13)) - p.in_row0) * row_len;
        let rb_14 = p.off_x + (u32(select(i32(p.in_row0), iy_14, rok_14)) - p.in_row0) * row_len;
        let rb_15 = p.off_x + (u32(select(i32(p.in_row0), iy_15, rok_15)) - p.in_row0) * row_len;
        let wrow = ky * kc;
        if (cols_in && rok_0 && rok_1 && rok_2 && rok_3 && rok_4 && rok_5 && rok_6 && rok_7 && rok_8 && rok_9 && rok_10 && rok_11 && rok_12 && rok_13 && rok_14 && rok_15) {
            // The k·Cin taps of this kernel row are contiguous in x and in W.
            let b_0 = rb_0 + u32(ix0_0) * p.cin;
            let b_1 = rb_1 + u32(ix0_1) * p.cin;
            let b_2 = rb_2 + u32(ix0_2) * p.cin;
            let b_3 = rb_3 + u32(ix0_3) * p.cin;
            let b_4 = rb_4 + u32(ix0_4) * p.cin;
            let b_5 = rb_5 + u32(ix0_5) * p.cin;
            let b_6 = rb_6 + u32(ix0_6) * p.cin;
            let b_7 = rb_7 + u32(ix0_7) * p.cin;
            let b_8 = rb_8 + u32(ix0_8) * p.cin;
            let b_9 = rb_9 + u32(ix0_9) * p.cin;
            let b_10 = rb_10 + u32(ix0_10) * p.cin;
            let b_11 = rb_11 + u32(ix0_11) * p.cin;
            let b_12 = rb_12 + u32(ix0_12) * p.cin;
            let b_13 = rb_13 + u32(ix0_13) * p.cin;
            let b_14 = rb_14 + u32(ix0_14) * p.cin;
            let b_15 = rb_15 + u32(ix0_15) * p.cin;
            for (var t = 0u; t < kc; t++) {
                let wr = (wrow + t) * p.cout + c0;
                let w0 = load_wc(wr + 0u, wend);
                let w1 = load_wc(wr + 32u, wend);
                let w2 = load_wc(wr + 64u, wend);
                let w3 = load_wc(wr + 96u, wend);
                let w4 = load_wc(wr + 128u, wend);
                let w5 = load_wc(wr + 160u, wend);
                let w6 = load_wc(wr + 192u, wend);
                let w7 = load_wc(wr + 224u, wend);
                let a0 = vec4<f32>(x[b_0 + t]);
                acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3); acc0_4 = fma(a0, w4, acc0_4); acc0_5 = fma(a0, w5, acc0_5); acc0_6 = fma(a0, w6, acc0_6); acc0_7 = fma(a0, w7, acc0_7);
                let a1 = vec4<f32>(x[b_1 + t]);
                acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3); acc1_4 = fma(a1, w4, acc1_4); acc1_5 = fma(a1, w5, acc1_5); acc1_6 = fma(a1, w6, acc1_6); acc1_7 = fma(a1, w7, acc1_7);
                let a2 = vec4<f32>(x[b_2 + t]);
                acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3); acc2_4 = fma(a2, w4, acc2_4); acc2_5 = fma(a2, w5, acc2_5); acc2_6 = fma(a2, w6, acc2_6); acc2_7 = fma(a2, w7, acc2_7);
                let a3 = vec4<f32>(x[b_3 + t]);
                acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3); acc3_4 = fma(a3, w4, acc3_4); acc3_5 = fma(a3, w5, acc3_5); acc3_6 = fma(a3, w6, acc3_6); acc3_7 = fma(a3, w7, acc3_7);
                let a4 = vec4<f32>(x[b_4 + t]);
                acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3); acc4_4 = fma(a4, w4, acc4_4); acc4_5 = fma(a4, w5, acc4_5); acc4_6 = fma(a4, w6, acc4_6); acc4_7 = fma(a4, w7, acc4_7);
                let a5 = vec4<f32>(x[b_5 + t]);
                acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3); acc5_4 = fma(a5, w4, acc5_4); acc5_5 = fma(a5, w5, acc5_5); acc5_6 = fma(a5, w6, acc5_6); acc5_7 = fma(a5, w7, acc5_7);
                let a6 = vec4<f32>(x[b_6 + t]);
                acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3); acc6_4 = fma(a6, w4, acc6_4); acc6_5 = fma(a6, w5, acc6_5); acc6_6 = fma(a6, w6, acc6_6); acc6_7 = fma(a6, w7, acc6_7);
                let a7 = vec4<f32>(x[b_7 + t]);
                acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3); acc7_4 = fma(a7, w4, acc7_4); acc7_5 = fma(a7, w5, acc7_5); acc7_6 = fma(a7, w6, acc7_6); acc7_7 = fma(a7, w7, acc7_7);
                let a8 = vec4<f32>(x[b_8 + t]);
                acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3); acc8_4 = fma(a8, w4, acc8_4); acc8_5 = fma(a8, w5, acc8_5); acc8_6 = fma(a8, w6, acc8_6); acc8_7 = fma(a8, w7, acc8_7);
                let a9 = vec4<f32>(x[b_9 + t]);
                acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3); acc9_4 = fma(a9, w4, acc9_4); acc9_5 = fma(a9, w5, acc9_5); acc9_6 = fma(a9, w6, acc9_6); acc9_7 = fma(a9, w7, acc9_7);
                let a10 = vec4<f32>(x[b_10 + t]);
                acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3); acc10_4 = fma(a10, w4, acc10_4); acc10_5 = fma(a10, w5, acc10_5); acc10_6 = fma(a10, w6, acc10_6); acc10_7 = fma(a10, w7, acc10_7);
                let a11 = vec4<f32>(x[b_11 + t]);
                acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3); acc11_4 = fma(a11, w4, acc11_4); acc11_5 = fma(a11, w5, acc11_5); acc11_6 = fma(a11, w6, acc11_6); acc11_7 = fma(a11, w7, acc11_7);
                let a12 = vec4<f32>(x[b_12 + t]);
                acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3); acc12_4 = fma(a12, w4, acc12_4); acc12_5 = fma(a12, w5, acc12_5); acc12_6 = fma(a12, w6, acc12_6); acc12_7 = fma(a12, w7, acc12_7);
                let a13 = vec4<f32>(x[b_13 + t]);
                acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3); acc13_4 = fma(a13, w4, acc13_4); acc13_5 = fma(a13, w5, acc13_5); acc13_6 = fma(a13, w6, acc13_6); acc13_7 = fma(a13, w7, acc13_7);
                let a14 = vec4<f32>(x[b_14 + t]);
                acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3); acc14_4 = fma(a14, w4, acc14_4); acc14_5 = fma(a14, w5, acc14_5); acc14_6 = fma(a14, w6, acc14_6); acc14_7 = fma(a14, w7, acc14_7);
                let a15 = vec4<f32>(x[b_15 + t]);
                acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3); acc15_4 = fma(a15, w4, acc15_4); acc15_5 = fma(a15, w5, acc15_5); acc15_6 = fma(a15, w6, acc15_6); acc15_7 = fma(a15, w7, acc15_7);
            }
        } else {
            // Border block: tap by tap, zero outside the map.
            for (var kx = 0u; kx < k; kx++) {
                let ix_0 = ix0_0 + i32(kx);
                let ix_1 = ix0_1 + i32(kx);
                let ix_2 = ix0_2 + i32(kx);
                let ix_3 = ix0_3 + i32(kx);
                let ix_4 = ix0_4 + i32(kx);
                let ix_5 = ix0_5 + i32(kx);
                let ix_6 = ix0_6 + i32(kx);
                let ix_7 = ix0_7 + i32(kx);
                let ix_8 = ix0_8 + i32(kx);
                let ix_9 = ix0_9 + i32(kx);
                let ix_10 = ix0_10 + i32(kx);
                let ix_11 = ix0_11 + i32(kx);
                let ix_12 = ix0_12 + i32(kx);
                let ix_13 = ix0_13 + i32(kx);
                let ix_14 = ix0_14 + i32(kx);
                let ix_15 = ix0_15 + i32(kx);
                let ok_0 = rok_0 && ix_0 >= 0 && ix_0 < wi;
                let ok_1 = rok_1 && ix_1 >= 0 && ix_1 < wi;
                let ok_2 = rok_2 && ix_2 >= 0 && ix_2 < wi;
                let ok_3 = rok_3 && ix_3 >= 0 && ix_3 < wi;
                let ok_4 = rok_4 && ix_4 >= 0 && ix_4 < wi;
                let ok_5 = rok_5 && ix_5 >= 0 && ix_5 < wi;
                let ok_6 = rok_6 && ix_6 >= 0 && ix_6 < wi;
                let ok_7 = rok_7 && ix_7 >= 0 && ix_7 < wi;
                let ok_8 = rok_8 && ix_8 >= 0 && ix_8 < wi;
                let ok_9 = rok_9 && ix_9 >= 0 && ix_9 < wi;
                let ok_10 = rok_10 && ix_10 >= 0 && ix_10 < wi;
                let ok_11 = rok_11 && ix_11 >= 0 && ix_11 < wi;
                let ok_12 = rok_12 && ix_12 >= 0 && ix_12 < wi;
                let ok_13 = rok_13 && ix_13 >= 0 && ix_13 < wi;
                let ok_14 = rok_14 && ix_14 >= 0 && ix_14 < wi;
                let ok_15 = rok_15 && ix_15 >= 0 && ix_15 < wi;
                let b_0 = rb_0 + select(0u, u32(ix_0) * p.cin, ok_0);
                let b_1 = rb_1 + select(0u, u32(ix_1) * p.cin, ok_1);
                let b_2 = rb_2 + select(0u, u32(ix_2) * p.cin, ok_2);
                let b_3 = rb_3 + select(0u, u32(ix_3) * p.cin, ok_3);
                let b_4 = rb_4 + select(0u, u32(ix_4) * p.cin, ok_4);
                let b_5 = rb_5 + select(0u, u32(ix_5) * p.cin, ok_5);
                let b_6 = rb_6 + select(0u, u32(ix_6) * p.cin, ok_6);
                let b_7 = rb_7 + select(0u, u32(ix_7) * p.cin, ok_7);
                let b_8 = rb_8 + select(0u, u32(ix_8) * p.cin, ok_8);
                let b_9 = rb_9 + select(0u, u32(ix_9) * p.cin, ok_9);
                let b_10 = rb_10 + select(0u, u32(ix_10) * p.cin, ok_10);
                let b_11 = rb_11 + select(0u, u32(ix_11) * p.cin, ok_11);
                let b_12 = rb_12 + select(0u, u32(ix_12) * p.cin, ok_12);
                let b_13 = rb_13 + select(0u, u32(ix_13) * p.cin, ok_13);
                let b_14 = rb_14 + select(0u, u32(ix_14) * p.cin, ok_14);
                let b_15 = rb_15 + select(0u, u32(ix_15) * p.cin, ok_15);
                let trow = wrow + kx * p.cin;
                for (var ci = 0u; ci < p.cin; ci++) {
                    let wr = (trow + ci) * p.cout + c0;
                    let w0 = load_wc(wr + 0u, wend);
                    let w1 = load_wc(wr + 32u, wend);
                    let w2 = load_wc(wr + 64u, wend);
                    let w3 = load_wc(wr + 96u, wend);
                    let w4 = load_wc(wr + 128u, wend);
                    let w5 = load_wc(wr + 160u, wend);
                    let w6 = load_wc(wr + 192u, wend);
                    let w7 = load_wc(wr + 224u, wend);
                    let a0 = vec4<f32>(select(0.0, x[b_0 + ci], ok_0));
                    acc0_0 = fma(a0, w0, acc0_0); acc0_1 = fma(a0, w1, acc0_1); acc0_2 = fma(a0, w2, acc0_2); acc0_3 = fma(a0, w3, acc0_3); acc0_4 = fma(a0, w4, acc0_4); acc0_5 = fma(a0, w5, acc0_5); acc0_6 = fma(a0, w6, acc0_6); acc0_7 = fma(a0, w7, acc0_7);
                    let a1 = vec4<f32>(select(0.0, x[b_1 + ci], ok_1));
                    acc1_0 = fma(a1, w0, acc1_0); acc1_1 = fma(a1, w1, acc1_1); acc1_2 = fma(a1, w2, acc1_2); acc1_3 = fma(a1, w3, acc1_3); acc1_4 = fma(a1, w4, acc1_4); acc1_5 = fma(a1, w5, acc1_5); acc1_6 = fma(a1, w6, acc1_6); acc1_7 = fma(a1, w7, acc1_7);
                    let a2 = vec4<f32>(select(0.0, x[b_2 + ci], ok_2));
                    acc2_0 = fma(a2, w0, acc2_0); acc2_1 = fma(a2, w1, acc2_1); acc2_2 = fma(a2, w2, acc2_2); acc2_3 = fma(a2, w3, acc2_3); acc2_4 = fma(a2, w4, acc2_4); acc2_5 = fma(a2, w5, acc2_5); acc2_6 = fma(a2, w6, acc2_6); acc2_7 = fma(a2, w7, acc2_7);
                    let a3 = vec4<f32>(select(0.0, x[b_3 + ci], ok_3));
                    acc3_0 = fma(a3, w0, acc3_0); acc3_1 = fma(a3, w1, acc3_1); acc3_2 = fma(a3, w2, acc3_2); acc3_3 = fma(a3, w3, acc3_3); acc3_4 = fma(a3, w4, acc3_4); acc3_5 = fma(a3, w5, acc3_5); acc3_6 = fma(a3, w6, acc3_6); acc3_7 = fma(a3, w7, acc3_7);
                    let a4 = vec4<f32>(select(0.0, x[b_4 + ci], ok_4));
                    acc4_0 = fma(a4, w0, acc4_0); acc4_1 = fma(a4, w1, acc4_1); acc4_2 = fma(a4, w2, acc4_2); acc4_3 = fma(a4, w3, acc4_3); acc4_4 = fma(a4, w4, acc4_4); acc4_5 = fma(a4, w5, acc4_5); acc4_6 = fma(a4, w6, acc4_6); acc4_7 = fma(a4, w7, acc4_7);
                    let a5 = vec4<f32>(select(0.0, x[b_5 + ci], ok_5));
                    acc5_0 = fma(a5, w0, acc5_0); acc5_1 = fma(a5, w1, acc5_1); acc5_2 = fma(a5, w2, acc5_2); acc5_3 = fma(a5, w3, acc5_3); acc5_4 = fma(a5, w4, acc5_4); acc5_5 = fma(a5, w5, acc5_5); acc5_6 = fma(a5, w6, acc5_6); acc5_7 = fma(a5, w7, acc5_7);
                    let a6 = vec4<f32>(select(0.0, x[b_6 + ci], ok_6));
                    acc6_0 = fma(a6, w0, acc6_0); acc6_1 = fma(a6, w1, acc6_1); acc6_2 = fma(a6, w2, acc6_2); acc6_3 = fma(a6, w3, acc6_3); acc6_4 = fma(a6, w4, acc6_4); acc6_5 = fma(a6, w5, acc6_5); acc6_6 = fma(a6, w6, acc6_6); acc6_7 = fma(a6, w7, acc6_7);
                    let a7 = vec4<f32>(select(0.0, x[b_7 + ci], ok_7));
                    acc7_0 = fma(a7, w0, acc7_0); acc7_1 = fma(a7, w1, acc7_1); acc7_2 = fma(a7, w2, acc7_2); acc7_3 = fma(a7, w3, acc7_3); acc7_4 = fma(a7, w4, acc7_4); acc7_5 = fma(a7, w5, acc7_5); acc7_6 = fma(a7, w6, acc7_6); acc7_7 = fma(a7, w7, acc7_7);
                    let a8 = vec4<f32>(select(0.0, x[b_8 + ci], ok_8));
                    acc8_0 = fma(a8, w0, acc8_0); acc8_1 = fma(a8, w1, acc8_1); acc8_2 = fma(a8, w2, acc8_2); acc8_3 = fma(a8, w3, acc8_3); acc8_4 = fma(a8, w4, acc8_4); acc8_5 = fma(a8, w5, acc8_5); acc8_6 = fma(a8, w6, acc8_6); acc8_7 = fma(a8, w7, acc8_7);
                    let a9 = vec4<f32>(select(0.0, x[b_9 + ci], ok_9));
                    acc9_0 = fma(a9, w0, acc9_0); acc9_1 = fma(a9, w1, acc9_1); acc9_2 = fma(a9, w2, acc9_2); acc9_3 = fma(a9, w3, acc9_3); acc9_4 = fma(a9, w4, acc9_4); acc9_5 = fma(a9, w5, acc9_5); acc9_6 = fma(a9, w6, acc9_6); acc9_7 = fma(a9, w7, acc9_7);
                    let a10 = vec4<f32>(select(0.0, x[b_10 + ci], ok_10));
                    acc10_0 = fma(a10, w0, acc10_0); acc10_1 = fma(a10, w1, acc10_1); acc10_2 = fma(a10, w2, acc10_2); acc10_3 = fma(a10, w3, acc10_3); acc10_4 = fma(a10, w4, acc10_4); acc10_5 = fma(a10, w5, acc10_5); acc10_6 = fma(a10, w6, acc10_6); acc10_7 = fma(a10, w7, acc10_7);
                    let a11 = vec4<f32>(select(0.0, x[b_11 + ci], ok_11));
                    acc11_0 = fma(a11, w0, acc11_0); acc11_1 = fma(a11, w1, acc11_1); acc11_2 = fma(a11, w2, acc11_2); acc11_3 = fma(a11, w3, acc11_3); acc11_4 = fma(a11, w4, acc11_4); acc11_5 = fma(a11, w5, acc11_5); acc11_6 = fma(a11, w6, acc11_6); acc11_7 = fma(a11, w7, acc11_7);
                    let a12 = vec4<f32>(select(0.0, x[b_12 + ci], ok_12));
                    acc12_0 = fma(a12, w0, acc12_0); acc12_1 = fma(a12, w1, acc12_1); acc12_2 = fma(a12, w2, acc12_2); acc12_3 = fma(a12, w3, acc12_3); acc12_4 = fma(a12, w4, acc12_4); acc12_5 = fma(a12, w5, acc12_5); acc12_6 = fma(a12, w6, acc12_6); acc12_7 = fma(a12, w7, acc12_7);
                    let a13 = vec4<f32>(select(0.0, x[b_13 + ci], ok_13));
                    acc13_0 = fma(a13, w0, acc13_0); acc13_1 = fma(a13, w1, acc13_1); acc13_2 = fma(a13, w2, acc13_2); acc13_3 = fma(a13, w3, acc13_3); acc13_4 = fma(a13, w4, acc13_4); acc13_5 = fma(a13, w5, acc13_5); acc13_6 = fma(a13, w6, acc13_6); acc13_7 = fma(a13, w7, acc13_7);
                    let a14 = vec4<f32>(select(0.0, x[b_14 + ci], ok_14));
                    acc14_0 = fma(a14, w0, acc14_0); acc14_1 = fma(a14, w1, acc14_1); acc14_2 = fma(a14, w2, acc14_2); acc14_3 = fma(a14, w3, acc14_3); acc14_4 = fma(a14, w4, acc14_4); acc14_5 = fma(a14, w5, acc14_5); acc14_6 = fma(a14, w6, acc14_6); acc14_7 = fma(a14, w7, acc14_7);
                    let a15 = vec4<f32>(select(0.0, x[b_15 + ci], ok_15));
                    acc15_0 = fma(a15, w0, acc15_0); acc15_1 = fma(a15, w1, acc15_1); acc15_2 = fma(a15, w2, acc15_2); acc15_3 = fma(a15, w3, acc15_3); acc15_4 = fma(a15, w4, acc15_4); acc15_5 = fma(a15, w5, acc15_5); acc15_6 = fma(a15, w6, acc15_6); acc15_7 = fma(a15, w7, acc15_7);
                }
            }
        }
    }
    if (q0 + 0u < p.npix) {
        store4(q0 + 0u, c0 + 0u, acc0_0);
        store4(q0 + 0u, c0 + 32u, acc0_1);
        store4(q0 + 0u, c0 + 64u, acc0_2);
        store4(q0 + 0u, c0 + 96u, acc0_3);
        store4(q0 + 0u, c0 + 128u, acc0_4);
        store4(q0 + 0u, c0 + 160u, acc0_5);
        store4(q0 + 0u, c0 + 192u, acc0_6);
        store4(q0 + 0u, c0 + 224u, acc0_7);
    }
    if (q0 + 1u < p.npix) {
        store4(q0 + 1u, c0 + 0u, acc1_0);
        store4(q0 + 1u, c0 + 32u, acc1_1);
        store4(q0 + 1u, c0 + 64u, acc1_2);
        store4(q0 + 1u, c0 + 96u, acc1_3);
        store4(q0 + 1u, c0 + 128u, acc1_4);
        store4(q0 + 1u, c0 + 160u, acc1_5);
        store4(q0 + 1u, c0 + 192u, acc1_6);
        store4(q0 + 1u, c0 + 224u, acc1_7);
    }
    if (q0 + 2u < p.npix) {
        store4(q0 + 2u, c0 + 0u, acc2_0);
        store4(q0 + 2u, c0 + 32u, acc2_1);
        store4(q0 + 2u, c0 + 64u, acc2_2);
        store4(q0 + 2u, c0 + 96u, acc2_3);
        store4(q0 + 2u, c0 + 128u, acc2_4);
        store4(q0 + 2u, c0 + 160u, acc2_5);
        store4(q0 + 2u, c0 + 192u, acc2_6);
        store4(q0 + 2u, c0 + 224u, acc2_7);
    }
    if (q0 + 3u < p.npix) {
        store4(q0 + 3u, c0 + 0u, acc3_0);
        store4(q0 + 3u, c0 + 32u, acc3_1);
        store4(q0 + 3u, c0 + 64u, acc3_2);
        store4(q0 + 3u, c0 + 96u, acc3_3);
        store4(q0 + 3u, c0 + 128u, acc3_4);
        store4(q0 + 3u, c0 + 160u, acc3_5);
        store4(q0 + 3u, c0 + 192u, acc3_6);
        store4(q0 + 3u, c0 + 224u, acc3_7);
    }
    if (q0 + 4u < p.npix) {
        store4(q0 + 4u, c0 + 0u, acc4_0);
        store4(q0 + 4u, c0 + 32u, acc4_1);
        store4(q0 + 4u, c0 + 64u, acc4_2);
        store4(q0 + 4u, c0 + 96u, acc4_3);
        store4(q0 + 4u, c0 + 128u, acc4_4);
        store4(q0 + 4u, c0 + 160u, acc4_5);
        store4(q0 + 4u, c0 + 192u, acc4_6);
        store4(q0 + 4u, c0 + 224u, acc4_7);
    }
    if (q0 + 5u < p.npix) {
        store4(q0 + 5u, c0 + 0u, acc5_0);
        store4(q0 + 5u, c0 + 32u, acc5_1);
        store4(q0 + 5u, c0 + 64u, acc5_2);
        store4(q0 + 5u, c0 + 96u, acc5_3);
        store4(q0 + 5u, c0 + 128u, acc5_4);
        store4(q0 + 5u, c0 + 160u, acc5_5);
        store4(q0 + 5u, c0 + 192u, acc5_6);
        store4(q0 + 5u, c0 + 224u, acc5_7);
    }
    if (q0 + 6u < p.npix) {
        store4(q0 + 6u, c0 + 0u, acc6_0);
        store4(q0 + 6u, c0 + 32u, acc6_1);
        store4(q0 + 6u, c0 + 64u, acc6_2);
        store4(q0 + 6u, c0 + 96u, acc6_3);
        store4(q0 + 6u, c0 + 128u, acc6_4);
        store4(q0 + 6u, c0 + 160u, acc6_5);
        store4(q0 + 6u, c0 + 192u, acc6_6);
        store4(q0 + 6u, c0 + 224u, acc6_7);
    }
    if (q0 + 7u < p.npix) {
        store4(q0 + 7u, c0 + 0u, acc7_0);
        store4(q0 + 7u, c0 + 32u, acc7_1);
        store4(q0 + 7u, c0 + 64u, acc7_2);
        store4(q0 + 7u, c0 + 96u, acc7_3);
        store4(q0 + 7u, c0 + 128u, acc7_4);
        store4(q0 + 7u, c0 + 160u, acc7_5);
        store4(q0 + 7u, c0 + 192u, acc7_6);
        store4(q0 + 7u, c0 + 224u, acc7_7);
    }
    if (q0 + 8u < p.npix) {
        store4(q0 + 8u, c0 + 0u, acc8_0);
        store4(q0 + 8u, c0 + 32u, acc8_1);
        store4(q0 + 8u, c0 + 64u, acc8_2);
        store4(q0 + 8u, c0 + 96u, acc8_3);
        store4(q0 + 8u, c0 + 128u, acc8_4);
        store4(q0 + 8u, c0 + 160u, acc8_5);
        store4(q0 + 8u, c0 + 192u, acc8_6);
        store4(q0 + 8u, c0 + 224u, acc8_7);
    }
    if (q0 + 9u < p.npix) {
        store4(q0 + 9u, c0 + 0u, acc9_0);
        store4(q0 + 9u, c0 + 32u, acc9_1);
        store4(q0 + 9u, c0 + 64u, acc9_2);
        store4(q0 + 9u, c0 + 96u, acc9_3);
        store4(q0 + 9u, c0 + 128u, acc9_4);
        store4(q0 + 9u, c0 + 160u, acc9_5);
        store4(q0 + 9u, c0 + 192u, acc9_6);
        store4(q0 + 9u, c0 + 224u, acc9_7);
    }
    if (q0 + 10u < p.npix) {
        store4(q0 + 10u, c0 + 0u, acc10_0);
        store4(q0 + 10u, c0 + 32u, acc10_1);
        store4(q0 + 10u, c0 + 64u, acc10_2);
        store4(q0 + 10u, c0 + 96u, acc10_3);
        store4(q0 + 10u, c0 + 128u, acc10_4);
        store4(q0 + 10u, c0 + 160u, acc10_5);
        store4(q0 + 10u, c0 + 192u, acc10_6);
        store4(q0 + 10u, c0 + 224u, acc10_7);
    }
    if (q0 + 11u < p.npix) {
        store4(q0 + 11u, c0 + 0u, acc11_0);
        store4(q0 + 11u, c0 + 32u, acc11_1);
        store4(q0 + 11u, c0 + 64u, acc11_2);
        store4(q0 + 11u, c0 + 96u, acc11_3);
        store4(q0 + 11u, c0 + 128u, acc11_4);
        store4(q0 + 11u, c0 + 160u, acc11_5);
        store4(q0 + 11u, c0 + 192u, acc11_6);
        store4(q0 + 11u, c0 + 224u, acc11_7);
    }
    if (q0 + 12u < p.npix) {
        store4(q0 + 12u, c0 + 0u, acc12_0);
        store4(q0 + 12u, c0 + 32u, acc12_1);
        store4(q0 + 12u, c0 + 64u, acc12_2);
        store4(q0 + 12u, c0 + 96u, acc12_3);
        store4(q0 + 12u, c0 + 128u, acc12_4);
        store4(q0 + 12u, c0 + 160u, acc12_5);
        store4(q0 + 12u, c0 + 192u, acc12_6);
        store4(q0 + 12u, c0 + 224u, acc12_7);
    }
    if (q0 + 13u < p.npix) {
        store4(q0 + 13u, c0 + 0u, acc13_0);
        store4(q0 + 13u, c0 + 32u, acc13_1);
        store4(q0 + 13u, c0 + 64u, acc13_2);
        store4(q0 + 13u, c0 + 96u, acc13_3);
        store4(q0 + 13u, c0 + 128u, acc13_4);
        store4(q0 + 13u, c0 + 160u, acc13_5);
        store4(q0 + 13u, c0 + 192u, acc13_6);
        store4(q0 + 13u, c0 + 224u, acc13_7);
    }
    if (q0 + 14u < p.npix) {
        store4(q0 + 14u, c0 + 0u, acc14_0);
        store4(q0 + 14u, c0 + 32u, acc14_1);
        store4(q0 + 14u, c0 + 64u, acc14_2);
        store4(q0 + 14u, c0 + 96u, acc14_3);
        store4(q0 + 14u, c0 + 128u, acc14_4);
        store4(q0 + 14u, c0 + 160u, acc14_5);
        store4(q0 + 14u, c0 + 192u, acc14_6);
        store4(q0 + 14u, c0 + 224u, acc14_7);
    }
    if (q0 + 15u < p.npix) {
        store4(q0 + 15u, c0 + 0u, acc15_0);
        store4(q0 + 15u, c0 + 32u, acc15_1);
        store4(q0 + 15u, c0 + 64u, acc15_2);
        store4(q0 + 15u, c0 + 96u, acc15_3);
        store4(q0 + 15u, c0 + 128u, acc15_4);
        store4(q0 + 15u, c0 + 160u, acc15_5);
        store4(q0 + 15u, c0 + 192u, acc15_6);
        store4(q0 + 15u, c0 + 224u, acc15_7);
    }
}
// ---- end generated ----

// ---- GPU tuning: implicit GEMM, 64 pixels × 64 channels per workgroup, 16×16 threads of 4×4
// outputs, the flat tap index t = (ky·k + kx)·Cin + ci in steps of 16 ------------------------
const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [TK][TM], transposed so a thread's 4 pixels are adjacent
var<workgroup> tile_b: array<f32, 1024>; // [TK][TN]

@compute @workgroup_size(16, 16)
fn conv2d_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_id) lid: vec3<u32>) {
    let row_tiles = (p.npix + TM - 1u) / TM;
    let col_tiles = (p.cout + TN - 1u) / TN;
    let flat = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (flat >= row_tiles * col_tiles) {
        return;
    }
    let r0 = (flat % row_tiles) * TM;
    let c0 = (flat / row_tiles) * TN;
    let tid = lid.y * 16u + lid.x;
    let kdim = p.k * p.k * p.cin;
    // This thread loads A-tile tap column ak for pixels ar = tid/16 + 16e (e = 0..3) and B-tile
    // rows bk = tid/64 + 4e at column bc.
    let ak = tid % TK;
    let bc = tid % TN;
    var iy0: array<i32, 4>;
    var ix0: array<i32, 4>;
    var pix_ok: array<bool, 4>;
    for (var e = 0u; e < 4u; e++) {
        let ar = tid / TK + e * 16u;
        pix_ok[e] = r0 + ar < p.npix;
        let q = p.pix0 + min(r0 + ar, p.npix - 1u);
        iy0[e] = i32((q / p.wo) * p.stride) - i32(p.pad);
        ix0[e] = i32((q % p.wo) * p.stride) - i32(p.pad);
    }
    var acc: array<array<f32, 4>, 4>;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = 0.0;
        }
    }
    for (var k0 = 0u; k0 < kdim; k0 += TK) {
        let t = k0 + ak;
        let kk = t / p.cin;
        let ci = t % p.cin;
        let ky = i32(kk / p.k);
        let kx = i32(kk % p.k);
        for (var e = 0u; e < 4u; e++) {
            let ar = tid / TK + e * 16u;
            let iy = iy0[e] + ky;
            let ix = ix0[e] + kx;
            var av = 0.0;
            if (pix_ok[e] && t < kdim && iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w)) {
                av = x[p.off_x + ((u32(iy) - p.in_row0) * p.w + u32(ix)) * p.cin + ci];
            }
            tile_a[ak * TM + ar] = av;
            let bk = tid / TN + e * 4u;
            var bv = 0.0;
            if (k0 + bk < kdim && c0 + bc < p.cout) {
                bv = load_w((k0 + bk) * p.cout + c0 + bc);
            }
            tile_b[bk * TN + bc] = bv;
        }
        workgroupBarrier();
        for (var kk2 = 0u; kk2 < TK; kk2++) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = tile_a[kk2 * TM + lid.y * 4u + i];
                bv[i] = tile_b[kk2 * TN + lid.x * 4u + i];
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
        for (var j = 0u; j < 4u; j++) {
            let c = c0 + lid.x * 4u + j;
            if (q < p.npix && c < p.cout) {
                store(q, c, acc[i][j]);
            }
        }
    }
}
