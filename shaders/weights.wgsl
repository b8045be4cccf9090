// weights.wgsl — weight-buffer access shared by matmul, conv2d and conv_transpose2d; prepended to
// those files after common.wgsl (their families' `wgsl_source!`, crates/engine/src/ops/*.rs). The
// op binds its weight tensor three times:
//   2 w     array<u32>         f32 bits, or (W_F16) two f16 per word, element 2i in the low half
//   6 w4    array<vec4<f32>>   the same buffer as vectors of 4 f32 (read only when W_VEC)
//   7 wh4   array<vec2<u32>>   the same buffer as vectors of 4 f16 (read only when W_VEC)
// W_VEC is set when the weight's row length (the output channels) is a multiple of 4: a lane then
// loads 4 weights with one vector load instead of four scalar ones, which matters on llvmpipe where
// every lane-dependent load is a per-lane loop. Constant buffers are padded to 16 bytes, so the
// vector views are always in bounds.

@group(0) @binding(2) var<storage, read> w: array<u32>;
@group(0) @binding(6) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> wh4: array<vec2<u32>>;

override W_F16: bool = false;
override W_VEC: bool = false;

fn load_w(i: u32) -> f32 {
    if (W_F16) {
        let pair = unpack2x16float(w[i >> 1u]);
        return select(pair.x, pair.y, (i & 1u) == 1u);
    }
    return bitcast<f32>(w[i]);
}

// Four consecutive weights starting at element i (all in range; i % 4 == 0 when W_VEC).
fn load_w4(i: u32) -> vec4<f32> {
    if (W_VEC) {
        if (W_F16) {
            let q = wh4[i >> 2u];
            return vec4<f32>(unpack2x16float(q.x), unpack2x16float(q.y));
        }
        return w4[i >> 2u];
    }
    if (W_F16) {
        if ((i & 1u) == 0u) {
            let j = i >> 1u;
            return vec4<f32>(unpack2x16float(w[j]), unpack2x16float(w[j + 1u]));
        }
        return vec4<f32>(load_w(i), load_w(i + 1u), load_w(i + 2u), load_w(i + 3u));
    }
    return bitcast<vec4<f32>>(vec4<u32>(w[i], w[i + 1u], w[i + 2u], w[i + 3u]));
}

// Four weights from element i, indices clamped below wend (the weight's element count): a lane
// past the last output channel reads valid weights whose results are never stored.
fn load_wc(i: u32, wend: u32) -> vec4<f32> {
    if (W_VEC) {
        return load_w4(min(i, wend - 4u));
    }
    let l = wend - 1u;
    return vec4<f32>(load_w(min(i, l)), load_w(min(i + 1u, l)), load_w(min(i + 2u, l)), load_w(min(i + 3u, l)));
}
