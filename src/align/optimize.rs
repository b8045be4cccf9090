//! `init_from_pts3d` and the Adam global alignment (pipeline.md §2.1, §2.2, §2.5), see the module
//! doc of `align` for the loss, parametrisation and determinism.

use super::geometry::{mat_mul, mat_vec, quat_grad, quat_to_rot, rot_to_quat, transpose, Mat3, Sim3};
use super::init::{register, Init};
use super::{input, signed_expm1, signed_log1p, AlignOptions, Alignment, Store};
use crate::error::Result;

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.9;
const EPS: f64 = 1e-8;

/// Per-pixel variables of one frame: log-depth and its Adam moments.
pub(crate) struct FrameVars {
    pub logd: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// All optimisation variables.
pub(crate) struct Params {
    /// Per frame [qx, qy, qz, qw, τx, τy, τz], then per edge [q(4), τ(3), λ], then the focal
    /// parameter(s) 20·ln f (one if shared).
    pub small: Vec<f64>,
    pub frames: Vec<FrameVars>,
    pub n: usize,
    pub e: usize,
    pub shared_focal: bool,
}

impl Params {
    fn fo(&self) -> usize {
        7 * self.n + 8 * self.e
    }
    fn focal_idx(&self, n: usize) -> usize {
        self.fo() + if self.shared_focal { 0 } else { n }
    }
    pub fn focal(&self, n: usize) -> f64 {
        (self.small[self.focal_idx(n)] / 20.0).exp()
    }
    pub fn frame_pose(&self, n: usize) -> (Mat3, [f64; 3]) {
        let p = &self.small[7 * n..7 * n + 7];
        let r = quat_to_rot([p[0], p[1], p[2], p[3]]);
        (r, [signed_expm1(p[4]), signed_expm1(p[5]), signed_expm1(p[6])])
    }
    fn mean_lambda(&self) -> f64 {
        (0..self.e).map(|k| self.small[7 * self.n + 8 * k + 7]).sum::<f64>() / self.e as f64
    }
    /// (σ_e, R_e, T_e).
    pub fn edge_pose(&self, k: usize, base_scale: f64) -> (f64, Mat3, [f64; 3]) {
        let o = 7 * self.n + 8 * k;
        let p = &self.small[o..o + 8];
        let sigma = (p[7] - self.mean_lambda() + base_scale.ln()).exp();
        let r = quat_to_rot([p[0], p[1], p[2], p[3]]);
        (sigma, r, [signed_expm1(p[4]), signed_expm1(p[5]), signed_expm1(p[6])])
    }
    fn c2w(&self, n: usize) -> [[f64; 4]; 4] {
        let (r, t) = self.frame_pose(n);
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// DUSt3R `init_from_pts3d` (+ MonST3R's shared focal = mean of the per-frame focals).
pub(crate) fn init_params(store: &Store, opts: &AlignOptions, init: &Init) -> Result<Params> {
    let (n, e) = (store.n_frames, store.edges.len());
    let mut small = vec![0.0; 7 * n + 8 * e + if opts.shared_focal { 1 } else { n }];
    let mut lam = Vec::with_capacity(e);
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let sim = register(store, 2 * k, &init.pts3d[i])
            .ok_or_else(|| input("pairs", format!("degenerate prediction for pair ({i}, {j})")))?;
        // A registration that is not a proper similarity (a degenerate, e.g. untrained, prediction)
        // starts from the identity instead of poisoning the parameters with NaN.
        let proper = sim.s.is_finite()
            && sim.s > 0.0
            && sim.t.iter().all(|x| x.is_finite())
            && sim.r.iter().flatten().all(|x| x.is_finite());
        let sim = if proper { sim } else { super::geometry::Sim3::identity() };
        let o = 7 * n + 8 * k;
        small[o..o + 4].copy_from_slice(&rot_to_quat(&sim.r));
        for d in 0..3 {
            small[o + 4 + d] = signed_log1p(sim.t[d] / sim.s);
        }
        small[o + 7] = sim.s.ln();
        lam.push(sim.s.ln());
    }
    let s_factor = (opts.base_scale.ln() - lam.iter().sum::<f64>() / e as f64).exp();
    let mut frames = Vec::with_capacity(n);
    for f in 0..n {
        let c = &init.c2w[f];
        let r: Mat3 = [
            [c[0][0], c[0][1], c[0][2]],
            [c[1][0], c[1][1], c[1][2]],
            [c[2][0], c[2][1], c[2][2]],
        ];
        let t = [c[0][3] * s_factor, c[1][3] * s_factor, c[2][3] * s_factor];
        small[7 * f..7 * f + 4].copy_from_slice(&rot_to_quat(&r));
        for d in 0..3 {
            small[7 * f + 4 + d] = signed_log1p(t[d]);
        }
        // depth = z of c2w⁻¹ · (s_factor · pts3d); log with nan/−inf → 0 (DUSt3R nan_to_num)
        let rt = transpose(&r);
        let logd: Vec<f32> = init.pts3d[f]
            .iter()
            .map(|p| {
                let q = [
                    p[0] as f64 * s_factor - t[0],
                    p[1] as f64 * s_factor - t[1],
                    p[2] as f64 * s_factor - t[2],
                ];
                let z = rt[2][0] * q[0] + rt[2][1] * q[1] + rt[2][2] * q[2];
                let l = z.ln();
                if l.is_finite() {
                    l as f32
                } else {
                    0.0
                }
            })
            .collect();
        let hw = logd.len();
        frames.push(FrameVars {
            logd,
            m: vec![0.0; hw],
            v: vec![0.0; hw],
        });
    }
    let fo = 7 * n + 8 * e;
    if opts.shared_focal {
        let mean = init.focals.iter().sum::<f64>() / n as f64;
        small[fo] = 20.0 * mean.ln();
    } else {
        for f in 0..n {
            small[fo + f] = 20.0 * init.focals[f].ln();
        }
    }
    Ok(Params {
        small,
        frames,
        n,
        e,
        shared_focal: opts.shared_focal,
    })
}

/// One observation's reduction: Σ w‖r‖, Σ g xᵀ (row-major 3×3), Σ g.
#[derive(Clone, Copy, Default)]
struct ObsOut {
    loss: f64,
    ga: [f64; 9],
    gb: [f64; 3],
}

struct FrameOut {
    obs: Vec<ObsOut>,
    /// Σ (g_x P_x + g_y P_y) over the frame.
    focal_sum: f64,
}

/// What a frame pass needs of one observation: its view index and affine (A, b) mapping the
/// prediction into camera n's frame at the current parameters.
#[derive(Clone, Copy)]
struct ObsJob {
    view: usize,
    a: [f32; 9],
    b: [f32; 3],
}

/// Per-thread scratch: camera points and their gradients.
struct Scratch {
    px: Vec<f32>,
    py: Vec<f32>,
    pz: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    gz: Vec<f32>,
}

impl Scratch {
    fn new(hw: usize) -> Self {
        let z = || vec![0f32; hw];
        Scratch {
            px: z(),
            py: z(),
            pz: z(),
            gx: z(),
            gy: z(),
            gz: z(),
        }
    }
}

/// Adam step info for the per-pixel variables (None = gradient only).
#[derive(Clone, Copy)]
struct AdamStep {
    lr: f64,
    bc1: f64,
    bc2: f64,
}

const LANES: usize = 8;

/// `‖(dx, dy, dz)‖` without overflow: squares in f64 (residuals of degenerate initialisations reach
/// 1e27, whose f32 squares are +inf).
#[inline(always)]
fn norm3(dx: f32, dy: f32, dz: f32) -> f32 {
    let (x, y, z) = (dx as f64, dy as f64, dz as f64);
    (x * x + y * y + z * z).sqrt() as f32
}

/// Accumulates one observation into the scratch gradient and returns its sums.
fn accumulate(store: &Store, job: &ObsJob, s: &mut Scratch, scale: f32) -> ObsOut {
    let v = &store.views[job.view];
    let a = job.a;
    let b = job.b;
    let hw = v.xs.len();
    let mut out = ObsOut::default();
    let w = store.w;
    let mut start = 0;
    while start < hw {
        // one image row (or the tail) at a time: f32 lane partials, flushed into f64
        let end = (start + w).min(hw);
        let mut acc = [[0f32; LANES]; 13];
        let mut k = start;
        while k + LANES <= end {
            for l in 0..LANES {
                let q = k + l;
                let (x, y, z, wt) = (v.xs[q], v.ys[q], v.zs[q], v.wt[q]);
                let dx = s.px[q] - (a[0] * x + a[1] * y + a[2] * z + b[0]);
                let dy = s.py[q] - (a[3] * x + a[4] * y + a[5] * z + b[1]);
                let dz = s.pz[q] - (a[6] * x + a[7] * y + a[8] * z + b[2]);
                let nrm = norm3(dx, dy, dz);
                let c = scale * wt / nrm.max(1e-30);
                let (gx, gy, gz) = (c * dx, c * dy, c * dz);
                s.gx[q] += gx;
                s.gy[q] += gy;
                s.gz[q] += gz;
                acc[0][l] += wt * nrm;
                acc[1][l] += gx * x;
                acc[2][l] += gx * y;
                acc[3][l] += gx * z;
                acc[4][l] += gy * x;
                acc[5][l] += gy * y;
                acc[6][l] += gy * z;
                acc[7][l] += gz * x;
                acc[8][l] += gz * y;
                acc[9][l] += gz * z;
                acc[10][l] += gx;
                acc[11][l] += gy;
                acc[12][l] += gz;
            }
            k += LANES;
        }
        while k < end {
            let (x, y, z, wt) = (v.xs[k], v.ys[k], v.zs[k], v.wt[k]);
            let dx = s.px[k] - (a[0] * x + a[1] * y + a[2] * z + b[0]);
            let dy = s.py[k] - (a[3] * x + a[4] * y + a[5] * z + b[1]);
            let dz = s.pz[k] - (a[6] * x + a[7] * y + a[8] * z + b[2]);
            let nrm = norm3(dx, dy, dz);
            let c = scale * wt / nrm.max(1e-30);
            let (gx, gy, gz) = (c * dx, c * dy, c * dz);
            s.gx[k] += gx;
            s.gy[k] += gy;
            s.gz[k] += gz;
            let vals = [
                wt * nrm,
                gx * x,
                gx * y,
                gx * z,
                gy * x,
                gy * y,
                gy * z,
                gz * x,
                gz * y,
                gz * z,
                gx,
                gy,
                gz,
            ];
            for (r, val) in acc.iter_mut().zip(vals) {
                r[0] += val;
            }
            k += 1;
        }
        let sum = |r: &[f32; LANES]| r.iter().map(|&x| x as f64).sum::<f64>();
        out.loss += sum(&acc[0]);
        for d in 0..9 {
            out.ga[d] += sum(&acc[1 + d]);
        }
        for d in 0..3 {
            out.gb[d] += sum(&acc[10 + d]);
        }
        start = end;
    }
    out.loss *= scale as f64;
    out
}

/// One frame: camera points from log-depth, every observation, the log-depth gradient (and Adam
/// step when `step` is given; otherwise the gradient is written into `grad_out`).
#[allow(clippy::too_many_arguments)]
fn frame_pass(
    store: &Store,
    fv: &mut FrameVars,
    focal: f64,
    jobs: &[ObsJob],
    s: &mut Scratch,
    scale: f32,
    step: Option<AdamStep>,
    grad_out: Option<&mut Vec<f32>>,
) -> FrameOut {
    let (h, w) = (store.h, store.w);
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let inv_f = (1.0 / focal) as f32;
    for r in 0..h {
        let ry = ((r as f64 - cy) as f32) * inv_f;
        for c in 0..w {
            let k = r * w + c;
            let d = fv.logd[k].exp();
            let rx = ((c as f64 - cx) as f32) * inv_f;
            s.px[k] = d * rx;
            s.py[k] = d * ry;
            s.pz[k] = d;
        }
    }
    s.gx.fill(0.0);
    s.gy.fill(0.0);
    s.gz.fill(0.0);
    let obs = jobs.iter().map(|j| accumulate(store, j, s, scale)).collect();
    let mut focal_sum = 0f64;
    let mut grads = grad_out;
    for r in 0..h {
        let mut fs = 0f32;
        for c in 0..w {
            let k = r * w + c;
            fs += s.gx[k] * s.px[k] + s.gy[k] * s.py[k];
            let g = s.gx[k] * s.px[k] + s.gy[k] * s.py[k] + s.gz[k] * s.pz[k];
            if let Some(st) = step {
                let m = BETA1 as f32 * fv.m[k] + (1.0 - BETA1 as f32) * g;
                let v = BETA2 as f32 * fv.v[k] + (1.0 - BETA2 as f32) * g * g;
                fv.m[k] = m;
                fv.v[k] = v;
                let denom = (v.sqrt() / (st.bc2.sqrt() as f32)) + EPS as f32;
                fv.logd[k] -= (st.lr / st.bc1) as f32 * m / denom;
            }
            if let Some(go) = grads.as_deref_mut() {
                go[k] = g;
            }
        }
        focal_sum += fs as f64;
    }
    FrameOut { obs, focal_sum }
}

/// Loss and gradient of the small parameters; runs the frame passes (with Adam steps on log-depth
/// when `step` is Some). `depth_grads`, when given, receives the log-depth gradients.
pub(crate) fn evaluate(
    store: &Store,
    opts: &AlignOptions,
    p: &mut Params,
    step: Option<(f64, usize)>,
    mut depth_grads: Option<&mut Vec<Vec<f32>>>,
) -> (f64, Vec<f64>) {
    let (n, ne) = (p.n, p.e);
    let hw = store.h * store.w;
    let frames: Vec<(Mat3, [f64; 3])> = (0..n).map(|f| p.frame_pose(f)).collect();
    let edges: Vec<(f64, Mat3, [f64; 3])> = (0..ne).map(|k| p.edge_pose(k, opts.base_scale)).collect();
    // observations per frame, in edge order (view i before view j)
    let mut jobs: Vec<Vec<ObsJob>> = vec![Vec::new(); n];
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let (sig, re, te) = edges[k];
        for (view, f) in [(2 * k, i), (2 * k + 1, j)] {
            let (rn, tn) = frames[f];
            let rnt = transpose(&rn);
            let am = mat_mul(&rnt, &re);
            let c = [sig * te[0] - tn[0], sig * te[1] - tn[1], sig * te[2] - tn[2]];
            let bv = mat_vec(&rnt, c);
            let mut a = [0f32; 9];
            for r in 0..3 {
                for q in 0..3 {
                    a[3 * r + q] = (sig * am[r][q]) as f32;
                }
            }
            jobs[f].push(ObsJob {
                view,
                a,
                b: [bv[0] as f32, bv[1] as f32, bv[2] as f32],
            });
        }
    }
    let scale = (1.0 / (ne as f64 * hw as f64)) as f32;
    let adam = step.map(|(lr, t)| AdamStep {
        lr,
        bc1: 1.0 - BETA1.powi(t as i32),
        bc2: 1.0 - BETA2.powi(t as i32),
    });
    let focals: Vec<f64> = (0..n).map(|f| p.focal(f)).collect();

