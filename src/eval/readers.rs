//! Dataset readers (docs/pipeline.md §6): TUM RGB-D, Bonn RGB-D Dynamic (same layout), GTA-IM, BEHAVE,
//! BEDLAM; ground-truth depth stacks and camera-to-world trajectories; prediction folders.

use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::npy::{read_npy, read_npz_member};
use super::pose::{associate_unique, pose, Trajectory};
use crate::{Error, Result};

fn err(msg: impl Into<String>) -> Error {
    Error::Eval(msg.into())
}

fn io(path: &Path, e: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: e,
    }
}

/// A [T, H, W] stack of depth maps in metres (0 or negative = invalid), with the source names.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthStack {
    /// Frames.
    pub t: usize,
    /// Height, pixels.
    pub h: usize,
    /// Width, pixels.
    pub w: usize,
    /// `t·h·w` depths, row-major per frame.
    pub data: Vec<f32>,
    /// Each frame's source name.
    pub names: Vec<String>,
}

impl DepthStack {
    /// A stack from `(name, h, w, depths)` frames, which must all be one size.
    pub fn from_frames(frames: Vec<(String, usize, usize, Vec<f32>)>) -> Result<DepthStack> {
        let Some(first) = frames.first() else {
            return Err(err("no depth frame"));
        };
        let (h, w) = (first.1, first.2);
        let mut data = Vec::with_capacity(frames.len() * h * w);
        let mut names = Vec::new();
        for (name, fh, fw, d) in frames {
            if (fh, fw) != (h, w) {
                return Err(err(format!("{name}: {fh}×{fw} but the first frame is {h}×{w}")));
            }
            data.extend_from_slice(&d);
            names.push(name);
        }
        Ok(DepthStack {
            t: names.len(),
            h,
            w,
            data,
            names,
        })
    }
    /// Frame `i`'s `h·w` depths.
    pub fn frame(&self, i: usize) -> &[f32] {
        &self.data[i * self.h * self.w..(i + 1) * self.h * self.w]
    }
}

/// Dataset layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// TUM RGB-D (`rgb.txt`, `depth.txt`, `groundtruth.txt`).
    Tum,
    /// Bonn RGB-D Dynamic (the TUM layout).
    Bonn,
    /// GTA-IM (`info_frames.npz` poses).
    GtaIm,
    /// BEHAVE (per-Kinect depth; static cameras).
    Behave,
    /// BEDLAM (synthetic scenes of people).
    Bedlam,
}

impl Format {
    /// Parses `tum`, `bonn`, `gtaim` (or `gta-im`), `behave` or `bedlam`.
    pub fn parse(s: &str) -> Result<Format> {
        Ok(match s {
            "tum" => Format::Tum,
            "bonn" => Format::Bonn,
            "gtaim" | "gta-im" => Format::GtaIm,
            "behave" => Format::Behave,
            "bedlam" => Format::Bedlam,
            _ => {
                return Err(err(format!(
                    "unknown dataset format `{s}` (tum, bonn, gtaim, behave, bedlam)"
                )))
            }
        })
    }
}

/// Frame selection by index over a sorted list: [start, end) then every `stride`-th, at most `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSel {
    /// First index.
    pub start: usize,
    /// End index (exclusive); None: to the end.
    pub end: Option<usize>,
    /// Every `stride`-th frame.
    pub stride: usize,
    /// At most this many frames.
    pub max: Option<usize>,
}

impl FrameSel {
    /// Every frame.
    pub const ALL: FrameSel = FrameSel {
        start: 0,
        end: None,
        stride: 1,
        max: None,
    };
    /// Frames `[start, end)`.
    pub fn range(start: usize, end: usize) -> FrameSel {
        FrameSel {
            start,
            end: Some(end),
            ..FrameSel::ALL
        }
    }
    /// The selected elements of `v`.
    pub fn apply<T: Clone>(&self, v: &[T]) -> Vec<T> {
        let end = self.end.unwrap_or(v.len()).min(v.len());
        let mut out: Vec<T> = v[self.start.min(end)..end]
            .iter()
            .step_by(self.stride.max(1))
            .cloned()
            .collect();
        if let Some(m) = self.max {
            out.truncate(m);
        }
        out
    }
}

