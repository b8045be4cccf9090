//! Closed-form geometry for the alignment (f64 throughout): weighted Umeyama / scaled Procrustes
//! (roma `rigid_points_registration`), the Weiszfeld focal estimate (DUSt3R
//! `estimate_focal_knowing_depth`), PnP-RANSAC (DLT-6 hypotheses + Gauss-Newton refinement on the
//! inliers, standing in for OpenCV's SQPnP RANSAC), and rotation/quaternion helpers.

use huprior3r_core::Rng;
use nalgebra::{DMatrix, Matrix3, Matrix6, Vector3, Vector6};

/// A row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];
/// A 3-vector.
pub type Vec3 = [f64; 3];

/// A similarity: `y = s·R·x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    /// Scale.
    pub s: f64,
    /// Rotation.
    pub r: Mat3,
    /// Translation.
    pub t: Vec3,
}

impl Sim3 {
    /// Scale 1, no rotation, no translation.
    pub fn identity() -> Self {
        Sim3 {
            s: 1.0,
            r: IDENTITY,
            t: [0.0; 3],
        }
    }
    /// `s·R·x + t`.
    pub fn apply(&self, x: Vec3) -> Vec3 {
        let y = mat_vec(&self.r, x);
        [
            self.s * y[0] + self.t[0],
            self.s * y[1] + self.t[1],
            self.s * y[2] + self.t[2],
        ]
    }
}

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// `m·x`.
pub fn mat_vec(m: &Mat3, x: Vec3) -> Vec3 {
    [
        m[0][0] * x[0] + m[0][1] * x[1] + m[0][2] * x[2],
        m[1][0] * x[0] + m[1][1] * x[1] + m[1][2] * x[2],
        m[2][0] * x[0] + m[2][1] * x[1] + m[2][2] * x[2],
    ]
}

/// `a·b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// `aᵀ`.
pub fn transpose(a: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[j][i];
        }
    }
    c
}

fn to_na(m: &Mat3) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

fn from_na(m: &Matrix3<f64>) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = m[(i, j)];
        }
    }
    r
}

/// Rotation matrix of the normalised quaternion `q = (x, y, z, w)` (roma's XYZW order).
pub fn quat_to_rot(q: [f64; 4]) -> Mat3 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Gradient with respect to the raw (unnormalised) quaternion `q` of a loss whose gradient with
/// respect to `R = quat_to_rot(q)` is `g`.
pub fn quat_grad(q: [f64; 4], g: &Mat3) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    let dx = [[0.0, y, z], [y, -2.0 * x, -w], [z, w, -2.0 * x]];
    let dy = [[-2.0 * y, x, w], [x, 0.0, z], [-w, z, -2.0 * y]];
    let dz = [[-2.0 * z, -w, x], [w, -2.0 * z, y], [x, y, 0.0]];
    let dw = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]];
    let dot = |d: &Mat3| -> f64 {
        let mut s = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                s += 2.0 * d[i][j] * g[i][j];
            }
        }
        s
    };
    let gh = [dot(&dx), dot(&dy), dot(&dz), dot(&dw)];
    let qh = [x, y, z, w];
    let proj: f64 = (0..4).map(|k| gh[k] * qh[k]).sum();
    [
        (gh[0] - qh[0] * proj) / n,
        (gh[1] - qh[1] * proj) / n,
        (gh[2] - qh[2] * proj) / n,
        (gh[3] - qh[3] * proj) / n,
    ]
}

/// Unit quaternion `(x, y, z, w)` of a rotation matrix, with `w ≥ 0` (Shepperd's method).
pub fn rot_to_quat(m: &Mat3) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
            0.25 * s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[2][1] - m[1][2]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
            (m[0][2] - m[2][0]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
            (m[1][0] - m[0][1]) / s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sgn = if q[3] < 0.0 { -1.0 } else { 1.0 };
    [sgn * q[0] / n, sgn * q[1] / n, sgn * q[2] / n, sgn * q[3] / n]
}

/// The rotation closest to `m` (SVD, determinant fixed to +1).
pub fn nearest_rotation(m: &Mat3) -> Mat3 {
    let svd = to_na(m).svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * vt).determinant().signum();
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    from_na(&(u * s * vt))
}

/// Rotation angle of `R_a^T R_b` in radians.
pub fn rotation_angle(a: &Mat3, b: &Mat3) -> f64 {
    let r = mat_mul(&transpose(a), b);
    let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos()
}

