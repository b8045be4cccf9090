//! `huprior3r eval run`: reconstruct dataset sequences (TUM RGB-D / Bonn layouts) with a model and
//! score them against their ground truth, printing a Markdown table like the paper's.
//!
//! Frames are the sequence's `rgb/` images in sorted order under the protocol's depth frame
//! selection (MonST3R's by-index convention, the same selection the depth ground truth uses);
//! depth is scored with the protocol's depth options (one alignment per sequence, prediction
//! resized to the ground truth); poses are scored by associating the reconstruction, stamped with
//! the rgb timestamps, to `groundtruth.txt` (evo's nearest-stamp association, 0.02 s, Sim(3)).

use std::path::{Path, PathBuf};

use super::depth::DepthMetrics;
use super::pose::{evaluate_poses, read_tum, PoseMetrics, PoseOptions, Trajectory};
use super::readers::{sorted_files, DepthStack, Format, FrameSel, ReaderOptions};
use super::{evaluate_depth_stacks, find_sequences, protocol, read_gt_depth};
use crate::error::{Error, Result};
use crate::reconstruct::{reconstruct, ReconstructOptions};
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
    /// The device to reconstruct on.
    pub device: huprior3r_engine::DeviceOptions,
}

/// One sequence's scores.
pub struct SeqScore {
    /// Sequence name.
    pub name: String,
    /// Frames reconstructed.
    pub frames: usize,
    /// Its depth metrics.
    pub depth: DepthMetrics,
    /// Its pose metrics.
    pub pose: PoseMetrics,
}

/// Reconstructs and scores every selected sequence; returns the Markdown table.
pub fn run_eval(opts: &RunOptions) -> Result<(String, Vec<SeqScore>)> {
    let p = protocol(&opts.protocol)?;
    if !matches!(p.format, Format::Tum | Format::Bonn) {
        return Err(Error::Eval(format!(
            "eval run supports the TUM RGB-D / Bonn layouts; protocol `{}` is {:?}",
            p.name, p.format
        )));
    }
    let (sel, depth_opts) = p
        .depth
        .ok_or_else(|| Error::Eval(format!("protocol `{}` has no depth part", p.name)))?;
    let sel = FrameSel {
        max: match (sel.max, opts.max_frames) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        },
        ..sel
    };
    if opts.max_frames.is_some_and(|m| m < 3) {
        return Err(Error::input(
            "--max-frames",
            "must be at least 3 (a trajectory needs three poses)",
        ));
    }
    crate::validate::model_path(&opts.model)?;
    crate::validate::out_dir(&opts.out)?;
    let seqs = find_sequences(&p, &opts.root, &opts.seqs)?;
    let device = huprior3r_engine::device::Device::new(&opts.device)?;
    let model = Network::load(&device, &opts.model, LoadOptions::default())?;
    let mut scores = Vec::new();
    for s in seqs {
        let rgb = sel.apply(&sorted_files(&s.dir.join("rgb"), |n| {
            n.ends_with(".png") || n.ends_with(".jpg")
        })?);
        if rgb.len() < 3 {
            return Err(Error::Input {
                name: s.dir.display().to_string(),
                msg: format!("{} rgb frames selected; a trajectory needs at least 3", rgb.len()),
            });
        }
        let out = opts.out.join(&s.name);
        let rec = ReconstructOptions {
            frames: s.dir.join("rgb"),
            frame_list: Some(rgb.clone()),
            out: out.clone(),
            model_path: Some(opts.model.clone()),
            graph: opts.graph.clone(),
            stride: 1,
            max_frames: None,
            image_size: None,
            priors: None,
            align: AlignOptions {
                iters: opts.align_iters,
                ..AlignOptions::default()
            },
            quiet: true,
            batch_size: 1,
        };
        reconstruct(&model, &rec)?;
        let mut frames = Vec::new();
        for k in 0..rgb.len() {
            let d = crate::depth_io::load_depth(&out.join(format!("depth_{k:04}.npy")), None)?;
            frames.push((format!("depth_{k:04}"), d.shape[0], d.shape[1], d.data));
        }
        let pred = DepthStack::from_frames(frames)?;
        let gt = read_gt_depth(p.format, &s, sel, &ReaderOptions::default())?;
        let depth =
            evaluate_depth_stacks(&pred, &gt, &depth_opts).map_err(|e| Error::Eval(format!("{}: {e}", s.name)))?;
        let est = read_tum(&out.join("poses_tum.txt"))?;
        let stamps: Vec<f64> = rgb
            .iter()
            .enumerate()
            .map(|(k, f)| stem_stamp(f).unwrap_or(k as f64))
            .collect();
        let est = Trajectory {
            stamps,
            poses: est.poses,
        };
        let gtp = read_tum(&s.dir.join("groundtruth.txt"))?;
        let pose =
            evaluate_poses(&gtp, &est, &PoseOptions::default()).map_err(|e| Error::Eval(format!("{}: {e}", s.name)))?;
        // Trajectory plot: estimate after alignment vs ground truth.
        let svg = out.join("trajectory.svg");
        let plot = super::plot::trajectory_svg(&pose.gt, &pose.aligned_est, &s.name);
        std::fs::write(&svg, plot).map_err(|e| Error::Io {
            path: svg.display().to_string(),
            source: e,
        })?;
        scores.push(SeqScore {
            name: s.name.clone(),
            frames: rgb.len(),
            depth,
            pose,
        });
    }
    let mut t = String::from(
        "| sequence | frames | Abs Rel ↓ | δ<1.25 ↑ | ATE ↓ | RTE ↓ | RRE (°) ↓ |\n|---|---|---|---|---|---|---|\n",
    );
    for s in &scores {
        t.push_str(&format!(
            "| {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} |\n",
            s.name, s.frames, s.depth.abs_rel, s.depth.delta1, s.pose.ate.rmse, s.pose.rte.rmse, s.pose.rre.rmse
        ));
    }
    Ok((t, scores))
}

/// A TUM frame name is its timestamp (`1305031102.175304.png`).
fn stem_stamp(p: &Path) -> Option<f64> {
    p.file_stem()?.to_str()?.parse().ok()
}
