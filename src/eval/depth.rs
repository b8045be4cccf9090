//! Video-depth metrics (MonST3R protocol, docs/pipeline.md §5.1): one alignment per sequence, valid mask
//! `min < gt < max`, Abs Rel / Sq Rel / RMSE / log RMSE / δ<1.25^k, pixel-weighted dataset average.

use serde::Serialize;

use crate::{Error, Result};

/// How the prediction is aligned to the ground truth (once per sequence, over all valid pixels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// s = median(gt) / median(pred), with torch's median (the lower middle value), t = 0.
    Median,
    /// Closed-form least-squares scale and shift (MonST3R `align_with_lstsq`).
    Lstsq,
    /// The exact minimiser of Σ|s·pred + t − gt| (what Align3R's scipy `align_with_lad` approximates).
    L1,
    /// MonST3R's `align_with_lad2`: Adam on (s, t) for the L1 loss, lr 1e-4, ≤ 1000 steps, tol 1e-6,
    /// s₀ = median(gt)/median(pred), t₀ = 0, parameters in float32, reproduced step for step.
    Monst3r,
    /// No alignment (metric prediction).
    None,
}

impl Align {
    /// Parses `median`, `lstsq`, `l1`, `monst3r` (or `lad2`) or `none`.
    pub fn parse(s: &str) -> Result<Align> {
        Ok(match s {
            "median" => Align::Median,
            "lstsq" => Align::Lstsq,
            "l1" => Align::L1,
            "monst3r" | "lad2" => Align::Monst3r,
            "none" => Align::None,
            _ => {
                return Err(Error::Eval(format!(
                    "unknown alignment `{s}` (want median, lstsq, l1, monst3r or none)"
                )))
            }
        })
    }
    /// The name [`Align::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            Align::Median => "median",
            Align::Lstsq => "lstsq",
            Align::L1 => "l1",
            Align::Monst3r => "monst3r",
            Align::None => "none",
        }
    }
}

/// Evaluation options for one sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthOptions {
    /// How the prediction is scaled (and shifted) onto the ground truth before the metrics.
    pub align: Align,
    /// Valid pixels have `min_depth < gt`; MonST3R uses 0, Align3R 1e-3.
    pub min_depth: f64,
    /// Valid pixels have `gt < max_depth` (None: no cap).
    pub max_depth: Option<f64>,
    /// Clamp of the aligned prediction (MonST3R Sintel: max 70; Align3R: [1e-5, 70]).
    pub post_clip_min: Option<f64>,
    /// Upper clamp of the aligned prediction.
    pub post_clip_max: Option<f64>,
    /// `monst3r` mode only: compute the L1 loss in float32 (true when the ground truth is a float32
    /// tensor, e.g. Sintel) or float64 (false: Bonn/TUM PNG depth is read as float64 by MonST3R).
    pub lad2_f32_loss: bool,
}

impl Default for DepthOptions {
    fn default() -> Self {
        DepthOptions {
            align: Align::Median,
            min_depth: 0.0,
            max_depth: None,
            post_clip_min: None,
            post_clip_max: None,
            lad2_f32_loss: false,
        }
    }
}

/// The metrics of one sequence (or a pixel-weighted average of several; then `scale`/`shift` are None).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthMetrics {
    /// Mean of |pred − gt| / gt.
    pub abs_rel: f64,
    /// Mean of (pred − gt)² / gt.
    pub sq_rel: f64,
    /// Root mean square error (m).
    pub rmse: f64,
    /// Root mean square error of ln(pred) − ln(gt).
    pub log_rmse: f64,
    /// Fraction of pixels with max(pred/gt, gt/pred) < 1.25.
    pub delta1: f64,
    /// The same below 1.25².
    pub delta2: f64,
    /// The same below 1.25³.
    pub delta3: f64,
    /// The alignment's scale, when it has one.
    pub scale: Option<f64>,
    /// The alignment's shift, when it has one.
    pub shift: Option<f64>,
    /// Pixels the metrics were computed over.
    pub valid_pixels: u64,
}

/// torch.median: the lower of the two middle values for an even count.
pub fn lower_median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut w = v.to_vec();
    let k = (w.len() - 1) / 2;
    let (_, m, _) = w.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    Some(*m)
}

/// Median scale s = median(gt)/median(pred) (torch's lower median).
pub fn align_median(pred: &[f64], gt: &[f64]) -> Result<f64> {
    let mp = lower_median(pred).ok_or_else(|| Error::Eval("no valid pixel".into()))?;
    let mg = lower_median(gt).ok_or_else(|| Error::Eval("no valid pixel".into()))?;
    if mp == 0.0 || !mp.is_finite() {
        return Err(Error::Eval(format!(
            "median of the prediction over the valid pixels is {mp}: median scaling undefined"
        )));
    }
    Ok(mg / mp)
}

