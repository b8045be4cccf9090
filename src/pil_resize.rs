//! Pillow's `Image.resize` for 8-bit RGB, bit for bit (LANCZOS and BICUBIC, no `reducing_gap`).
//!
//! DUSt3R's `load_images` and the refinement crops resize frames with Pillow, so a network input only
//! matches the official pipeline when every resized pixel is Pillow's. This mirrors
//! `libImaging/Resample.c` (`precompute_coeffs`, `normalize_coeffs_8bpc`,
//! `ImagingResample{Horizontal,Vertical}_8bpc`, `ImagingResampleInner`):
//! - per axis, the filter support is scaled by the reduction factor (never below 1), the taps of output
//!   `i` span `[trunc(c − s + 0.5), trunc(c + s + 0.5))` clamped to the image, with `c = (i + 0.5)·scale`;
//!   the f64 weights are divided by their sum, then quantised to 22 fractional bits (round half away from
//!   zero);
//! - two separable passes, each rounding and clamping to 8 bits: horizontal then vertical, except that
//!   the vertical pass goes first when the height loses more than twice as many pixels as the width
//!   (Pillow 13's order; Pillow ≤ 12 always went horizontal first — the fixtures were made with 13);
//! - an axis whose size does not change is not filtered at all, and an unchanged size is a plain copy.
//!
//! The integer sums are exact, so the SIMD build (AVX2, chosen at run time) gives the same bytes as the
//! plain one. [`resize_crop_rgb8`] computes only the pixels of a crop of the resized image; they are the
//! same bytes as resizing everything and cropping afterwards, since every output pixel depends only on
//! its own taps.

use std::f64::consts::PI;
use std::ops::Range;

use crate::error::{Error, Result};

/// The two filters DUSt3R's `_resize_pil_image` uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PilFilter {
    /// `Image.LANCZOS`: windowed sinc, a = 3 (used when the long side shrinks).
    Lanczos,
    /// `Image.BICUBIC`: cubic convolution with a = −0.5 (used when enlarging or keeping the size).
    Bicubic,
}

impl PilFilter {
    /// DUSt3R's choice: Lanczos when the source's long side is larger than the target's, bicubic
    /// otherwise (docs/model.md §2.1 step 2; the refinement crops use the same rule).
    pub fn for_sizes((sw, sh): (usize, usize), (dw, dh): (usize, usize)) -> PilFilter {
        if sw.max(sh) > dw.max(dh) {
            PilFilter::Lanczos
        } else {
            PilFilter::Bicubic
        }
    }

    fn support(self) -> f64 {
        match self {
            PilFilter::Lanczos => 3.0,
            PilFilter::Bicubic => 2.0,
        }
    }

    /// The filter kernel; the expressions keep Resample.c's operation order so the f64 weights are
    /// the same bits.
    fn weight(self, x: f64) -> f64 {
        match self {
            PilFilter::Lanczos => {
                if (-3.0..3.0).contains(&x) {
                    sinc(x) * sinc(x / 3.0)
                } else {
                    0.0
                }
            }
            PilFilter::Bicubic => {
                const A: f64 = -0.5;
                let x = x.abs();
                if x < 1.0 {
                    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    (((x - 5.0) * x + 8.0) * x - 4.0) * A
                } else {
                    0.0
                }
            }
        }
    }
}

fn sinc(x: f64) -> f64 {
    if x == 0.0 {
        return 1.0;
    }
    let x = x * PI;
    x.sin() / x
}

/// Fixed-point fraction bits of the quantised weights: 32 bits minus 8 for the pixel and 2 of
/// headroom for the lobes (Resample.c's `PRECISION_BITS`).
const PRECISION_BITS: u32 = 22;

/// The taps of one axis: output `i` reads `len[i]` source samples from `first[i]` with the weights
/// `weights[i·ksize ..]`.
struct Taps {
    ksize: usize,
    first: Vec<usize>,
    len: Vec<usize>,
    weights: Vec<i32>,
}

