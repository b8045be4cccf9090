//! Windowed alignment of long videos (docs/pipeline.md §10): overlapping windows of frames, each
//! aligned alone by the ordinary [`Aligner`](super::Aligner) on its own pairs, then chained into one
//! world by the Sim(3) that maps each window's copy of the shared frames onto the copies already
//! placed, and refined as a Sim(3) pose graph over every pair of windows that share frames.
//!
//! Why this shape: the global alignment holds every pair's predictions in memory and its time grows
//! faster than the pair count; a window holds `O(window)` pairs, so memory depends on the window
//! and time on the number of windows. The shared frames give dense correspondences for free: the
//! same pixel of the same frame is the same surface point in both windows, so the chaining Sim(3)
//! is a weighted Umeyama over the confident pixels of the shared frames (subsampled), not a fit
//! to a handful of camera centres.
//!
//! What the caller keeps: [`WindowChain::add`] takes each window's [`Alignment`] as soon as it is
//! done and keeps its frames' poses, focals, depth and confidence maps, plus a subsample of the
//! shared frames' points; the window's own store is dropped by the caller. A frame that two
//! windows hold ends as the weighted mean of the two placed copies, the weight ramping across the
//! overlap ([`WindowPlan::weight`]): taking either copy alone leaves a jump in the trajectory
//! where the result switches windows (measured: the relative rotation error then grows ~10 %).
//!
//! The pose graph: nodes are the windows' Sim(3)s (window 0 fixed, the gauge), edges every pair of
//! windows sharing frames, the cost the weighted squared distance between the two copies of every
//! kept shared point. It is solved by block coordinate descent (each window's Sim(3) in turn is the
//! Umeyama fit of its points to its neighbours' current placement). On a chain of windows (overlap
//! at most half the window, the usual case) the graph is a path, every edge can be satisfied
//! independently and the chaining already is the optimum: the refinement then changes nothing
//! beyond rounding, which the summary reports. With overlap above half the window, windows two
//! apart share frames and the refinement spreads the disagreement over the chain.

use super::geometry::{mat_mul, nearest_rotation, umeyama, Sim3};
use super::{Alignment, PairGraph};
use crate::error::{Error, Result};
use std::ops::Range;

/// Which frames each window holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WindowPlan {
    /// Frames of the whole video.
    pub n_frames: usize,
    /// Frames per window (the last window is shifted back to end at the last frame).
    pub window: usize,
    /// Frames consecutive windows share (at least; the shifted last window may share more).
    pub overlap: usize,
    /// Each window's frames, in order; consecutive windows overlap.
    pub windows: Vec<Range<usize>>,
}

impl WindowPlan {
    /// Windows of `window` frames starting every `window − overlap` frames; a video no longer than
    /// one window is one window. Fails when the overlap is not smaller than the window (the windows
    /// would not advance), when it is zero (the windows could not be chained), or when a window
    /// would have fewer than 2 frames.
    pub fn new(n_frames: usize, window: usize, overlap: usize) -> Result<WindowPlan> {
        WindowPlan::check(window, overlap)?;
        if n_frames < 2 {
            return Err(Error::input(
                "frames",
                format!("alignment needs at least 2 frames, got {n_frames}"),
            ));
        }
        let mut windows = Vec::new();
        if n_frames <= window {
            windows.push(0..n_frames);
        } else {
            let step = window - overlap;
            let mut start = 0;
            loop {
                if start + window >= n_frames {
                    windows.push(n_frames - window..n_frames);
                    break;
                }
                windows.push(start..start + window);
                start += step;
            }
        }
        Ok(WindowPlan {
            n_frames,
            window,
            overlap,
            windows,
        })
    }

    /// The checks of [`WindowPlan::new`] that do not depend on the video's length.
    pub fn check(window: usize, overlap: usize) -> Result<()> {
        if window < 2 {
            return Err(Error::input(
                "--window",
                format!("a window needs at least 2 frames, got {window}"),
            ));
        }
        if overlap >= window {
            return Err(Error::input(
                "--overlap",
                format!("the overlap ({overlap}) must be smaller than the window ({window}), else the windows do not advance"),
            ));
        }
        if overlap == 0 {
            return Err(Error::input(
                "--overlap",
                "0 shared frames: consecutive windows could not be chained (give at least 1; a few frames with \
                 confident points make the chaining robust)",
            ));
        }
        Ok(())
    }

