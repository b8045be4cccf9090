// resize_common.wgsl — bilinear and bicubic resampling of channels-last maps [H, W, C] → [Ho, Wo, C],
// with PyTorch F.interpolate semantics (docs/model.md §7.2; docs/model.md §13), no antialias.
//
// This part (the formulas, Params, binding 0 and the source coordinates) is shared by resize.wgsl
// (storage buffers: every interpolation, both tunings) and resize_texture.wgsl (bilinear on
// lavapipe with the input map read through a texture).
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        input map [H, W, C]; this launch sees rows in_row0.. of it:
//              element (y, x, c) at off_in + ((y − in_row0)·W + x)·C + c
//   2 out      output map [Ho, Wo, C]; this launch writes rows out_row0 ..
//              out_row0 + rows: element (oy, ox, c) at off_out + ((oy − out_row0)·Wo + ox)·C + c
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

// The bilinear taps of output pixel (oy, ox): rows y0, y1 relative to the launch's first input
// row, columns x0, x1, and the fractions (a source coordinate below 0 clamps to tap 0, weight 0).
struct Taps {
    y0: u32,
    y1: u32,
    x0: u32,
    x1: u32,
    ty: f32,
    tx: f32,
}

fn bilinear_taps(oy: u32, ox: u32) -> Taps {
    let sy = source(oy, p.h, p.ho);
    let sx = source(ox, p.w, p.wo);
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
    let row0 = i32(p.in_row0);
    let y1 = min(y0 + 1, i32(p.h) - 1);
    let x1 = min(x0 + 1, i32(p.w) - 1);
    return Taps(u32(y0 - row0), u32(y1 - row0), u32(x0), u32(x1), ty, tx);
}