/// Least squares min Σ(s·x + t − y)²; errors when x is constant.
pub fn align_lstsq(x: &[f64], y: &[f64]) -> Result<(f64, f64)> {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
    }
    if sxx <= 0.0 || !sxx.is_finite() {
        return Err(Error::Eval(
            "prediction is constant over the valid pixels: least-squares scale & shift undefined".into(),
        ));
    }
    let s = sxy / sxx;
    Ok((s, my - s * mx))
}

fn l1_loss(x: &[f64], y: &[f64], s: f64, t: f64) -> f64 {
    x.iter().zip(y).map(|(a, b)| (s * a + t - b).abs()).sum()
}

/// Weighted median of (value, weight): the smallest value whose cumulative weight reaches half the
/// total (a minimiser of Σ wᵢ|vᵢ − m|).
fn weighted_median(items: &mut [(f64, f64)]) -> f64 {
    items.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = items.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    for &(v, w) in items.iter() {
        acc += w;
        if acc >= 0.5 * total {
            return v;
        }
    }
    items.last().map(|p| p.0).unwrap_or(0.0)
}

/// The exact L1 (least absolute deviations) scale & shift: min over (s, t) of Σ|s·xᵢ + t − yᵢ|.
///
/// Wesolowsky's (1981) direct descent: an optimal line passes through two data points; from a pivot
/// point on the current line, the best line through the pivot has the weighted median of the slopes
/// (yᵢ−y_k)/(xᵢ−x_k) with weights |xᵢ−x_k|; the next pivot is the point that median came from. The
/// loss never increases and the method stops when it no longer decreases.
pub fn align_l1(x: &[f64], y: &[f64]) -> Result<(f64, f64)> {
    let n = x.len();
    if n == 0 {
        return Err(Error::Eval("no valid pixel".into()));
    }
    let x0 = x[0];
    if x.iter().all(|&v| v == x0) {
        return Err(Error::Eval(
            "prediction is constant over the valid pixels: L1 scale & shift undefined".into(),
        ));
    }
    // initial line: median scale, t = median residual; pivot = a point with (near) zero residual
    let s0 = align_median(x, y).unwrap_or(1.0);
    let r: Vec<f64> = x.iter().zip(y).map(|(a, b)| b - s0 * a).collect();
    let t0 = lower_median(&r).unwrap_or(0.0);
    let mut k = r
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - t0).abs().total_cmp(&(b.1 - t0).abs()))
        .map(|p| p.0)
        .unwrap_or(0);
    let mut best = (s0, t0);
    let mut best_loss = l1_loss(x, y, s0, t0);
    let mut items: Vec<(f64, f64, usize)> = Vec::with_capacity(n);
    let mut visited = std::collections::HashSet::new();
    for _ in 0..10_000 {
        if !visited.insert(k) {
            break;
        }
        let (xk, yk) = (x[k], y[k]);
        items.clear();
        for i in 0..n {
            let dx = x[i] - xk;
            if dx != 0.0 {
                items.push(((y[i] - yk) / dx, dx.abs(), i));
            }
        }
        if items.is_empty() {
            break;
        }
        items.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = items.iter().map(|p| p.1).sum();
        let mut acc = 0.0;
        let mut pick = items.len() - 1;
        for (j, it) in items.iter().enumerate() {
            acc += it.1;
            if acc >= 0.5 * total {
                pick = j;
                break;
            }
        }
        let (s, _, j) = items[pick];
        let t = yk - s * xk;
        let loss = l1_loss(x, y, s, t);
        if loss < best_loss {
            best_loss = loss;
            best = (s, t);
            k = j;
        } else {
            break;
        }
    }
    // the final shift: for the chosen slope, the median residual is optimal too (same loss or lower)
    let (s, t) = best;
    let r: Vec<(f64, f64)> = x.iter().zip(y).map(|(a, b)| (b - s * a, 1.0)).collect();
    let mut r = r;
    let tm = weighted_median(&mut r);
    if l1_loss(x, y, s, tm) < l1_loss(x, y, s, t) {
        return Ok((s, tm));
    }
    Ok((s, t))
}

