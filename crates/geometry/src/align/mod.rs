//! Global alignment on the CPU (docs/pipeline.md §1–§3): pair graphs, DUSt3R's MST initialisation and
//! the Adam global alignment (`PointCloudOptimizer`, with MonST3R's shared focal and temporal
//! smoothness), read out as camera-to-world poses, focals, depth maps and confidences.
//!
//! # API
//! - [`PairGraph`] (`pairs.rs`): `"swinstride-5-noncyclic".parse()?` → `.pairs(n)` directed pairs.
//! - [`PairPrediction`]: one directed pair's network output — `pts_i` = view1 `pts3d` (view i in
//!   camera i), `pts_j` = view2 `pts3d_in_other_view` (view j in camera i), raw `conf_i`/`conf_j`
//!   (≥ 1), all row-major `h × w`.
//! - [`Aligner`]: streaming entry. `Aligner::new(n_frames, h, w, opts)`, then `add_pair(&pred)` for
//!   each pair in any order (the caller may drop or unmap each prediction right after), then
//!   `run()` → [`Alignment`]. [`global_align`] wraps it for a slice.
//! - [`AlignOptions`]: `Default` = docs/pipeline.md §9 (MonST3R eval: linear 0.01 → 1e-3, 300 iters,
//!   shared focal, smoothing 0.01 with translation weight 1, min_conf_thr 3, PnP 10 it / 5 px);
//!   [`AlignOptions::dust3r`] = DUSt3R README (cosine to 1e-6, per-frame focal, no smoothing).
//!   `fast_init_only` (= niter 0) stops after the MST initialisation.
//!
//! # What alignment keeps (memory)
//! `add_pair` copies each view into a structure-of-arrays store: x, y, z and the loss weight
//! `ln(conf)`. With the default [`PointStore::F16`] each is an IEEE half (coordinates divided by a
//! per-view power of two that keeps the view's largest one below 2¹⁵; relative rounding ≤ 2⁻¹²,
//! far below any network's error) — 8 bytes per pixel per view, 2·8·H·W per directed pair
//! (2.4 MB at 512×288; 1.06 GB for 450 pairs). [`PointStore::F32`] keeps the prediction exactly at
//! 16 bytes. That is exactly what DUSt3R's loss reads every iteration, and reading it is what
//! bounds the Adam loop on a CPU (memory bandwidth), hence the f16 default. Raw confidence for the
//! Umeyama weights is recovered as `exp(w)`. Also kept: per-frame
//! `im_conf` (running max of raw conf), per-edge mean confidences (MST scores), and per frame
//! log-depth plus two Adam moments (12 bytes per pixel). Nothing else of a prediction survives
//! `add_pair`. [`Aligner::store_bytes`] reports the store's size.
//!
//! # Loss and gradients (docs/pipeline.md §2.2)
//! `L = Σ_e Σ_px w_i‖X_i − P_e x_i‖ / A_i + Σ_e Σ_px w_j‖X_j − P_e x_j‖ / A_j
//!      + λ_s Σ_n (‖R_rel − I‖_F + λ_t‖t_rel‖)`, `X_n = R_n D_n K⁻¹[u, v, 1] + t_n`,
//! `P_e x = σ_e (R_e x + T_e)`, `A = Σ_e H·W`, `w = ln conf`. Parameters as DUSt3R: log-depth,
//! unnormalised quaternion (XYZW) + `signed_log1p` translation per frame, `20·ln f` per frame (or
//! one shared), per edge quaternion + `signed_log1p` translation + log-scale with
//! `σ_e = exp(λ_e − mean λ) · base_scale` (gradient through the mean). Gradients are analytic
//! (each residual is evaluated in camera n's frame with one 3×4 affine per observation); a unit
//! test checks them against finite differences. The gradient of ‖r‖ at r = 0 is taken as 0.
//!
//! # Determinism
//! Frames are split into contiguous blocks across threads; every per-frame and per-observation sum
//! is computed by one thread in a fixed order and combined serially, so the bits do not depend on
//! the thread count. RANSAC is seeded from `opts.seed` and the frame index.

// `!(x > 0.0)` is deliberate (NaN counts as bad); index loops mirror the formulas.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

mod geometry;
mod init;
mod optimize;
mod pairs;
pub mod synth;
mod windowed;

pub use geometry::{
    mat_mul, mat_vec, nearest_rotation, pnp_ransac, quat_to_rot, rot_to_quat, rotation_angle, transpose, umeyama,
    weiszfeld_focal, Mat3, Pinhole, Sim3, Vec3, W2c,
};
pub use pairs::PairGraph;
pub use windowed::{ChainReport, WindowChain, WindowPlan};

