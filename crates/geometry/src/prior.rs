//! The HuPrior3R hybrid depth prior on the CPU (docs/model.md §11, docs/model.md §10.1).
//!
//! Per frame: a RANSAC fit of `d_smpl ≈ S·d_mono + B` ([`fit_scale_shift`]), the aligned depth
//! `D_aligned = S·D_mono + B`, the unprojection of `D_aligned` and `D_smpl` with the SMPL focal
//! (`cx = W0/2`, `cy = H0/2`), the shared per-channel min-max normalisation ([`hybrid_prior`],
//! steps 1–4), and the resize + centre crop to the network size ([`resize_points_to_network`],
//! step 5, `cv2.resize` through [`crate::cv_resize`]). [`resize_bilinear_map`] brings a depth map
//! of another size to `H0 × W0` first (`cv2.resize` `INTER_LINEAR`).
//!
//! # Choices where the spec is silent (documented behaviour)
//! - The mask is `d_smpl > 0` (`+inf` is in it, NaN is not). A mask pixel whose mono or SMPL depth is
//!   NaN, ±inf or ≤ 0 is left out of the fit and counted in [`Fit::n_invalid`].
//! - Two-point model: `S = (y_j − y_i)/(x_j − x_i)`, `B = y_i − S·x_i`. A sample whose `S` or `B` is not
//!   finite (possible only for pathological inputs) has no inliers. If no sample has an inlier (or every
//!   sample is degenerate), the median fallback is used.
//! - Tie rule: most inliers, then the smaller summed inlier residual (a sequential f64 sum in row-major
//!   pixel order), then the earlier iteration.
//! - Refit: the centred OLS formula over the winner's inliers in row-major order.
//! - `inlier_ratio` is measured under the final model, fallbacks included; 0 when `n_valid = 0`.
//! - No valid pixel (empty mask, or every mask pixel invalid): `S = 1`, `B = 0`, [`Fallback::NoPrior`],
//!   and the SMPL point map is all zeros.
//! - `D_aligned` is `S·d + B` computed in f64 at every pixel and stored as f32, so a NaN mono depth
//!   stays NaN and ±inf stays ±inf there (a finite value that overflows f32 becomes ±inf).
//! - Normalisation: the per-channel min/max are taken over the finite values of the mono point map
//!   only (min 0 and max 1 if none is finite). Any point that is not finite (in either map) is written
//!   as `(0, 0, 0)` in the normalised maps, so no NaN/inf reaches the network.

#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord, clippy::useless_vec)]

use crate::cv_resize::{cv_resize, shrink_or_enlarge};
use crate::error::{Error, Result};
use crate::frame_size::target_size;
use huprior3r_core::{HostTensor, Rng};

/// RANSAC parameters (docs/model.md §11.2).
#[derive(Clone, Debug, PartialEq)]
pub struct RansacParams {
    /// Number of sampled iterations (degenerate samples count). Default 1000.
    pub iters: usize,
    /// Inlier threshold on `|y − S·x − B|`, in SMPL depth units (metres). Default 0.001.
    pub tau: f64,
    /// SplitMix64 seed of the sampler. Default 0.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            iters: 1000,
            tau: 0.001,
            seed: 0,
        }
    }
}

/// Which fallback produced the final `(S, B)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fallback {
    /// The RANSAC winner, refit by least squares.
    None,
    /// No valid pixel: `S = 1`, `B = 0`.
    NoPrior,
    /// Fewer than 2 valid pixels, every sample degenerate (or without inliers), or a final `S ≤ 0`:
    /// `S = median(y)/median(x)`, `B = 0`.
    Median,
}

impl Fallback {
    /// `none`, `no_prior` or `median` (the names of the golden cases).
    pub fn name(self) -> &'static str {
        match self {
            Fallback::None => "none",
            Fallback::NoPrior => "no_prior",
            Fallback::Median => "median",
        }
    }
}

/// Result of [`fit_scale_shift`].
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// Scale S of `d_smpl ≈ S·d_mono + B`.
    pub s: f64,
    /// Shift B.
    pub b: f64,
    /// `#{|y − S·x − B| ≤ tau}/n_valid` under the final model; 0 when `n_valid = 0`.
    pub inlier_ratio: f64,
    /// Pixels used by the fit (mask and both depths finite and > 0).
    pub n_valid: usize,
    /// Mask pixels (`d_smpl > 0`) ignored because a depth is NaN, ±inf or ≤ 0.
    pub n_invalid: usize,
    /// Which fallback, if any, produced the model.
    pub fallback: Fallback,
    /// The winning sample iteration, `None` for the fallbacks that have no winner.
    pub best_iter: Option<usize>,
}

/// One report line: S, B, inlier ratio, fallback, valid and invalid pixel counts.
pub fn report_line(fit: &Fit) -> String {
    format!(
        "S={:.6} B={:.6} inliers={:.2}% fallback={} n_valid={} n_invalid={}",
        fit.s,
        fit.b,
        100.0 * fit.inlier_ratio,
        fit.fallback.name(),
        fit.n_valid,
        fit.n_invalid
    )
}

/// The per-frame prior report: the fit, the focal used, and the original size of a mono depth map
/// that had to be resized to `H0 × W0` first.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorReport {
    /// The RANSAC fit.
    pub fit: Fit,
    /// The focal used to unproject, in pixels.
    pub focal: f64,
    /// `(H, W)` of the mono depth map before [`resize_bilinear_map`], if it was resized.
    pub mono_resized_from: Option<(usize, usize)>,
}

impl PriorReport {
    /// The report line (see [`report_line`]), plus the resize note.
    pub fn line(&self) -> String {
        let mut s = format!("{} focal={}", report_line(&self.fit), self.focal);
        if let Some((h, w)) = self.mono_resized_from {
            s.push_str(&format!(
                " (mono depth resized from {w}×{h} with bilinear interpolation)"
            ));
        }
        s
    }
}

// ---------------------------------------------------------------------------------------------
// RANSAC
// ---------------------------------------------------------------------------------------------

