//! Camera-pose metrics exactly as evo defines them (docs/pipeline.md §5.2): timestamp association
//! (`sync.associate_trajectories`), Umeyama Sim(3)/SE(3) alignment on positions, APE translation
//! (ATE) and RPE with Δ = 1 frame over all consecutive pairs (RTE in metres, RRE in degrees).

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::{Error, Result};

/// A trajectory of camera-to-world poses with timestamps (seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Timestamps, seconds (or frame indices).
    pub stamps: Vec<f64>,
    /// Camera-to-world poses.
    pub poses: Vec<Matrix4<f64>>,
}

fn err(msg: impl Into<String>) -> Error {
    Error::Eval(msg.into())
}

/// Build a 4×4 pose from a rotation and a translation.
pub fn pose(r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    m
}

/// The rotation block of a 4×4 pose.
pub fn rot(m: &Matrix4<f64>) -> Matrix3<f64> {
    m.fixed_view::<3, 3>(0, 0).into_owned()
}

/// The translation column of a 4×4 pose.
pub fn trans(m: &Matrix4<f64>) -> Vector3<f64> {
    m.fixed_view::<3, 1>(0, 3).into_owned()
}

/// The exact SE(3) inverse [Rᵀ | −Rᵀt] (evo `lie.se3_inverse`).
pub fn se3_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rt = rot(m).transpose();
    pose(&rt, &(-(rt * trans(m))))
}

/// a⁻¹·b (evo `lie.relative_se3`).
pub fn relative_se3(a: &Matrix4<f64>, b: &Matrix4<f64>) -> Matrix4<f64> {
    se3_inverse(a) * b
}

/// The rotation angle of a rotation matrix in radians, as scipy's `Rotation.from_matrix(r)
/// .as_rotvec()` norm (evo `so3_log_angle`): matrix → unit quaternion, angle = 2·atan2(‖v‖, |w|).
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    let q = quat_from_matrix(r);
    let v = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    2.0 * v.atan2(q[3].abs())
}

/// scipy's `from_matrix` quaternion (x, y, z, w), normalised: the largest of the four
/// candidate diagonals decides the branch.
pub fn quat_from_matrix(m: &Matrix3<f64>) -> [f64; 4] {
    let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let d = [m[(0, 0)], m[(1, 1)], m[(2, 2)], tr];
    let mut c = 0;
    for i in 1..4 {
        if d[i] > d[c] {
            c = i;
        }
    }
    let mut q = [0.0; 4];
    if c == 3 {
        q[0] = m[(2, 1)] - m[(1, 2)];
        q[1] = m[(0, 2)] - m[(2, 0)];
        q[2] = m[(1, 0)] - m[(0, 1)];
        q[3] = 1.0 + tr;
    } else {
        let i = c;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - tr + 2.0 * m[(i, i)];
        q[j] = m[(j, i)] + m[(i, j)];
        q[k] = m[(k, i)] + m[(i, k)];
        q[3] = m[(k, j)] - m[(j, k)];
    }
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }
    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
    /// The camera centres.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(trans).collect()
    }
    /// Keep the poses at `ids` (in that order).
    pub fn reduce_to_ids(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps: ids.iter().map(|&i| self.stamps[i]).collect(),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }
    /// Poses [start, end) by index (clamped), then every `stride`-th, then at most `max` of them.
    pub fn slice(&self, start: usize, end: usize, stride: usize, max: Option<usize>) -> Trajectory {
        let end = end.min(self.len());
        let mut ids: Vec<usize> = (start.min(end)..end).step_by(stride.max(1)).collect();
        if let Some(m) = max {
            ids.truncate(m);
        }
        self.reduce_to_ids(&ids)
    }

    /// evo `PoseTrajectory3D.scale(s)`: scale the translations only.
    pub fn scale(&mut self, s: f64) {
        for p in &mut self.poses {
            let t = trans(p) * s;
            p.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        }
    }
    /// Left-multiply every pose by `t`.
    pub fn transform(&mut self, t: &Matrix4<f64>) {
        for p in &mut self.poses {
            *p = t * *p;
        }
    }
}