use crate::error::{Error, Result};

/// One directed pair's network output (DUSt3R `view1.pts3d`, `view2.pts3d_in_other_view`).
#[derive(Clone, Debug)]
pub struct PairPrediction {
    /// First view (frame index).
    pub i: usize,
    /// Second view (frame index).
    pub j: usize,
    /// Rows of each map.
    pub h: usize,
    /// Columns of each map.
    pub w: usize,
    /// View i's points in camera i, row-major `h·w`.
    pub pts_i: Vec<[f32; 3]>,
    /// Raw confidence of view i (≥ 1).
    pub conf_i: Vec<f32>,
    /// View j's points in camera i.
    pub pts_j: Vec<[f32; 3]>,
    /// Raw confidence of view j (≥ 1).
    pub conf_j: Vec<f32>,
}

/// Learning-rate schedule (DUSt3R `cosine_schedule` / `linear_schedule`, t = it / niter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// Linear from `lr0` to `lr_min`.
    Linear,
    /// Half a cosine from `lr0` down to `lr_min`.
    Cosine,
}

impl Schedule {
    /// The learning rate at progress `t` in [0, 1].
    pub fn lr(&self, t: f64, lr0: f64, lr_min: f64) -> f64 {
        match self {
            Schedule::Linear => lr0 + (lr_min - lr0) * t,
            Schedule::Cosine => lr_min + (lr0 - lr_min) * (1.0 + (std::f64::consts::PI * t).cos()) / 2.0,
        }
    }
}

/// Options of the global alignment (DUSt3R `global_aligner` / MonST3R `PointCloudOptimizer` settings).
#[derive(Clone, Debug)]
pub struct AlignOptions {
    /// Adam iterations (niter).
    pub iters: usize,
    /// Initial Adam learning rate.
    pub lr: f64,
    /// Final learning rate of the schedule.
    pub lr_min: f64,
    /// How the learning rate goes from `lr` to `lr_min`.
    pub schedule: Schedule,
    /// Raw-confidence threshold of the PnP mask (and of [`Alignment::mask`]).
    pub min_conf_thr: f64,
    /// Stop after the MST initialisation (niter = 0).
    pub fast_init_only: bool,
    /// One focal for all frames (MonST3R), initialised to the mean of the per-frame estimates.
    pub shared_focal: bool,
    /// MonST3R `temporal_smoothing_weight` (0 disables).
    pub temporal_smoothing: f64,
    /// MonST3R `translation_weight` inside the smoothness term.
    pub translation_weight: f64,
    /// Geometric mean of the pairwise scales (DUSt3R `base_scale`).
    pub base_scale: f64,
    /// RANSAC iterations of the PnP fallback (DUSt3R `niter_PnP`).
    pub niter_pnp: usize,
    /// PnP inlier threshold in pixels.
    pub pnp_reproj_px: f64,
    /// Seed of the PnP-RANSAC sampler ([`huprior3r_core::Rng`]).
    pub seed: u64,
    /// Worker threads (0 = available parallelism).
    pub threads: usize,
    /// Precision of the prediction store (module doc).
    pub store: PointStore,
}

impl Default for AlignOptions {
    fn default() -> Self {
        AlignOptions {
            iters: 300,
            lr: 0.01,
            lr_min: 1e-3,
            schedule: Schedule::Linear,
            min_conf_thr: 3.0,
            fast_init_only: false,
            shared_focal: true,
            temporal_smoothing: 0.01,
            translation_weight: 1.0,
            base_scale: 0.5,
            niter_pnp: 10,
            pnp_reproj_px: 5.0,
            seed: 0,
            threads: 0,
            store: PointStore::F16,
        }
    }
}

impl AlignOptions {
    /// DUSt3R README settings: cosine 0.01 → 1e-6, per-frame focal, no temporal term.
    pub fn dust3r() -> Self {
        AlignOptions {
            schedule: Schedule::Cosine,
            lr_min: 1e-6,
            shared_focal: false,
            temporal_smoothing: 0.0,
            ..Default::default()
        }
    }
}