/// `precompute_coeffs` + `normalize_coeffs_8bpc` for `in_size → out_size` samples (box = whole axis).
fn taps(in_size: usize, out_size: usize, filter: PilFilter) -> Taps {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filter.support() * filterscale;
    let ksize = support.ceil() as usize * 2 + 1;
    let ss = 1.0 / filterscale;
    let mut first = Vec::with_capacity(out_size);
    let mut len = Vec::with_capacity(out_size);
    let mut weights = vec![0i32; out_size * ksize];
    let mut w = vec![0f64; ksize];
    for i in 0..out_size {
        let center = (i as f64 + 0.5) * scale;
        // C's (int) cast truncates toward zero; a negative start is clamped to 0 right after.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let n = xmax.saturating_sub(xmin).min(ksize);
        let mut sum = 0.0;
        for (x, wx) in w.iter_mut().enumerate().take(n) {
            *wx = filter.weight(((x + xmin) as f64 - center + 0.5) * ss);
            sum += *wx;
        }
        let row = &mut weights[i * ksize..i * ksize + n];
        for (q, &wx) in row.iter_mut().zip(&w[..n]) {
            let k = if sum != 0.0 { wx / sum } else { wx };
            let f = k * f64::from(1u32 << PRECISION_BITS);
            *q = if k < 0.0 { (-0.5 + f) as i32 } else { (0.5 + f) as i32 };
        }
        first.push(xmin);
        len.push(n);
    }
    Taps {
        ksize,
        first,
        len,
        weights,
    }
}

/// Resample.c's `clip8`: drop the fraction bits (arithmetic shift) and saturate to 0..=255.
#[inline(always)]
fn clip8(acc: i32) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

const HALF: i32 = 1 << (PRECISION_BITS - 1);

/// The horizontal weights laid out for the row kernel: each tap's weight repeated over the 4 lanes of
/// an RGBX pixel, and each output's taps padded with zero weights to an even count, so the kernel is a
/// plain product of two contiguous i32 runs, 8 lanes (two taps) at a time, with no remainder loop.
struct LaneWeights {
    stride: usize,
    lanes: Vec<i32>,
}

impl LaneWeights {
    fn new(t: &Taps) -> LaneWeights {
        let stride = t.ksize.div_ceil(2) * 2 * 4;
        let mut lanes = vec![0i32; t.len.len() * stride];
        for (i, dst) in lanes.chunks_exact_mut(stride).enumerate() {
            let k = &t.weights[i * t.ksize..i * t.ksize + t.len[i]];
            for (d, &kx) in dst.chunks_exact_mut(4).zip(k) {
                d.fill(kx);
            }
        }
        LaneWeights { stride, lanes }
    }
}

/// One horizontal-pass row: `src` is RGBX as i32 starting at source column `x_off`, with one zero
/// pixel of padding at the end (read by the padded odd tap); `out` is RGB8 for the output columns
/// `cols`. The integer sum is exact, so accumulating two taps per vector gives Pillow's value.
#[inline(always)]
fn horizontal_row(src: &[i32], x_off: usize, t: &Taps, lw: &LaneWeights, cols: Range<usize>, out: &mut [u8]) {
    for (o, i) in out.chunks_exact_mut(3).zip(cols) {
        let (x0, n2) = (t.first[i] - x_off, t.len[i].div_ceil(2) * 2);
        let px = &src[x0 * 4..(x0 + n2) * 4];
        let k = &lw.lanes[i * lw.stride..i * lw.stride + n2 * 4];
        let mut acc = [0i32; 8];
        for (p, kk) in px.chunks_exact(8).zip(k.chunks_exact(8)) {
            for l in 0..8 {
                acc[l] = acc[l].wrapping_add(p[l].wrapping_mul(kk[l]));
            }
        }
        for c in 0..3 {
            o[c] = clip8(HALF.wrapping_add(acc[c]).wrapping_add(acc[c + 4]));
        }
    }
}