/// The valid pixels, in row-major order: f64 for the exact maths, and the same values as f32 (the
/// inputs are f32, so these are exact) for the filtered counting kernel.
struct Points {
    x: Vec<f64>,
    y: Vec<f64>,
    x32: Vec<f32>,
    y32: Vec<f32>,
    xmax: f64,
    ymax: f64,
}

/// Elements per block of the filtered counting kernel: a block with an undecided element is
/// recounted exactly, so small blocks keep that rare work small.
const BLOCK: usize = 64;

/// Points per tile of the model sweep (a multiple of [`BLOCK`]): 4096 points are 32 KiB of f32 pairs.
const TILE: usize = 4096;

/// Exact inlier count in f64: `#{|y − S·x − B| ≤ tau}`, evaluated as `((y − S·x) − B)`.
#[inline(always)]
fn count_exact(x: &[f64], y: &[f64], s: f64, b: f64, tau: f64) -> usize {
    let mut c = 0usize;
    for (&xi, &yi) in x.iter().zip(y) {
        c += ((yi - s * xi - b).abs() <= tau) as usize;
    }
    c
}

/// [`count_exact`] on the f32 copies: the f64 maths of the same (exactly widened) values, so the
/// same bits, without touching the f64 arrays (10 MB at 1080p), which would evict the tile.
#[inline(always)]
fn count_exact32(x: &[f32], y: &[f32], s: f64, b: f64, tau: f64) -> usize {
    let mut c = 0usize;
    for (&xi, &yi) in x.iter().zip(y) {
        c += ((f64::from(yi) - s * f64::from(xi) - b).abs() <= tau) as usize;
    }
    c
}

/// How a model is counted: precomputed once per model, not once per tile.
#[derive(Clone, Copy)]
enum Mode {
    /// A non-finite model has no inliers.
    Zero,
    /// The f32 filter with an exact recount of undecided blocks.
    Filtered { s32: f32, b32: f32, lo: f32, hi: f32 },
    /// Magnitudes too large for the filter's bound: f64 throughout.
    Exact,
}

/// One non-degenerate sample: its iteration, model and counting mode.
#[derive(Clone, Copy)]
struct Model {
    t: usize,
    s: f64,
    b: f64,
    mode: Mode,
}

impl Model {
    fn new(t: usize, s: f64, b: f64, tau: f64, p: &Points) -> Model {
        if !(s.is_finite() && b.is_finite()) {
            return Model {
                t,
                s,
                b,
                mode: Mode::Zero,
            };
        }
        // Bound on |r32 − r| for r32 = |fl32(fl32(y − fl32(ŝ·x)) − b̂)| with ŝ, b̂ the f32 roundings of
        // S, B and x, y exact in f32 (u = 2^-24): model rounding ≤ u(|S|X + |B|) + 2^-149(X + 1), the
        // three f32 operations ≤ u(3|ŝ|X + 2Y + |b̂|)(1 + u)^2. Both together are below
        // 4u(|S|X + Y + |B|) + tiny, so δ = 8u(|S|X + Y + |B| + tau) + 1e-36 is at least twice that.
        let mag = s.abs() * p.xmax + p.ymax + b.abs() + tau.abs();
        let delta = 8.0 * f64::from(f32::EPSILON / 2.0) * mag + 1e-36;
        let (lo, hi) = (tau - delta, tau + delta);
        // Thresholds: r32 ≤ lo ⇒ r ≤ tau − δ + δ/2 + u(tau + δ) < tau − δ/4 ⇒ the f64 residual ≤ tau;
        // r32 > hi ⇒ likewise > tau. In between the block is recounted in f64.
        let mode = if mag < 1e30 && delta < 0.25 * tau {
            Mode::Filtered {
                s32: s as f32,
                b32: b as f32,
                lo: lo as f32,
                hi: hi as f32,
            }
        } else {
            Mode::Exact
        };
        Model { t, s, b, mode }
    }
}

/// The filtered count. Every element is classified in f32 as surely in (`r32 ≤ lo`), surely out
/// (`r32 > hi`) or undecided; a block holding an undecided element is recounted exactly in f64.
/// `lo`/`hi` are `tau ∓ δ` with `δ` at least twice the bound on `|r32 − r|` (see [`Model::new`]),
/// so the count equals [`count_exact`] bit for bit.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn count_filtered_impl(
    x32: &[f32],
    y32: &[f32],
    s: f64,
    b: f64,
    tau: f64,
    s32: f32,
    b32: f32,
    lo: f32,
    hi: f32,
) -> usize {
    let mut total = 0usize;
    let mut acc = [0u32; 16];
    let xb = x32.chunks_exact(BLOCK);
    let yb = y32.chunks_exact(BLOCK);
    let tail = xb.remainder().len();
    for (xs, ys) in xb.zip(yb) {
        let mut n_lo = [0u32; 16];
        let mut n_hi = [0u32; 16];
        for (xc, yc) in xs.chunks_exact(16).zip(ys.chunks_exact(16)) {
            for l in 0..16 {
                let r = (yc[l] - s32 * xc[l] - b32).abs();
                n_lo[l] += (r <= lo) as u32;
                n_hi[l] += (r <= hi) as u32;
            }
        }
        // Lane-wise: any lane with an undecided element sends the block to the exact recount.
        let mut diff = 0u32;
        for l in 0..16 {
            diff |= n_lo[l] ^ n_hi[l];
            acc[l] += n_lo[l];
        }
        if diff != 0 {
            let lo_sum: u32 = n_lo.iter().sum();
            total += count_exact32(xs, ys, s, b, tau);
            total -= lo_sum as usize;
        }
    }
    total += acc.iter().map(|&v| v as usize).sum::<usize>();
    let n = x32.len();
    total + count_exact32(&x32[n - tail..], &y32[n - tail..], s, b, tau)
}