/// The result of [`Aligner::run`]. All values at processing resolution, in the arbitrary GA scale.
#[derive(Clone, Debug)]
pub struct Alignment {
    /// Rows of every map.
    pub h: usize,
    /// Columns of every map.
    pub w: usize,
    /// Camera-to-world, OpenCV camera (x right, y down, z forward), row-major 4×4.
    pub poses_c2w: Vec<[[f64; 4]; 4]>,
    /// Focal per frame, in pixels.
    pub focals: Vec<f64>,
    /// (cx, cy) = (W/2, H/2) (not optimised).
    pub principal_points: Vec<(f64, f64)>,
    /// Depth maps exp(log-depth), row-major `h·w`.
    pub depths: Vec<Vec<f32>>,
    /// Per-frame pixel-wise max of every raw confidence map the frame received (DUSt3R `im_conf`).
    pub conf: Vec<Vec<f32>>,
    /// The directed edges in the order they were added.
    pub edges: Vec<(usize, usize)>,
    /// Per edge `P_e x = s R x + t` (t already includes σ_e).
    pub pair_poses: Vec<Sim3>,
    /// Loss before each Adam step (empty in fast mode).
    pub loss_history: Vec<f64>,
    /// Loss at the initialisation.
    pub init_loss: f64,
    /// MST edges in the order they were attached (first = seed; world = its camera i before GA).
    pub mst_edges: Vec<(usize, usize)>,
    /// Frames posed by PnP-RANSAC (those the tree walk left unposed), and frames PnP failed on
    /// (identity).
    pub pnp_frames: Vec<usize>,
    /// Frames PnP-RANSAC failed on (left at the identity pose).
    pub pnp_failed: Vec<usize>,
    /// The raw-confidence threshold the masks use.
    pub min_conf_thr: f64,
    /// Wall seconds of the MST initialisation (incl. PnP) and of the Adam loop (incl. reading out).
    pub init_s: f64,
    /// Wall seconds of the Adam loop (incl. reading out).
    pub optimize_s: f64,
}

impl Alignment {
    /// World points of frame n: `c2w · [D(u−cx)/f, D(v−cy)/f, D]`.
    pub fn world_points(&self, n: usize) -> Vec<[f32; 3]> {
        let (f, (cx, cy)) = (self.focals[n], self.principal_points[n]);
        let p = &self.poses_c2w[n];
        self.depths[n]
            .iter()
            .enumerate()
            .map(|(k, &d)| {
                let d = d as f64;
                let c = [
                    d * ((k % self.w) as f64 - cx) / f,
                    d * ((k / self.w) as f64 - cy) / f,
                    d,
                ];
                let mut o = [0f32; 3];
                for (r, v) in o.iter_mut().enumerate() {
                    *v = (p[r][0] * c[0] + p[r][1] * c[1] + p[r][2] * c[2] + p[r][3]) as f32;
                }
                o
            })
            .collect()
    }

    /// `conf > min_conf_thr` per pixel (DUSt3R `get_masks`).
    pub fn mask(&self, n: usize) -> Vec<bool> {
        self.conf[n].iter().map(|&c| c as f64 > self.min_conf_thr).collect()
    }

    /// Intrinsics K of frame n.
    pub fn intrinsics(&self, n: usize) -> [[f64; 3]; 3] {
        let (cx, cy) = self.principal_points[n];
        let f = self.focals[n];
        [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]
    }
}

/// How the store keeps each view's points and weights (module doc, "What alignment keeps").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointStore {
    /// IEEE half precision (8 bytes per pixel per view): coordinates to 2⁻¹² relative, half the
    /// memory traffic of the loss — which bounds the Adam loop's speed.
    F16,
    /// f32 (16 bytes per pixel per view), exactly the prediction.
    F32,
}

impl PointStore {
    /// `f16` or `f32`.
    pub fn parse(s: &str) -> Result<PointStore> {
        match s {
            "f16" => Ok(PointStore::F16),
            "f32" => Ok(PointStore::F32),
            _ => Err(Error::input("--align-store", format!("`{s}`: expected f16 or f32"))),
        }
    }
    /// Bytes one pixel of one view takes in the store (points and confidence).
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PointStore::F16 => 8,
            PointStore::F32 => 16,
        }
    }
}

/// One view's x, y, z and ln(conf) in structure-of-arrays form (`T` = f32, or u16 f16 bits).
pub(crate) struct Lanes<T> {
    pub xs: Vec<T>,
    pub ys: Vec<T>,
    pub zs: Vec<T>,
    pub wt: Vec<T>,
}

pub(crate) enum ViewData {
    F32(Lanes<f32>),
    F16(Lanes<u16>),
}