/// Per-format reading options (the parts docs/pipeline.md §6 calls unsettled are settable).
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderOptions {
    /// GTA-IM: near/far clip when the sequence has no `info_frames.json` sidecar (far defaults to 800).
    pub gta_near: Option<f64>,
    /// GTA-IM: far clip (m).
    pub gta_far: f64,
    /// BEHAVE: which Kinect (k0..k3).
    pub behave_camera: u32,
    /// BEDLAM: multiply the stored depth by this to get metres (1 if stored in m, 0.01 if cm).
    pub bedlam_depth_scale: f64,
}

impl Default for ReaderOptions {
    fn default() -> Self {
        ReaderOptions {
            gta_near: None,
            gta_far: 800.0,
            behave_camera: 1,
            bedlam_depth_scale: 1.0,
        }
    }
}

/// Sorted files of `dir` whose names satisfy `keep`.
pub fn sorted_files(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(|e| io(dir, e))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(&keep))
        .collect();
    v.sort();
    Ok(v)
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// A 16-bit single-channel PNG divided by `divisor` (TUM/Bonn 5000, BEHAVE 1000). 8-bit files are
/// rejected (MonST3R asserts max > 255 for the same reason: an 8-bit depth PNG is a preview).
pub fn read_depth_png16(path: &Path, divisor: f64) -> Result<(usize, usize, Vec<f32>)> {
    let img = crate::limits::open_image(path)?;
    let img = match img {
        image::DynamicImage::ImageLuma16(b) => b,
        other => {
            return Err(err(format!(
                "{}: depth PNG must be 16-bit single-channel, got {:?}",
                path.display(),
                other.color()
            )))
        }
    };
    let (w, h) = img.dimensions();
    let data = img.as_raw().iter().map(|&v| (v as f64 / divisor) as f32).collect();
    Ok((h as usize, w as usize, data))
}

/// `timestamp filename` lists (TUM rgb.txt / depth.txt), `#` comments skipped.
pub fn read_stamp_list(path: &Path) -> Result<Vec<(f64, String)>> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_BYTES, "stamp list")?;
    let mut out = Vec::new();
    for (ln, l) in text.lines().enumerate() {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut it = l.split_whitespace();
        let (Some(ts), Some(f)) = (it.next(), it.next()) else {
            return Err(err(format!("{}:{}: want `timestamp filename`", path.display(), ln + 1)));
        };
        let ts: f64 = ts
            .parse()
            .map_err(|_| err(format!("{}:{}: bad timestamp `{ts}`", path.display(), ln + 1)))?;
        out.push((ts, f.to_string()));
    }
    Ok(out)
}

/// TUM / Bonn depth: sorted `depth/*.png` (index selection, as MonST3R/Align3R do), value / 5000.
pub fn read_tum_depth(seq: &Path, sel: FrameSel) -> Result<DepthStack> {
    let files = sorted_files(&seq.join("depth"), |n| n.ends_with(".png"))?;
    if files.is_empty() {
        return Err(err(format!("{}: no depth/*.png", seq.display())));
    }
    let files = sel.apply(&files);
    let mut frames = Vec::new();
    for f in files {
        let (h, w, d) = read_depth_png16(&f, 5000.0)?;
        frames.push((name_of(&f), h, w, d));
    }
    DepthStack::from_frames(frames)
}

/// TUM / Bonn `groundtruth.txt` (c2w, `t tx ty tz qx qy qz qw`).
pub fn read_tum_groundtruth(seq: &Path) -> Result<Trajectory> {
    super::pose::read_tum(&seq.join("groundtruth.txt"))
}

/// How the pose ground truth is taken from a TUM/Bonn sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TumPoseSel {
    /// Lines of groundtruth.txt by index (MonST3R Bonn, Align3R).
    Lines(FrameSel),
    /// Associate rgb.txt ↔ groundtruth.txt (greedy unique, max_diff) and select the matched frames
    /// by index (MonST3R TUM: 0.02 s, `[::3][:90]`). Stamps are the rgb timestamps.
    Associated {
        /// Largest timestamp difference of an associated pair, seconds.
        max_diff: f64,
        /// Which associated frames to keep.
        sel: FrameSel,
    },
}