    /// Window `w`'s directed pairs in video frame indices: `graph` applied to the window as if it
    /// were the whole video. Fails, naming the window, when that leaves one of its frames in no pair.
    pub fn pairs(&self, w: usize, graph: &PairGraph) -> Result<Vec<(usize, usize)>> {
        let r = &self.windows[w];
        let local = graph.pairs(r.len()).map_err(|e| {
            Error::input(
                "--window",
                format!("window {w} (frames {}..{}): {e}", r.start, r.end - 1),
            )
        })?;
        let mut covered = vec![false; r.len()];
        for &(i, j) in &local {
            covered[i] = true;
            covered[j] = true;
        }
        if let Some(k) = covered.iter().position(|c| !c) {
            return Err(Error::input(
                "--window",
                format!(
                    "window {w} (frames {}..{}): the pair graph leaves frame {} in no pair; use a larger window or another graph",
                    r.start,
                    r.end - 1,
                    r.start + k
                ),
            ));
        }
        Ok(local.into_iter().map(|(i, j)| (r.start + i, r.start + j)).collect())
    }

    /// How much window `w`'s copy of frame `f` counts when the copies are blended: 1 + its distance
    /// to the nearest edge of the window that another window continues past (a window's edge at
    /// the video's first or last frame does not count), 0 when `f` is not in `w`. Across an
    /// overlap the weights ramp linearly from one window to the next, so the result has no seam.
    pub fn weight(&self, w: usize, f: usize) -> f64 {
        let r = &self.windows[w];
        if !r.contains(&f) {
            return 0.0;
        }
        let far = self.n_frames;
        let left = if r.start > 0 { f - r.start } else { far };
        let right = if r.end < self.n_frames { r.end - 1 - f } else { far };
        (left.min(right) + 1) as f64
    }

    /// The window whose copy of frame `f` weighs most (the earlier on a tie).
    pub fn owner(&self, f: usize) -> usize {
        let mut best = (0, 0.0);
        for w in 0..self.windows.len() {
            let x = self.weight(w, f);
            if x > best.1 {
                best = (w, x);
            }
        }
        best.0
    }

    /// Frames window `w` shares with earlier windows or later ones.
    fn shared(&self, w: usize) -> Vec<usize> {
        let r = &self.windows[w];
        r.clone()
            .filter(|f| self.windows.iter().enumerate().any(|(v, o)| v != w && o.contains(f)))
            .collect()
    }
}

/// The kept pixels of one shared frame in one window: their window-frame points and confidences.
struct SharedView {
    frame: usize,
    pixels: Vec<u32>,
    /// f32, as the alignment gave them (a long video keeps hundreds of these).
    pts: Vec<[f32; 3]>,
    conf: Vec<f32>,
}

/// One window's copy of a frame's result, in the window's own frame until
/// [`WindowChain::finish`] places and blends the copies.
struct FrameCopy {
    window: usize,
    weight: f64,
    c2w: [[f64; 4]; 4],
    focal: f64,
    pp: (f64, f64),
    depth: Vec<f32>,
    conf: Vec<f32>,
}

/// How the chaining and the pose graph went (for the run's summary).
#[derive(Clone, Debug, Default)]
pub struct ChainReport {
    /// Per window: its Sim(3) scale after chaining, and after the pose-graph refinement.
    pub chain_scale: Vec<f64>,
    /// Per window after the refinement.
    pub refined_scale: Vec<f64>,
    /// Per window pair sharing frames `(v, w)`: the weighted RMS distance between the two copies of
    /// their shared points after the refinement, in world units, and the number of points.
    pub edges: Vec<((usize, usize), f64, usize)>,
    /// Weighted RMS over all edges after chaining and after the refinement.
    pub rms_chain: f64,
    /// See `rms_chain`.
    pub rms_refined: f64,
    /// Block-descent sweeps run.
    pub sweeps: usize,
}

/// Collects windows' alignments one by one and places them in one world (module doc).
pub struct WindowChain {
    plan: WindowPlan,
    h: usize,
    w: usize,
    /// Every `stride`-th pixel of a shared frame is kept for the chaining and the pose graph.
    stride: usize,
    min_conf_thr: f64,
    shared: Vec<Vec<SharedView>>,
    sims: Vec<Sim3>,
    /// Per frame, the copies of every window that holds it.
    copies: Vec<Vec<FrameCopy>>,
    edges: Vec<(usize, usize)>,
    /// The window each of `edges` came from.
    edge_window: Vec<usize>,
    pair_poses: Vec<Sim3>,
    loss_history: Vec<f64>,
    init_loss: f64,
    pnp_frames: Vec<usize>,
    pnp_failed: Vec<usize>,
    init_s: f64,
    optimize_s: f64,
}

