//! `cv2.resize` of float32 maps, reproduced bit for bit where we could (OpenCV 5.1.0 as shipped in
//! `opencv-python-headless`, x86-64 with AVX2/FMA), for the HuPrior3R prior maps (docs/model.md §10.1
//! step 4, docs/model.md §11.1, §11.4, §13.3).
//!
//! It mirrors two implementations, because `cv::resize` picks one per call:
//! - OpenCV's own `resizeGeneric_` (`modules/imgproc/src/resize.cpp`): `HResizeLinear`,
//!   `HResizeCubic`, `HResizeLanczos4` (horizontal pass of each source row into a float row
//!   buffer), then `VResizeLinear`, `VResizeCubic`, `VResizeLanczos4` with their `*Vec_32f` helpers,
//!   coefficients from `interpolateCubic` / `interpolateLanczos4` in float, and `resizeAreaFast_`
//!   for the `INTER_LINEAR` → `INTER_AREA` switch on an exact 2× shrink.
//! - The Intel IPP HAL (`hal/ipp/src/resize_ipp.cpp` → `ippiResizeLinear_32f` /
//!   `ippiResizeCubic_32f`), which the wheel calls first for `INTER_LINEAR` and `INTER_CUBIC` on
//!   float maps with 1, 3 or 4 channels that are at least 2×2 (4×4 for cubic). Its kernels were
//!   measured, not read (IPP is closed). Linear: horizontal pass then vertical pass, each
//!   `fma(s1 − s0, t, s0)` with `t` the f64 source coordinate's fraction rounded to f32 (scale
//!   `src/dst`); see `ipp_linear` for the borders. Cubic: the same `t`, moved onto the 2^-23 grid
//!   by `1 + t` in float, exact Keys (a = −0.75) weights rounded once to float, and fixed
//!   product/FMA trees that differ between interior and border pixels and with the channel count;
//!   see `ipp_cubic_axis` and `ipp_cubic`.
//!
//! Known difference (see `tests/fixtures/cv_resize/README.md`): one 3-channel `INTER_LINEAR`
//! enlargement rounds a few border values 1 ULP differently.

use crate::error::{Error, Result};

/// The `cv2.resize` interpolation flags this module reproduces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CvInterp {
    /// `INTER_LINEAR`.
    Linear,
    /// `INTER_CUBIC` (Keys, a = −0.75).
    Cubic,
    /// `INTER_LANCZOS4` (8 taps).
    Lanczos4,
}

/// Align3R's rule for the prior maps (docs/model.md §10.1 step 4): `INTER_LANCZOS4` when the long side
/// shrinks, `INTER_CUBIC` otherwise.
pub fn shrink_or_enlarge((h, w): (usize, usize), (dh, dw): (usize, usize)) -> CvInterp {
    if h.max(w) > dh.max(dw) {
        CvInterp::Lanczos4
    } else {
        CvInterp::Cubic
    }
}

/// `cv2.resize(src, (dw, dh), interpolation)` of a channels-last `[h, w, c]` f32 map (any `c ≥ 1`).
/// Same size returns a copy, as OpenCV does. Errors: an empty source or target, or a buffer of the
/// wrong length.
pub fn cv_resize(
    src: &[f32],
    (h, w, c): (usize, usize, usize),
    (dh, dw): (usize, usize),
    interp: CvInterp,
) -> Result<Vec<f32>> {
    if h == 0 || w == 0 || c == 0 || dh == 0 || dw == 0 {
        return Err(Error::input(
            "cv_resize",
            format!("cannot resize {w}×{h}×{c} to {dw}×{dh}: empty"),
        ));
    }
    if src.len() != h * w * c {
        return Err(Error::input(
            "cv_resize",
            format!("buffer has {} values, {w}×{h}×{c} needs {}", src.len(), h * w * c),
        ));
    }
    if (h, w) == (dh, dw) {
        return Ok(src.to_vec());
    }
    let img = Img { data: src, h, w, c };
    Ok(match interp {
        // The exact 2x shrink gives OpenCV's INTER_AREA values (measured for 1 and 4 channels).
        // Otherwise resize_ipp.cpp hands float INTER_LINEAR to IPP, which takes 1, 3 and 4
        // channels and a source of at least 2x2; anything else runs OpenCV's own code.
        CvInterp::Linear if is_exact_2x(h, w, dh, dw) => area_fast_2x(&img, dh, dw),
        CvInterp::Linear if h >= 2 && w >= 2 && matches!(c, 1 | 3 | 4) => ipp_linear(&img, dh, dw),
        // INTER_CUBIC goes to IPP for 1, 3 and 4 channels and a source of at least 4x4.
        CvInterp::Cubic if h >= 4 && w >= 4 && matches!(c, 1 | 3 | 4) => ipp_cubic(&img, dh, dw),
        _ => generic(&img, dh, dw, interp),
    })
}

