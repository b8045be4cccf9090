//! Synthetic pair predictions from known poses, depths and focal (tests and the alignment
//! benchmark), and the error of an [`Alignment`] against them after the Sim(3) gauge is removed.

use super::geometry::{mat_mul, mat_vec, rotation_angle, transpose, umeyama, Mat3};
use super::{Alignment, PairPrediction};
use huprior3r_core::Rng;

/// Ground truth: OpenCV cameras, shared focal, principal point (W/2, H/2), integer pixel grid.
#[derive(Clone, Debug)]
pub struct SynthScene {
    /// Frames.
    pub n: usize,
    /// Rows of each depth map.
    pub h: usize,
    /// Columns of each depth map.
    pub w: usize,
    /// Focal length, in pixels.
    pub focal: f64,
    /// Per frame, camera-to-world rotation and camera centre.
    pub poses_c2w: Vec<(Mat3, [f64; 3])>,
    /// Per frame, the true depth map, row-major `h·w`.
    pub depths: Vec<Vec<f64>>,
}

fn rot_xyz(ax: f64, ay: f64, az: f64) -> Mat3 {
    let (sx, cx) = ax.sin_cos();
    let (sy, cy) = ay.sin_cos();
    let (sz, cz) = az.sin_cos();
    let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
    let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
    let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
    mat_mul(&rz, &mat_mul(&ry, &rx))
}

impl SynthScene {
    /// A camera moving sideways and forward while panning, looking at smooth depth maps
    /// (1.5..2.9 units).
    pub fn new(n: usize, h: usize, w: usize, focal: f64, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut u = move || rng.uniform_f64();
        let phase: Vec<f64> = (0..4).map(|_| 6.0 * u()).collect();
        let mut poses = Vec::new();
        let mut depths = Vec::new();
        for k in 0..n {
            let t = k as f64;
            let r = rot_xyz(0.02 * (0.7 * t + phase[0]).sin(), 0.04 * t, 0.01 * t);
            poses.push((r, [0.08 * t, 0.02 * (0.5 * t + phase[1]).sin(), 0.03 * t]));
            let d = (0..h * w)
                .map(|p| {
                    let (x, y) = ((p % w) as f64 / w as f64, (p / w) as f64 / h as f64);
                    2.2 + 0.4 * (3.0 * x + 0.3 * t + phase[2]).sin() + 0.3 * (2.0 * y + phase[3]).cos()
                })
                .collect();
            depths.push(d);
        }
        SynthScene {
            n,
            h,
            w,
            focal,
            poses_c2w: poses,
            depths,
        }
    }

    /// Camera-frame point of pixel p of frame n.
    pub fn cam_point(&self, n: usize, p: usize) -> [f64; 3] {
        let d = self.depths[n][p];
        let (cx, cy) = (self.w as f64 / 2.0, self.h as f64 / 2.0);
        [
            d * ((p % self.w) as f64 - cx) / self.focal,
            d * ((p / self.w) as f64 - cy) / self.focal,
            d,
        ]
    }

    /// World coordinates of pixel `p` of frame `n`.
    pub fn world_point(&self, n: usize, p: usize) -> [f64; 3] {
        let (r, t) = &self.poses_c2w[n];
        let x = mat_vec(r, self.cam_point(n, p));
        [x[0] + t[0], x[1] + t[1], x[2] + t[2]]
    }

    /// Predictions for directed pairs: each pair in camera i's frame times a random pair scale in
    /// [e^-0.5, e^0.5], plus Gaussian noise of `noise` × ‖point‖ per coordinate; confidences in
    /// [1.5, 11].
    pub fn predictions(&self, pairs: &[(usize, usize)], noise: f64, seed: u64) -> Vec<PairPrediction> {
        pairs
            .iter()
            .enumerate()
            .map(|(e, &(i, j))| self.prediction(i, j, noise, seed.wrapping_add(e as u64 * 7919)))
            .collect()
    }