    // split frames into contiguous blocks balanced by observation count
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism().map(|v| v.get()).unwrap_or(1)
    } else {
        opts.threads
    }
    .clamp(1, n);
    let total: usize = jobs.iter().map(|j| j.len()).sum();
    let mut bounds = vec![0usize];
    let mut acc = 0;
    for (f, j) in jobs.iter().enumerate() {
        acc += j.len();
        if bounds.len() < threads && acc * threads >= total * bounds.len() && f + 1 < n {
            bounds.push(f + 1);
        }
    }
    bounds.push(n);
    let mut outs: Vec<Option<FrameOut>> = (0..n).map(|_| None).collect();
    {
        let mut fv_rest: &mut [FrameVars] = &mut p.frames;
        let mut out_rest: &mut [Option<FrameOut>] = &mut outs;
        let mut grad_rest: Option<&mut [Vec<f32>]> = depth_grads.as_deref_mut().map(|g| g.as_mut_slice());
        let jobs = &jobs;
        let focals = &focals;
        std::thread::scope(|sc| {
            for t in 0..bounds.len() - 1 {
                let (lo, hi) = (bounds[t], bounds[t + 1]);
                let (fv, fr) = std::mem::take(&mut fv_rest).split_at_mut(hi - lo);
                fv_rest = fr;
                let (oc, or) = std::mem::take(&mut out_rest).split_at_mut(hi - lo);
                out_rest = or;
                let gchunk = match grad_rest.take() {
                    Some(g) => {
                        let (a, b) = g.split_at_mut(hi - lo);
                        grad_rest = Some(b);
                        Some(a)
                    }
                    None => None,
                };
                let work = move || {
                    let mut s = Scratch::new(hw);
                    let mut gchunk = gchunk;
                    for (idx, f) in (lo..hi).enumerate() {
                        let go = gchunk.as_deref_mut().map(|g| &mut g[idx]);
                        oc[idx] = Some(frame_pass(
                            store,
                            &mut fv[idx],
                            focals[f],
                            &jobs[f],
                            &mut s,
                            scale,
                            adam,
                            go,
                        ));
                    }
                };
                if t + 2 == bounds.len() {
                    work();
                } else {
                    sc.spawn(work);
                }
            }
        });
    }
    let outs: Vec<FrameOut> = outs.into_iter().map(|o| o.expect("every frame ran")).collect();