struct Img<'a> {
    data: &'a [f32],
    h: usize,
    w: usize,
    c: usize,
}

/// `cv::resize`'s test for the INTER_AREA switch: `scale = 1/(dst/src)` in double equal to 2 within
/// DBL_EPSILON on both axes.
fn is_exact_2x(h: usize, w: usize, dh: usize, dw: usize) -> bool {
    let sx = 1.0 / (dw as f64 / w as f64);
    let sy = 1.0 / (dh as f64 / h as f64);
    (sx - 2.0).abs() < f64::EPSILON && (sy - 2.0).abs() < f64::EPSILON
}

/// Source coordinate of destination index `d` as OpenCV's resizeGeneric_ computes it:
/// `(float)((d + 0.5)·scale − 0.5)` with `scale = 1/(dst/src)` in double, then `cvFloor`.
fn cv_coord(d: usize, scale: f64) -> (isize, f32) {
    let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
    let s = f.floor();
    (s as isize, f - s)
}

/// `interpolateCubic`: all float, no FMA (the wheel's baseline is SSE3, so the compiler had none).
fn cubic_coeffs(x: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c0 = ((A * (x + 1.0) - 5.0 * A) * (x + 1.0) + 8.0 * A) * (x + 1.0) - 4.0 * A;
    let c1 = ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = ((A + 2.0) * (1.0 - x) - (A + 3.0)) * (1.0 - x) * (1.0 - x) + 1.0;
    [c0, c1, c2, 1.0 - c0 - c1 - c2]
}

/// `interpolateLanczos4`: sin/cos of the first tap's angle in double, the other taps through the
/// `cs` table (the sine recurrence), each weight rounded to float, a float running sum, and a
/// multiply by the float reciprocal. A tap within 1e-6 of the sample takes `1e30` before the
/// normalisation, which leaves it 1 and the others 0.
fn lanczos4_coeffs(x: f32) -> [f32; 8] {
    // OpenCV writes the literal 0.707106781186547524400844362104849; it is this same double.
    const S45: f64 = std::f64::consts::FRAC_1_SQRT_2;
    const CS: [[f64; 2]; 8] = [
        [1.0, 0.0],
        [-S45, -S45],
        [0.0, 1.0],
        [S45, -S45],
        [-1.0, 0.0],
        [S45, S45],
        [0.0, -1.0],
        [-S45, S45],
    ];
    let x3 = x + 3.0;
    let y0 = f64::from(-x3) * std::f64::consts::PI * 0.25;
    let (s0, c0) = (y0.sin(), y0.cos());
    let mut k = [0f32; 8];
    let mut sum = 0f32;
    for (i, ki) in k.iter_mut().enumerate() {
        let t = x3 - i as f32;
        *ki = if t.abs() >= 1e-6 {
            let y = f64::from(-t) * std::f64::consts::PI * 0.25;
            ((CS[i][0] * s0 + CS[i][1] * c0) / (y * y)) as f32
        } else {
            1e30
        };
        sum += *ki;
    }
    let inv = 1.0 / sum;
    k.map(|v| v * inv)
}

/// One axis of resizeGeneric_: per destination index the first source tap (unclamped) and the
/// `k` weights. `clamp_linear` is the x-axis special case of INTER_LINEAR (a sample left of the
/// first or right of the last pixel snaps to it with weight (1, 0)); the y axis has none.
struct Axis {
    first: Vec<isize>,
    coeffs: Vec<f32>,
    k: usize,
}