    /// The prediction of one directed pair `(i, j)` (see [`SynthScene::predictions`]).
    pub fn prediction(&self, i: usize, j: usize, noise: f64, seed: u64) -> PairPrediction {
        let mut rng = Rng::new(seed ^ 0xA5A5_5A5A);
        let mut u = move || rng.uniform_f64();
        let s = (u() - 0.5).exp();
        let (ri, ti) = &self.poses_c2w[i];
        let rit = transpose(ri);
        let hw = self.h * self.w;
        let gauss = move |uu: &mut dyn FnMut() -> f64| {
            let (a, b) = (uu().max(1e-300), uu());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let mut view = |pt: &dyn Fn(usize) -> [f64; 3]| -> (Vec<[f32; 3]>, Vec<f32>) {
            let mut pts = Vec::with_capacity(hw);
            let mut conf = Vec::with_capacity(hw);
            for p in 0..hw {
                let x = pt(p);
                let nrm = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                let mut o = [0f32; 3];
                for d in 0..3 {
                    let nz = if noise > 0.0 { noise * nrm * gauss(&mut u) } else { 0.0 };
                    o[d] = (s * x[d] + s * nz) as f32;
                }
                pts.push(o);
                conf.push((1.5 + 9.5 * u()) as f32);
            }
            (pts, conf)
        };
        let (pts_i, conf_i) = view(&|p| self.cam_point(i, p));
        let (pts_j, conf_j) = view(&|p| {
            let x = self.world_point(j, p);
            mat_vec(&rit, [x[0] - ti[0], x[1] - ti[1], x[2] - ti[2]])
        });
        PairPrediction {
            i,
            j,
            h: self.h,
            w: self.w,
            pts_i,
            conf_i,
            pts_j,
            conf_j,
        }
    }

    /// Errors of `est` after the best Sim(3) from ground-truth world to estimated world
    /// (Umeyama over every frame's world points).
    pub fn errors(&self, est: &Alignment) -> SynthErrors {
        let hw = self.h * self.w;
        let est_pts: Vec<Vec<[f32; 3]>> = (0..self.n).map(|k| est.world_points(k)).collect();
        let g = umeyama(self.n * hw, |q| {
            let (k, p) = (q / hw, q % hw);
            let e = est_pts[k][p];
            (self.world_point(k, p), [e[0] as f64, e[1] as f64, e[2] as f64], 1.0)
        })
        .expect("non-degenerate ground truth");
        let mut out = SynthErrors {
            gauge_scale: g.s,
            ..Default::default()
        };
        let mean_depth: f64 = self.depths.iter().flatten().sum::<f64>() / (self.n * hw) as f64;
        for k in 0..self.n {
            let (r, t) = &self.poses_c2w[k];
            let c = &est.poses_c2w[k];
            let re: Mat3 = [
                [c[0][0], c[0][1], c[0][2]],
                [c[1][0], c[1][1], c[1][2]],
                [c[2][0], c[2][1], c[2][2]],
            ];
            let rot = rotation_angle(&mat_mul(&g.r, r), &re);
            let tg = g.apply(*t);
            let dt = ((tg[0] - c[0][3]).powi(2) + (tg[1] - c[1][3]).powi(2) + (tg[2] - c[2][3]).powi(2)).sqrt();
            out.rot_rad = out.rot_rad.max(rot);
            out.trans_rel = out.trans_rel.max(dt / (g.s * mean_depth));
            out.focal_rel = out.focal_rel.max((est.focals[k] / self.focal - 1.0).abs());
            let mut sum = 0.0;
            for p in 0..hw {
                let e = ((est.depths[k][p] as f64) / (g.s * self.depths[k][p]) - 1.0).abs();
                out.depth_rel_max = out.depth_rel_max.max(e);
                sum += e;
            }
            out.depth_rel_mean += sum / (self.n * hw) as f64;
        }
        out
    }
}

/// Worst-case errors over frames after the Sim(3) gauge (see [`SynthScene::errors`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct SynthErrors {
    /// Rotation error (radians).
    pub rot_rad: f64,
    /// Camera-position error relative to the mean scene depth.
    pub trans_rel: f64,
    /// |f / f_gt − 1|.
    pub focal_rel: f64,
    /// Largest per-pixel relative depth error, after removing the gauge scale.
    pub depth_rel_max: f64,
    /// Mean per-pixel relative depth error, after removing the gauge scale.
    pub depth_rel_mean: f64,
    /// Scale of the gauge (estimated world units per ground-truth unit).
    pub gauge_scale: f64,
}

impl SynthErrors {
    /// The largest of the rotation, translation and focal errors.
    pub fn pose_max(&self) -> f64 {
        self.rot_rad.max(self.trans_rel).max(self.focal_rel)
    }
}
