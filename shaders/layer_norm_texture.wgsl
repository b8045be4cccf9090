// layer_norm_texture.wgsl — the lavapipe LayerNorm reading x, weight and bias through textures, on
// top of layer_norm_common.wgsl (the formula, Params). A texel fetch costs lavapipe about a tenth
// of a storage load (docs/engine.md §10) and this kernel reads each element three times. Same
// arithmetic in the same order as layer_norm_lavapipe, so the same bits.
//   1 x_tex   texture_2d<f32>        texel (c4, r) = x[r, 4·c4 … 4·c4+3] of the launch's rows
//   2 w_tex   texture_2d<f32>        texel (c4, 0) = weight[4·c4 … 4·c4+3] (rgba32f or rgba16f)
//   3 b_tex   texture_2d<f32>        texel (c4, 0) = bias, likewise
//   4 out4    array<vec4<f32>>       [R, C/4]: vector (r, c4) at off_o/4 + r·C/4 + c4
// Taken when C % 64 == 0 (whole 256-byte texel rows for the copy of x; C % 128 with f16 weights).

@group(0) @binding(1) var x_tex: texture_2d<f32>;
@group(0) @binding(2) var w_tex: texture_2d<f32>;
@group(0) @binding(3) var b_tex: texture_2d<f32>;
@group(0) @binding(4) var<storage, read_write> out4: array<vec4<f32>>;

const TEX_WG: u32 = 8u;

@compute @workgroup_size(8)
fn layer_norm_texture(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg) * TEX_WG + lane;
    if (r >= p.rows) {
        return;
    }
    let c4n = p.c / 4u;
    let ob = p.off_o / 4u + r * c4n;
    // Pass 1: provisional mean, four accumulators.
    var s = vec4<f32>(0.0);
    for (var k = 0u; k < c4n; k++) {
        s += textureLoad(x_tex, vec2<u32>(k, r), 0);
    }
    let inv_c = 1.0 / f32(p.c);
    let m0 = ((s.x + s.y) + (s.z + s.w)) * inv_c;
    // Pass 2: shifted first and second moments.
    var s1 = vec4<f32>(0.0);
    var s2 = vec4<f32>(0.0);
    for (var k = 0u; k < c4n; k++) {
        let d = textureLoad(x_tex, vec2<u32>(k, r), 0) - m0;
        s1 += d;
        s2 = fma(d, d, s2);
    }
    let dm = ((s1.x + s1.y) + (s1.z + s1.w)) * inv_c;
    let variance = max(((s2.x + s2.y) + (s2.z + s2.w)) * inv_c - dm * dm, 0.0);
    let rstd = 1.0 / sqrt(variance + p.eps);
    // Pass 3: normalise and apply the affine transform.
    for (var k = 0u; k < c4n; k++) {
        let v = ((textureLoad(x_tex, vec2<u32>(k, r), 0) - m0) - dm) * rstd;
        out4[ob + k] = fma(v, textureLoad(w_tex, vec2<u32>(k, 0u), 0), textureLoad(b_tex, vec2<u32>(k, 0u), 0));
    }
}
