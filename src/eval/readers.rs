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
    /// BEDLAM: multiply the stored depth by this to get metres. 0.01 by default: the EXR's
    /// `Depth` channel is in centimetres (CUT3R's and Human3R's preprocessors divide it by 100), and
    /// a `.npy` converted from it keeps its values; 1 for depth already in metres.
    pub bedlam_depth_scale: f64,
}

impl Default for ReaderOptions {
    fn default() -> Self {
        ReaderOptions {
            gta_near: None,
            gta_far: 800.0,
            behave_camera: 1,
            bedlam_depth_scale: 0.01,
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

/// A BEHAVE sequence's frame folders `t*.000/`, sorted; none is an error naming the sequence.
fn behave_frame_dirs(seq: &Path) -> Result<Vec<PathBuf>> {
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
    Ok(dirs)
}

/// BEHAVE depth: sorted `t*.000/k{cam}.depth.png`, uint16 millimetres / 1000.
pub fn read_behave_depth(seq: &Path, sel: FrameSel, o: &ReaderOptions) -> Result<DepthStack> {
    let dirs = behave_frame_dirs(seq)?;
    let mut frames = Vec::new();
    for d in sel.apply(&dirs) {
        let f = d.join(format!("k{}.depth.png", o.behave_camera));
        let (h, w, data) = read_depth_png16(&f, 1000.0)?;
        frames.push((name_of(&d), h, w, data));
    }
    DepthStack::from_frames(frames)
}

/// BEDLAM depth: `<scene>/depth/<seq>/*_depth.npy` (EXR is not decoded here: convert it to .npy,
/// `[H,W]` float, the EXR's centimetres kept), × `bedlam_depth_scale` to metres.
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
    let rows = bedlam_camera_rows(&path, false)?;
    let tr = Trajectory {
        stamps: (0..rows.len()).map(|i| i as f64 / 30.0).collect(),
        poses: rows
            .iter()
            .map(|v| bedlam_c2w(v[0], v[1], v[2], v[3], v[4], v[5]))
            .collect(),
    };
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

// ---------------------------------------------------------------------------------------------
// Whole sequences for `eval run`: the frames to reconstruct with the ground truth that pairs with
// them frame by frame (depth, human mask, intrinsics, poses), every file checked before use.

/// How a sequence's camera-pose ground truth pairs with its frames.
#[derive(Debug, Clone, PartialEq)]
pub enum GtPoses {
    /// One camera-to-world pose per frame, in frame order (GTA-IM, BEDLAM): paired by index.
    PerFrame(Trajectory),
    /// The whole `groundtruth.txt` (TUM, Bonn): associated to the frames' timestamps.
    Stamped(Trajectory),
    /// No pose ground truth; the reason.
    Unavailable(&'static str),
}

/// One sequence's frames and the ground truth of each (all `frames.len()` long).
#[derive(Debug, Clone, PartialEq)]
pub struct GtSequence {
    /// The colour frames to reconstruct, in order.
    pub frames: Vec<PathBuf>,
    /// Ground-truth depth, one frame per entry of `frames`.
    pub depth: DepthStack,
    /// The human mask, `t·h·w` at the depth's resolution (None: the layout has none).
    pub human: Option<Vec<bool>>,
    /// Each frame's camera matrix in the original frame's pixels (None: the layout has none).
    pub intrinsics: Option<Vec<Matrix3<f64>>>,
    /// The camera poses.
    pub poses: GtPoses,
}

fn need_file(p: &Path, what: &str) -> Result<()> {
    if p.is_file() {
        Ok(())
    } else {
        Err(err(format!("{}: {what} not found", p.display())))
    }
}

/// A single-channel view of an image as `cv2.imread(path, IMREAD_GRAYSCALE | IMREAD_ANYDEPTH)`
/// gives it: 8- or 16-bit grey as stored; colour through cv2's fixed-point BT.601 luma
/// `(4899·R + 9617·G + 1868·B + 2¹³) >> 14`.
pub fn read_gray_cv2(path: &Path) -> Result<(usize, usize, Vec<u16>)> {
    let img = crate::limits::open_image(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let luma = |r: u32, g: u32, b: u32| ((4899 * r + 9617 * g + 1868 * b + (1 << 13)) >> 14) as u16;
    let v: Vec<u16> = match img {
        image::DynamicImage::ImageLuma8(b) => b.as_raw().iter().map(|&x| x as u16).collect(),
        image::DynamicImage::ImageLuma16(b) => b.as_raw().clone(),
        image::DynamicImage::ImageLumaA8(b) => b.as_raw().chunks_exact(2).map(|p| p[0] as u16).collect(),
        image::DynamicImage::ImageRgb8(b) => b
            .as_raw()
            .chunks_exact(3)
            .map(|p| luma(p[0] as u32, p[1] as u32, p[2] as u32))
            .collect(),
        image::DynamicImage::ImageRgba8(b) => b
            .as_raw()
            .chunks_exact(4)
            .map(|p| luma(p[0] as u32, p[1] as u32, p[2] as u32))
            .collect(),
        other => {
            return Err(err(format!(
                "{}: mask must be 8/16-bit grey or 8-bit colour, got {:?}",
                path.display(),
                other.color()
            )))
        }
    };
    Ok((h, w, v))
}

/// A GTA-IM instance map `%05d_id.png` as the official `generate_id_map` reads it: the 3-channel
/// PNG's cv2 BGR bytes plus a zero byte as a little-endian u32, `B | G<<8 | R<<16` (the depth's
/// encoding); a grey file's values as they are.
pub fn read_gta_ids(path: &Path) -> Result<(usize, usize, Vec<u32>)> {
    let img = crate::limits::open_image(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let v: Vec<u32> = match img {
        image::DynamicImage::ImageRgb8(b) => b
            .as_raw()
            .chunks_exact(3)
            .map(|p| p[2] as u32 | (p[1] as u32) << 8 | (p[0] as u32) << 16)
            .collect(),
        image::DynamicImage::ImageLuma8(b) => b.as_raw().iter().map(|&x| x as u32).collect(),
        image::DynamicImage::ImageLuma16(b) => b.as_raw().iter().map(|&x| x as u32).collect(),
        other => {
            return Err(err(format!(
                "{}: GTA-IM instance map must be 8-bit 3-channel (or grey), got {:?}",
                path.display(),
                other.color()
            )))
        }
    };
    Ok((h, w, v))
}

fn check_mask_size(path: &Path, (mh, mw): (usize, usize), (h, w): (usize, usize)) -> Result<()> {
    if (mh, mw) != (h, w) {
        return Err(err(format!(
            "{}: mask is {mw}×{mh} but its depth frame is {w}×{h}",
            path.display()
        )));
    }
    Ok(())
}

/// The sorted `%05d` frame numbers of a GTA-IM sequence (its `%05d.png` depth files).
fn gta_frame_ids(seq: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let files = gta_depth_files(seq)?;
    if files.is_empty() {
        return Err(err(format!("{}: no %05d.png depth file", seq.display())));
    }
    Ok(files
        .into_iter()
        .map(|f| (name_of(&f)[..5].parse().unwrap_or(0), f))
        .collect())
}

fn npz_rows(npz: &Path, name: &str, tail: &[usize]) -> Result<NpyRows> {
    let a = read_npz_member(npz, name)?;
    if a.shape.len() != tail.len() + 1 || a.shape[1..] != *tail {
        return Err(err(format!(
            "{}: {name} has shape {:?}, want [N,{}]",
            npz.display(),
            a.shape,
            tail.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(",")
        )));
    }
    Ok(NpyRows {
        n: a.shape[0],
        row: tail.iter().product(),
        data: a.data,
    })
}

struct NpyRows {
    n: usize,
    row: usize,
    data: Vec<f64>,
}

impl NpyRows {
    fn get(&self, i: usize) -> &[f64] {
        &self.data[i * self.row..(i + 1) * self.row]
    }
}

/// A GTA-IM sequence (`%05d.jpg` colour, `%05d.png` depth, `%05d_id.png` instance map,
/// `info_frames.npz`): intrinsics from `intrinsics[i]`, c2w = `inv(world2cam_trans[i])ᵀ`, and the
/// human mask as the official `vis_skeleton_pcd.py` takes it: the instance id ([`read_gta_ids`])
/// under the head joint `joints_2d[i, 0]` (x, y truncated, clipped into the image), mask =
/// `id_map == that id`.
pub fn read_gta_sequence(seq: &Path, sel: FrameSel, o: &ReaderOptions) -> Result<GtSequence> {
    let all = gta_frame_ids(seq)?;
    let npz = seq.join("info_frames.npz");
    need_file(&npz, "GTA-IM info_frames.npz (poses, intrinsics, joints)")?;
    let w2c = npz_rows(&npz, "world2cam_trans", &[4, 4])?;
    let k = npz_rows(&npz, "intrinsics", &[3, 3])?;
    let j2d = read_npz_member(&npz, "joints_2d")?;
    if j2d.shape.len() != 3 || j2d.shape[2] != 2 || j2d.shape[1] == 0 {
        return Err(err(format!(
            "{}: joints_2d has shape {:?}, want [N,J,2]",
            npz.display(),
            j2d.shape
        )));
    }
    let j_row = j2d.shape[1] * 2;
    for (name, n) in [("intrinsics", k.n), ("joints_2d", j2d.shape[0])] {
        if n != w2c.n {
            return Err(err(format!(
                "{}: {name} has {n} frames but world2cam_trans {}",
                npz.display(),
                w2c.n
            )));
        }
    }
    if all.len() != w2c.n {
        return Err(err(format!(
            "{}: {} frames but {} has {} (one row per frame)",
            seq.display(),
            all.len(),
            npz.display(),
            w2c.n
        )));
    }
    let clips = gta_clips(seq, w2c.n, o)?;
    if clips.len() != w2c.n {
        return Err(err(format!(
            "{}: {} frames of clip planes but {} frames",
            seq.join("info_frames.json").display(),
            clips.len(),
            w2c.n
        )));
    }
    let mut out = Builder::default();
    for (idx, f) in sel.apply(&all) {
        if idx >= w2c.n {
            return Err(err(format!(
                "{}: frame {idx} but {} has {} rows",
                f.display(),
                npz.display(),
                w2c.n
            )));
        }
        let rgb = seq.join(format!("{idx:05}.jpg"));
        need_file(&rgb, "GTA-IM colour frame")?;
        let id_path = seq.join(format!("{idx:05}_id.png"));
        need_file(&id_path, "GTA-IM instance map (the human mask)")?;
        let (near, far) = clips[idx];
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
        let (w, h) = (img.width() as usize, img.height() as usize);
        let depth = gta_decode(img.as_raw(), near, far);
        let (mh, mw, ids) = read_gta_ids(&id_path)?;
        check_mask_size(&id_path, (mh, mw), (h, w))?;
        let head = &j2d.data[idx * j_row..idx * j_row + 2];
        if !head.iter().all(|v| v.is_finite()) {
            return Err(err(format!("{}: joints_2d[{idx}, 0] is not finite", npz.display())));
        }
        // numpy's int() truncates toward zero, then np.clip into the image
        let px = (head[0].trunc() as i64).clamp(0, w as i64 - 1) as usize;
        let py = (head[1].trunc() as i64).clamp(0, h as i64 - 1) as usize;
        let id = ids[py * w + px];
        let m = Matrix4::from_row_slice(w2c.get(idx));
        let c2w = m
            .try_inverse()
            .ok_or_else(|| err(format!("{}: world2cam_trans[{idx}] is singular", npz.display())))?
            .transpose();
        out.push(
            rgb,
            (name_of(&f), h, w, depth),
            Some(ids.iter().map(|&v| v == id).collect()),
            Some(Matrix3::from_row_slice(k.get(idx))),
            Some((idx as f64, c2w)),
        );
    }
    out.finish(seq, |t| GtPoses::PerFrame(t))
}

#[derive(Default)]
struct Builder {
    frames: Vec<PathBuf>,
    depth: Vec<(String, usize, usize, Vec<f32>)>,
    human: Vec<Option<Vec<bool>>>,
    k: Vec<Option<Matrix3<f64>>>,
    poses: Vec<Option<(f64, Matrix4<f64>)>>,
}

impl Builder {
    fn push(
        &mut self,
        frame: PathBuf,
        depth: (String, usize, usize, Vec<f32>),
        human: Option<Vec<bool>>,
        k: Option<Matrix3<f64>>,
        pose: Option<(f64, Matrix4<f64>)>,
    ) {
        self.frames.push(frame);
        self.depth.push(depth);
        self.human.push(human);
        self.k.push(k);
        self.poses.push(pose);
    }
    fn finish(self, seq: &Path, poses: impl FnOnce(Trajectory) -> GtPoses) -> Result<GtSequence> {
        if self.frames.is_empty() {
            return Err(err(format!("{}: no frame selected", seq.display())));
        }
        let depth = DepthStack::from_frames(self.depth)?;
        let human: Option<Vec<bool>> = self.human.into_iter().collect::<Option<Vec<_>>>().map(|v| v.concat());
        let intrinsics = self.k.into_iter().collect::<Option<Vec<_>>>();
        let poses = match self.poses.into_iter().collect::<Option<Vec<_>>>() {
            Some(p) => poses(Trajectory {
                stamps: p.iter().map(|x| x.0).collect(),
                poses: p.iter().map(|x| x.1).collect(),
            }),
            None => GtPoses::Unavailable("BEHAVE's Kinects are static: camera-pose metrics are undefined"),
        };
        Ok(GtSequence {
            frames: self.frames,
            depth,
            human,
            intrinsics,
            poses,
        })
    }
}

/// BEHAVE colour intrinsics of Kinect `cam`: the sequence's `info.json` names the intrinsics
/// folder (`"intrinsic"`, relative to the sequence, as the official `SeqInfo` resolves it), which
/// holds `<cam>/calibration.json` with `color.{fx, fy, cx, cy}` (the official `KinectCalib`).
pub fn read_behave_intrinsics(seq: &Path, cam: u32) -> Result<Matrix3<f64>> {
    let info = seq.join("info.json");
    need_file(&info, "BEHAVE sequence info.json (names the intrinsics folder)")?;
    let v = crate::limits::read_json(&info, "BEHAVE info.json")?;
    let rel = v
        .get("intrinsic")
        .and_then(|x| x.as_str())
        .ok_or_else(|| err(format!("{}: no \"intrinsic\" path", info.display())))?;
    let calib = seq.join(rel).join(cam.to_string()).join("calibration.json");
    need_file(&calib, "BEHAVE Kinect calibration.json")?;
    let c = crate::limits::read_json(&calib, "BEHAVE calibration.json")?;
    let col = c
        .get("color")
        .ok_or_else(|| err(format!("{}: no \"color\" calibration", calib.display())))?;
    let f = |k: &str| {
        col.get(k)
            .and_then(|x| x.as_f64())
            .filter(|x| x.is_finite())
            .ok_or_else(|| err(format!("{}: color.{k} missing or not a number", calib.display())))
    };
    let (fx, fy, cx, cy) = (f("fx")?, f("fy")?, f("cx")?, f("cy")?);
    if fx <= 0.0 || fy <= 0.0 {
        return Err(err(format!("{}: focal {fx}, {fy} is not positive", calib.display())));
    }
    Ok(Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0))
}

/// A BEHAVE sequence: frame folders `t*.000/` (sorted) holding `k{cam}.color.jpg`,
/// `k{cam}.depth.png` (uint16 mm) and `k{cam}.person_mask.png` (else `.jpg`; person where the
/// grey value > 127, as the official `get_mask`). The Kinects are static: no pose ground truth.
pub fn read_behave_sequence(seq: &Path, sel: FrameSel, o: &ReaderOptions) -> Result<GtSequence> {
    let dirs = behave_frame_dirs(seq)?;
    let c = o.behave_camera;
    let k = read_behave_intrinsics(seq, c)?;
    let mut out = Builder::default();
    for d in sel.apply(&dirs) {
        let mut rgb = d.join(format!("k{c}.color.jpg"));
        if !rgb.is_file() && d.join(format!("k{c}.color.png")).is_file() {
            rgb = d.join(format!("k{c}.color.png"));
        }
        need_file(&rgb, "BEHAVE colour frame")?;
        let mut mask = d.join(format!("k{c}.person_mask.png"));
        if !mask.is_file() {
            mask = d.join(format!("k{c}.person_mask.jpg"));
        }
        need_file(&mask, "BEHAVE person mask")?;
        let dp = d.join(format!("k{c}.depth.png"));
        need_file(&dp, "BEHAVE depth")?;
        let (h, w, depth) = read_depth_png16(&dp, 1000.0)?;
        let (mh, mw, m) = read_gray_cv2(&mask)?;
        check_mask_size(&mask, (mh, mw), (h, w))?;
        out.push(
            rgb,
            (name_of(&d), h, w, depth),
            Some(m.iter().map(|&v| v > 127).collect()),
            Some(k),
            None,
        );
    }
    out.finish(seq, |t| GtPoses::PerFrame(t))
}

/// The rows of a BEDLAM camera CSV: `[x, y, z, yaw, pitch, roll, focal_length]` (focal NaN when
/// the column is absent and `need_focal` is false).
fn bedlam_camera_rows(path: &Path, need_focal: bool) -> Result<Vec<[f64; 7]>> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_BYTES, "BEDLAM camera CSV")?;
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
    let mut ci = vec![
        col("x")?,
        col("y")?,
        col("z")?,
        col("yaw")?,
        col("pitch")?,
        col("roll")?,
    ];
    let focal = if need_focal {
        Some(col("focal_length")?)
    } else {
        col("focal_length").ok()
    };
    ci.extend(focal);
    let mut rows = Vec::new();
    for (i, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').map(|s| s.trim()).collect();
        let mut v = [f64::NAN; 7];
        for (k, &c) in ci.iter().enumerate() {
            v[k] = f
                .get(c)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "{}: row {}: bad value in column {}",
                        path.display(),
                        i + 2,
                        header[c]
                    ))
                })?;
        }
        rows.push(v);
    }
    Ok(rows)
}