/// [`horizontal_row`] with AVX2 intrinsics: one 8-lane multiply-add per tap pair. The same exact
/// integer sums, so the same bytes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn horizontal_row_avx2(src: &[i32], x_off: usize, t: &Taps, lw: &LaneWeights, cols: Range<usize>, out: &mut [u8]) {
    use std::arch::x86_64::*;
    for (o, i) in out.chunks_exact_mut(3).zip(cols) {
        let (x0, n2) = (t.first[i] - x_off, t.len[i].div_ceil(2) * 2);
        let px = &src[x0 * 4..(x0 + n2) * 4];
        let k = &lw.lanes[i * lw.stride..i * lw.stride + n2 * 4];
        let mut acc = _mm256_setzero_si256();
        for (p, kk) in px.chunks_exact(8).zip(k.chunks_exact(8)) {
            // SAFETY: both chunks are exactly 8 i32 long; unaligned loads.
            let (pv, kv) = unsafe {
                (
                    _mm256_loadu_si256(p.as_ptr().cast()),
                    _mm256_loadu_si256(kk.as_ptr().cast()),
                )
            };
            acc = _mm256_add_epi32(acc, _mm256_mullo_epi32(pv, kv));
        }
        let sum = _mm_add_epi32(_mm256_castsi256_si128(acc), _mm256_extracti128_si256::<1>(acc));
        // clip8 on all lanes at once: the saturating packs clamp to 0..=255 exactly as `clip8` does.
        let shifted = _mm_srai_epi32::<22>(_mm_add_epi32(sum, _mm_set1_epi32(HALF)));
        let bytes = _mm_packus_epi16(_mm_packs_epi32(shifted, shifted), _mm_setzero_si128());
        let rgbx = _mm_cvtsi128_si32(bytes).to_le_bytes();
        o.copy_from_slice(&rgbx[..3]);
    }
}

/// RGB8 → RGBX i32 for one row (`dst` holds at least `src.len() / 3` pixels).
#[inline(always)]
fn widen_row(src: &[u8], dst: &mut [i32]) {
    for (d, s) in dst.chunks_exact_mut(4).zip(src.chunks_exact(3)) {
        d[0] = i32::from(s[0]);
        d[1] = i32::from(s[1]);
        d[2] = i32::from(s[2]);
    }
}

/// [`widen_row`] with AVX2: 4 pixels (12 bytes) spread to RGBX by one byte shuffle, then widened.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn widen_row_avx2(src: &[u8], dst: &mut [i32]) {
    use std::arch::x86_64::*;
    // Bytes 0..12 of the load as R G B 0 R G B 0 ...; 0x80 writes a zero.
    let spread = _mm_setr_epi8(0, 1, 2, -128, 3, 4, 5, -128, 6, 7, 8, -128, 9, 10, 11, -128);
    let px = src.len() / 3;
    let mut x = 0;
    // Each step reads 16 bytes (4 past the 12 it uses), so stop while 16 remain.
    while x + 4 <= px && x * 3 + 16 <= src.len() {
        // SAFETY: 16 bytes from x·3 are inside `src` (checked above) and 16 i32 from x·4 are inside
        // `dst` (it holds at least `px` pixels and x + 4 ≤ px).
        unsafe {
            let v = _mm_shuffle_epi8(_mm_loadu_si128(src.as_ptr().add(x * 3).cast()), spread);
            let lo = _mm256_cvtepu8_epi32(v);
            let hi = _mm256_cvtepu8_epi32(_mm_unpackhi_epi64(v, v));
            _mm256_storeu_si256(dst.as_mut_ptr().add(x * 4).cast(), lo);
            _mm256_storeu_si256(dst.as_mut_ptr().add(x * 4 + 8).cast(), hi);
        }
        x += 4;
    }
    widen_row(&src[x * 3..], &mut dst[x * 4..]);
}