/// The counting kernels, one compilation per instruction set (same source, same bits).
macro_rules! count_kernels {
    ($filtered:ident, $exact:ident $(, $feat:literal)?) => {
        $(#[target_feature(enable = $feat)])?
        #[allow(clippy::too_many_arguments)]
        fn $filtered(x32: &[f32], y32: &[f32], s: f64, b: f64, tau: f64, s32: f32, b32: f32, lo: f32, hi: f32) -> usize {
            count_filtered_impl(x32, y32, s, b, tau, s32, b32, lo, hi)
        }
        $(#[target_feature(enable = $feat)])?
        fn $exact(x32: &[f32], y32: &[f32], s: f64, b: f64, tau: f64) -> usize {
            count_exact32(x32, y32, s, b, tau)
        }
    };
}
#[cfg(target_arch = "x86_64")]
count_kernels!(
    count_filtered_avx512,
    count_exact_avx512,
    "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma"
);
#[cfg(target_arch = "x86_64")]
count_kernels!(count_filtered_avx2, count_exact_avx2, "avx2,fma");
count_kernels!(count_filtered_generic, count_exact_generic);

#[derive(Clone, Copy, PartialEq, Eq)]
enum Isa {
    Generic,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The widest counting kernel this CPU runs. Every kernel gives the same bits; to force one
/// (tests, benchmarks) call [`fit_scale_shift_isa`].
fn detect_isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        let f = huprior3r_core::cpu::features();
        if f.avx512_full() {
            return Isa::Avx512;
        }
        if f.avx2 && f.fma {
            return Isa::Avx2;
        }
    }
    Isa::Generic
}

/// Exact inlier count of model `m` over the points `(x32, y32)` (f32 copies of the valid points).
fn count(isa: Isa, m: &Model, tau: f64, x32: &[f32], y32: &[f32]) -> usize {
    let (s, b) = (m.s, m.b);
    match (isa, m.mode) {
        (_, Mode::Zero) => 0,
        // SAFETY: the features were detected at run time.
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, Mode::Filtered { s32, b32, lo, hi }) => unsafe {
            count_filtered_avx512(x32, y32, s, b, tau, s32, b32, lo, hi)
        },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Mode::Filtered { s32, b32, lo, hi }) => unsafe {
            count_filtered_avx2(x32, y32, s, b, tau, s32, b32, lo, hi)
        },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, Mode::Exact) => unsafe { count_exact_avx512(x32, y32, s, b, tau) },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Mode::Exact) => unsafe { count_exact_avx2(x32, y32, s, b, tau) },
        (Isa::Generic, Mode::Filtered { s32, b32, lo, hi }) => {
            count_filtered_generic(x32, y32, s, b, tau, s32, b32, lo, hi)
        }
        (Isa::Generic, Mode::Exact) => count_exact_generic(x32, y32, s, b, tau),
    }
}

/// Sequential f64 sum of the inlier residuals in row-major order (the tie-break).
fn inlier_residual_sum(p: &Points, s: f64, b: f64, tau: f64) -> f64 {
    let mut sum = 0.0;
    for (&xi, &yi) in p.x.iter().zip(&p.y) {
        let r = (yi - s * xi - b).abs();
        sum += if r <= tau { r } else { 0.0 };
    }
    sum
}

/// Median (even count: mean of the two middle values). `v` must be non-empty; it is reordered.
fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        hi
    } else {
        let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo + hi) / 2.0
    }
}

fn collect_points(d_mono: &[f32], d_smpl: &[f32]) -> (Points, usize) {
    let mut n_invalid = 0usize;
    let mut x32 = Vec::new();
    let mut y32 = Vec::new();
    for (&m, &s) in d_mono.iter().zip(d_smpl) {
        if s > 0.0 {
            if m.is_finite() && s.is_finite() && m > 0.0 {
                x32.push(m);
                y32.push(s);
            } else {
                n_invalid += 1;
            }
        }
    }
    let x: Vec<f64> = x32.iter().map(|&v| f64::from(v)).collect();
    let y: Vec<f64> = y32.iter().map(|&v| f64::from(v)).collect();
    let xmax = x.iter().copied().fold(0.0, f64::max);
    let ymax = y.iter().copied().fold(0.0, f64::max);
    (
        Points {
            x,
            y,
            x32,
            y32,
            xmax,
            ymax,
        },
        n_invalid,
    )
}

/// RANSAC fit of `d_smpl ≈ S·d_mono + B` over the pixels where `d_smpl > 0` and both depths are
/// finite and > 0 (docs/model.md §11.2; see the module docs for the choices). The slices are
/// two maps of the same size in row-major order (pixels beyond the shorter one are ignored).
/// Deterministic: the result depends only on the inputs and `params`, not on the CPU features used.
pub fn fit_scale_shift(d_mono: &[f32], d_smpl: &[f32], params: &RansacParams) -> Fit {
    let (p, n_invalid) = collect_points(d_mono, d_smpl);
    fit_points(&p, n_invalid, params, detect_isa())
}

/// [`fit_scale_shift`] with the counting kernel forced to `isa` (`generic`, `avx2` or `avx512`);
/// `None` when this CPU lacks it. For tests that check every kernel gives the same bits.
#[doc(hidden)]
pub fn fit_scale_shift_isa(d_mono: &[f32], d_smpl: &[f32], params: &RansacParams, isa: &str) -> Option<Fit> {
    let isa = match isa {
        "generic" => Isa::Generic,
        #[cfg(target_arch = "x86_64")]
        "avx2" if huprior3r_core::cpu::features().avx2 && huprior3r_core::cpu::features().fma => Isa::Avx2,
        #[cfg(target_arch = "x86_64")]
        "avx512" if detect_isa() == Isa::Avx512 => Isa::Avx512,
        _ => return None,
    };
    let (p, n_invalid) = collect_points(d_mono, d_smpl);
    Some(fit_points(&p, n_invalid, params, isa))
}

/// One RANSAC sample (docs/model.md §11): two indices from the seeded stream, the line through them;
/// None for a degenerate sample (same index, same x, non-finite model), which still uses its draw.
fn sample_model(rng: &mut Rng, p: &Points, n: usize) -> Option<(f64, f64)> {
    let i = (rng.next_u64() % n as u64) as usize;
    let j = (rng.next_u64() % n as u64) as usize;
    if i == j || p.x[i] == p.x[j] {
        return None;
    }
    let s = (p.y[j] - p.y[i]) / (p.x[j] - p.x[i]);
    let b = p.y[i] - s * p.x[i];
    (s.is_finite() && b.is_finite()).then_some((s, b))
}

