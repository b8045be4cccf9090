// resize_texture.wgsl — bilinear resampling on lavapipe with the input map read through a
// texture, on top of resize_common.wgsl (the formulas, Params, source coordinates). A texel fetch
// costs lavapipe about a tenth of a storage load (docs/engine.md §10). The same arithmetic per
// channel as the bilinear branch of resize.wgsl, so the same bits.
//   1 x_tex  texture_2d<f32>   texel (ix·C/4 + c4, iy − in_row0) = x[iy, ix, 4·c4 … 4·c4+3]
//   2 out4   array<vec4<f32>>  output vector (oy, ox, c4) at off_out/4 + ((oy − out_row0)·Wo + ox)·C/4 + c4
// Taken for bilinear when C % 4 == 0 and W·C % 64 == 0 (whole texels per pixel, 256-byte rows for
// the copy). Entry point `resize_bilinear_texture`: 8 lanes = 8 output pixels of one row, each
// lane walking its pixel's channels a vec4 at a time.

@group(0) @binding(1) var x_tex: texture_2d<f32>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

const TEX_PX: u32 = 8u;

@compute @workgroup_size(8)
fn resize_bilinear_texture(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lane: u32) {
    let xblocks = (p.wo + TEX_PX - 1u) / TEX_PX;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= p.rows * xblocks) {
        return;
    }
    let yl = flat / xblocks;
    let ox = (flat % xblocks) * TEX_PX + lane;
    if (ox >= p.wo) {
        return;
    }
    let c4n = p.c / 4u;
    let t = bilinear_taps(p.out_row0 + yl, ox);
    let c0 = t.x0 * c4n;
    let c1 = t.x1 * c4n;
    let ob = p.off_out / 4u + (yl * p.wo + ox) * c4n;
    for (var k = 0u; k < c4n; k++) {
        let top = mix(textureLoad(x_tex, vec2<u32>(c0 + k, t.y0), 0), textureLoad(x_tex, vec2<u32>(c1 + k, t.y0), 0), vec4<f32>(t.tx));
        let bot = mix(textureLoad(x_tex, vec2<u32>(c0 + k, t.y1), 0), textureLoad(x_tex, vec2<u32>(c1 + k, t.y1), 0), vec4<f32>(t.tx));
        out4[ob + k] = mix(top, bot, vec4<f32>(t.ty));
    }
}