/// One view of one edge.
pub(crate) struct View {
    pub data: ViewData,
    /// Stored coordinate × `scale` = the prediction's coordinate. A power of two (exact to fold
    /// into the affine): 1 for f32; for f16 it puts the view's largest |coordinate| in
    /// [2¹⁴, 2¹⁵], so nothing overflows f16's 65504.
    pub scale: f32,
    /// max |coordinate| over the view (bounds the residuals, see `optimize::F32_NORM_SAFE`).
    pub max_abs: f32,
}

impl View {
    fn from(pts: &[[f32; 3]], conf: &[f32], store: PointStore) -> View {
        let max_abs = pts.iter().flatten().fold(0f32, |m, v| m.max(v.abs()));
        let wt = conf.iter().map(|&c| c.ln());
        let axis = |d: usize| pts.iter().map(move |p| p[d]);
        match store {
            PointStore::F32 => View {
                data: ViewData::F32(Lanes {
                    xs: axis(0).collect(),
                    ys: axis(1).collect(),
                    zs: axis(2).collect(),
                    wt: wt.collect(),
                }),
                scale: 1.0,
                max_abs,
            },
            PointStore::F16 => {
                let scale = if max_abs > 0.0 {
                    2f32.powi((max_abs as f64).log2().ceil() as i32 - 15)
                } else {
                    1.0
                };
                let half = |it: &mut dyn Iterator<Item = f32>| -> Vec<u16> {
                    it.map(|v| half::f16::from_f32(v).to_bits()).collect()
                };
                let inv = 1.0 / scale;
                View {
                    data: ViewData::F16(Lanes {
                        xs: half(&mut axis(0).map(|v| v * inv)),
                        ys: half(&mut axis(1).map(|v| v * inv)),
                        zs: half(&mut axis(2).map(|v| v * inv)),
                        wt: half(&mut wt.into_iter()),
                    }),
                    scale,
                    max_abs,
                }
            }
        }
    }
    pub fn pt(&self, k: usize) -> [f64; 3] {
        let s = self.scale as f64;
        match &self.data {
            ViewData::F32(l) => [l.xs[k] as f64, l.ys[k] as f64, l.zs[k] as f64],
            ViewData::F16(l) => [l.xs[k], l.ys[k], l.zs[k]].map(|b| half::f16::from_bits(b).to_f64() * s),
        }
    }
    pub fn conf(&self, k: usize) -> f64 {
        match &self.data {
            ViewData::F32(l) => (l.wt[k] as f64).exp(),
            ViewData::F16(l) => half::f16::from_bits(l.wt[k]).to_f64().exp(),
        }
    }
    pub fn len(&self) -> usize {
        match &self.data {
            ViewData::F32(l) => l.xs.len(),
            ViewData::F16(l) => l.xs.len(),
        }
    }
    pub fn pts_f32(&self) -> Vec<[f32; 3]> {
        (0..self.len()).map(|k| self.pt(k).map(|v| v as f32)).collect()
    }
}

/// Everything alignment keeps of the predictions (see the module doc).
pub(crate) struct Store {
    pub n_frames: usize,
    pub h: usize,
    pub w: usize,
    pub edges: Vec<(usize, usize)>,
    /// `views[2e]` = view i of edge e, `views[2e + 1]` = view j.
    pub views: Vec<View>,
    /// mean(conf_i) · mean(conf_j) per edge.
    pub score: Vec<f64>,
    pub im_conf: Vec<Vec<f32>>,
}

/// Streaming global aligner (module doc).
pub struct Aligner {
    store: Store,
    opts: AlignOptions,
    seen: std::collections::HashSet<(usize, usize)>,
}

impl Aligner {
    /// An aligner for `n_frames` frames of `h × w`; fails on fewer than 2 frames or an invalid option.
    pub fn new(n_frames: usize, h: usize, w: usize, opts: AlignOptions) -> Result<Self> {
        if n_frames < 2 {
            return Err(Error::input(
                "frames",
                format!("global alignment needs at least 2 frames, got {n_frames}"),
            ));
        }
        if h == 0 || w == 0 {
            return Err(Error::input("frames", format!("empty frame size {w}×{h}")));
        }
        if !(opts.lr > 0.0) || !(opts.lr_min >= 0.0) || !(opts.base_scale > 0.0) {
            return Err(Error::input(
                "align options",
                "lr and base_scale must be > 0, lr_min ≥ 0",
            ));
        }
        Ok(Aligner {
            store: Store {
                n_frames,
                h,
                w,
                edges: Vec::new(),
                views: Vec::new(),
                score: Vec::new(),
                im_conf: vec![vec![0.0; h * w]; n_frames],
            },
            opts,
            seen: Default::default(),
        })
    }