/// The valid points bucketed into columns of equal mono-depth width, each column sorted by
/// `z = y − s_ref·x`, `s_ref` the slope most models agree on. A model's inliers in a column are
/// the points whose z lies in a band about `B + (S − s_ref)·x ± tau`; over the column's x-range the
/// band's edges move by `|S − s_ref|·Δx`, so binary searches split the column into points surely
/// out, surely in (counted without looking at them) and the few near an edge, which get the exact
/// f64 test. A model costs a few searches per column plus the points near its band's edges,
/// instead of a pass over every point.
struct Index {
    s_ref: f64,
    /// Column c holds the sorted points `start[c]..start[c + 1]`.
    start: Vec<usize>,
    /// The smallest and largest x of each column's points.
    xlo: Vec<f64>,
    xhi: Vec<f64>,
    /// `z` rounded to f32, ascending within each column, and the points' coordinates in that order.
    z: Vec<f32>,
    x32: Vec<f32>,
    y32: Vec<f32>,
    /// A bound on `|z32 − (y − s_ref·x)|` (the f64 evaluation and the rounding to f32).
    zerr: f64,
}

/// The slope most models agree on: the middle of the tightest run of a tenth of the sorted slopes
/// (the models through two inliers cluster, the others scatter). Only the index's speed depends
/// on it, never a count.
fn dominant_slope(models: &[Model]) -> f64 {
    let mut v: Vec<f64> = models.iter().map(|m| m.s).filter(|s| s.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_unstable_by(f64::total_cmp);
    let k = (v.len() / 10).max(1).min(v.len() - 1);
    let mut best = (f64::INFINITY, v.len() / 2);
    for i in 0..v.len() - k {
        let w = v[i + k] - v[i];
        if w < best.0 {
            best = (w, i + k / 2);
        }
    }
    v[best.1]
}

/// f32 bits mapped so that unsigned order is numeric order (finite values).
fn order_key(z: f32) -> u32 {
    let b = z.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | 1 << 31
    }
}

/// For ascending `z` (non-empty): `#{v < t[0]}`, `#{v < t[1]}`, `#{v ≤ t[2]}`, `#{v ≤ t[3]}`. Four
/// branchless binary searches in lockstep, so their cache misses overlap instead of queueing.
#[inline]
fn ranks(z: &[f32], t: [f64; 4]) -> [usize; 4] {
    let pass = |k: usize, v: f32| {
        if k < 2 {
            f64::from(v) < t[k]
        } else {
            f64::from(v) <= t[k]
        }
    };
    let mut base = [0usize; 4];
    let mut size = z.len();
    while size > 1 {
        let half = size / 2;
        for k in 0..4 {
            let mid = base[k] + half;
            base[k] = if pass(k, z[mid]) { mid } else { base[k] };
        }
        size -= half;
    }
    for k in 0..4 {
        base[k] += pass(k, z[base[k]]) as usize;
    }
    base
}

/// Sorts `keys` by their high 32 bits (stable): an LSD radix sort in 11-bit digits, skipping a
/// digit every key shares. `tmp` is scratch.
fn radix_sort_hi32(keys: &mut Vec<u64>, tmp: &mut Vec<u64>) {
    tmp.resize(keys.len(), 0);
    for shift in [32u32, 43, 54] {
        let mut hist = [0usize; 2048];
        for &k in keys.iter() {
            hist[(k >> shift) as usize & 2047] += 1;
        }
        if hist.contains(&keys.len()) {
            continue;
        }
        let mut sum = 0;
        for h in hist.iter_mut() {
            let c = *h;
            *h = sum;
            sum += c;
        }
        for &k in keys.iter() {
            let d = (k >> shift) as usize & 2047;
            tmp[hist[d]] = k;
            hist[d] += 1;
        }
        std::mem::swap(keys, tmp);
    }
}

impl Index {
    /// `None` when the magnitudes leave no room for the error bounds (the models are then counted
    /// by full passes).
    fn new(p: &Points, s_ref: f64) -> Option<Index> {
        let n = p.x.len();
        let g = (n / 8192).clamp(1, 32);
        let xmin = p.x.iter().copied().fold(f64::INFINITY, f64::min);
        let inv = if p.xmax > xmin { g as f64 / (p.xmax - xmin) } else { 0.0 };
        let col: Vec<usize> = p.x.iter().map(|&x| (((x - xmin) * inv) as usize).min(g - 1)).collect();
        let mut start = vec![0usize; g + 1];
        for &c in &col {
            start[c + 1] += 1;
        }
        for c in 0..g {
            start[c + 1] += start[c];
        }
        // Into column order first (streaming reads), so the sort's gather stays inside a column.
        let mut fill = start.clone();
        let (mut cx, mut cy) = (vec![0f32; n], vec![0f32; n]);
        for (i, &c) in col.iter().enumerate() {
            cx[fill[c]] = p.x32[i];
            cy[fill[c]] = p.y32[i];
            fill[c] += 1;
        }
        let zf = |x: f32, y: f32| f64::from(y) - s_ref * f64::from(x);
        let zmax = cx.iter().zip(&cy).map(|(&x, &y)| zf(x, y).abs()).fold(0.0, f64::max);
        let zerr = zmax * f64::from(f32::EPSILON) + 1e-14 * (p.ymax + s_ref.abs() * p.xmax);
        if !(zerr.is_finite() && zmax < 1e30 && n < 1 << 32) {
            return None;
        }
        let (mut xlo, mut xhi) = (vec![f64::INFINITY; g], vec![f64::NEG_INFINITY; g]);
        let (mut z, mut x32, mut y32) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        let (mut keys, mut tmp): (Vec<u64>, Vec<u64>) = (Vec::new(), Vec::new());
        for c in 0..g {
            let (a0, a1) = (start[c], start[c + 1]);
            keys.clear();
            keys.extend((a0..a1).map(|i| u64::from(order_key(zf(cx[i], cy[i]) as f32)) << 32 | (i - a0) as u64));
            radix_sort_hi32(&mut keys, &mut tmp);
            for &k in &keys {
                let i = a0 + (k & 0xffff_ffff) as usize;
                z.push(zf(cx[i], cy[i]) as f32);
                x32.push(cx[i]);
                y32.push(cy[i]);
                xlo[c] = xlo[c].min(f64::from(cx[i]));
                xhi[c] = xhi[c].max(f64::from(cx[i]));
            }
        }
        Some(Index {
            s_ref,
            start,
            xlo,
            xhi,
            z,
            x32,
            y32,
            zerr,
        })
    }

