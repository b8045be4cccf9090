//! `huprior3r eval run`: reconstruct dataset sequences with a model and score them against their
//! ground truth, printing a Markdown table like the paper's. Layouts: TUM RGB-D, Bonn, GTA-IM,
//! BEHAVE, BEDLAM (docs/pipeline.md §6).
//!
//! Every selected sequence's frames and ground truth (depth, human mask, intrinsics, poses) are
//! read and checked before the device opens, so a bad input is one error and no output. Frames
//! are selected by index under the protocol's depth selection (MonST3R's convention, the same
//! selection the depth ground truth uses); depth is scored with the protocol's options (one
//! alignment per sequence, prediction resized to the ground truth) over the frame and, where the
//! layout has human masks, inside them at the frame's alignment. Poses: TUM/Bonn associate the
//! reconstruction, stamped with the rgb timestamps, to `groundtruth.txt` (evo's nearest stamp,
//! 0.02 s); GTA-IM and BEDLAM pair them frame by frame; BEHAVE's static Kinects have none. All
//! Sim(3) as evo. The focal error compares the reconstruction's focal in original pixels with the
//! dataset's intrinsics.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::depth::{Align, DepthMetrics, DepthOptions};
use super::pose::{evaluate_poses, read_tum, PoseMetrics, PoseOptions, Trajectory};
use super::readers::{DepthStack, FrameSel, GtPoses, GtSequence, ReaderOptions};
use super::{evaluate_depth_stacks_in_region, find_sequences, protocol, read_gt_sequence};
use crate::error::{Error, Result};
use crate::reconstruct::{reconstruct, FramePriors, ReconstructOptions};
use huprior3r_geometry::align::AlignOptions;
use huprior3r_model::{LoadOptions, Network};

/// What `huprior3r eval run` reconstructs and scores.
pub struct RunOptions {
    /// The model folder or file.
    pub model: PathBuf,
    /// The dataset root.
    pub root: PathBuf,
    /// The protocol name (see [`crate::eval::protocol`]).
    pub protocol: String,
    /// Sequences (empty: the protocol's).
    pub seqs: Vec<String>,
    /// Output folder (one reconstruction per sequence, the table, plots).
    pub out: PathBuf,
    /// Pair graph of the reconstructions.
    pub graph: String,
    /// At most this many frames per sequence.
    pub max_frames: Option<usize>,
    /// Adam iterations of each alignment.
    pub align_iters: usize,
    /// Preprocessing size of the reconstructions; `None`: the model's.
    pub image_size: Option<usize>,
    /// The depth alignment; `None`: the protocol's.
    pub depth_align: Option<Align>,
    /// How the dataset files are read (GTA-IM clip planes, BEHAVE camera, BEDLAM depth unit).
    pub readers: ReaderOptions,
    /// Per-frame depth priors, for a model with a prior branch: `<priors>/<seq>/mono/<frame
    /// stem>.npy|.png` and optionally `<priors>/<seq>/smpl/…`; each frame's focal is the dataset's
    /// (the mean of fx and fy, original pixels) where the layout has intrinsics.
    pub priors: Option<PathBuf>,
    /// The device to reconstruct on.
    pub device: huprior3r_engine::DeviceOptions,
}

/// One sequence's scores.
#[derive(Debug, Clone, Serialize)]
pub struct SeqScore {
    /// Sequence name.
    #[serde(rename = "sequence")]
    pub name: String,
    /// Frames reconstructed.
    pub frames: usize,
    /// Depth metrics over the whole frame.
    pub depth: DepthMetrics,
    /// Depth metrics inside the ground-truth human mask at the whole frame's alignment (None:
    /// the layout has no masks, or no valid pixel lies inside them).
    pub depth_human: Option<DepthMetrics>,
    /// Pose metrics (None: the layout has no pose ground truth; see `pose_note`).
    pub pose: Option<PoseMetrics>,
    /// Why there are no pose metrics.
    pub pose_note: Option<String>,
    /// Mean over frames of |f̂ − f| / f, f̂ the reconstruction's focal in original pixels and f
    /// the dataset's (the mean of fx and fy of each); None: the layout has no intrinsics.
    pub focal_rel_err: Option<f64>,
}

fn effective_sel(sel: FrameSel, max_frames: Option<usize>) -> FrameSel {
    FrameSel {
        max: match (sel.max, max_frames) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        },
        ..sel
    }
}

/// Reconstructs and scores every selected sequence on a device opened with `opts.device` (after
/// every input is checked); returns the Markdown table.
pub fn run_eval(opts: &RunOptions) -> Result<(String, Vec<SeqScore>)> {
    let plan = plan(opts)?;
    let device = huprior3r_engine::device::Device::new(&opts.device)?;
    run_planned(&device, opts, plan)
}