/// One vertical-pass row: `rows[j]` are the source rows (RGB8 slices of one length) of one output
/// row; accumulates along the row so the loop runs over contiguous lanes.
#[inline(always)]
fn vertical_row(rows: &[&[u8]], k: &[i32], acc: &mut [i32], out: &mut [u8]) {
    acc.fill(HALF);
    for (r, &ky) in rows.iter().zip(k) {
        for (a, &p) in acc.iter_mut().zip(r.iter()) {
            *a = a.wrapping_add(i32::from(p).wrapping_mul(ky));
        }
    }
    for (o, &a) in out.iter_mut().zip(acc.iter()) {
        *o = clip8(a);
    }
}

/// [`vertical_row`] compiled with AVX2 (8-lane multiply-adds; the loop is already vector-shaped).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn vertical_row_avx2(rows: &[&[u8]], k: &[i32], acc: &mut [i32], out: &mut [u8]) {
    vertical_row(rows, k, acc, out)
}

/// An RGB8 image region: `rows` rows of `width` pixels whose first row and column are the source
/// sample `(x_off, y_off)` of the axis the next pass filters.
struct Plane<'a> {
    data: &'a [u8],
    width: usize,
    x_off: usize,
    y_off: usize,
}

impl Plane<'_> {
    #[inline(always)]
    fn row(&self, y: usize) -> &[u8] {
        let r = y - self.y_off;
        &self.data[r * self.width * 3..(r + 1) * self.width * 3]
    }
}

/// Horizontal pass (or a column copy when the width is unchanged) of the plane's rows `rows`
/// (source row numbers) to the output columns `cols`: `[rows.len(), cols.len()]` RGB8. Rows are
/// split over threads; each output byte depends only on its own row, so the split does not show.
fn pass_horizontal<const AVX2: bool>(
    p: &Plane,
    rows: Range<usize>,
    taps: Option<&Taps>,
    cols: Range<usize>,
) -> Vec<u8> {
    let cw = cols.len();
    let mut out = vec![0u8; rows.len() * cw * 3];
    let Some(t) = taps else {
        for (y, o) in rows.zip(out.chunks_exact_mut(cw * 3)) {
            o.copy_from_slice(&p.row(y)[(cols.start - p.x_off) * 3..(cols.end - p.x_off) * 3]);
        }
        return out;
    };
    let lw = LaneWeights::new(t);
    let work = rows.len() * cw * t.ksize;
    let y0 = rows.start;
    for_row_blocks(&mut out, cw * 3, work, |first, block| {
        // One zero pixel past the end for the padded tap of an odd tap count.
        let mut row32 = vec![0i32; (p.width + 1) * 4];
        for (r, o) in block.chunks_exact_mut(cw * 3).enumerate() {
            let src = p.row(y0 + first + r);
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: only instantiated with AVX2 = true after the CPU check in `resample_dispatch`.
                unsafe {
                    widen_row_avx2(src, &mut row32);
                    horizontal_row_avx2(&row32, p.x_off, t, &lw, cols.clone(), o);
                }
                continue;
            }
            widen_row(src, &mut row32);
            horizontal_row(&row32, p.x_off, t, &lw, cols.clone(), o);
        }
    });
    out
}

/// Runs `f(first_row, rows)` over blocks of consecutive rows of `out` (rows of `row_len` bytes) on
/// up to 4 threads when `work` (multiply-adds) is large enough to pay for them.
fn for_row_blocks(out: &mut [u8], row_len: usize, work: usize, f: impl Fn(usize, &mut [u8]) + Sync) {
    let n_rows = out.len() / row_len.max(1);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(4);
    if threads < 2 || work < (1 << 21) || n_rows < 2 * threads {
        f(0, out);
        return;
    }
    let per = n_rows.div_ceil(threads);
    std::thread::scope(|scope| {
        for (b, block) in out.chunks_mut(per * row_len).enumerate() {
            let f = &f;
            scope.spawn(move || f(b * per, block));
        }
    });
}