fn generic_axis(n: usize, dn: usize, interp: CvInterp, clamp_linear: bool) -> Axis {
    let scale = 1.0 / (dn as f64 / n as f64);
    let k = match interp {
        CvInterp::Linear => 2,
        CvInterp::Cubic => 4,
        CvInterp::Lanczos4 => 8,
    };
    let mut first = Vec::with_capacity(dn);
    let mut coeffs = Vec::with_capacity(dn * k);
    for d in 0..dn {
        let (mut s, mut f) = cv_coord(d, scale);
        match interp {
            CvInterp::Linear => {
                if clamp_linear && s < 0 {
                    (s, f) = (0, 0.0);
                }
                if clamp_linear && s >= n as isize - 1 {
                    (s, f) = (n as isize - 1, 0.0);
                }
                coeffs.extend_from_slice(&[1.0 - f, f]);
            }
            CvInterp::Cubic => coeffs.extend_from_slice(&cubic_coeffs(f)),
            CvInterp::Lanczos4 => coeffs.extend_from_slice(&lanczos4_coeffs(f)),
        }
        first.push(s - (k as isize / 2 - 1));
    }
    Axis { first, coeffs, k }
}

fn clampi(i: isize, n: usize) -> usize {
    i.clamp(0, n as isize - 1) as usize
}

/// resizeGeneric_ with OpenCV's own kernels.
fn generic(img: &Img, dh: usize, dw: usize, interp: CvInterp) -> Vec<f32> {
    let Img { data, h, w, c } = *img;
    let ax = generic_axis(w, dw, interp, true);
    let ay = generic_axis(h, dh, interp, false);
    let width = dw * c;
    // The horizontal pass of every source row once; resizeGeneric_ caches rows the same way, so
    // the values are those of its per-stripe row buffers.
    let mut rows = vec![0f32; h * width];
    for (y, out) in rows.chunks_exact_mut(width).enumerate() {
        hresize(&data[y * w * c..(y + 1) * w * c], w, c, &ax, interp, out);
    }
    let mut dst = vec![0f32; dh * width];
    let mut srows: Vec<&[f32]> = Vec::with_capacity(ay.k);
    for (dy, out) in dst.chunks_exact_mut(width).enumerate() {
        srows.clear();
        for j in 0..ay.k {
            let sy = clampi(ay.first[dy] + j as isize, h);
            srows.push(&rows[sy * width..(sy + 1) * width]);
        }
        vresize(&srows, &ay.coeffs[dy * ay.k..(dy + 1) * ay.k], out);
    }
    dst
}

/// HResizeLinear / HResizeCubic / HResizeLanczos4 for float: a left-to-right sum of products. Taps
/// inside the row use the plain expression; a destination pixel with a tap outside (`dx < xmin`
/// or `dx ≥ xmax`) goes through the border loop, which starts from `0` (so `−0` becomes `+0`) and
/// folds each outside tap onto the first/last pixel of its channel. INTER_LINEAR's right border
/// (`sx ≥ w − 1`) is the bare pixel times 1.
fn hresize(row: &[f32], w: usize, c: usize, ax: &Axis, interp: CvInterp, out: &mut [f32]) {
    let k = ax.k;
    for (dx, o) in out.chunks_exact_mut(c).enumerate() {
        let s = ax.first[dx];
        let a = &ax.coeffs[dx * k..(dx + 1) * k];
        if interp == CvInterp::Linear {
            // s is already clamped to [0, w-1] by generic_axis.
            let s = s as usize;
            for (ch, ov) in o.iter_mut().enumerate() {
                *ov = if s + 1 < w {
                    row[s * c + ch] * a[0] + row[(s + 1) * c + ch] * a[1]
                } else {
                    row[s * c + ch]
                };
            }
            continue;
        }
        let inside = s >= 0 && s + k as isize <= w as isize;
        for (ch, ov) in o.iter_mut().enumerate() {
            *ov = if inside {
                let base = s as usize * c + ch;
                let mut v = row[base] * a[0];
                for (j, &aj) in a.iter().enumerate().skip(1) {
                    v += row[base + j * c] * aj;
                }
                v
            } else {
                let mut v = 0f32;
                for (j, &aj) in a.iter().enumerate() {
                    v += row[clampi(s + j as isize, w) * c + ch] * aj;
                }
                v
            };
        }
    }
}