fn compose(a: &Sim3, b: &Sim3) -> Sim3 {
    let t = a.apply(b.t);
    Sim3 {
        s: a.s * b.s,
        r: mat_mul(&a.r, &b.r),
        t,
    }
}

impl WindowChain {
    /// A chain for `plan`'s windows of `h × w` maps; `min_conf_thr` picks the confident pixels of
    /// the shared frames, of which every `stride`-th is kept.
    pub fn new(plan: WindowPlan, h: usize, w: usize, min_conf_thr: f64, stride: usize) -> WindowChain {
        let nw = plan.windows.len();
        let n = plan.n_frames;
        WindowChain {
            plan,
            h,
            w,
            stride: stride.max(1),
            min_conf_thr,
            shared: (0..nw).map(|_| Vec::new()).collect(),
            sims: Vec::with_capacity(nw),
            copies: (0..n).map(|_| Vec::new()).collect(),
            edges: Vec::new(),
            edge_window: Vec::new(),
            pair_poses: Vec::new(),
            loss_history: Vec::new(),
            init_loss: 0.0,
            pnp_frames: Vec::new(),
            pnp_failed: Vec::new(),
            init_s: 0.0,
            optimize_s: 0.0,
        }
    }

    /// The plan.
    pub fn plan(&self) -> &WindowPlan {
        &self.plan
    }

    /// Windows added so far (the next [`WindowChain::add`] takes window `added()`).
    pub fn added(&self) -> usize {
        self.sims.len()
    }

    /// Takes window `added()`'s alignment (frames in window order) and chains it onto the windows
    /// before it. Fails, naming both windows, when their shared frames have no confident pixels
    /// in common.
    pub fn add(&mut self, al: &Alignment) -> Result<()> {
        let wi = self.sims.len();
        let r = self.plan.windows[wi].clone();
        if al.poses_c2w.len() != r.len() || al.h != self.h || al.w != self.w {
            return Err(Error::input(
                "window",
                format!(
                    "window {wi}: its alignment has {} frames of {}×{}, the plan {} of {}×{}",
                    al.poses_c2w.len(),
                    al.w,
                    al.h,
                    r.len(),
                    self.w,
                    self.h
                ),
            ));
        }
        // The shared frames' kept points, in the window's frame.
        let mut views = Vec::new();
        for f in self.plan.shared(wi) {
            let k = f - r.start;
            let world = al.world_points(k);
            let (mut pixels, mut pts, mut conf) = (Vec::new(), Vec::new(), Vec::new());
            for px in (0..self.h * self.w).step_by(self.stride) {
                let c = al.conf[k][px] as f64;
                let p = world[px];
                if c > self.min_conf_thr && p.iter().all(|v| v.is_finite()) {
                    pixels.push(px as u32);
                    pts.push(p);
                    conf.push(c as f32);
                }
            }
            views.push(SharedView {
                frame: f,
                pixels,
                pts,
                conf,
            });
        }
        // Chained onto every earlier window it shares frames with.
        let sim = if wi == 0 {
            Sim3::identity()
        } else {
            let pairs = self.correspondences(wi, &views, |v| v < wi);
            let fit = umeyama(pairs.len(), |q| pairs[q]);
            match fit {
                Some(s) if s.s.is_finite() && s.s > 0.0 => s,
                _ => {
                    return Err(Error::input(
                        "--overlap",
                        format!(
                            "window {wi} (frames {}..{}) cannot be chained to the windows before it: their shared frames have {} confident pixel(s) in common; use a larger --overlap",
                            r.start,
                            r.end - 1,
                            pairs.len()
                        ),
                    ))
                }
            }
        };
        self.shared[wi] = views;
        for f in r.clone() {
            let k = f - r.start;
            self.copies[f].push(FrameCopy {
                window: wi,
                weight: self.plan.weight(wi, f),
                c2w: al.poses_c2w[k],
                focal: al.focals[k],
                pp: al.principal_points[k],
                depth: al.depths[k].clone(),
                conf: al.conf[k].clone(),
            });
        }
        for (e, &(i, j)) in al.edges.iter().enumerate() {
            self.edges.push((r.start + i, r.start + j));
            self.edge_window.push(wi);
            self.pair_poses.push(al.pair_poses[e]);
        }
        if self.loss_history.is_empty() {
            self.loss_history = al.loss_history.clone();
        } else {
            for (a, b) in self.loss_history.iter_mut().zip(&al.loss_history) {
                *a += b;
            }
        }
        self.init_loss += al.init_loss;
        self.pnp_frames.extend(al.pnp_frames.iter().map(|k| r.start + k));
        self.pnp_failed.extend(al.pnp_failed.iter().map(|k| r.start + k));
        self.init_s += al.init_s;
        self.optimize_s += al.optimize_s;
        self.sims.push(sim);
        Ok(())
    }