/// Parse a TUM trajectory (`timestamp tx ty tz qx qy qz qw` per line, `#` comments, blank lines
/// skipped; commas are accepted as separators). Quaternions are normalised; a zero one is an error.
/// The poses come back sorted by timestamp (a file out of order is sorted, with a warning, since
/// the metrics pair and difference poses in time order); two poses with one timestamp are an
/// error naming both lines.
pub fn parse_tum(text: &str, what: &str) -> Result<Trajectory> {
    let mut rows: Vec<(f64, usize, Matrix4<f64>)> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = l
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| err(format!("{what}:{}: not a number ({e}): `{l}`", ln + 1)))?;
        if v.len() != 8 {
            return Err(err(format!(
                "{what}:{}: a TUM line has 8 values (timestamp tx ty tz qx qy qz qw), this one has {}",
                ln + 1,
                v.len()
            )));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(err(format!("{what}:{}: non-finite value", ln + 1)));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if q.norm() < 1e-12 {
            return Err(err(format!("{what}:{}: zero quaternion", ln + 1)));
        }
        let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix().into_inner();
        rows.push((v[0], ln + 1, pose(&r, &Vector3::new(v[1], v[2], v[3]))));
    }
    if rows.windows(2).any(|w| w[1].0 < w[0].0) {
        log::warn!("{what}: timestamps are not in increasing order; the poses are sorted by timestamp");
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    if let Some(w) = rows.windows(2).find(|w| w[1].0 == w[0].0) {
        return Err(err(format!(
            "{what}: timestamp {} appears twice (lines {} and {}); a trajectory has one pose per time",
            w[0].0, w[0].1, w[1].1
        )));
    }
    Ok(Trajectory {
        stamps: rows.iter().map(|r| r.0).collect(),
        poses: rows.into_iter().map(|r| r.2).collect(),
    })
}

/// Reads a TUM trajectory file (`timestamp tx ty tz qx qy qz qw` per line; `#` comments).
pub fn read_tum(path: &Path) -> Result<Trajectory> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_BYTES, "TUM trajectory")?;
    let t = parse_tum(&text, &path.display().to_string())?;
    if t.is_empty() {
        return Err(err(format!("{}: no pose in the trajectory file", path.display())));
    }
    Ok(t)
}

/// Format as TUM text (evo `write_tum_trajectory_file`: `t tx ty tz qx qy qz qw`).
pub fn format_tum(t: &Trajectory) -> String {
    let mut s = String::new();
    for (st, p) in t.stamps.iter().zip(&t.poses) {
        let q = quat_from_matrix(&rot(p));
        // canonical sign: w ≥ 0
        let sg = if q[3] < 0.0 { -1.0 } else { 1.0 };
        let x = trans(p);
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {}",
            st,
            x[0],
            x[1],
            x[2],
            sg * q[0],
            sg * q[1],
            sg * q[2],
            sg * q[3]
        );
    }
    s
}

/// Writes a TUM trajectory file.
pub fn write_tum(path: &Path, t: &Trajectory) -> Result<()> {
    fs::write(path, format_tum(t)).map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: e,
    })
}

/// evo `sync.matching_time_indices`: for each stamp of `a`, the nearest stamp of `b` (first of
/// equals) if |diff| ≤ max_diff. A `b` stamp may be used more than once.
pub fn matching_time_indices(a: &[f64], b: &[f64], max_diff: f64, offset_b: f64) -> (Vec<usize>, Vec<usize>) {
    let (mut ia, mut ib) = (Vec::new(), Vec::new());
    if b.is_empty() {
        return (ia, ib);
    }
    for (i, &sa) in a.iter().enumerate() {
        let mut best = 0;
        let mut bd = f64::INFINITY;
        for (j, &sb) in b.iter().enumerate() {
            let d = (sb + offset_b - sa).abs();
            if d < bd {
                bd = d;
                best = j;
            }
        }
        if bd <= max_diff {
            ia.push(i);
            ib.push(best);
        }
    }
    (ia, ib)
}

/// evo `sync.associate_trajectories(traj_1, traj_2, max_diff)`: iterate the shorter trajectory,
/// match each of its stamps to the nearest one of the longer; returns (traj_1', traj_2').
/// No match at all is an error.
pub fn associate_trajectories(t1: &Trajectory, t2: &Trajectory, max_diff: f64) -> Result<(Trajectory, Trajectory)> {
    let snd_longer = t2.len() > t1.len();
    let (long, short) = if snd_longer { (t2, t1) } else { (t1, t2) };
    let (is, il) = matching_time_indices(&short.stamps, &long.stamps, max_diff, 0.0);
    if is.is_empty() {
        return Err(err(format!(
            "found no matching timestamps between the ground truth and the estimate with max. time diff {max_diff} s \
             (estimate stamps {}..{}, ground truth {}..{}; use --no-timestamps to pair poses by index)",
            t2.stamps.first().copied().unwrap_or(f64::NAN),
            t2.stamps.last().copied().unwrap_or(f64::NAN),
            t1.stamps.first().copied().unwrap_or(f64::NAN),
            t1.stamps.last().copied().unwrap_or(f64::NAN),
        )));
    }
    let s = short.reduce_to_ids(&is);
    let l = long.reduce_to_ids(&il);
    Ok(if snd_longer { (s, l) } else { (l, s) })
}