/// The pose ground truth of a TUM/Bonn sequence folder, selected as `how` says.
pub fn read_tum_pose_gt(seq: &Path, how: TumPoseSel) -> Result<Trajectory> {
    let gt = read_tum_groundtruth(seq)?;
    match how {
        TumPoseSel::Lines(sel) => {
            let ids: Vec<usize> = sel.apply(&(0..gt.len()).collect::<Vec<_>>());
            Ok(gt.reduce_to_ids(&ids))
        }
        TumPoseSel::Associated { max_diff, sel } => {
            let rgb = read_stamp_list(&seq.join("rgb.txt"))?;
            let rs: Vec<f64> = rgb.iter().map(|r| r.0).collect();
            let m = associate_unique(&rs, &gt.stamps, 0.0, max_diff);
            if m.is_empty() {
                return Err(err(format!(
                    "{}: no rgb.txt stamp associates with groundtruth.txt within {max_diff} s",
                    seq.display()
                )));
            }
            let m = sel.apply(&m);
            Ok(Trajectory {
                stamps: m.iter().map(|&(i, _)| rs[i]).collect(),
                poses: m.iter().map(|&(_, j)| gt.poses[j]).collect(),
            })
        }
    }
}

/// GTA-IM depth decode of one 3-channel PNG: v = B | G<<8 | R<<16 (cv2's BGR bytes plus a zero
/// byte read as a little-endian u32), ndc = 0.05·1000/v, depth = near·far/(near + ndc·(far − near)).
/// v = 0 gives depth 0 (invalid).
pub fn gta_decode(rgb: &[u8], near: f64, far: f64) -> Vec<f32> {
    rgb.chunks_exact(3)
        .map(|p| {
            let v = p[2] as u32 | (p[1] as u32) << 8 | (p[0] as u32) << 16;
            if v == 0 {
                return 0.0;
            }
            let ndc = 0.05 * 1000.0 / v as f64;
            (near * far / (near + ndc * (far - near))) as f32
        })
        .collect()
}

/// Per-frame clip planes from `info_frames.json` (a list of objects with `cam_near_clip` and
/// optionally `cam_far_clip`, exported from `info_frames.pickle`), else the options.
fn gta_clips(seq: &Path, n: usize, o: &ReaderOptions) -> Result<Vec<(f64, f64)>> {
    let side = seq.join("info_frames.json");
    if side.is_file() {
        let v = crate::limits::read_json(&side, "GTA-IM info_frames")?;
        let arr = v
            .as_array()
            .ok_or_else(|| err(format!("{}: want a JSON list of per-frame objects", side.display())))?;
        let mut out = Vec::new();
        for (i, f) in arr.iter().enumerate() {
            let near = f
                .get("cam_near_clip")
                .and_then(|x| x.as_f64())
                .ok_or_else(|| err(format!("{}: frame {i} lacks cam_near_clip", side.display())))?;
            let far = f.get("cam_far_clip").and_then(|x| x.as_f64()).unwrap_or(o.gta_far);
            out.push((near, far));
        }
        return Ok(out);
    }
    match o.gta_near {
        Some(near) => Ok(vec![(near, o.gta_far); n]),
        None => Err(err(format!(
            "{}: GTA-IM depth needs the near clip: add info_frames.json (per-frame cam_near_clip/cam_far_clip \
             from info_frames.pickle) or pass --gta-near",
            seq.display()
        ))),
    }
}

fn gta_depth_files(seq: &Path) -> Result<Vec<PathBuf>> {
    sorted_files(seq, |n| {
        n.len() == 9 && n.ends_with(".png") && n[..5].bytes().all(|b| b.is_ascii_digit())
    })
}

/// GTA-IM depth `%05d.png` (not `%05d_id.png`), frames selected by index over the sorted files.
pub fn read_gta_depth(seq: &Path, sel: FrameSel, o: &ReaderOptions) -> Result<DepthStack> {
    let all = gta_depth_files(seq)?;
    if all.is_empty() {
        return Err(err(format!("{}: no %05d.png depth file", seq.display())));
    }
    let clips = gta_clips(seq, 100_000, o)?;
    let mut frames = Vec::new();
    for f in sel.apply(&all) {
        let idx: usize = name_of(&f)[..5].parse().unwrap_or(0);
        let &(near, far) = clips
            .get(idx)
            .ok_or_else(|| err(format!("{}: no clip planes for frame {idx}", seq.display())))?;
        let img = crate::limits::open_image(&f)?;
        let img = match img {
            image::DynamicImage::ImageRgb8(b) => b,
            other => {
                return Err(err(format!(
                    "{}: GTA-IM depth must be 8-bit 3-channel, got {:?}",
                    f.display(),
                    other.color()
                )))
            }
        };
        let (w, h) = img.dimensions();
        frames.push((name_of(&f), h as usize, w as usize, gta_decode(img.as_raw(), near, far)));
    }
    DepthStack::from_frames(frames)
}