    /// `(point of window wi, the other window's placed point, weight)` for every kept pixel both
    /// copies of a shared frame have, over the windows `v` that `which(v)` selects.
    fn correspondences(
        &self,
        wi: usize,
        views: &[SharedView],
        which: impl Fn(usize) -> bool,
    ) -> Vec<([f64; 3], [f64; 3], f64)> {
        let mut out = Vec::new();
        for (v, other) in self.shared.iter().enumerate() {
            if v == wi || !which(v) || v >= self.sims.len() {
                continue;
            }
            for a in views {
                let Some(b) = other.iter().find(|b| b.frame == a.frame) else {
                    continue;
                };
                // both lists are in pixel order: a merge walk finds the common pixels
                let (mut x, mut y) = (0, 0);
                while x < a.pixels.len() && y < b.pixels.len() {
                    match a.pixels[x].cmp(&b.pixels[y]) {
                        std::cmp::Ordering::Less => x += 1,
                        std::cmp::Ordering::Greater => y += 1,
                        std::cmp::Ordering::Equal => {
                            let f64s = |p: [f32; 3]| [p[0] as f64, p[1] as f64, p[2] as f64];
                            out.push((
                                f64s(a.pts[x]),
                                self.sims[v].apply(f64s(b.pts[y])),
                                a.conf[x].min(b.conf[y]) as f64,
                            ));
                            x += 1;
                            y += 1;
                        }
                    }
                }
            }
        }
        out
    }

    /// Weighted sum of squared distances between the copies of the points windows `v < w` share,
    /// the sum of the weights, and how many points.
    fn edge_cost(&self, v: usize, w: usize) -> (f64, f64, usize) {
        let c = self.correspondences(w, &self.shared[w], |u| u == v);
        let (mut num, mut den) = (0.0, 0.0);
        for (a, b, wt) in &c {
            let p = self.sims[w].apply(*a);
            num += wt * ((p[0] - b[0]).powi(2) + (p[1] - b[1]).powi(2) + (p[2] - b[2]).powi(2));
            den += wt;
        }
        (num, den, c.len())
    }

    fn window_edges(&self) -> Vec<(usize, usize)> {
        let nw = self.plan.windows.len();
        let mut out = Vec::new();
        for w in 0..nw {
            for v in 0..w {
                let (a, b) = (&self.plan.windows[v], &self.plan.windows[w]);
                if a.start < b.end && b.start < a.end {
                    out.push((v, w));
                }
            }
        }
        out
    }