/// Vertical pass (or a row copy when the height is unchanged) to the output rows `rows`, over all of
/// the plane's columns: `[rows.len(), p.width]` RGB8, rows split over threads as above.
fn pass_vertical<const AVX2: bool>(p: &Plane, taps: Option<&Taps>, rows: Range<usize>) -> Vec<u8> {
    let rw = p.width * 3;
    let mut out = vec![0u8; rows.len() * rw];
    let Some(t) = taps else {
        for (i, o) in rows.zip(out.chunks_exact_mut(rw)) {
            o.copy_from_slice(p.row(i));
        }
        return out;
    };
    let i0 = rows.start;
    for_row_blocks(&mut out, rw, rows.len() * rw * t.ksize, |first, block| {
        let mut acc = vec![0i32; rw];
        let mut src: Vec<&[u8]> = Vec::with_capacity(t.ksize);
        for (r, o) in block.chunks_exact_mut(rw).enumerate() {
            let i = i0 + first + r;
            let (y0, n) = (t.first[i], t.len[i]);
            src.clear();
            src.extend((y0..y0 + n).map(|y| p.row(y)));
            let k = &t.weights[i * t.ksize..i * t.ksize + n];
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: only instantiated with AVX2 = true after the CPU check in `resample_dispatch`.
                unsafe { vertical_row_avx2(&src, k, &mut acc, o) };
                continue;
            }
            vertical_row(&src, k, &mut acc, o);
        }
    });
    out
}

/// The source samples `[lo, hi)` that outputs `range` of one axis read.
fn span(taps: Option<&Taps>, range: &Range<usize>) -> (usize, usize) {
    match taps {
        Some(t) => {
            let hi = range.clone().map(|i| t.first[i] + t.len[i]).max().unwrap_or(0);
            (t.first[range.start], hi)
        }
        None => (range.start, range.end),
    }
}