    /// The exact inlier count of `m` (the count of [`count_exact`] over every point), or `None`
    /// when its magnitudes leave no room for the error bounds.
    fn count(&self, m: &Model, tau: f64, p: &Points, isa: Isa) -> Option<usize> {
        let (s, b) = (m.s, m.b);
        let d = s - self.s_ref;
        // r = y − S·x − B = z − (S − s_ref)·x − B exactly. The margin covers z's error, the
        // rounding of d and of d·x, of the band's edges, and the f64 evaluation of the reference
        // test (each a few units of 2^-53 of the magnitudes; 1e-14 is some 90 of them).
        let mag = p.ymax + (s.abs() + self.s_ref.abs() + d.abs()) * p.xmax + b.abs() + tau;
        let margin = self.zerr + 1e-14 * mag;
        if !(margin.is_finite() && mag < 1e30 && margin < 0.25 * tau) {
            return None;
        }
        let exact = |r: std::ops::Range<usize>| count(isa, m, tau, &self.x32[r.clone()], &self.y32[r]);
        let mut total = 0usize;
        for c in 0..self.xlo.len() {
            let (a0, a1) = (self.start[c], self.start[c + 1]);
            if a0 == a1 {
                continue;
            }
            let (u0, u1) = (d * self.xlo[c], d * self.xhi[c]);
            let (lo, hi) = (u0.min(u1), u0.max(u1));
            // below t1 or above t4: surely out; in [t2, t3]: surely in; otherwise undecided
            let t1 = b - tau + lo - margin;
            let t2 = b - tau + hi + margin;
            let t3 = b + tau + lo - margin;
            let t4 = b + tau + hi + margin;
            let [i1, i2, i3, i4] = ranks(&self.z[a0..a1], [t1, t2, t3, t4]);
            if i1 == i4 {
                continue;
            }
            if t2 <= t3 {
                total += (i3 - i2) + exact(a0 + i1..a0 + i2) + exact(a0 + i3..a0 + i4);
            } else {
                total += exact(a0 + i1..a0 + i4);
            }
        }
        Some(total)
    }
}

fn fit_points(p: &Points, n_invalid: usize, params: &RansacParams, isa: Isa) -> Fit {
    let n = p.x.len();
    let tau = params.tau;
    if n == 0 {
        return finish(p, n_invalid, tau, 1.0, 0.0, Fallback::NoPrior, None);
    }
    if n < 2 {
        return median_fallback(p, n_invalid, tau);
    }
    let mut rng = Rng::new(params.seed);
    let mut models: Vec<Model> = Vec::with_capacity(params.iters.min(1 << 20));
    for t in 0..params.iters {
        if let Some((s, b)) = sample_model(&mut rng, p, n) {
            models.push(Model::new(t, s, b, tau, p));
        }
    }
    // The exact inlier count of every non-degenerate sample: through the index where the error
    // bounds allow, else by full passes, the points swept in cache-sized tiles, each tile against
    // every such model.
    let index = Index::new(p, dominant_slope(&models));
    let mut counts: Vec<usize> = vec![0; models.len()];
    let mut full: Vec<usize> = Vec::new();
    for (k, m) in models.iter().enumerate() {
        match index.as_ref().and_then(|ix| ix.count(m, tau, p, isa)) {
            Some(c) => counts[k] = c,
            None => full.push(k),
        }
    }
    let mut r0 = 0;
    while r0 < n && !full.is_empty() {
        let r1 = (r0 + TILE).min(n);
        for &k in &full {
            counts[k] += count(isa, &models[k], tau, &p.x32[r0..r1], &p.y32[r0..r1]);
        }
        r0 = r1;
    }
    let best_count = counts.iter().copied().max().unwrap_or(0);
    if best_count == 0 {
        return median_fallback(p, n_invalid, tau);
    }
    // Among the samples with the most inliers, the smallest summed residual, then the earliest
    // (`models` is in iteration order).
    let tied: Vec<&Model> = models
        .iter()
        .zip(&counts)
        .filter(|(_, &c)| c == best_count)
        .map(|(m, _)| m)
        .collect();
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for m in &tied {
        let sum = if tied.len() > 1 {
            inlier_residual_sum(p, m.s, m.b, tau)
        } else {
            0.0
        };
        if best.is_none_or(|bb| sum < bb.3) {
            best = Some((m.t, m.s, m.b, sum));
        }
    }
    let Some((t, s0, b0, _)) = best else {
        return median_fallback(p, n_invalid, tau);
    };
    refit_and_finish(p, n_invalid, tau, t, s0, b0)
}

/// The final model and its report for a frame whose fit ends in a fallback or a winner.
fn finish(p: &Points, n_invalid: usize, tau: f64, s: f64, b: f64, fallback: Fallback, best_iter: Option<usize>) -> Fit {
    let n = p.x.len();
    let k = if n > 0 { count_exact(&p.x, &p.y, s, b, tau) } else { 0 };
    Fit {
        s,
        b,
        inlier_ratio: if n > 0 { k as f64 / n as f64 } else { 0.0 },
        n_valid: n,
        n_invalid,
        fallback,
        best_iter,
    }
}

fn median_fallback(p: &Points, n_invalid: usize, tau: f64) -> Fit {
    let mut xs = p.x.clone();
    let mut ys = p.y.clone();
    let s = median(&mut ys) / median(&mut xs);
    finish(p, n_invalid, tau, s, 0.0, Fallback::Median, None)
}

