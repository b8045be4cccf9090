// resize.wgsl — bilinear and bicubic resampling of channels-last maps [H, W, C] → [Ho, Wo, C],
// with PyTorch F.interpolate semantics (docs/model.md §7.2; docs/model.md §13), no antialias.
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  input map [H, W, C]; this launch sees rows in_row0.. of it:
//                          element (y, x, c) at off_in + ((y − in_row0)·W + x)·C + c
//   2 out      array<f32>  output map [Ho, Wo, C]; this launch writes rows out_row0 ..
//                          out_row0 + rows: element (oy, ox, c) at off_out + ((oy − out_row0)·Wo + ox)·C + c
//
// Source coordinate of output index d along an axis of n_in → n_out samples, in exact integer
// form num/den (so floor and fraction carry no rounding):
//   align_corners = 1: src = d·(n_in − 1)/(n_out − 1)         (n_out = 1: src = 0)
//   align_corners = 0: src = (d + 0.5)·n_in/n_out − 0.5 = ((2d + 1)·n_in − n_out) / (2·n_out)
// Bilinear (BICUBIC = false): src clamped at 0 below (align 0), i0 = floor(src), i1 = min(i0 + 1,
//   n_in − 1), t = src − i0; out = (1−ty)((1−tx)·v00 + tx·v01) + ty((1−tx)·v10 + tx·v11).
// Bicubic (BICUBIC = true): no clamp of src; taps floor(src) − 1 .. + 2 clamped to [0, n_in − 1];
//   Keys cubic convolution weights with A = −0.75 (PyTorch's upsample_bicubic2d).
//
// Entry point `resize`, 64 invocations per workgroup. CH_LANES (1 or 8) invocations share one
// output pixel and stride over its channels (8 for C ≥ 8, so the loads of a pixel's channels are
// contiguous across lanes; 1 for small C). A workgroup covers 64 / CH_LANES pixels of one output
// row; workgroup f: row f / xblocks, pixel block f % xblocks.

struct Params {
    h: u32,
    w: u32,
    c: u32,
    ho: u32,
    wo: u32,
    rows: u32,      // output rows of this launch
    out_row0: u32,  // global index of its first output row
    in_row0: u32,   // global index of the first input row of the bound window
    off_in: u32,
    off_out: u32,
    align: u32,     // align_corners
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

override BICUBIC: bool = false;
override CH_LANES: u32 = 8u;
const WG: u32 = 64u;
const A: f32 = -0.75;

struct Src {
    i: i32,  // floor(src)
    t: f32,  // src − floor(src)
}

fn source(d: u32, n_in: u32, n_out: u32) -> Src {
    var num: i32;
    var den: i32;
    if (p.align != 0u) {
        if (n_out <= 1u) {
            return Src(0, 0.0);
        }
        num = i32(d * (n_in - 1u));
        den = i32(n_out - 1u);
    } else {
        num = i32((2u * d + 1u) * n_in) - i32(n_out);
        den = i32(2u * n_out);
    }
    // A float quotient, then an exact integer correction of the floor.
    var q = i32(floor(f32(num) / f32(den)));
    var r = num - q * den;
    if (r < 0) {
        q -= 1;
        r += den;
    }
    if (r >= den) {
        q += 1;
        r -= den;
    }
    return Src(q, f32(r) / f32(den));
}

// Keys cubic convolution weights of the taps at floor − 1 .. floor + 2 for fraction t, in
// factored forms of PyTorch's polynomials (no cancellation in f32):
//   |s| ≤ 1:     (A+2)|s|³ − (A+3)|s|² + 1       = (1 − |s|)(1 + |s| − (A+2)s²)
//   1 < |s| < 2: A(|s|³ − 5|s|² + 8|s| − 4)       = A(|s| − 1)(|s| − 2)²
fn cubic_weights(t: f32) -> vec4<f32> {
    let u = 1.0 - t;
    return vec4<f32>(
        A * t * u * u,
        u * (1.0 + t - (A + 2.0) * t * t),
        t * (1.0 + u - (A + 2.0) * u * u),
        A * u * t * t,
    );
}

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
    let sy = source(p.out_row0 + yl, p.h, p.ho);
    let sx = source(ox, p.w, p.wo);
    let ob = p.off_out + (yl * p.wo + ox) * c;
    let hmax = i32(p.h) - 1;
    let wmax = i32(p.w) - 1;
    let row0 = i32(p.in_row0);
    if (BICUBIC) {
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
        var y0 = sy.i;
        var ty = sy.t;
        if (y0 < 0) {
            y0 = 0;
            ty = 0.0;
        }
        var x0 = sx.i;
        var tx = sx.t;
        if (x0 < 0) {
            x0 = 0;
            tx = 0.0;
        }
        let y1 = min(y0 + 1, hmax);
        let x1 = min(x0 + 1, wmax);
        let r0 = p.off_in + u32(y0 - row0) * p.w * c;
        let r1 = p.off_in + u32(y1 - row0) * p.w * c;
        let c0 = u32(x0) * c;
        let c1 = u32(x1) * c;
        for (var ch = cl; ch < c; ch += CH_LANES) {
            let top = mix(x[r0 + c0 + ch], x[r0 + c1 + ch], tx);
            let bot = mix(x[r1 + c0 + ch], x[r1 + c1 + ch], tx);
            out[ob + ch] = mix(top, bot, ty);
        }
    }
}