    // assemble the small-parameter gradient (serial, fixed order)
    let mut grad = vec![0.0; p.small.len()];
    let mut g_rn = vec![[[0.0; 3]; 3]; n];
    let mut g_tn = vec![[0.0; 3]; n];
    let mut g_re = vec![[[0.0; 3]; 3]; ne];
    let mut g_te = vec![[0.0; 3]; ne];
    let mut g_sig = vec![0.0; ne];
    let mut loss = 0.0;
    let mut cursor = vec![0usize; n];
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let (sig, re, te) = edges[k];
        for f in [i, j] {
            let o = outs[f].obs[cursor[f]];
            cursor[f] += 1;
            loss += o.loss;
            let (rn, tn) = frames[f];
            // M = dL/dA = −Σ g xᵀ, m = dL/db = −Σ g
            let mut mm = [[0.0; 3]; 3];
            for r in 0..3 {
                for q in 0..3 {
                    mm[r][q] = -o.ga[3 * r + q];
                }
            }
            let mv = [-o.gb[0], -o.gb[1], -o.gb[2]];
            let c = [sig * te[0] - tn[0], sig * te[1] - tn[1], sig * te[2] - tn[2]];
            let rn_m = mat_mul(&rn, &mm);
            let re_mt = mat_mul(&re, &transpose(&mm));
            let rnt_re = mat_mul(&transpose(&rn), &re);
            let rn_mv = mat_vec(&rn, mv);
            let rnt_te = mat_vec(&transpose(&rn), te);
            for r in 0..3 {
                for q in 0..3 {
                    g_re[k][r][q] += sig * rn_m[r][q];
                    g_rn[f][r][q] += sig * re_mt[r][q] + c[r] * mv[q];
                    g_sig[k] += mm[r][q] * rnt_re[r][q];
                }
                g_sig[k] += mv[r] * rnt_te[r];
                g_te[k][r] += sig * rn_mv[r];
                g_tn[f][r] -= rn_mv[r];
            }
        }
    }
    // temporal smoothness: Σ_n ‖R_rel − I‖_F + λ_t ‖t_rel‖, (R_rel, t_rel) = c2w_n⁻¹ c2w_{n+1}
    if opts.temporal_smoothing != 0.0 {
        let ws = opts.temporal_smoothing;
        for f in 0..n - 1 {
            let (ra, ta) = frames[f];
            let (rb, tb) = frames[f + 1];
            let rel = mat_mul(&transpose(&ra), &rb);
            let d = [tb[0] - ta[0], tb[1] - ta[1], tb[2] - ta[2]];
            let trel = mat_vec(&transpose(&ra), d);
            let mut diff = rel;
            for (q, row) in diff.iter_mut().enumerate() {
                row[q] -= 1.0;
            }
            let fro = diff.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            let tn = (trel[0] * trel[0] + trel[1] * trel[1] + trel[2] * trel[2]).sqrt();
            loss += ws * (fro + opts.translation_weight * tn);
            let mut gr = [[0.0; 3]; 3];
            if fro > 0.0 {
                for r in 0..3 {
                    for q in 0..3 {
                        gr[r][q] = ws * diff[r][q] / fro;
                    }
                }
            }
            let gt = if tn > 0.0 {
                let c = ws * opts.translation_weight / tn;
                [c * trel[0], c * trel[1], c * trel[2]]
            } else {
                [0.0; 3]
            };
            let ra_g = mat_mul(&ra, &gr);
            let rb_gt = mat_mul(&rb, &transpose(&gr));
            let ra_gt = mat_vec(&ra, gt);
            for r in 0..3 {
                for q in 0..3 {
                    g_rn[f + 1][r][q] += ra_g[r][q];
                    g_rn[f][r][q] += rb_gt[r][q] + d[r] * gt[q];
                }
                g_tn[f + 1][r] += ra_gt[r];
                g_tn[f][r] -= ra_gt[r];
            }
        }
    }
    for f in 0..n {
        let o = 7 * f;
        let q = [p.small[o], p.small[o + 1], p.small[o + 2], p.small[o + 3]];
        grad[o..o + 4].copy_from_slice(&quat_grad(q, &g_rn[f]));
        for d in 0..3 {
            grad[o + 4 + d] = g_tn[f][d] * p.small[o + 4 + d].abs().exp();
        }
    }
    let mean_gs: f64 = (0..ne).map(|k| g_sig[k] * edges[k].0).sum::<f64>() / ne as f64;
    for k in 0..ne {
        let o = 7 * n + 8 * k;
        let q = [p.small[o], p.small[o + 1], p.small[o + 2], p.small[o + 3]];
        grad[o..o + 4].copy_from_slice(&quat_grad(q, &g_re[k]));
        for d in 0..3 {
            grad[o + 4 + d] = g_te[k][d] * p.small[o + 4 + d].abs().exp();
        }
        grad[o + 7] = g_sig[k] * edges[k].0 - mean_gs;
    }
    for (f, out) in outs.iter().enumerate() {
        grad[p.focal_idx(f)] += -out.focal_sum / 20.0;
    }
    (loss, grad)
}