/// Refit: centred OLS over the winner's inliers (row-major order); all-equal x keeps the sample's
/// model; a final S ≤ 0 (or non-finite model) falls back to the median.
fn refit_and_finish(p: &Points, n_invalid: usize, tau: f64, t: usize, s0: f64, b0: f64) -> Fit {
    let (mut sx, mut sy, mut k) = (0.0f64, 0.0f64, 0usize);
    let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
    // Branch-free (inliers and outliers interleave at random): adding +0 for an outlier leaves
    // every sum's bits as skipping it would (no sum can be −0).
    for (&xi, &yi) in p.x.iter().zip(&p.y) {
        let inl = (yi - s0 * xi - b0).abs() <= tau;
        sx += if inl { xi } else { 0.0 };
        sy += if inl { yi } else { 0.0 };
        k += inl as usize;
        xmin = if inl { xmin.min(xi) } else { xmin };
        xmax = if inl { xmax.max(xi) } else { xmax };
    }
    let (mut s, mut b) = (s0, b0);
    if k >= 1 && xmin < xmax {
        let (mx, my) = (sx / k as f64, sy / k as f64);
        let (mut sxy, mut sxx) = (0.0f64, 0.0f64);
        for (&xi, &yi) in p.x.iter().zip(&p.y) {
            let inl = (yi - s0 * xi - b0).abs() <= tau;
            let dx = xi - mx;
            sxy += if inl { dx * (yi - my) } else { 0.0 };
            sxx += if inl { dx * dx } else { 0.0 };
        }
        s = sxy / sxx;
        b = my - s * mx;
    }
    if !(s > 0.0 && s.is_finite() && b.is_finite()) {
        return median_fallback(p, n_invalid, tau);
    }
    finish(p, n_invalid, tau, s, b, Fallback::None, Some(t))
}

/// The plain f64 reference of [`fit_scale_shift`]: the sequential best-so-far loop exactly as the
/// spec words it, every count and residual sum a full f64 scan. For tests that check the filtered
/// kernel and the two-pass tie handling change nothing.
#[doc(hidden)]
pub fn fit_scale_shift_reference(d_mono: &[f32], d_smpl: &[f32], params: &RansacParams) -> Fit {
    let (p, n_invalid) = collect_points(d_mono, d_smpl);
    let n = p.x.len();
    let tau = params.tau;
    if n == 0 {
        return finish(&p, n_invalid, tau, 1.0, 0.0, Fallback::NoPrior, None);
    }
    if n < 2 {
        return median_fallback(&p, n_invalid, tau);
    }
    let mut rng = Rng::new(params.seed);
    let mut best: Option<(usize, f64, f64, usize, f64)> = None;
    for t in 0..params.iters {
        let Some((s, b)) = sample_model(&mut rng, &p, n) else {
            continue;
        };
        let c = count_exact(&p.x, &p.y, s, b, tau);
        let sum = inlier_residual_sum(&p, s, b, tau);
        if c > 0 && best.is_none_or(|bb| c > bb.3 || (c == bb.3 && sum < bb.4)) {
            best = Some((t, s, b, c, sum));
        }
    }
    match best {
        None => median_fallback(&p, n_invalid, tau),
        Some((t, s, b, _, _)) => refit_and_finish(&p, n_invalid, tau, t, s, b),
    }
}

// ---------------------------------------------------------------------------------------------
// Steps 2–4
// ---------------------------------------------------------------------------------------------

/// The hybrid prior of one frame at its original resolution (steps 1–4).
#[derive(Clone, Debug, PartialEq)]
pub struct HybridPrior {
    /// `[H0, W0]`: `S·D_mono + B` (f64 maths, f32 storage).
    pub aligned: HostTensor,
    /// `[H0, W0, 3]`: the unprojected aligned mono map, min-max normalised per channel.
    pub pts_mono: HostTensor,
    /// `[H0, W0, 3]`: the unprojected SMPL map, normalised with the mono min/max, zero outside the mask.
    pub pts_smpl: HostTensor,
    /// The RANSAC fit of the SMPL depth to the mono depth.
    pub fit: Fit,
    /// The focal used to unproject, in pixels.
    pub focal: f64,
}

fn check_map(name: &str, t: &HostTensor) -> Result<(usize, usize)> {
    if t.shape.len() != 2 {
        return Err(Error::input(
            name,
            format!("expected a 2-D [H, W] depth map, got shape {:?}", t.shape),
        ));
    }
    let (h, w) = (t.shape[0], t.shape[1]);
    if h == 0 || w == 0 {
        return Err(Error::input(name, format!("depth map is empty ({w}×{h})")));
    }
    if t.data.len() != h * w {
        return Err(Error::input(
            name,
            format!("shape {:?} needs {} values, holds {}", t.shape, h * w, t.data.len()),
        ));
    }
    Ok((h, w))
}

/// Steps 1–4 of docs/model.md §11 for one frame: `d_mono` and `d_smpl` are `[H0, W0]` (0 = no body in
/// `d_smpl`), `focal` the SMPL focal in pixels at `H0 × W0`. See the module docs for the handling of
/// non-finite and non-positive depths and of frames without a valid body pixel.
///
/// Errors ([`Error::Input`]): a map that is not 2-D or is empty (naming it), the two shapes differ
/// (naming both), `focal` not finite or ≤ 0.
pub fn hybrid_prior(
    d_mono: &HostTensor,
    d_smpl: &HostTensor,
    focal: f64,
    params: &RansacParams,
) -> Result<HybridPrior> {
    let (h, w) = check_map("d_mono", d_mono)?;
    let hs = check_map("d_smpl", d_smpl)?;
    if (h, w) != hs {
        return Err(Error::input(
            "d_mono/d_smpl",
            format!(
                "mono depth is {w}×{h} but SMPL depth is {}×{} (resize the mono map with resize_bilinear_map first)",
                hs.1, hs.0
            ),
        ));
    }
    if !(focal.is_finite() && focal > 0.0) {
        return Err(Error::input(
            "focal",
            format!("SMPL focal must be finite and > 0, got {focal}"),
        ));
    }
    let fit = fit_scale_shift(&d_mono.data, &d_smpl.data, params);
    let (s, b) = (fit.s, fit.b);

    // Step 2, then steps 3 and 4 over the whole frame.
    let aligned: Vec<f32> = d_mono.data.iter().map(|&d| (s * f64::from(d) + b) as f32).collect();
    let (pm, ps) = normalised_points(
        &aligned,
        &d_smpl.data,
        (w, h),
        [0, 0, w, h],
        focal,
        fit.fallback != Fallback::NoPrior,
    );
    Ok(HybridPrior {
        aligned: HostTensor::new(&[h, w], aligned)?,
        pts_mono: HostTensor::new(&[h, w, 3], pm)?,
        pts_smpl: HostTensor::new(&[h, w, 3], ps)?,
        fit,
        focal,
    })
}

