// attention_texture.wgsl — the lavapipe attention kernel with q, k, v read through textures, on
// top of attention_common.wgsl (the formula, the Params block and bindings 0, 4–6 are described
// there). On lavapipe a texel fetch costs about a tenth of a storage load (docs/engine.md §10),
// and this kernel's speed is set by its key and value loads. Same arithmetic in the same order
// as attention_lavapipe in attention.wgsl, so the same bits.
//   1 qt  texture_2d<f32>  q: texel (c4, n) = elements 4·c4 … 4·c4+3 of query row n of the chunk
//   2 kt  texture_2d<f32>  k: texel (c4, m) of key row m
//   3 vt  texture_2d<f32>  v: texel (c4, m) of value row m
// One texture row per token row (q_stride/4, k_stride/4, v_stride/4 texels wide), so q_base,
// k_base and v_base are the column of channel 0 inside a row (0, C, 2C for the fused qkv) and
// the strides are not read. Entry point: attention_texture (lavapipe tuning, dh ≤ 96).

@group(0) @binding(1) var qt: texture_2d<f32>;
@group(0) @binding(2) var kt: texture_2d<f32>;
@group(0) @binding(3) var vt: texture_2d<f32>;

fn q_at(row: u32, c4: u32) -> vec4<f32> {
    return textureLoad(qt, vec2<u32>(c4, row), 0);
}

fn k_at(row: u32, c4: u32) -> vec4<f32> {
    return textureLoad(kt, vec2<u32>(c4, row), 0);
}

fn v_at(row: u32, c4: u32) -> vec4<f32> {
    return textureLoad(vt, vec2<u32>(c4, row), 0);
}

// Element column `e` of row `row` of q (sel 0), k (1) or v (2).
fn elem_rc(sel: u32, row: u32, e: u32) -> f32 {
    let at = vec2<u32>(e / 4u, row);
    if (sel == 0u) {
        return textureLoad(qt, at, 0)[e % 4u];
    } else if (sel == 1u) {
        return textureLoad(kt, at, 0)[e % 4u];
    }
    return textureLoad(vt, at, 0)[e % 4u];
}

@compute @workgroup_size(8)
fn attention_texture(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lane: u32) {
    attention_lavapipe_body(wid, nwg, lane);
}