    /// Copies what alignment needs of one directed pair (module doc).
    pub fn add_pair(&mut self, p: &PairPrediction) -> Result<()> {
        let s = &mut self.store;
        let name = format!("pair ({}, {})", p.i, p.j);
        if p.i >= s.n_frames || p.j >= s.n_frames || p.i == p.j {
            return Err(Error::input(
                &name,
                format!("frame indices must be distinct and < {}", s.n_frames),
            ));
        }
        if p.h != s.h || p.w != s.w {
            return Err(Error::input(
                &name,
                format!("size {}×{} differs from the aligner's {}×{}", p.w, p.h, s.w, s.h),
            ));
        }
        let hw = s.h * s.w;
        for (what, len) in [
            ("pts_i", p.pts_i.len()),
            ("conf_i", p.conf_i.len()),
            ("pts_j", p.pts_j.len()),
            ("conf_j", p.conf_j.len()),
        ] {
            if len != hw {
                return Err(Error::input(
                    &name,
                    format!("{what} has {len} entries, expected h·w = {hw}"),
                ));
            }
        }
        let finite = p.pts_i.iter().chain(&p.pts_j).all(|q| q.iter().all(|v| v.is_finite()))
            && p.conf_i.iter().chain(&p.conf_j).all(|c| c.is_finite() && *c > 0.0);
        if !finite {
            return Err(Error::input(&name, "non-finite points or non-positive confidence"));
        }
        if !self.seen.insert((p.i, p.j)) {
            return Err(Error::input(&name, "this directed pair was added twice"));
        }
        let mean = |c: &[f32]| c.iter().map(|&v| v as f64).sum::<f64>() / c.len() as f64;
        s.score.push(mean(&p.conf_i) * mean(&p.conf_j));
        for (n, c) in [(p.i, &p.conf_i), (p.j, &p.conf_j)] {
            for (m, &v) in s.im_conf[n].iter_mut().zip(c.iter()) {
                *m = m.max(v);
            }
        }
        s.edges.push((p.i, p.j));
        s.views.push(View::from(&p.pts_i, &p.conf_i, self.opts.store));
        s.views.push(View::from(&p.pts_j, &p.conf_j, self.opts.store));
        Ok(())
    }

    /// Bytes held by the prediction store (points and weights of every view).
    pub fn store_bytes(&self) -> usize {
        self.store.views.len() * self.store.h * self.store.w * self.opts.store.bytes_per_pixel()
    }

    /// MST initialisation, then (unless `fast_init_only` or `iters == 0`) Adam.
    pub fn run(self) -> Result<Alignment> {
        self.run_with_progress(&mut |_, _| {})
    }

    /// [`Aligner::run`], calling `progress(iteration, loss)` after each Adam step.
    pub fn run_with_progress(self, progress: &mut dyn FnMut(usize, f64)) -> Result<Alignment> {
        let s = &self.store;
        if s.edges.is_empty() {
            return Err(Error::input("pairs", "no pair predictions were given"));
        }
        let mut covered = vec![false; s.n_frames];
        for &(i, j) in &s.edges {
            covered[i] = true;
            covered[j] = true;
        }
        if let Some(n) = covered.iter().position(|c| !c) {
            return Err(Error::input("pairs", format!("frame {n} is in no pair")));
        }
        let t0 = std::time::Instant::now();
        let init = init::mst_init(s, &self.opts)?;
        let init_s = t0.elapsed().as_secs_f64();
        let t1 = std::time::Instant::now();
        let mut a = optimize::optimize(s, &self.opts, init, progress)?;
        a.init_s = init_s;
        a.optimize_s = t1.elapsed().as_secs_f64();
        Ok(a)
    }
}

/// [`Aligner`] over a slice of predictions (all of the same size).
pub fn global_align(preds: &[PairPrediction], n_frames: usize, opts: &AlignOptions) -> Result<Alignment> {
    let first = preds
        .first()
        .ok_or_else(|| Error::input("pairs", "no pair predictions were given"))?;
    let mut a = Aligner::new(n_frames, first.h, first.w, opts.clone())?;
    for p in preds {
        a.add_pair(p)?;
    }
    a.run()
}

pub(crate) fn signed_log1p(x: f64) -> f64 {
    x.signum() * x.abs().ln_1p()
}

pub(crate) fn signed_expm1(x: f64) -> f64 {
    x.signum() * x.abs().exp_m1()
}