/// Weighted Umeyama with scale: the `(s, R, t)` minimising `Σ w‖s R x + t − y‖²`
/// (roma `rigid_points_registration(x, y, weights, compute_scaling=True)`). Points are
/// `[x, y, z]` triples; `w = None` weighs all equally. Returns `None` for an empty or
/// degenerate (zero-spread or zero-weight) set.
pub fn umeyama<P: Fn(usize) -> (Vec3, Vec3, f64)>(n: usize, pt: P) -> Option<Sim3> {
    let mut sw = 0.0;
    let (mut mx, mut my) = ([0.0; 3], [0.0; 3]);
    for k in 0..n {
        let (x, y, w) = pt(k);
        sw += w;
        for d in 0..3 {
            mx[d] += w * x[d];
            my[d] += w * y[d];
        }
    }
    if !(sw > 0.0) || !sw.is_finite() {
        return None;
    }
    for d in 0..3 {
        mx[d] /= sw;
        my[d] /= sw;
    }
    let mut cov = [[0.0; 3]; 3];
    let mut var = 0.0;
    for k in 0..n {
        let (x, y, w) = pt(k);
        let xc = [x[0] - mx[0], x[1] - mx[1], x[2] - mx[2]];
        let yc = [y[0] - my[0], y[1] - my[1], y[2] - my[2]];
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += w * yc[i] * xc[j];
            }
        }
        var += w * (xc[0] * xc[0] + xc[1] * xc[1] + xc[2] * xc[2]);
    }
    if !(var > 0.0) {
        return None;
    }
    let svd = to_na(&cov).svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let sdiag = Vector3::new(1.0, 1.0, d);
    let r = u * Matrix3::from_diagonal(&sdiag) * vt;
    let s = (svd.singular_values.component_mul(&sdiag)).sum() / var;
    let r = from_na(&r);
    let rm = mat_vec(&r, mx);
    Some(Sim3 {
        s,
        r,
        t: [my[0] - s * rm[0], my[1] - s * rm[1], my[2] - s * rm[2]],
    })
}

/// Weiszfeld focal estimate (DUSt3R `estimate_focal_knowing_depth`, `focal_mode='weiszfeld'`):
/// pixels `(u − cx, v − cy)` on the integer grid of a `h × w` map with `pp = (cx, cy)`, ray slopes
/// `(x/z, y/z)` (non-finite → 0); L2 closed form then 10 IRLS iterations with weights
/// `1 / max(‖p − f r‖, 1e-8)`. `pts` is row-major `[h·w]` camera-frame points. No clipping
/// (upstream's defaults are 0..∞).
pub fn weiszfeld_focal(pts: &[[f32; 3]], h: usize, w: usize, pp: (f64, f64)) -> f64 {
    let n = (h * w).min(pts.len());
    let ray = |k: usize| -> (f64, f64, f64, f64) {
        let p = pts[k];
        let z = p[2] as f64;
        let fin = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (rx, ry) = (fin(p[0] as f64 / z), fin(p[1] as f64 / z));
        let (px, py) = ((k % w) as f64 - pp.0, (k / w) as f64 - pp.1);
        (rx, ry, px, py)
    };
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..n {
        let (rx, ry, px, py) = ray(k);
        num += rx * px + ry * py;
        den += rx * rx + ry * ry;
    }
    let mut f = num / den;
    for _ in 0..10 {
        let (mut num, mut den) = (0.0, 0.0);
        for k in 0..n {
            let (rx, ry, px, py) = ray(k);
            let dis = ((px - f * rx).powi(2) + (py - f * ry).powi(2)).sqrt();
            let wt = 1.0 / dis.max(1e-8);
            num += wt * (rx * px + ry * py);
            den += wt * (rx * rx + ry * ry);
        }
        f = num / den;
    }
    f
}

/// A world-to-camera pose `x_c = R x_w + t`.
#[derive(Clone, Copy, Debug)]
pub struct W2c {
    /// Rotation world → camera.
    pub r: Mat3,
    /// Translation (the world origin in camera coordinates).
    pub t: Vec3,
}