/// BEDLAM's sensor (mm): 36 × 20.25, the principal point at the centre (`get_cam_int`).
pub const BEDLAM_SENSOR_MM: (f64, f64) = (36.0, 20.25);

/// The camera matrix of a `w`×`h` BEDLAM frame with lens `focal_mm`: fx = f/36·w, fy = f/20.25·h,
/// (cx, cy) = (w/2, h/2) — `get_cam_int(fl, 36, 20.25, W/2, H/2)` of the official tools, whose W×H
/// is 1280×720.
pub fn bedlam_intrinsics(focal_mm: f64, w: usize, h: usize) -> Matrix3<f64> {
    let (sw, sh) = BEDLAM_SENSOR_MM;
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    Matrix3::new(
        focal_mm / sw * cx * 2.0,
        0.0,
        cx,
        0.0,
        focal_mm / sh * cy * 2.0,
        cy,
        0.0,
        0.0,
        1.0,
    )
}

/// A BEDLAM sequence of scene folder `scene`: frames `png/<seq>/*.png` (sorted), depth
/// `depth/<seq>/<stem>_depth.npy` (converted from the EXR; × `bedlam_depth_scale`), human mask
/// `masks/<seq>/<stem>_env.png` (the environment mask: the people are where it is ≤ 127, as CUT3R's
/// and Human3R's `255 − mask`), camera CSV row i for frame i (pose and `focal_length`).
pub fn read_bedlam_sequence(scene: &Path, seq: &str, sel: FrameSel, o: &ReaderOptions) -> Result<GtSequence> {
    let png = scene.join("png").join(seq);
    let frames = sorted_files(&png, |n| n.ends_with(".png"))?;
    if frames.is_empty() {
        return Err(err(format!("{}: no .png frame", png.display())));
    }
    let ddir = scene.join("depth").join(seq);
    let mdir = scene.join("masks").join(seq);
    if !mdir.is_dir() {
        return Err(err(format!(
            "{}: no BEDLAM masks folder (masks/<seq>/<frame>_env.png)",
            mdir.display()
        )));
    }
    let ndepth = sorted_files(&ddir, |n| n.ends_with("_depth.npy"))?.len();
    if ndepth != frames.len() {
        if ndepth == 0 {
            // say what is there instead (EXR, nothing)
            read_bedlam_depth(scene, seq, FrameSel::ALL, o)?;
        }
        return Err(err(format!(
            "{}: {ndepth} *_depth.npy files but {} has {} frames",
            ddir.display(),
            png.display(),
            frames.len()
        )));
    }
    let csv = scene
        .join("ground_truth")
        .join("camera")
        .join(format!("{seq}_camera.csv"));
    let rows = bedlam_camera_rows(&csv, true)?;
    if rows.len() != frames.len() {
        return Err(err(format!(
            "{}: {} rows but {} has {} frames (one row per frame)",
            csv.display(),
            rows.len(),
            png.display(),
            frames.len()
        )));
    }
    let idx: Vec<usize> = (0..frames.len()).collect();
    let mut out = Builder::default();
    for i in sel.apply(&idx) {
        let f = &frames[i];
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let dp = ddir.join(format!("{stem}_depth.npy"));
        need_file(&dp, "BEDLAM depth")?;
        let mp = mdir.join(format!("{stem}_env.png"));
        need_file(&mp, "BEDLAM environment mask")?;
        let a = read_npy(&dp)?;
        let (h, w) = match a.shape[..] {
            [h, w] | [h, w, _] => (h, w),
            _ => return Err(err(format!("{}: shape {:?}, want [H,W]", dp.display(), a.shape))),
        };
        let c = a.len() / (h * w).max(1);
        let depth: Vec<f32> = (0..h * w)
            .map(|p| (a.data[p * c] * o.bedlam_depth_scale) as f32)
            .collect();
        let (mh, mw, m) = read_gray_cv2(&mp)?;
        check_mask_size(&mp, (mh, mw), (h, w))?;
        let (iw, ih) = image::image_dimensions(f).map_err(|e| err(format!("{}: {e}", f.display())))?;
        if (iw as usize, ih as usize) != (w, h) {
            return Err(err(format!(
                "{}: frame is {iw}×{ih} but its depth {} is {w}×{h}",
                f.display(),
                dp.display()
            )));
        }
        let r = rows[i];
        out.push(
            f.clone(),
            (name_of(&dp), h, w, depth),
            Some(m.iter().map(|&v| v <= 127).collect()),
            Some(bedlam_intrinsics(r[6], w, h)),
            Some((i as f64 / 30.0, bedlam_c2w(r[0], r[1], r[2], r[3], r[4], r[5]))),
        );
    }
    out.finish(scene, |t| GtPoses::PerFrame(t))
}

/// A TUM RGB-D / Bonn sequence: sorted `rgb/` frames and `depth/` maps, each selected by index
/// (MonST3R's convention), and the whole `groundtruth.txt` for timestamp association.
pub fn read_tum_sequence(seq: &Path, sel: FrameSel) -> Result<GtSequence> {
    let rgb = sel.apply(&sorted_files(&seq.join("rgb"), |n| {
        n.ends_with(".png") || n.ends_with(".jpg")
    })?);
    let depth = read_tum_depth(seq, sel)?;
    if depth.t != rgb.len() {
        return Err(err(format!(
            "{}: {} rgb frames selected but {} depth maps",
            seq.display(),
            rgb.len(),
            depth.t
        )));
    }
    Ok(GtSequence {
        frames: rgb,
        depth,
        human: None,
        intrinsics: None,
        poses: GtPoses::Stamped(read_tum_groundtruth(seq)?),
    })
}