/// Steps 3–4 of docs/model.md §11 inside `[x0, y0, x1, y1)` of a `(w0, h0)` frame: unproject with
/// the full-frame intrinsics (`cx = W0/2`, `cy = H0/2`), min-max normalise each channel of the
/// aligned mono map over the box (finite values only; a denominator under 1e-12 becomes 1;
/// non-finite points become 0), the SMPL map with the same min/max and zero outside its mask (all
/// zero when `with_smpl` is false). Returns the two `[y1−y0, x1−x0, 3]` maps' data.
fn normalised_points(
    aligned: &[f32],
    d_smpl: &[f32],
    (w0, h0): (usize, usize),
    [x0, y0, x1, y1]: [usize; 4],
    focal: f64,
    with_smpl: bool,
) -> (Vec<f32>, Vec<f32>) {
    let (cw, ch) = (x1 - x0, y1 - y0);
    let (cx, cy) = (w0 as f64 / 2.0, h0 as f64 / 2.0);
    let point = |u: usize, v: usize, z: f32| {
        let z64 = f64::from(z);
        [
            ((u as f64 - cx) * z64 / focal) as f32,
            ((v as f64 - cy) * z64 / focal) as f32,
            z,
        ]
    };
    let mut pm = vec![0f32; cw * ch * 3];
    let mut mn = [f32::INFINITY; 3];
    let mut mx = [f32::NEG_INFINITY; 3];
    for v in y0..y1 {
        for u in x0..x1 {
            let p = point(u, v, aligned[v * w0 + u]);
            let o = ((v - y0) * cw + (u - x0)) * 3;
            for c in 0..3 {
                pm[o + c] = p[c];
                if p[c].is_finite() {
                    mn[c] = mn[c].min(p[c]);
                    mx[c] = mx[c].max(p[c]);
                }
            }
        }
    }
    let mut den = [1f32; 3];
    for c in 0..3 {
        if mn[c] > mx[c] {
            // No finite value in this channel.
            mn[c] = 0.0;
            mx[c] = 1.0;
        }
        let d = mx[c] - mn[c];
        den[c] = if f64::from(d) < 1e-12 { 1.0 } else { d };
    }
    let norm = |p: f32, c: usize| {
        let q = (p - mn[c]) / den[c];
        if q.is_finite() {
            q
        } else {
            0.0
        }
    };
    for o in pm.chunks_exact_mut(3) {
        let fin = o.iter().all(|q| q.is_finite());
        for c in 0..3 {
            o[c] = if fin { norm(o[c], c) } else { 0.0 };
        }
    }
    let mut ps = vec![0f32; cw * ch * 3];
    if with_smpl {
        for v in y0..y1 {
            for u in x0..x1 {
                let z = d_smpl[v * w0 + u];
                if !(z > 0.0) {
                    continue;
                }
                let p = point(u, v, z);
                if p.iter().all(|q| q.is_finite()) {
                    let o = ((v - y0) * cw + (u - x0)) * 3;
                    for c in 0..3 {
                        ps[o + c] = norm(p[c], c);
                    }
                }
            }
        }
    }
    (pm, ps)
}

/// The refinement crop priors (docs/model.md §13.3): the full-frame points of docs/model.md §11 step
/// 3 (full-frame intrinsics: `cx = W0/2`, `cy = H0/2`) inside `box_orig = [x0, y0, x1, y1)`,
/// re-normalised per channel with the min/max of the cropped aligned mono map (SMPL zero outside
/// the cropped mask), resized to exactly `(w, h)` with step 5's rule (Lanczos-4 when the long side
/// shrinks, bicubic otherwise). `aligned` and `d_smpl` are the `[H0, W0]` maps of
/// [`hybrid_prior`]. Returns `(mono, smpl)`, each `[h, w, 3]`.
pub fn crop_priors(
    aligned: &HostTensor,
    d_smpl: &HostTensor,
    focal: f64,
    box_orig: [usize; 4],
    (w, h): (usize, usize),
) -> Result<(HostTensor, HostTensor)> {
    let (h0, w0) = check_map("aligned", aligned)?;
    if check_map("d_smpl", d_smpl)? != (h0, w0) {
        return Err(Error::input(
            "d_smpl",
            format!(
                "shape {:?} differs from the aligned map {:?}",
                d_smpl.shape, aligned.shape
            ),
        ));
    }
    let [x0, y0, x1, y1] = box_orig;
    if x0 >= x1 || y0 >= y1 || x1 > w0 || y1 > h0 || w == 0 || h == 0 || !(focal.is_finite() && focal > 0.0) {
        return Err(Error::input(
            "crop box",
            format!("box [{x0}, {y0}, {x1}, {y1}) in a {w0}×{h0} frame, target {w}×{h}, focal {focal}: empty, outside or invalid"),
        ));
    }
    let (cw, ch) = (x1 - x0, y1 - y0);
    let (pm, ps) = normalised_points(&aligned.data, &d_smpl.data, (w0, h0), box_orig, focal, true);
    let interp = shrink_or_enlarge((ch, cw), (h, w));
    Ok((
        HostTensor::new(&[h, w, 3], cv_resize(&pm, (ch, cw, 3), (h, w), interp)?)?,
        HostTensor::new(&[h, w, 3], cv_resize(&ps, (ch, cw, 3), (h, w), interp)?)?,
    ))
}

