// resize.wgsl — resampling with the maps in storage buffers, on top of resize_common.wgsl (the
// formulas, Params, source coordinates):
//   1 x    array<f32>  the input map window
//   2 out  array<f32>  the output rows
// Entry point `resize`, 64 invocations per workgroup. CH_LANES (1 or 8) invocations share one
// output pixel and stride over its channels (8 for C ≥ 8, so the loads of a pixel's channels are
// contiguous across lanes; 1 for small C). A workgroup covers 64 / CH_LANES pixels of one output
// row; workgroup f: row f / xblocks, pixel block f % xblocks.

@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

override BICUBIC: bool = false;
override CH_LANES: u32 = 8u;
const WG: u32 = 64u;

@compute @workgroup_size(64)
fn resize(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let px_per_wg = WG / CH_LANES;
    let xblocks = (p.wo + px_per_wg - 1u) / px_per_wg;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= p.rows * xblocks) {
        return;
    }
    let yl = flat / xblocks;
    let ox = (flat % xblocks) * px_per_wg + lid / CH_LANES;
    if (ox >= p.wo) {
        return;
    }
    let cl = lid % CH_LANES;
    let c = p.c;
    let ob = p.off_out + (yl * p.wo + ox) * c;
    if (BICUBIC) {
        let sy = source(p.out_row0 + yl, p.h, p.ho);
        let sx = source(ox, p.w, p.wo);
        let hmax = i32(p.h) - 1;
        let wmax = i32(p.w) - 1;
        let row0 = i32(p.in_row0);
        let wy = cubic_weights(sy.t);
        let wx = cubic_weights(sx.t);
        var rb: array<u32, 4>;
        var cb: array<u32, 4>;
        for (var k = 0; k < 4; k++) {
            let iy = clamp(sy.i - 1 + k, 0, hmax) - row0;
            rb[k] = p.off_in + u32(iy) * p.w * c;
            cb[k] = u32(clamp(sx.i - 1 + k, 0, wmax)) * c;
        }
        for (var ch = cl; ch < c; ch += CH_LANES) {
            var acc = 0.0;
            for (var k = 0u; k < 4u; k++) {
                let b = rb[k] + ch;
                let v = vec4<f32>(x[b + cb[0]], x[b + cb[1]], x[b + cb[2]], x[b + cb[3]]);
                acc = fma(wy[k], dot(wx, v), acc);
            }
            out[ob + ch] = acc;
        }
    } else {
        let t = bilinear_taps(p.out_row0 + yl, ox);
        let r0 = p.off_in + t.y0 * p.w * c;
        let r1 = p.off_in + t.y1 * p.w * c;
        let c0 = t.x0 * c;
        let c1 = t.x1 * c;
        for (var ch = cl; ch < c; ch += CH_LANES) {
            let top = mix(x[r0 + c0 + ch], x[r0 + c1 + ch], t.tx);
            let bot = mix(x[r1 + c0 + ch], x[r1 + c1 + ch], t.tx);
            out[ob + ch] = mix(top, bot, t.ty);
        }
    }
}