/// VResize*: the `*Vec_32f` helper covers the first `width − width % 4` values (the wheel's SSE3
/// baseline: 4 lanes, `v_muladd` is a multiply then an add) and nests the products from the last
/// row inwards, `S0·b0 + (S1·b1 + (… + S{k−1}·b{k−1}))`; the scalar tail sums left to right.
fn vresize(srows: &[&[f32]], b: &[f32], out: &mut [f32]) {
    let k = b.len();
    let vec_end = out.len() - out.len() % 4;
    for (x, ov) in out.iter_mut().enumerate() {
        *ov = if x < vec_end {
            let mut v = srows[k - 1][x] * b[k - 1];
            for j in (0..k - 1).rev() {
                v += srows[j][x] * b[j];
            }
            v
        } else {
            let mut v = srows[0][x] * b[0];
            for j in 1..k {
                v += srows[j][x] * b[j];
            }
            v
        };
    }
}

/// resizeAreaFast_ for scale 2: the four samples `r0[x], r0[x+1], r1[x], r1[x+1]` times 0.25. For 1
/// and 4 channels `ResizeAreaFastVec_SIMD_32f` adds them pairwise, `((a+b) + (c+d))`, over whole
/// vectors (4 destination values); 3 channels are pairwise for every pixel but the last (measured:
/// a 4-lane vector per 3-channel pixel needs a lane past it); the rest, and every 2-channel value,
/// is the scalar `0 + (((a+b)+c)+d)`.
fn area_fast_2x(img: &Img, dh: usize, dw: usize) -> Vec<f32> {
    let Img { data, w, c, .. } = *img;
    let width = dw * c;
    let vec_end = match c {
        1 | 4 => width - width % 4,
        3 => width - 3,
        _ => 0,
    };
    let mut dst = vec![0f32; dh * width];
    for (dy, out) in dst.chunks_exact_mut(width).enumerate() {
        let r0 = &data[2 * dy * w * c..(2 * dy + 1) * w * c];
        let r1 = &data[(2 * dy + 1) * w * c..(2 * dy + 2) * w * c];
        for (x, ov) in out.iter_mut().enumerate() {
            let (px, ch) = (x / c, x % c);
            let i0 = 2 * px * c + ch;
            let (a, b2, cc, d) = (r0[i0], r0[i0 + c], r1[i0], r1[i0 + c]);
            *ov = if x < vec_end {
                ((a + b2) + (cc + d)) * 0.25
            } else {
                (0.0 + (((a + b2) + cc) + d)) * 0.25
            };
        }
    }
    dst
}