/// MonST3R's `absolute_value_scaling2` (lad2): torch Adam (β = 0.9/0.999, ε = 1e-8) on float32
/// parameters s, t for loss = Σ|s·x + t − y|, lr 1e-4, ≤ `max_iters` steps; it stops after the step
/// whose pre-step loss differs from the previous one by less than `tol`. Sums are accumulated in
/// f64 and rounded to the loss precision (torch's own reduction order cannot be reproduced).
pub fn align_lad2(x: &[f32], y: &[f64], s_init: f32, f32_loss: bool) -> (f32, f32, usize) {
    let lr: f64 = 1e-4;
    let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f32);
    let tol = 1e-6f64;
    let (mut s, mut t) = (s_init, 0.0f32);
    let (mut m_s, mut m_t, mut v_s, mut v_t) = (0f32, 0f32, 0f32, 0f32);
    let mut prev: Option<f64> = None;
    let mut steps = 0;
    for step in 1..=1000usize {
        steps = step;
        // forward + backward
        let (mut loss, mut gs, mut gt) = (0f64, 0f64, 0f64);
        for (&a, &b) in x.iter().zip(y) {
            let pa = s * a + t; // float32, as torch computes s * x + t
            let r = if f32_loss {
                (pa - b as f32) as f64
            } else {
                pa as f64 - b
            };
            loss += r.abs();
            let sg = if r > 0.0 {
                1.0
            } else if r < 0.0 {
                -1.0
            } else {
                0.0
            };
            gs += sg * a as f64;
            gt += sg;
        }
        let loss = if f32_loss { loss as f32 as f64 } else { loss };
        let (gs, gt) = (gs as f32, gt as f32);
        // torch _single_tensor_adam
        let bc1 = 1.0 - b1.powi(step as i32);
        let bc2 = 1.0 - b2.powi(step as i32);
        let step_size = (lr / bc1) as f32;
        let bc2_sqrt = bc2.sqrt() as f32;
        m_s += (gs - m_s) * (1.0 - b1 as f32);
        m_t += (gt - m_t) * (1.0 - b1 as f32);
        v_s = v_s * b2 as f32 + gs * gs * (1.0 - b2) as f32;
        v_t = v_t * b2 as f32 + gt * gt * (1.0 - b2) as f32;
        let ds = v_s.sqrt() / bc2_sqrt + eps;
        let dt = v_t.sqrt() / bc2_sqrt + eps;
        s += -step_size * (m_s / ds);
        t += -step_size * (m_t / dt);
        if let Some(p) = prev {
            let diff = if f32_loss {
                (p as f32 - loss as f32).abs() as f64
            } else {
                (p - loss).abs()
            };
            if diff < tol {
                break;
            }
        }
        prev = Some(loss);
    }
    (s, t, steps)
}

/// Evaluate one sequence: `pred` and `gt` are [T, H, W] stacks of the same shape (resize first).
pub fn evaluate_sequence(pred: &[f32], gt: &[f32], opts: &DepthOptions) -> Result<DepthMetrics> {
    if pred.len() != gt.len() {
        return Err(Error::Eval(format!(
            "prediction has {} values but ground truth {}: resize to the ground-truth resolution first",
            pred.len(),
            gt.len()
        )));
    }
    let mut p32 = Vec::new();
    let mut g = Vec::new();
    for (&a, &b) in pred.iter().zip(gt) {
        let b = b as f64;
        if b > opts.min_depth && opts.max_depth.is_none_or(|m| b < m) && b.is_finite() {
            if !a.is_finite() {
                return Err(Error::Eval(format!(
                    "prediction has a non-finite value ({a}) at a valid ground-truth pixel"
                )));
            }
            p32.push(a);
            g.push(b);
        }
    }
    if g.is_empty() {
        return Err(Error::Eval(format!(
            "ground truth has no valid pixel ({} < gt < {})",
            opts.min_depth,
            opts.max_depth.map(|m| m.to_string()).unwrap_or("inf".into())
        )));
    }
    let p: Vec<f64> = p32.iter().map(|&v| v as f64).collect();
    let (s, t) = match opts.align {
        Align::None => (1.0, 0.0),
        Align::Median => (align_median(&p, &g)?, 0.0),
        Align::Lstsq => align_lstsq(&p, &g)?,
        Align::L1 => align_l1(&p, &g)?,
        Align::Monst3r => {
            let s0 = align_median(&p, &g)? as f32;
            let (s, t, _) = align_lad2(&p32, &g, s0, opts.lad2_f32_loss);
            (s as f64, t as f64)
        }
    };
    Ok(metrics_at(&p, &g, s, t, opts))
}