/// TUM `associate.py`: greedy unique nearest matching of two stamp lists, |a − (b + offset)| <
/// max_difference, smallest differences first (ties by a then b); pairs returned sorted by a.
pub fn associate_unique(a: &[f64], b: &[f64], offset: f64, max_difference: f64) -> Vec<(usize, usize)> {
    let mut bi: Vec<usize> = (0..b.len()).collect();
    bi.sort_by(|&x, &y| b[x].total_cmp(&b[y]));
    let mut cands: Vec<(f64, f64, f64, usize, usize)> = Vec::new();
    for (i, &sa) in a.iter().enumerate() {
        // candidates b with |sa − (sb + offset)| < max_difference, found by binary search on sorted b
        let lo = bi.partition_point(|&j| b[j] + offset <= sa - max_difference);
        for &j in &bi[lo..] {
            let d = (sa - (b[j] + offset)).abs();
            if b[j] + offset >= sa + max_difference {
                break;
            }
            if d < max_difference {
                cands.push((d, sa, b[j], i, j));
            }
        }
    }
    cands.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)).then(x.2.total_cmp(&y.2)));
    let mut ua = vec![false; a.len()];
    let mut ub = vec![false; b.len()];
    let mut out = Vec::new();
    for (_, _, _, i, j) in cands {
        if !ua[i] && !ub[j] {
            ua[i] = true;
            ub[j] = true;
            out.push((i, j));
        }
    }
    out.sort_by(|x, y| a[x.0].total_cmp(&a[y.0]).then(b[x.1].total_cmp(&b[y.1])));
    out
}

/// A Sim(3) (or SE(3) when c = 1): y ≈ c·R·x + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    /// Rotation.
    pub r: Matrix3<f64>,
    /// Translation.
    pub t: Vector3<f64>,
    /// Scale (1 for SE(3)).
    pub c: f64,
}

/// evo `geometry.umeyama_alignment(x, y, with_scale)`: x = estimate positions, y = reference.
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>], with_scale: bool) -> Result<Sim3> {
    if x.len() != y.len() {
        return Err(err(format!("umeyama: {} vs {} points", x.len(), y.len())));
    }
    let n = x.len() as f64;
    if x.is_empty() {
        return Err(err("umeyama: no point"));
    }
    let mx = x.iter().sum::<Vector3<f64>>() / n;
    let my = y.iter().sum::<Vector3<f64>>() / n;
    let sigma_x = x.iter().map(|p| (p - mx).norm_squared()).sum::<f64>() / n;
    let mut cov = Matrix3::zeros();
    for (a, b) in x.iter().zip(y) {
        cov += (b - my) * (a - mx).transpose();
    }
    cov /= n;
    let mut svd = cov.svd(true, true);
    svd.sort_by_singular_values();
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(v)) => (u, v),
        _ => return Err(err("umeyama: SVD failed")),
    };
    let d = svd.singular_values;
    let rank = d.iter().filter(|&&v| v > f64::EPSILON).count();
    if rank < 2 {
        return Err(err(
            "Degenerate covariance rank, Umeyama alignment is not possible (are the positions all on one \
             line or one point, e.g. a static camera?)",
        ));
    }
    let mut s = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * vt;
    let c = if with_scale {
        if sigma_x <= 0.0 {
            return Err(err("umeyama: estimate positions have zero variance"));
        }
        (Matrix3::from_diagonal(&d) * s).trace() / sigma_x
    } else {
        1.0
    };
    let t = my - c * r * mx;
    Ok(Sim3 { r, t, c })
}

/// Statistics of an error vector as evo reports them (median = numpy's, the mean of the two middle
/// values for an even count).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Maximum.
    pub max: f64,
    /// Minimum.
    pub min: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Sum of squares.
    pub sse: f64,
}

/// The [`Stats`] of `e` (NaN when empty).
pub fn stats(e: &[f64]) -> Stats {
    let n = e.len() as f64;
    if e.is_empty() {
        return Stats {
            rmse: f64::NAN,
            mean: f64::NAN,
            median: f64::NAN,
            max: f64::NAN,
            min: f64::NAN,
            std: f64::NAN,
            sse: f64::NAN,
        };
    }
    let sse: f64 = e.iter().map(|v| v * v).sum();
    let mean = e.iter().sum::<f64>() / n;
    let mut s = e.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let m = s.len();
    let median = if m % 2 == 1 {
        s[m / 2]
    } else {
        0.5 * (s[m / 2 - 1] + s[m / 2])
    };
    Stats {
        rmse: (sse / n).sqrt(),
        mean,
        median,
        max: s[m - 1],
        min: s[0],
        std: (e.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt(),
        sse,
    }
}

/// Alignment of the estimate before the metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseAlign {
    /// Umeyama with scale (monocular estimates).
    Sim3,
    /// Umeyama without scale.
    Se3,
    /// No alignment.
    None,
}