/// IPP's float linear resize as measured on the wheel: source coordinate `(d + 0.5)·(src/dst) − 0.5`
/// in double, its floor, the fraction rounded to float, border samples replicated, and
/// `fma(s1 − s0, t, s0)` per pass, the horizontal pass first. An axis whose size is unchanged is
/// not resampled.
fn ipp_linear(img: &Img, dh: usize, dw: usize) -> Vec<f32> {
    let Img { data, h, w, c } = *img;
    let taps = |n: usize, dn: usize| -> Vec<(usize, usize, f32, bool)> {
        // IPP's scale is src/dst, not OpenCV's 1/(dst/src): they differ in the last bit for
        // some sizes, and that moves t.
        let scale = n as f64 / dn as f64;
        (0..dn)
            .map(|d| {
                let f = (d as f64 + 0.5) * scale - 0.5;
                let s = f.floor();
                let i = s as isize;
                (clampi(i, n), clampi(i + 1, n), (f - s) as f32, f < 0.0)
            })
            .collect()
    };
    // Measured at the borders: a sample left of the first column, or above the first / below the
    // last row, is that pixel as is (an inf stays inf); right of the last column IPP still
    // interpolates the replicated pair (inf − inf = NaN).
    let lerp = |s0: f32, s1: f32, t: f32, before: bool| if before { s0 } else { (s1 - s0).mul_add(t, s0) };
    let mid: Vec<f32> = if dw == w {
        data.to_vec()
    } else {
        let tx = taps(w, dw);
        let mut m = Vec::with_capacity(h * dw * c);
        for row in data.chunks_exact(w * c) {
            for &(x0, x1, t, before) in &tx {
                for ch in 0..c {
                    m.push(lerp(row[x0 * c + ch], row[x1 * c + ch], t, before));
                }
            }
        }
        m
    };
    if dh == h {
        return mid;
    }
    let width = dw * c;
    let mut dst = Vec::with_capacity(dh * width);
    for (y0, y1, t, before) in taps(h, dh) {
        let (r0, r1) = (&mid[y0 * width..(y0 + 1) * width], &mid[y1 * width..(y1 + 1) * width]);
        dst.extend(r0.iter().zip(r1).map(|(&a, &b)| lerp(a, b, t, before || y0 == y1)));
    }
    dst
}

/// One axis of IPP's cubic resize: per destination index the four (clamped) source taps, their
/// weights, and whether all four taps lie inside the source (`fl − 1 ≥ 0` and `fl + 2 ≤ n − 1`).
struct CubicAxis {
    taps: Vec<[usize; 4]>,
    w: Vec<[f32; 4]>,
    inside: Vec<bool>,
}

/// Measured: the source coordinate `(d + 0.5)·(src/dst) − 0.5` in double, its floor `fl`, the
/// fraction rounded to float, then `x = 1 + t` in float (so `t` lands on the 2^-23 grid), and the
/// Keys weights (a = −0.75) of `t = x − 1` evaluated exactly and rounded once to float.
fn ipp_cubic_axis(n: usize, dn: usize) -> CubicAxis {
    let scale = n as f64 / dn as f64;
    let mut ax = CubicAxis {
        taps: Vec::with_capacity(dn),
        w: Vec::with_capacity(dn),
        inside: Vec::with_capacity(dn),
    };
    for d in 0..dn {
        let f = (d as f64 + 0.5) * scale - 0.5;
        let s = f.floor();
        let i = s as isize;
        let x = 1.0f32 + (f - s) as f32;
        // t = m / 2^23 exactly (x is in [1, 2]).
        let m = ((x - 1.0) as f64 * (1u64 << 23) as f64) as i128;
        ax.taps
            .push([clampi(i - 1, n), clampi(i, n), clampi(i + 1, n), clampi(i + 2, n)]);
        ax.w.push(keys_exact(m));
        ax.inside.push(i >= 1 && i + 2 < n as isize);
    }
    ax
}

/// The Keys weights (a = −3/4) at `t = m / 2^23`, each the exact rational rounded once to f32:
/// `w0 = −¾·t(1−t)²`, `w1 = 1 − (9/4)t² + (5/4)t³`, `w2 = w1(1−t)`, `w3 = −¾·t²(1−t)`. With
/// `u = 2^23 − m` every numerator over `4·2^69` is an integer below 2^73.
fn keys_exact(m: i128) -> [f32; 4] {
    const S: i128 = 1 << 23;
    let u = S - m;
    let one = 4 * S * S * S;
    let n0 = -3 * m * u * u;
    let n1 = 5 * m * m * m - 9 * m * m * S + one;
    let n2 = 5 * u * u * u - 9 * u * u * S + one;
    let n3 = -3 * u * m * m;
    // i128 -> f32 rounds to nearest (ties to even); the power-of-two scale is exact here.
    let scale = 2f32.powi(-71);
    [n0, n1, n2, n3].map(|v| v as f32 * scale)
}