    /// The weighted RMS over all edges: the square root of the pose graph's cost per unit weight.
    fn total_rms(&self, edges: &[(usize, usize)]) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for &(v, w) in edges {
            let (a, b, _) = self.edge_cost(v, w);
            num += a;
            den += b;
        }
        if den > 0.0 {
            (num / den).sqrt()
        } else {
            0.0
        }
    }

    /// Refines the windows' Sim(3)s over the pose graph (at most `sweeps` block-descent sweeps,
    /// stopping when no Sim(3) moves by more than 1e-9 relative) and places every frame in the
    /// world: the alignment of the whole video, with the report. Fails if a window is missing.
    pub fn finish(mut self, sweeps: usize) -> Result<(Alignment, ChainReport)> {
        let nw = self.plan.windows.len();
        if self.sims.len() != nw {
            return Err(Error::input(
                "window",
                format!("{} of {nw} windows were aligned", self.sims.len()),
            ));
        }
        let edges = self.window_edges();
        let mut report = ChainReport {
            chain_scale: self.sims.iter().map(|s| s.s).collect(),
            rms_chain: self.total_rms(&edges),
            ..Default::default()
        };
        for sweep in 0..sweeps {
            let mut moved = 0f64;
            for wi in 1..nw {
                let c = self.correspondences(wi, &self.shared[wi], |_| true);
                if let Some(s) = umeyama(c.len(), |q| c[q]) {
                    let old = self.sims[wi];
                    let dt = (0..3).map(|d| (s.t[d] - old.t[d]).abs()).fold(0.0, f64::max);
                    let dr = (0..3)
                        .flat_map(|i| (0..3).map(move |j| (i, j)))
                        .map(|(i, j)| (s.r[i][j] - old.r[i][j]).abs())
                        .fold(0.0, f64::max);
                    moved = moved.max((s.s / old.s - 1.0).abs()).max(dr).max(dt / old.s.max(1e-300));
                    self.sims[wi] = s;
                }
            }
            report.sweeps = sweep + 1;
            if moved < 1e-9 {
                break;
            }
        }
        report.refined_scale = self.sims.iter().map(|s| s.s).collect();
        let costs: Vec<(f64, f64, usize)> = edges.iter().map(|&(v, w)| self.edge_cost(v, w)).collect();
        let rms = |num: f64, den: f64| if den > 0.0 { (num / den).sqrt() } else { 0.0 };
        report.edges = edges
            .iter()
            .zip(&costs)
            .map(|(&e, &(num, den, k))| (e, rms(num, den), k))
            .collect();
        let (num, den) = costs.iter().fold((0.0, 0.0), |(a, b), &(n, d, _)| (a + n, b + d));
        report.rms_refined = rms(num, den);
        let n = self.plan.n_frames;
        let (mut poses, mut focals, mut pps, mut depths, mut confs) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        let hw = self.h * self.w;
        for (f, copies) in self.copies.iter_mut().enumerate() {
            if copies.is_empty() {
                return Err(Error::input(
                    "window",
                    format!("frame {f} belongs to no aligned window"),
                ));
            }
            // each copy placed by its window's Sim(3) (the scale goes into the depths), then the
            // weighted mean: rotations by their chordal mean, the rest linearly
            let total: f64 = copies.iter().map(|c| c.weight).sum();
            let (mut rsum, mut tsum) = ([[0.0; 3]; 3], [0.0; 3]);
            let (mut focal, mut cx, mut cy) = (0.0, 0.0, 0.0);
            let mut weights = Vec::with_capacity(copies.len());
            for c in copies.iter() {
                let s = &self.sims[c.window];
                let a = c.weight / total;
                let rc = [
                    [c.c2w[0][0], c.c2w[0][1], c.c2w[0][2]],
                    [c.c2w[1][0], c.c2w[1][1], c.c2w[1][2]],
                    [c.c2w[2][0], c.c2w[2][1], c.c2w[2][2]],
                ];
                let r = mat_mul(&s.r, &rc);
                let t = s.apply([c.c2w[0][3], c.c2w[1][3], c.c2w[2][3]]);
                for i in 0..3 {
                    tsum[i] += a * t[i];
                    for j in 0..3 {
                        rsum[i][j] += a * r[i][j];
                    }
                }
                focal += a * c.focal;
                cx += a * c.pp.0;
                cy += a * c.pp.1;
                weights.push((a, s.s));
            }
            // the maps are blended into the first copy's buffers (a long video's frames are
            // hundreds of megabytes: no second set is allocated)
            let (mut depth, mut conf) = (
                std::mem::take(&mut copies[0].depth),
                std::mem::take(&mut copies[0].conf),
            );
            for px in 0..hw {
                let (mut d, mut k) = (
                    weights[0].0 * depth[px] as f64 * weights[0].1,
                    weights[0].0 * conf[px] as f64,
                );
                for (c, &(a, sc)) in copies.iter().zip(&weights).skip(1) {
                    d += a * c.depth[px] as f64 * sc;
                    k += a * c.conf[px] as f64;
                }
                depth[px] = d as f32;
                conf[px] = k as f32;
            }
            let r = if copies.len() == 1 {
                rsum
            } else {
                nearest_rotation(&rsum)
            };
            poses.push([
                [r[0][0], r[0][1], r[0][2], tsum[0]],
                [r[1][0], r[1][1], r[1][2], tsum[1]],
                [r[2][0], r[2][1], r[2][2], tsum[2]],
                [0.0, 0.0, 0.0, 1.0],
            ]);
            focals.push(focal);
            pps.push((cx, cy));
            depths.push(depth);
            confs.push(conf);
            copies.clear();
            copies.shrink_to_fit();
        }
        // pair poses map a pair's camera-i frame into its window's world: chain them on
        let pair_poses = self
            .pair_poses
            .iter()
            .zip(&self.edge_window)
            .map(|(p, &wi)| compose(&self.sims[wi], p))
            .collect();
        Ok((
            Alignment {
                h: self.h,
                w: self.w,
                poses_c2w: poses,
                focals,
                principal_points: pps,
                depths,
                conf: confs,
                edges: self.edges,
                pair_poses,
                loss_history: self.loss_history,
                init_loss: self.init_loss,
                mst_edges: Vec::new(),
                pnp_frames: self.pnp_frames,
                pnp_failed: self.pnp_failed,
                min_conf_thr: self.min_conf_thr,
                init_s: self.init_s,
                optimize_s: self.optimize_s,
            },
            report,
        ))
    }
}