impl PoseAlign {
    /// Parses `sim3`, `se3` or `none`.
    pub fn parse(s: &str) -> Result<PoseAlign> {
        match s {
            "sim3" => Ok(PoseAlign::Sim3),
            "se3" => Ok(PoseAlign::Se3),
            "none" => Ok(PoseAlign::None),
            _ => Err(err(format!("unknown pose alignment `{s}` (want sim3, se3 or none)"))),
        }
    }
    /// The name [`PoseAlign::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            PoseAlign::Sim3 => "sim3",
            PoseAlign::Se3 => "se3",
            PoseAlign::None => "none",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
/// How poses are paired and aligned.
pub struct PoseOptions {
    /// The alignment of the estimate onto the ground truth.
    pub align: PoseAlign,
    /// Some(max_diff): associate by timestamp (evo); None: pair by index (equal lengths required).
    pub max_diff: Option<f64>,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            align: PoseAlign::Sim3,
            max_diff: Some(0.02),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
/// Pose metrics of one trajectory (evo's APE and RPE).
pub struct PoseMetrics {
    /// APE on the translation part after alignment (m).
    pub ate: Stats,
    /// RPE translation part, Δ = 1 frame, all consecutive pairs (m).
    pub rte: Stats,
    /// RPE rotation angle, Δ = 1 frame (degrees).
    pub rre: Stats,
    /// The Sim(3) scale applied to the estimate (1 for se3/none).
    pub scale: f64,
    /// The alignment's name (`sim3`, `se3`, `none`).
    pub align: &'static str,
    /// Number of associated poses.
    pub poses: usize,
    #[serde(skip)]
    /// The estimate after alignment (for plots).
    pub aligned_est: Trajectory,
    #[serde(skip)]
    /// The ground truth it was paired with (for plots).
    pub gt: Trajectory,
}

/// Pair the ground truth and the estimate (timestamps or index) — errors on every bad input.
pub fn pair_trajectories(gt: &Trajectory, est: &Trajectory, opts: &PoseOptions) -> Result<(Trajectory, Trajectory)> {
    if gt.is_empty() || est.is_empty() {
        return Err(err("empty trajectory"));
    }
    match opts.max_diff {
        None => {
            if gt.len() != est.len() {
                return Err(err(format!(
                    "without timestamps the trajectories must have the same length: ground truth has {} poses, \
                     the estimate {}",
                    gt.len(),
                    est.len()
                )));
            }
            Ok((gt.clone(), est.clone()))
        }
        Some(md) => associate_trajectories(gt, est, md),
    }
}

/// ATE / RTE / RRE of `est` against `gt` (evo APE + RPE with align & correct_scale).
pub fn evaluate_poses(gt: &Trajectory, est: &Trajectory, opts: &PoseOptions) -> Result<PoseMetrics> {
    let (gt, mut est) = pair_trajectories(gt, est, opts)?;
    let need = if opts.align == PoseAlign::None { 2 } else { 3 };
    if gt.len() < need {
        return Err(err(format!(
            "{} poses after pairing; {} alignment needs at least 3 (Umeyama is undefined below that)",
            gt.len(),
            opts.align.name()
        )));
    }
    let mut scale = 1.0;
    if opts.align != PoseAlign::None {
        let a = umeyama(&est.positions(), &gt.positions(), opts.align == PoseAlign::Sim3)?;
        if opts.align == PoseAlign::Sim3 {
            est.scale(a.c);
            scale = a.c;
        }
        est.transform(&pose(&a.r, &a.t));
    }
    let ate: Vec<f64> = gt
        .poses
        .iter()
        .zip(&est.poses)
        .map(|(q, p)| (trans(q) - trans(p)).norm())
        .collect();
    let mut rte = Vec::new();
    let mut rre = Vec::new();
    for i in 0..gt.len() - 1 {
        let q_rel = relative_se3(&gt.poses[i], &gt.poses[i + 1]);
        let p_rel = relative_se3(&est.poses[i], &est.poses[i + 1]);
        let e = relative_se3(&q_rel, &p_rel);
        rte.push(trans(&e).norm());
        rre.push(rotation_angle(&rot(&e)).to_degrees());
    }
    Ok(PoseMetrics {
        ate: stats(&ate),
        rte: stats(&rte),
        rre: stats(&rre),
        scale,
        align: opts.align.name(),
        poses: gt.len(),
        aligned_est: est,
        gt,
    })
}