/// GTA-IM camera-to-world poses from `info_frames.npz` `world2cam_trans` `[N,4,4]` (row-vector
/// convention): c2w = `inv(world2cam_trans[i])ᵀ`. Stamps are frame indices.
pub fn read_gta_poses(seq: &Path, sel: FrameSel) -> Result<Trajectory> {
    let a = read_npz_member(&seq.join("info_frames.npz"), "world2cam_trans")?;
    if a.shape.len() != 3 || a.shape[1] != 4 || a.shape[2] != 4 {
        return Err(err(format!("world2cam_trans has shape {:?}, want [N,4,4]", a.shape)));
    }
    let mut tr = Trajectory {
        stamps: Vec::new(),
        poses: Vec::new(),
    };
    for i in 0..a.shape[0] {
        let m = Matrix4::from_row_slice(&a.data[i * 16..(i + 1) * 16]);
        let inv = m
            .try_inverse()
            .ok_or_else(|| err(format!("world2cam_trans[{i}] is singular")))?;
        tr.stamps.push(i as f64);
        tr.poses.push(inv.transpose());
    }
    let ids = sel.apply(&(0..tr.len()).collect::<Vec<_>>());
    Ok(tr.reduce_to_ids(&ids))
}

/// BEHAVE depth: sorted `t*.000/k{cam}.depth.png`, uint16 millimetres / 1000.
pub fn read_behave_depth(seq: &Path, sel: FrameSel, o: &ReaderOptions) -> Result<DepthStack> {
    let mut dirs: Vec<PathBuf> = fs::read_dir(seq)
        .map_err(|e| io(seq, e))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir() && name_of(p).starts_with('t'))
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(err(format!("{}: no t*.000 frame folder", seq.display())));
    }
    let mut frames = Vec::new();
    for d in sel.apply(&dirs) {
        let f = d.join(format!("k{}.depth.png", o.behave_camera));
        let (h, w, data) = read_depth_png16(&f, 1000.0)?;
        frames.push((name_of(&d), h, w, data));
    }
    DepthStack::from_frames(frames)
}

/// BEDLAM depth: `<scene>/depth/<seq>/*_depth.npy` (EXR is not decoded here: convert it to .npy,
/// `[H,W]` float), × `bedlam_depth_scale` to metres.
pub fn read_bedlam_depth(scene: &Path, seq: &str, sel: FrameSel, o: &ReaderOptions) -> Result<DepthStack> {
    let dir = scene.join("depth").join(seq);
    let files = sorted_files(&dir, |n| n.ends_with("_depth.npy"))?;
    if files.is_empty() {
        let exr = sorted_files(&dir, |n| n.ends_with(".exr")).unwrap_or_default();
        return Err(err(if exr.is_empty() {
            format!("{}: no *_depth.npy", dir.display())
        } else {
            format!(
                "{}: found {} EXR depth files; EXR is not decoded by huprior3r: convert each to <frame>_depth.npy \
                 ([H,W] float32)",
                dir.display(),
                exr.len()
            )
        }));
    }
    let mut frames = Vec::new();
    for f in sel.apply(&files) {
        let a = read_npy(&f)?;
        let (h, w) = match a.shape[..] {
            [h, w] => (h, w),
            [h, w, _] => (h, w),
            _ => return Err(err(format!("{}: shape {:?}, want [H,W]", f.display(), a.shape))),
        };
        let c = a.len() / (h * w).max(1);
        let data = (0..h * w)
            .map(|i| (a.data[i * c] * o.bedlam_depth_scale) as f32)
            .collect();
        frames.push((name_of(&f), h, w, data));
    }
    DepthStack::from_frames(frames)
}