/// Both passes over the cropped output region, in Pillow's order. `AVX2` picks the kernels (chosen
/// at run time); the integer maths is the same, so are the bytes.
#[inline(always)]
fn resample<const AVX2: bool>(
    src: &[u8],
    (w, h): (usize, usize),
    (dw, dh): (usize, usize),
    filter: PilFilter,
    crop: Crop,
) -> Vec<u8> {
    let (cols, rows) = (crop.left..crop.right, crop.top..crop.bottom);
    let ht = (dw != w).then(|| taps(w, dw, filter));
    let vt = (dh != h).then(|| taps(h, dh, filter));
    // Pillow 13 (ImagingResampleInner) filters the rows first when the height loses more than twice
    // as many pixels as the width; each pass rounds to 8 bits, so the order shows in the bytes.
    let (shrink_w, shrink_h) = (w as i64 - dw as i64, h as i64 - dh as i64);
    let vertical_first = ht.is_some() && vt.is_some() && shrink_h > 0 && shrink_h > shrink_w * 2;
    let whole = Plane {
        data: src,
        width: w,
        x_off: 0,
        y_off: 0,
    };
    if vertical_first {
        let (x_lo, x_hi) = span(ht.as_ref(), &cols);
        // Only the columns the horizontal pass reads.
        let mut narrow = Vec::with_capacity(h * (x_hi - x_lo) * 3);
        for y in 0..h {
            narrow.extend_from_slice(&whole.row(y)[x_lo * 3..x_hi * 3]);
        }
        let narrow = Plane {
            data: &narrow,
            width: x_hi - x_lo,
            x_off: x_lo,
            y_off: 0,
        };
        let mid = pass_vertical::<AVX2>(&narrow, vt.as_ref(), rows.clone());
        let mid = Plane {
            data: &mid,
            width: x_hi - x_lo,
            x_off: x_lo,
            y_off: rows.start,
        };
        pass_horizontal::<AVX2>(&mid, rows, ht.as_ref(), cols)
    } else {
        let (y_lo, y_hi) = span(vt.as_ref(), &rows);
        let mid = pass_horizontal::<AVX2>(&whole, y_lo..y_hi, ht.as_ref(), cols.clone());
        let mid = Plane {
            data: &mid,
            width: cols.len(),
            x_off: cols.start,
            y_off: y_lo,
        };
        pass_vertical::<AVX2>(&mid, vt.as_ref(), rows)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn resample_avx2(src: &[u8], wh: (usize, usize), dwh: (usize, usize), filter: PilFilter, crop: Crop) -> Vec<u8> {
    resample::<true>(src, wh, dwh, filter, crop)
}

fn resample_dispatch(src: &[u8], wh: (usize, usize), dwh: (usize, usize), filter: PilFilter, crop: Crop) -> Vec<u8> {
    #[cfg(target_arch = "x86_64")]
    if huprior3r_core::cpu::features().avx2 {
        // SAFETY: the CPU supports AVX2 (checked just above).
        return unsafe { resample_avx2(src, wh, dwh, filter, crop) };
    }
    resample::<false>(src, wh, dwh, filter, crop)
}

/// A crop `[left, right) × [top, bottom)` of the resized image, in resized pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    pub left: usize,
    pub top: usize,
    pub right: usize,
    pub bottom: usize,
}

impl Crop {
    /// The whole `w × h` image.
    pub fn whole((w, h): (usize, usize)) -> Crop {
        Crop {
            left: 0,
            top: 0,
            right: w,
            bottom: h,
        }
    }
}

fn check(src: &[u8], (w, h): (usize, usize), (dw, dh): (usize, usize), crop: Crop) -> Result<()> {
    let bad = |msg: String| Error::Input {
        name: "resize".into(),
        msg,
    };
    if w == 0 || h == 0 || dw == 0 || dh == 0 {
        return Err(bad(format!("cannot resize {w}×{h} px to {dw}×{dh} px: empty image")));
    }
    if w.checked_mul(h).and_then(|n| n.checked_mul(3)) != Some(src.len()) {
        return Err(bad(format!("{} bytes are not a {w}×{h} RGB8 image", src.len())));
    }
    let Crop {
        left,
        top,
        right,
        bottom,
    } = crop;
    if left >= right || top >= bottom || right > dw || bottom > dh {
        return Err(bad(format!(
            "crop [{left}, {right}) × [{top}, {bottom}) is empty or outside the {dw}×{dh} px resized image"
        )));
    }
    Ok(())
}

/// `Image.resize((dw, dh), filter)` of a `w × h` RGB8 image (row-major, 3 bytes per pixel).
pub fn resize_rgb8(src: &[u8], wh: (usize, usize), dwh: (usize, usize), filter: PilFilter) -> Result<Vec<u8>> {
    resize_crop_rgb8(src, wh, dwh, filter, Crop::whole(dwh))
}

/// `Image.resize((dw, dh), filter).crop(crop)`, computing only the cropped pixels.
pub fn resize_crop_rgb8(
    src: &[u8],
    wh: (usize, usize),
    dwh: (usize, usize),
    filter: PilFilter,
    crop: Crop,
) -> Result<Vec<u8>> {
    check(src, wh, dwh, crop)?;
    Ok(resample_dispatch(src, wh, dwh, filter, crop))
}

/// The same pixels computed by the plain (non-AVX2) build, for the test that the two agree.
#[doc(hidden)]
pub fn resize_crop_rgb8_generic(
    src: &[u8],
    wh: (usize, usize),
    dwh: (usize, usize),
    filter: PilFilter,
    crop: Crop,
) -> Result<Vec<u8>> {
    check(src, wh, dwh, crop)?;
    Ok(resample::<false>(src, wh, dwh, filter, crop))
}