/// The metrics of `s·p + t` (clamped as `opts` says) against `g`, every pixel valid.
fn metrics_at(p: &[f64], g: &[f64], s: f64, t: f64, opts: &DepthOptions) -> DepthMetrics {
    let n = g.len() as f64;
    let (mut abs_rel, mut sq_rel, mut se, mut sle) = (0.0, 0.0, 0.0, 0.0);
    let (mut d1, mut d2, mut d3) = (0u64, 0u64, 0u64);
    for (&a, &b) in p.iter().zip(g) {
        let mut d = s * a + t;
        if let Some(lo) = opts.post_clip_min {
            d = d.max(lo);
        }
        if let Some(hi) = opts.post_clip_max {
            d = d.min(hi);
        }
        let e = d - b;
        abs_rel += e.abs() / b;
        sq_rel += e * e / b;
        se += e * e;
        let dc = d.max(1e-5);
        let le = dc.ln() - b.ln();
        sle += le * le;
        let ratio = (dc / b).max(b / dc);
        d1 += (ratio < 1.25) as u64;
        d2 += (ratio < 1.25f64.powi(2)) as u64;
        d3 += (ratio < 1.25f64.powi(3)) as u64;
    }
    DepthMetrics {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (se / n).sqrt(),
        log_rmse: (sle / n).sqrt(),
        delta1: d1 as f64 / n,
        delta2: d2 as f64 / n,
        delta3: d3 as f64 / n,
        scale: Some(s),
        shift: Some(t),
        valid_pixels: g.len() as u64,
    }
}

/// The metrics inside a region (the human mask) at an alignment found over the whole frame:
/// `s·pred + t` over the pixels where `keep` holds and the ground truth is valid. The region is
/// not re-aligned, so it scores how the human sits in the scene, as tools/train/eval_heldout.py
/// scores "Abs Rel human". `None`: the region holds no valid pixel.
pub fn evaluate_region(
    pred: &[f32],
    gt: &[f32],
    keep: &[bool],
    opts: &DepthOptions,
    scale: f64,
    shift: f64,
) -> Result<Option<DepthMetrics>> {
    if pred.len() != gt.len() || keep.len() != gt.len() {
        return Err(Error::Eval(format!(
            "region metrics: prediction {} values, ground truth {}, mask {}: all must be one size",
            pred.len(),
            gt.len(),
            keep.len()
        )));
    }
    let (mut p, mut g) = (Vec::new(), Vec::new());
    for ((&a, &b), &k) in pred.iter().zip(gt).zip(keep) {
        let b = b as f64;
        if k && b > opts.min_depth && opts.max_depth.is_none_or(|m| b < m) && b.is_finite() {
            if !a.is_finite() {
                return Err(Error::Eval(format!(
                    "prediction has a non-finite value ({a}) at a valid ground-truth pixel"
                )));
            }
            p.push(a as f64);
            g.push(b);
        }
    }
    if g.is_empty() {
        return Ok(None);
    }
    Ok(Some(metrics_at(&p, &g, scale, shift, opts)))
}

/// The dataset average: each metric weighted by the sequence's valid-pixel count (MonST3R).
pub fn weighted_average(seqs: &[DepthMetrics]) -> Result<DepthMetrics> {
    let w: u64 = seqs.iter().map(|m| m.valid_pixels).sum();
    if w == 0 {
        return Err(Error::Eval("no sequence with a valid pixel to average".into()));
    }
    let avg = |f: fn(&DepthMetrics) -> f64| seqs.iter().map(|m| f(m) * m.valid_pixels as f64).sum::<f64>() / w as f64;
    Ok(DepthMetrics {
        abs_rel: avg(|m| m.abs_rel),
        sq_rel: avg(|m| m.sq_rel),
        rmse: avg(|m| m.rmse),
        log_rmse: avg(|m| m.log_rmse),
        delta1: avg(|m| m.delta1),
        delta2: avg(|m| m.delta2),
        delta3: avg(|m| m.delta3),
        scale: None,
        shift: None,
        valid_pixels: w,
    })
}

/// `cv2.resize(src, (dw, dh), interpolation=INTER_CUBIC)` of one [sh, sw] map through
/// [`huprior3r_geometry::cv_resize`] (half-pixel centres, Keys a = −0.75, border replicated), bit-identical to
/// the opencv-python wheel, whose IPP kernel takes sources ≥ 4×4. Same size returns a copy. A NaN or ±inf sample reaches every
/// output whose 4×4 footprint holds it, even with a zero weight (0·NaN = NaN, 0·inf = NaN), as in
/// cv2; [`evaluate_sequence`] then rejects a non-finite prediction at a valid ground-truth pixel.
/// An empty source or target gives `dh·dw` NaNs.
pub fn resize_cubic(src: &[f32], sh: usize, sw: usize, dh: usize, dw: usize) -> Vec<f32> {
    huprior3r_geometry::cv_resize::cv_resize(
        src,
        (sh, sw, 1),
        (dh, dw),
        huprior3r_geometry::cv_resize::CvInterp::Cubic,
    )
    .unwrap_or_else(|_| vec![f32::NAN; dh * dw])
}