/// Runs init_from_pts3d and (unless fast mode) the Adam loop; reads out the result.
pub(crate) fn optimize(store: &Store, opts: &AlignOptions, init: Init) -> Result<Alignment> {
    let mut p = init_params(store, opts, &init)?;
    let iters = if opts.fast_init_only { 0 } else { opts.iters };
    let mut m = vec![0.0; p.small.len()];
    let mut v = vec![0.0; p.small.len()];
    let mut history = Vec::with_capacity(iters);
    let mut init_loss = f64::NAN;
    if iters == 0 {
        init_loss = evaluate(store, opts, &mut p, None, None).0;
    }
    for it in 0..iters {
        let t = it as f64 / iters as f64;
        let lr = opts.schedule.lr(t, opts.lr, opts.lr_min);
        let step = it + 1;
        let (loss, grad) = evaluate(store, opts, &mut p, Some((lr, step)), None);
        if it == 0 {
            init_loss = loss;
        }
        if !loss.is_finite() {
            return Err(input(
                "alignment",
                format!("the loss became non-finite at iteration {it}"),
            ));
        }
        history.push(loss);
        let bc1 = 1.0 - BETA1.powi(step as i32);
        let bc2 = 1.0 - BETA2.powi(step as i32);
        for k in 0..p.small.len() {
            let g = grad[k];
            m[k] = BETA1 * m[k] + (1.0 - BETA1) * g;
            v[k] = BETA2 * v[k] + (1.0 - BETA2) * g * g;
            let denom = v[k].sqrt() / bc2.sqrt() + EPS;
            p.small[k] -= lr / bc1 * m[k] / denom;
        }
    }
    let n = p.n;
    let (h, w) = (store.h, store.w);
    Ok(Alignment {
        h,
        w,
        poses_c2w: (0..n).map(|f| p.c2w(f)).collect(),
        focals: (0..n).map(|f| p.focal(f)).collect(),
        principal_points: vec![(w as f64 / 2.0, h as f64 / 2.0); n],
        depths: p
            .frames
            .iter()
            .map(|fv| fv.logd.iter().map(|l| l.exp()).collect())
            .collect(),
        conf: store.im_conf.clone(),
        edges: store.edges.clone(),
        pair_poses: (0..p.e)
            .map(|k| {
                let (s, r, t) = p.edge_pose(k, opts.base_scale);
                Sim3 {
                    s,
                    r,
                    t: [s * t[0], s * t[1], s * t[2]],
                }
            })
            .collect(),
        loss_history: history,
        init_loss,
        mst_edges: init.mst_edges,
        pnp_frames: init.pnp_frames,
        pnp_failed: init.pnp_failed,
        min_conf_thr: opts.min_conf_thr,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Analytic gradient of the small parameters and of log-depth against central differences.
    #[test]
    fn gradients_match_finite_differences() {
        let (h, w, n) = (4usize, 5usize, 3usize);
        let mut rng = super::super::SplitMix(7);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut store = Store {
            n_frames: n,
            h,
            w,
            edges: vec![(0, 1), (1, 0), (1, 2), (2, 1), (0, 2)],
            views: Vec::new(),
            score: vec![1.0; 5],
            im_conf: vec![vec![2.0; h * w]; n],
        };
        for _ in 0..2 * store.edges.len() {
            let mut v = super::super::View {
                xs: vec![],
                ys: vec![],
                zs: vec![],
                wt: vec![],
            };
            for _ in 0..h * w {
                v.xs.push((u() - 0.5) as f32);
                v.ys.push((u() - 0.5) as f32);
                v.zs.push((1.0 + u()) as f32);
                v.wt.push((0.5 + u()) as f32);
            }
            store.views.push(v);
        }
        for shared in [false, true] {
            let opts = AlignOptions {
                shared_focal: shared,
                temporal_smoothing: 0.3,
                translation_weight: 0.7,
                threads: 2,
                ..Default::default()
            };
            let ne = store.edges.len();
            let mut small = vec![0.0; 7 * n + 8 * ne + if shared { 1 } else { n }];
            for x in small.iter_mut() {
                *x = u() - 0.5;
            }
            let fo = 7 * n + 8 * ne;
            for x in small[fo..].iter_mut() {
                *x = 20.0 * (5.0 + u()).ln();
            }
            let frames = (0..n)
                .map(|_| FrameVars {
                    logd: (0..h * w).map(|_| (u() - 0.5) as f32).collect(),
                    m: vec![0.0; h * w],
                    v: vec![0.0; h * w],
                })
                .collect();
            let mut p = Params {
                small,
                frames,
                n,
                e: ne,
                shared_focal: shared,
            };
            let mut dg = vec![vec![0f32; h * w]; n];
            let (_, g) = evaluate(&store, &opts, &mut p, None, Some(&mut dg));
            let eps = 3e-3;
            let mut worst = 0f64;
            for k in 0..p.small.len() {
                let x0 = p.small[k];
                p.small[k] = x0 + eps;
                let lp = evaluate(&store, &opts, &mut p, None, None).0;
                p.small[k] = x0 - eps;
                let lm = evaluate(&store, &opts, &mut p, None, None).0;
                p.small[k] = x0;
                let fd = (lp - lm) / (2.0 * eps);
                let err = (fd - g[k]).abs() / (1e-3 + fd.abs().max(g[k].abs()));
                worst = worst.max(err);
                assert!(err < 2e-2, "param {k}: analytic {} vs fd {fd}", g[k]);
            }
            for f in 0..n {
                for k in [0usize, 7, h * w - 1] {
                    let x0 = p.frames[f].logd[k];
                    let e32 = 1e-2f32;
                    p.frames[f].logd[k] = x0 + e32;
                    let lp = evaluate(&store, &opts, &mut p, None, None).0;
                    p.frames[f].logd[k] = x0 - e32;
                    let lm = evaluate(&store, &opts, &mut p, None, None).0;
                    p.frames[f].logd[k] = x0;
                    let fd = (lp - lm) / (2.0 * e32 as f64);
                    let an = dg[f][k] as f64;
                    assert!(
                        (fd - an).abs() < 2e-2 * fd.abs().max(an.abs()) + 1e-5,
                        "logd {f},{k}: {an} vs {fd}"
                    );
                }
            }
            eprintln!("shared={shared}: worst relative gradient error {worst:.2e}");
        }
    }
}