/// IPP's float cubic resize as measured on the wheel (`ippiResizeCubic_32f`, AVX2 dispatch). The
/// weights are `ipp_cubic_axis`; the sums are fixed trees of float products and FMAs that depend
/// on where the destination pixel lies:
/// - all 16 taps inside the source: horizontal pass per source row, 1 channel
///   `(p0 + p1) + (p2 + p3)` (the last `k mod 4` such columns of a row, `k` their count:
///   `(p0 + p2) + (p1 + p3)`), 3 or 4 channels `fma(s0, w0, p3) + fma(s1, w1, p2)`; vertical
///   `fma(r0, v0, r1·v1) + fma(r2, v2, r3·v3)`;
/// - otherwise (border, taps replicated): the horizontal value of vertical tap 0 and 3 is the chain
///   `fma(s3, w3, fma(s2, w2, fma(s1, w1, s0·w0)))`, of taps 1 and 2 the same chain started from
///   `s1·w1` with `s0` fused next; vertical `(q0 + q2) + (q1 + q3)`.
fn ipp_cubic(img: &Img, dh: usize, dw: usize) -> Vec<f32> {
    let Img { data, h, w, c } = *img;
    let ax = ipp_cubic_axis(w, dw);
    let ay = ipp_cubic_axis(h, dh);
    // The 1-channel tail: the last (count mod 4) inside columns.
    let mut tail = vec![false; dw];
    if c == 1 {
        let inside: Vec<usize> = (0..dw).filter(|&d| ax.inside[d]).collect();
        let nt = inside.len() % 4;
        for &d in &inside[inside.len() - nt..] {
            tail[d] = true;
        }
    }
    let width = dw * c;
    // The border chains are read only for border columns and for the source rows of border output
    // rows; everywhere else they are left at 0 and never read.
    let mut border_row = vec![false; h];
    for (dy, taps) in ay.taps.iter().enumerate() {
        if !ay.inside[dy] {
            for &y in taps {
                border_row[y] = true;
            }
        }
    }
    // Per source row: the interior tree, chain A (s0 first) and chain B (s1 first).
    let mut hi = vec![0f32; h * width];
    let mut ha = vec![0f32; h * width];
    let mut hb = vec![0f32; h * width];
    for y in 0..h {
        let row = &data[y * w * c..(y + 1) * w * c];
        for (dx, (&t, &is_tail)) in ax.taps.iter().zip(&tail).enumerate() {
            let [w0, w1, w2, w3] = ax.w[dx];
            for ch in 0..c {
                let [s0, s1, s2, s3] = t.map(|i| row[i * c + ch]);
                let o = y * width + dx * c + ch;
                hi[o] = if c == 1 && !is_tail {
                    (s0 * w0 + s1 * w1) + (s2 * w2 + s3 * w3)
                } else if c == 1 {
                    (s0 * w0 + s2 * w2) + (s1 * w1 + s3 * w3)
                } else {
                    s0.mul_add(w0, s3 * w3) + s1.mul_add(w1, s2 * w2)
                };
                if border_row[y] || !ax.inside[dx] {
                    ha[o] = s3.mul_add(w3, s2.mul_add(w2, s1.mul_add(w1, s0 * w0)));
                    hb[o] = s3.mul_add(w3, s2.mul_add(w2, s0.mul_add(w0, s1 * w1)));
                }
            }
        }
    }
    let mut dst = vec![0f32; dh * width];
    for (dy, out) in dst.chunks_exact_mut(width).enumerate() {
        let [y0, y1, y2, y3] = ay.taps[dy];
        let [v0, v1, v2, v3] = ay.w[dy];
        for dx in 0..dw {
            for ch in 0..c {
                let x = dx * c + ch;
                out[x] = if ay.inside[dy] && ax.inside[dx] {
                    let r = |y: usize| hi[y * width + x];
                    r(y0).mul_add(v0, r(y1) * v1) + r(y2).mul_add(v2, r(y3) * v3)
                } else {
                    let (q0, q1, q2, q3) = (
                        ha[y0 * width + x],
                        hb[y1 * width + x],
                        hb[y2 * width + x],
                        ha[y3 * width + x],
                    );
                    (q0 * v0 + q2 * v2) + (q1 * v1 + q3 * v3)
                };
            }
        }
    }
    dst
}