impl W2c {
    /// The camera-to-world 4×4 of this pose.
    pub fn c2w(&self) -> [[f64; 4]; 4] {
        let rt = transpose(&self.r);
        let c = mat_vec(&rt, self.t);
        [
            [rt[0][0], rt[0][1], rt[0][2], -c[0]],
            [rt[1][0], rt[1][1], rt[1][2], -c[1]],
            [rt[2][0], rt[2][1], rt[2][2], -c[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Pinhole intrinsics with square pixels.
#[derive(Clone, Copy, Debug)]
pub struct Pinhole {
    /// Focal length, in pixels.
    pub f: f64,
    /// Principal point x, in pixels.
    pub cx: f64,
    /// Principal point y, in pixels.
    pub cy: f64,
}

fn reproj_err(p: &W2c, k: &Pinhole, x: Vec3, uv: [f64; 2]) -> f64 {
    let c = mat_vec(&p.r, x);
    let c = [c[0] + p.t[0], c[1] + p.t[1], c[2] + p.t[2]];
    if c[2] <= 0.0 {
        return f64::INFINITY;
    }
    let u = k.f * c[0] / c[2] + k.cx;
    let v = k.f * c[1] / c[2] + k.cy;
    ((u - uv[0]).powi(2) + (v - uv[1]).powi(2)).sqrt()
}

/// DLT from ≥ 6 correspondences in normalised image coordinates.
fn dlt(world: &[Vec3], uv: &[[f64; 2]], idx: &[usize], k: &Pinhole) -> Option<W2c> {
    let n = idx.len();
    if n < 6 {
        return None;
    }
    // normalise the world points for conditioning
    let mut c = [0.0; 3];
    for &i in idx {
        for d in 0..3 {
            c[d] += world[i][d] / n as f64;
        }
    }
    let mut sc = 0.0;
    for &i in idx {
        sc += ((world[i][0] - c[0]).powi(2) + (world[i][1] - c[1]).powi(2) + (world[i][2] - c[2]).powi(2)).sqrt();
    }
    sc /= n as f64;
    if !(sc > 0.0) {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(2 * n, 12);
    for (r, &i) in idx.iter().enumerate() {
        let x = [
            (world[i][0] - c[0]) / sc,
            (world[i][1] - c[1]) / sc,
            (world[i][2] - c[2]) / sc,
            1.0,
        ];
        let (u, v) = ((uv[i][0] - k.cx) / k.f, (uv[i][1] - k.cy) / k.f);
        for j in 0..4 {
            a[(2 * r, j)] = x[j];
            a[(2 * r, 8 + j)] = -u * x[j];
            a[(2 * r + 1, 4 + j)] = x[j];
            a[(2 * r + 1, 8 + j)] = -v * x[j];
        }
    }
    let ata = a.transpose() * &a;
    let eig = ata.symmetric_eigen();
    let (mut best, mut bv) = (0, f64::INFINITY);
    for (j, &e) in eig.eigenvalues.iter().enumerate() {
        if e < bv {
            bv = e;
            best = j;
        }
    }
    let p = eig.eigenvectors.column(best);
    let mut m = Matrix3::from_fn(|i, j| p[4 * i + j]);
    let mut p4 = Vector3::new(p[3], p[7], p[11]);
    if m.determinant() < 0.0 {
        m = -m;
        p4 = -p4;
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let lam = svd.singular_values.mean();
    if !(lam > 0.0) {
        return None;
    }
    let r = u * vt;
    let t = p4 / lam;
    // undo the normalisation: x_c = R (x − c)/sc + t  ⇒ scale by sc: R x + (sc t − R c)
    let rc = r * Vector3::new(c[0], c[1], c[2]);
    let t = t * sc - rc;
    Some(W2c {
        r: from_na(&r),
        t: [t[0], t[1], t[2]],
    })
}

/// Gauss-Newton / Levenberg-Marquardt refinement of the reprojection error over `idx`.
fn refine(mut pose: W2c, world: &[Vec3], uv: &[[f64; 2]], idx: &[usize], k: &Pinhole, iters: usize) -> W2c {
    let mut lambda = 1e-3;
    let cost = |p: &W2c| -> f64 {
        idx.iter()
            .map(|&i| {
                let e = reproj_err(p, k, world[i], uv[i]);
                if e.is_finite() {
                    e * e
                } else {
                    1e12
                }
            })
            .sum()
    };
    let mut c0 = cost(&pose);
    for _ in 0..iters {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for &i in idx {
            let rx = mat_vec(&pose.r, world[i]);
            let xc = [rx[0] + pose.t[0], rx[1] + pose.t[1], rx[2] + pose.t[2]];
            if xc[2] <= 1e-12 {
                continue;
            }
            let iz = 1.0 / xc[2];
            let u = k.f * xc[0] * iz + k.cx;
            let v = k.f * xc[1] * iz + k.cy;
            let e = [u - uv[i][0], v - uv[i][1]];
            // d(u,v)/d xc
            let ju = [k.f * iz, 0.0, -k.f * xc[0] * iz * iz];
            let jv = [0.0, k.f * iz, -k.f * xc[1] * iz * iz];
            // x_c' = dR (R x + t) + dt ≈ x_c + ω × x_c + dt: d x_c / d ω = −[x_c]×, d x_c / d t = I
            let skew = |j: [f64; 3]| -> [f64; 6] {
                let (x, y, z) = (xc[0], xc[1], xc[2]);
                let a = [-(j[1] * z - j[2] * y), -(-j[0] * z + j[2] * x), -(j[0] * y - j[1] * x)];
                [a[0], a[1], a[2], j[0], j[1], j[2]]
            };
            for (jr, er) in [(skew(ju), e[0]), (skew(jv), e[1])] {
                let jv6 = Vector6::from_row_slice(&jr);
                h += jv6 * jv6.transpose();
                g += jv6 * er;
            }
        }
        let mut hd = h;
        for d in 0..6 {
            hd[(d, d)] += lambda * h[(d, d)].max(1e-9);
        }
        let Some(delta) = hd.lu().solve(&(-g)) else { break };
        let w = [delta[0], delta[1], delta[2]];
        let th = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        let dr = if th > 0.0 {
            let ax = Vector3::new(w[0] / th, w[1] / th, w[2] / th);
            from_na(nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(ax), th).matrix())
        } else {
            IDENTITY
        };
        let cand = W2c {
            r: mat_mul(&dr, &pose.r),
            t: {
                let t = mat_vec(&dr, pose.t);
                [t[0] + delta[3], t[1] + delta[4], t[2] + delta[5]]
            },
        };
        let c1 = cost(&cand);
        if c1 < c0 {
            pose = cand;
            let rel = (c0 - c1) / c0.max(1e-300);
            c0 = c1;
            lambda = (lambda * 0.3).max(1e-9);
            if rel < 1e-12 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    pose
}

/// PnP-RANSAC: the world-to-camera pose that best explains `uv ≈ K (R X + t)`. Each of `iters`
/// hypotheses is a DLT on 6 random correspondences; each new best (most inliers, reprojection
/// error ≤ `thresh` px) is locally optimised — Levenberg-Marquardt on its inliers, re-scored,
/// repeated while the inlier count grows (LO-RANSAC).
/// Returns the pose and its inlier count, or `None` with fewer than 6 points or no inlier.
pub fn pnp_ransac(
    world: &[Vec3],
    uv: &[[f64; 2]],
    k: &Pinhole,
    iters: usize,
    thresh: f64,
    seed: u64,
) -> Option<(W2c, usize)> {
    let n = world.len().min(uv.len());
    if n < 6 {
        return None;
    }
    let mut rng = Rng::new(seed);
    let mut best: Option<(W2c, usize)> = None;
    let count = |p: &W2c| (0..n).filter(|&i| reproj_err(p, k, world[i], uv[i]) <= thresh).count();
    let local_opt = |mut p: W2c, mut c: usize| -> (W2c, usize) {
        for _ in 0..5 {
            let inl: Vec<usize> = (0..n)
                .filter(|&i| reproj_err(&p, k, world[i], uv[i]) <= thresh)
                .collect();
            if inl.len() < 6 {
                break;
            }
            let p2 = refine(p, world, uv, &inl, k, 30);
            let c2 = count(&p2);
            if c2 < c {
                break;
            }
            let grew = c2 > c;
            p = p2;
            c = c2;
            if !grew {
                break;
            }
        }
        (p, c)
    };
    for _ in 0..iters.max(1) {
        let mut sample = Vec::with_capacity(6);
        let mut guard = 0;
        while sample.len() < 6 && guard < 1000 {
            let s = rng.below(n);
            if !sample.contains(&s) {
                sample.push(s);
            }
            guard += 1;
        }
        let Some(p) = dlt(world, uv, &sample, k) else { continue };
        let c = count(&p);
        if best.as_ref().is_none_or(|b| c > b.1) {
            // local optimisation of each new best: refine on its inliers until the count stops growing
            best = Some(local_opt(p, c));
        }
    }
    let (p, c) = best?;
    if c == 0 {
        return None;
    }
    Some((p, c))
}