/// BEDLAM Unreal → OpenCV camera-to-world from one camera-CSV row (CUT3R's preprocess_bedlam):
/// R_u = R_roll·R_pitch·R_yaw (yaw left-handed), R_cv = C·R_u·Cᵀ with C = `[[0,1,0],[0,0,−1],[1,0,0]]`,
/// t_cv = (y, −z, x)/100; w2c = [R_cv | −R_cv·t_cv], so c2w = [R_cvᵀ | t_cv].
pub fn bedlam_c2w(x: f64, y: f64, z: f64, yaw: f64, pitch: f64, roll: f64) -> Matrix4<f64> {
    let (yw, p, r) = (yaw.to_radians(), pitch.to_radians(), roll.to_radians());
    let r_yaw = Matrix3::new(
        (-yw).cos(),
        -(-yw).sin(),
        0.0,
        (-yw).sin(),
        (-yw).cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let r_pitch = Matrix3::new(p.cos(), 0.0, p.sin(), 0.0, 1.0, 0.0, -p.sin(), 0.0, p.cos());
    let r_roll = Matrix3::new(1.0, 0.0, 0.0, 0.0, r.cos(), -r.sin(), 0.0, r.sin(), r.cos());
    let ru = r_roll * r_pitch * r_yaw;
    let c = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
    let rcv = c * ru * c.transpose();
    let t = Vector3::new(y, -z, x) / 100.0;
    pose(&rcv.transpose(), &t)
}

/// BEDLAM camera CSV `<scene>/ground_truth/camera/<seq>_camera.csv` (columns x, y, z, yaw, pitch,
/// roll by header name) → c2w trajectory; stamps = row index / 30 (30 fps).
pub fn read_bedlam_poses(scene: &Path, seq: &str, sel: FrameSel) -> Result<Trajectory> {
    let path = scene
        .join("ground_truth")
        .join("camera")
        .join(format!("{seq}_camera.csv"));
    let text = crate::limits::read_text_capped(&path, crate::limits::MAX_TEXT_BYTES, "BEDLAM camera CSV")?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| err(format!("{}: empty", path.display())))?
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| h == n)
            .ok_or_else(|| err(format!("{}: no column `{n}` (header {:?})", path.display(), header)))
    };
    let ci = [
        col("x")?,
        col("y")?,
        col("z")?,
        col("yaw")?,
        col("pitch")?,
        col("roll")?,
    ];
    let mut tr = Trajectory {
        stamps: Vec::new(),
        poses: Vec::new(),
    };
    for (i, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').map(|s| s.trim()).collect();
        let mut v = [0.0; 6];
        for (k, &c) in ci.iter().enumerate() {
            v[k] = f.get(c).and_then(|s| s.parse::<f64>().ok()).ok_or_else(|| {
                err(format!(
                    "{}: row {}: bad value in column {}",
                    path.display(),
                    i + 2,
                    header[c]
                ))
            })?;
        }
        tr.stamps.push(i as f64 / 30.0);
        tr.poses.push(bedlam_c2w(v[0], v[1], v[2], v[3], v[4], v[5]));
    }
    let ids = sel.apply(&(0..tr.len()).collect::<Vec<_>>());
    Ok(tr.reduce_to_ids(&ids))
}

/// A prediction: a folder of per-frame `.npy` maps (MonST3R `frame_%04d.npy`, sorted by name; `[H,W]`
/// or `[1,H,W]`) or one `.npy` stack `[T,H,W]`.
pub fn read_prediction(path: &Path) -> Result<DepthStack> {
    if path.is_file() {
        return read_npy_stack(path);
    }
    let files = sorted_files(path, |n| {
        n.ends_with(".npy") && !n.starts_with("conf") && !n.starts_with("init_conf")
    })?;
    let files: Vec<PathBuf> = if files.iter().any(|f| name_of(f).starts_with("frame_")) {
        files.into_iter().filter(|f| name_of(f).starts_with("frame_")).collect()
    } else {
        files
    };
    if files.is_empty() {
        return Err(err(format!("{}: no .npy prediction frame", path.display())));
    }
    let mut frames = Vec::new();
    for f in files {
        let a = read_npy(&f)?;
        let (h, w) = match a.shape[..] {
            [h, w] | [1, h, w] => (h, w),
            _ => return Err(err(format!("{}: shape {:?}, want [H,W]", f.display(), a.shape))),
        };
        frames.push((name_of(&f), h, w, a.data.iter().map(|&v| v as f32).collect()));
    }
    DepthStack::from_frames(frames)
}

/// A `[T,H,W]` (or `[H,W]`) `.npy` stack.
pub fn read_npy_stack(path: &Path) -> Result<DepthStack> {
    let a = read_npy(path)?;
    let (t, h, w) = match a.shape[..] {
        [t, h, w] => (t, h, w),
        [h, w] => (1, h, w),
        _ => return Err(err(format!("{}: shape {:?}, want [T,H,W]", path.display(), a.shape))),
    };
    if t == 0 || h == 0 || w == 0 {
        return Err(err(format!("{}: empty stack {:?}", path.display(), a.shape)));
    }
    Ok(DepthStack {
        t,
        h,
        w,
        data: a.data.iter().map(|&v| v as f32).collect(),
        names: (0..t).map(|i| format!("{}[{i}]", name_of(path))).collect(),
    })
}