/// [`run_eval`] on an open device (`opts.device` unused), which keeps its compiled kernels
/// between calls.
pub fn run_eval_on(device: &huprior3r_engine::Device, opts: &RunOptions) -> Result<(String, Vec<SeqScore>)> {
    let plan = plan(opts)?;
    run_planned(device, opts, plan)
}

/// What [`plan`] found: the protocol's layout, selection and depth options, the sequences.
struct Plan {
    format: super::readers::Format,
    sel: FrameSel,
    depth_opts: DepthOptions,
    seqs: Vec<super::SeqRef>,
}

/// The protocol and sequences of `opts`, with every sequence's inputs read and checked.
fn plan(opts: &RunOptions) -> Result<Plan> {
    let p = protocol(&opts.protocol)?;
    let (sel, mut depth_opts) = p
        .depth
        .ok_or_else(|| Error::Eval(format!("protocol `{}` has no depth part", p.name)))?;
    if let Some(a) = opts.depth_align {
        depth_opts.align = a;
    }
    let sel = effective_sel(sel, opts.max_frames);
    if opts.max_frames.is_some_and(|m| m < 3) {
        return Err(Error::input(
            "--max-frames",
            "must be at least 3 (a trajectory needs three poses)",
        ));
    }
    crate::validate::model_path(&opts.model)?;
    crate::validate::out_dir(&opts.out)?;
    let seqs = find_sequences(&p, &opts.root, &opts.seqs)?;
    // Everything read and checked before the device opens and before anything is written; it is
    // read again when the sequence is reconstructed rather than held (a dataset's depth does not
    // fit in memory).
    for s in &seqs {
        let g = read_gt_sequence(p.format, s, sel, &opts.readers)
            .map_err(|e| Error::Eval(format!("sequence `{}`: {e}", s.name)))?;
        if g.frames.len() < 3 {
            return Err(Error::Input {
                name: s.dir.display().to_string(),
                msg: format!(
                    "{} frames selected for sequence `{}`; a trajectory needs at least 3",
                    g.frames.len(),
                    s.name
                ),
            });
        }
        if let Some(root) = &opts.priors {
            check_priors(&root.join(&s.name), &frame_stems(&g.frames))?;
        }
    }
    Ok(Plan {
        format: p.format,
        sel,
        depth_opts,
        seqs,
    })
}

fn run_planned(device: &huprior3r_engine::Device, opts: &RunOptions, plan: Plan) -> Result<(String, Vec<SeqScore>)> {
    let Plan {
        format,
        sel,
        depth_opts,
        seqs,
    } = plan;
    let model = Network::load(device, &opts.model, LoadOptions::default())?;
    let mut scores = Vec::new();
    for s in seqs {
        let g = read_gt_sequence(format, &s, sel, &opts.readers)
            .map_err(|e| Error::Eval(format!("sequence `{}`: {e}", s.name)))?;
        let out = opts.out.join(&s.name);
        let frames = distinct_frame_names(&g.frames, &opts.out.join(format!("{}.frames", s.name)))?;
        let mut rec = ReconstructOptions::new(frames.first().and_then(|f| f.parent()).unwrap_or(&s.dir), out.clone())
            .graph(opts.graph.clone())
            .align(AlignOptions {
                iters: opts.align_iters,
                ..AlignOptions::default()
            })
            .quiet(true);
        if let Some(root) = &opts.priors {
            rec = rec.priors(sequence_priors(&root.join(&s.name), &g, &frames, &opts.out, &s.name)?);
        }
        rec.frame_list = Some(frames);
        rec.model_path = Some(opts.model.clone());
        rec.image_size = opts.image_size;
        reconstruct(&model, &rec)?;
        let score = score_reconstruction(&s.name, &g, &out, &depth_opts)?;
        // Trajectory plot: estimate after alignment vs ground truth.
        if let Some(pose) = &score.pose {
            let svg = out.join("trajectory.svg");
            let plot = super::plot::trajectory_svg(&pose.gt, &pose.aligned_est, &s.name);
            crate::outputs::write_bytes(&svg, plot.as_bytes())?;
        }
        scores.push(score);
    }
    Ok((table(&scores), scores))
}