// ---------------------------------------------------------------------------------------------
// Resampling
// ---------------------------------------------------------------------------------------------

/// Brings a `[H, W]` depth map to `(h, w)` with `cv2.resize(d, (w, h), interpolation=INTER_LINEAR)`
/// (docs/model.md §11.1: bilinear), bit-identical to the opencv-python wheel ([`crate::cv_resize`]).
/// Errors: the map is not 2-D/empty, or `(h, w)` has a zero.
pub fn resize_bilinear_map(d: &HostTensor, (h, w): (usize, usize)) -> Result<HostTensor> {
    let (ih, iw) = check_map("depth map", d)?;
    if h == 0 || w == 0 {
        return Err(Error::input(
            "depth map",
            format!("cannot resize to an empty {w}×{h} map"),
        ));
    }
    let out = cv_resize(&d.data, (ih, iw, 1), (h, w), crate::cv_resize::CvInterp::Linear)?;
    Ok(HostTensor::new(&[h, w], out)?)
}

/// Step 5 (docs/model.md §10.1 step 4): resize a `[H0, W0, C]` point map to the image's target size for
/// network size `size` ([`target_size`]) with `cv2.resize` maths — `INTER_LANCZOS4` when the long side
/// shrinks, `INTER_CUBIC` otherwise, nothing when the size is unchanged — then the same centre crop as
/// the RGB. Returns `[h, w, C]` of the crop. Errors: not a non-empty 3-D map, or an empty crop.
pub fn resize_points_to_network(pts: &HostTensor, size: usize) -> Result<HostTensor> {
    if pts.shape.len() != 3 || pts.shape.contains(&0) || pts.data.len() != pts.shape.iter().product::<usize>() {
        return Err(Error::input(
            "point map",
            format!("expected a non-empty [H, W, C] point map, got shape {:?}", pts.shape),
        ));
    }
    if size == 0 {
        return Err(Error::input("point map", "network image size is 0"));
    }
    let (h, w, c) = (pts.shape[0], pts.shape[1], pts.shape[2]);
    let ((rw, rh), (l, t, r, b)) = target_size(w, h, size);
    if rw == 0 || rh == 0 || r <= l || b <= t {
        return Err(Error::input(
            "point map",
            format!("{w}×{h} resizes to {rw}×{rh} with an empty crop for size {size}"),
        ));
    }
    let interp = shrink_or_enlarge((h, w), (rh, rw));
    let resized = cv_resize(&pts.data, (h, w, c), (rh, rw), interp)?;
    let (cw, ch) = (r - l, b - t);
    let mut out = Vec::with_capacity(cw * ch * c);
    for y in t..b {
        out.extend_from_slice(&resized[(y * rw + l) * c..(y * rw + r) * c]);
    }
    Ok(HostTensor::new(&[ch, cw, c], out)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` points, a fraction `inl` on `y = s·x + b` with uniform noise `±noise`, the rest uniform
    /// in `[0.5, 6)`; x optionally quantised to steps of `q` (many equal x, ties in the counts).
    fn cloud(n: usize, s: f64, b: f64, noise: f64, inl: f64, q: f32, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut rng = Rng::new(seed);
        let (mut x, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            let mut m = rng.range(1.5, 4.5);
            if q > 0.0 {
                m = (m / q).round() * q;
            }
            let v = if rng.uniform_f64() < inl {
                (s * f64::from(m) + b + f64::from(rng.range(-1.0, 1.0)) * noise) as f32
            } else {
                rng.range(0.5, 6.0)
            };
            x.push(m);
            y.push(v);
        }
        (x, y)
    }

    /// The column index against the plain f64 reference on frames big enough for many columns:
    /// tight and loose inlier bands, no structure at all, quantised depths with tied counts, a
    /// steep and a negative slope, noise right at tau. Every kernel, the same bits.
    #[test]
    fn index_counts_match_the_reference() {
        let cases: [(usize, f64, f64, f64, f64, f32); 7] = [
            (70_000, 1.3, 0.2, 8e-4, 0.7, 0.0),
            (40_000, 0.9, -0.1, 3e-3, 0.4, 0.0),
            (40_000, 1.0, 0.0, 0.0, 0.0, 0.0),
            (50_000, 1.0, 0.05, 0.0, 0.6, 1.0 / 64.0),
            (30_000, 25.0, -40.0, 5e-4, 0.5, 0.0),
            (30_000, -0.7, 5.0, 5e-4, 0.5, 0.0),
            (30_000, 1.1, 0.3, 1e-3, 0.8, 0.0),
        ];
        for (k, &(n, s, b, noise, inl, q)) in cases.iter().enumerate() {
            let (x, y) = cloud(n, s, b, noise, inl, q, 40 + k as u64);
            let p = RansacParams {
                iters: 300,
                ..RansacParams::default()
            };
            let want = fit_scale_shift_reference(&x, &y, &p);
            for isa in ["generic", "avx2", "avx512"] {
                if let Some(got) = fit_scale_shift_isa(&x, &y, &p, isa) {
                    assert_eq!(got, want, "case {k} kernel {isa}");
                }
            }
            eprintln!("case {k}: {}", report_line(&want));
        }
    }

    /// Each model's count through the index equals the full f64 count, model by model.
    #[test]
    fn index_count_equals_full_count_per_model() {
        let (x, y) = cloud(60_000, 1.3, 0.2, 8e-4, 0.7, 0.0, 3);
        let mask: Vec<f32> = y.clone();
        let (p, _) = collect_points(&x, &mask);
        let tau = 1e-3;
        let mut rng = Rng::new(9);
        let models: Vec<Model> = (0..400)
            .filter_map(|t| sample_model(&mut rng, &p, p.x.len()).map(|(s, b)| Model::new(t, s, b, tau, &p)))
            .collect();
        let ix = Index::new(&p, dominant_slope(&models)).expect("index");
        for m in &models {
            let got = ix.count(m, tau, &p, detect_isa()).expect("in range");
            assert_eq!(got, count_exact(&p.x, &p.y, m.s, m.b, tau), "model {}", m.t);
        }
    }
}