/// The Markdown table of [`run_eval`].
pub fn table(scores: &[SeqScore]) -> String {
    let mut t = String::from(
        "| sequence | frames | Abs Rel ↓ | δ<1.25 ↑ | Abs Rel human ↓ | δ<1.25 human ↑ | ATE ↓ | RTE ↓ | RRE (°) ↓ | focal err ↓ |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or("–".into());
    for s in scores {
        let h = s.depth_human.as_ref();
        let p = s.pose.as_ref();
        t.push_str(&format!(
            "| {} | {} | {:.4} | {:.4} | {} | {} | {} | {} | {} | {} |\n",
            s.name,
            s.frames,
            s.depth.abs_rel,
            s.depth.delta1,
            opt(h.map(|m| m.abs_rel), 4),
            opt(h.map(|m| m.delta1), 4),
            opt(p.map(|m| m.ate.rmse), 4),
            opt(p.map(|m| m.rte.rmse), 4),
            opt(p.map(|m| m.rre.rmse), 3),
            opt(s.focal_rel_err, 4),
        ));
    }
    t
}

/// Whether the frames' names (less the extension) are all different.
fn stems_distinct(frames: &[PathBuf]) -> bool {
    let mut seen = std::collections::HashSet::new();
    frames
        .iter()
        .all(|f| seen.insert(f.file_stem().map(|s| s.to_os_string())))
}

fn folder_name(f: &Path) -> String {
    f.parent()
        .and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// The names the reconstruction knows the frames by (its `intrinsics.json` `frame`, the prior
/// files' stems): the file stems, or the folder names when the stems repeat
/// (as `eval run` links BEHAVE's frames).
pub fn frame_stems(frames: &[PathBuf]) -> Vec<String> {
    if stems_distinct(frames) {
        frames
            .iter()
            .map(|f| {
                f.file_stem()
                    .map(|s| s.to_string_lossy().to_string())
                    .unwrap_or_default()
            })
            .collect()
    } else {
        frames.iter().map(|f| folder_name(f)).collect()
    }
}

/// `frames` themselves when their names (less the extension) differ, else links (copies where
/// links fail) named after their folders in `dir`: BEHAVE's frames are all `k1.color.jpg`, one
/// per `t*.000/` folder, and a reconstruction keys its frames by name.
fn distinct_frame_names(frames: &[PathBuf], dir: &Path) -> Result<Vec<PathBuf>> {
    if stems_distinct(frames) {
        return Ok(frames.to_vec());
    }
    let io = |p: &Path, e| Error::Io {
        path: p.display().to_string(),
        source: e,
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let mut out = Vec::new();
    for f in frames {
        let ext = f
            .extension()
            .map(|e| e.to_string_lossy().to_string())
            .unwrap_or_default();
        let to = dir.join(format!("{}.{ext}", folder_name(f)));
        let _ = std::fs::remove_file(&to);
        if std::fs::hard_link(f, &to).is_err() {
            std::fs::copy(f, &to).map_err(|e| io(&to, e))?;
        }
        out.push(to);
    }
    Ok(out)
}

fn prior_file(dir: &Path, stem: &str) -> Option<PathBuf> {
    ["npy", "png"]
        .iter()
        .map(|e| dir.join(format!("{stem}.{e}")))
        .find(|p| p.is_file())
}

/// Every frame has a mono depth in `<dir>/mono/` (and an SMPL depth in `<dir>/smpl/` when that
/// folder exists).
fn check_priors(dir: &Path, stems: &[String]) -> Result<()> {
    let mono = dir.join("mono");
    if !mono.is_dir() {
        return Err(Error::input(
            mono.display().to_string(),
            "no mono-depth folder for this sequence (--priors DIR holds <seq>/mono/<frame>.npy|.png)",
        ));
    }
    let smpl = dir.join("smpl");
    for d in [Some(&mono), smpl.is_dir().then_some(&smpl)].into_iter().flatten() {
        for s in stems {
            if prior_file(d, s).is_none() {
                return Err(Error::input(
                    d.join(format!("{s}.npy")).display().to_string(),
                    "no prior for this frame (.npy or .png)",
                ));
            }
        }
    }
    Ok(())
}

/// The reconstruction's priors of one sequence; with the dataset's intrinsics, their focals are
/// written to `<out>/<seq>.focals.json`.
fn sequence_priors(dir: &Path, g: &GtSequence, frames: &[PathBuf], out: &Path, seq: &str) -> Result<FramePriors> {
    let mut fp = FramePriors::new(dir.join("mono"));
    if dir.join("smpl").is_dir() {
        fp.smpl_dir = Some(dir.join("smpl"));
    }
    if let Some(ks) = &g.intrinsics {
        let focals: serde_json::Map<String, serde_json::Value> = frame_stems(frames)
            .into_iter()
            .zip(ks)
            .map(|(s, k)| (s, serde_json::json!((k[(0, 0)] + k[(1, 1)]) / 2.0)))
            .collect();
        std::fs::create_dir_all(out).map_err(|e| Error::Io {
            path: out.display().to_string(),
            source: e,
        })?;
        let path = out.join(format!("{seq}.focals.json"));
        let text = serde_json::to_string_pretty(&focals).map_err(|e| Error::Eval(e.to_string()))?;
        crate::outputs::write_bytes(&path, text.as_bytes())?;
        fp.focals = Some(path);
    }
    Ok(fp)
}

fn rec_err(rec: &Path, e: impl std::fmt::Display) -> Error {
    Error::Eval(format!("reconstruction {}: {e}", rec.display()))
}

/// Scores one reconstruction folder (`depth_%04d.npy`, `poses_tum.txt`, `intrinsics.json`, one
/// entry per frame of `g`) against its sequence's ground truth.
pub fn score_reconstruction(name: &str, g: &GtSequence, rec: &Path, depth_opts: &DepthOptions) -> Result<SeqScore> {
    let n = g.frames.len();
    let named = |e: Error| Error::Eval(format!("sequence `{name}`: {e}"));
    let mut frames = Vec::new();
    for k in 0..n {
        let d = crate::depth_io::load_depth(&rec.join(format!("depth_{k:04}.npy")), None)?;
        frames.push((format!("depth_{k:04}"), d.shape[0], d.shape[1], d.data));
    }
    let pred = DepthStack::from_frames(frames)?;
    let (depth, depth_human) =
        evaluate_depth_stacks_in_region(&pred, &g.depth, g.human.as_deref(), depth_opts).map_err(named)?;
    if g.human.is_some() && depth_human.is_none() {
        log::warn!("sequence `{name}`: no valid ground-truth depth inside the human masks; no human-region score");
    }
    let est = read_tum(&rec.join("poses_tum.txt"))?;
    if est.len() != n {
        return Err(rec_err(
            rec,
            format!("poses_tum.txt has {} poses for {n} frames", est.len()),
        ));
    }
    let (pose, pose_note) = match &g.poses {
        GtPoses::Stamped(gt) => {
            let stamps: Vec<f64> = g
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| stem_stamp(f).unwrap_or(k as f64))
                .collect();
            let est = Trajectory {
                stamps,
                poses: est.poses,
            };
            (
                Some(evaluate_poses(gt, &est, &PoseOptions::default()).map_err(named)?),
                None,
            )
        }
        GtPoses::PerFrame(gt) => {
            let o = PoseOptions {
                max_diff: None,
                ..PoseOptions::default()
            };
            (Some(evaluate_poses(gt, &est, &o).map_err(named)?), None)
        }
        GtPoses::Unavailable(why) => (None, Some(why.to_string())),
    };
    let focal_rel_err = match &g.intrinsics {
        None => None,
        Some(ks) => Some(focal_error(rec, ks)?),
    };
    Ok(SeqScore {
        name: name.to_string(),
        frames: n,
        depth,
        depth_human,
        pose,
        pose_note,
        focal_rel_err,
    })
}

/// Mean |f̂ − f| / f over frames, f̂ from `intrinsics.json`'s `K_original` (the network's focal
/// mapped back through the resize), f = (fx + fy)/2 of the dataset's K and of K_original alike.
fn focal_error(rec: &Path, ks: &[nalgebra::Matrix3<f64>]) -> Result<f64> {
    let path = rec.join("intrinsics.json");
    let v = crate::limits::read_json(&path, "reconstruction intrinsics.json")?;
    let arr = v
        .as_array()
        .ok_or_else(|| rec_err(rec, "intrinsics.json is not a list"))?;
    if arr.len() != ks.len() {
        return Err(rec_err(
            rec,
            format!("intrinsics.json has {} frames for {}", arr.len(), ks.len()),
        ));
    }
    let mut sum = 0.0;
    for (i, (e, k)) in arr.iter().zip(ks).enumerate() {
        let at = |r: usize, c: usize| {
            e.get("K_original")
                .and_then(|m| m.get(r))
                .and_then(|m| m.get(c))
                .and_then(|x| x.as_f64())
        };
        let (Some(fx), Some(fy)) = (at(0, 0), at(1, 1)) else {
            return Err(rec_err(rec, format!("intrinsics.json frame {i} has no K_original")));
        };
        let f = (k[(0, 0)] + k[(1, 1)]) / 2.0;
        sum += ((fx + fy) / 2.0 - f).abs() / f;
    }
    Ok(sum / ks.len() as f64)
}

/// A TUM frame name is its timestamp (`1305031102.175304.png`).
fn stem_stamp(p: &Path) -> Option<f64> {
    p.file_stem()?.to_str()?.parse().ok()
}
