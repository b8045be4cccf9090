//! `huprior3r eval`: the paper's depth and pose metrics computed the way the reference tools compute
//! them (MonST3R's `depth_evaluation`, evo's APE/RPE as called by MonST3R/Align3R `eval_metrics`),
//! dataset readers and the protocol presets (docs/pipeline.md §5–§6).
//!
//! Every bad input is an error naming the sequence, never a silent skip.

#[doc(hidden)]
pub mod cli;
pub mod depth;
pub mod npy;
pub mod plot;
pub mod pose;
pub mod readers;
pub mod run;

use std::path::{Path, PathBuf};

use depth::{evaluate_sequence, resize_cubic, Align, DepthMetrics, DepthOptions};
use readers::{DepthStack, Format, FrameSel, ReaderOptions, TumPoseSel};

use crate::{Error, Result};

/// How a protocol selects the pose ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseSel {
    /// Pose ground truth of a TUM RGB-D / Bonn sequence.
    Tum(TumPoseSel),
    /// Pose ground truth by frame index (GTA-IM, BEDLAM).
    Frames(FrameSel),
}

/// A named evaluation protocol: dataset layout, sequences, frames, mask, alignment.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// The name the CLI's `--protocol` takes.
    pub name: &'static str,
    /// The dataset layout.
    pub format: Format,
    /// Sequence names (empty: every sequence found under the ground-truth root).
    pub sequences: &'static [&'static str],
    /// Folder name = prefix + sequence name.
    pub dir_prefix: &'static str,
    /// None: the protocol has no depth part.
    pub depth: Option<(FrameSel, DepthOptions)>,
    /// None: the protocol has no pose part.
    pub pose: Option<PoseSel>,
    /// Where the protocol comes from (paper, table), for reports.
    pub note: &'static str,
}

const BONN_SEQS: &[&str] = &["balloon2", "crowd2", "crowd3", "person_tracking2", "synchronous"];
const TUM_SEQS: &[&str] = &[
    "sitting_static",
    "sitting_xyz",
    "sitting_halfsphere",
    "sitting_rpy",
    "walking_static",
    "walking_xyz",
    "walking_halfsphere",
    "walking_rpy",
];

fn monst3r_depth(max: Option<f64>) -> DepthOptions {
    DepthOptions {
        align: Align::Monst3r,
        min_depth: 0.0,
        max_depth: max,
        ..DepthOptions::default()
    }
}

fn align3r_depth() -> DepthOptions {
    DepthOptions {
        align: Align::L1,
        min_depth: 1e-3,
        max_depth: Some(70.0),
        post_clip_min: Some(1e-5),
        post_clip_max: Some(70.0),
        lad2_f32_loss: false,
    }
}

/// The protocol presets (docs/pipeline.md §5–§6). Names: `monst3r-bonn`, `monst3r-tum`, `align3r-bonn`,
/// `align3r-tum`, `gtaim`, `behave`, `bedlam`, and the plain layouts `tum`, `bonn`.
pub fn protocols() -> Vec<Protocol> {
    let all = FrameSel::ALL;
    vec![
        Protocol {
            name: "monst3r-bonn",
            format: Format::Bonn,
            sequences: BONN_SEQS,
            dir_prefix: "rgbd_bonn_",
            depth: Some((FrameSel::range(30, 140), monst3r_depth(Some(70.0)))),
            pose: Some(PoseSel::Tum(TumPoseSel::Lines(FrameSel::range(30, 140)))),
            note: "MonST3R Bonn: sorted frames [30:140], 0<gt<70, lad2 (Adam L1) per sequence; GT pose lines [30:140]",
        },
        Protocol {
            name: "monst3r-tum",
            format: Format::Tum,
            sequences: TUM_SEQS,
            dir_prefix: "rgbd_dataset_freiburg3_",
            depth: None,
            pose: Some(PoseSel::Tum(TumPoseSel::Associated {
                max_diff: 0.02,
                sel: FrameSel {
                    start: 0,
                    end: None,
                    stride: 3,
                    max: Some(90),
                },
            })),
            note: "MonST3R TUM pose: rgb.txt↔groundtruth.txt associated (0.02 s), then [::3][:90]",
        },
        Protocol {
            name: "align3r-bonn",
            format: Format::Bonn,
            sequences: BONN_SEQS,
            dir_prefix: "rgbd_bonn_",
            depth: Some((FrameSel::range(30, 140), align3r_depth())),
            pose: Some(PoseSel::Tum(TumPoseSel::Lines(FrameSel {
                start: 30,
                end: Some(140),
                stride: 1,
                max: Some(30),
            }))),
            note: "Align3R Bonn: rgb_110 = [30:140], 1e-3<gt<70, L1 scale&shift, clamp [1e-5,70]; pose: first 30",
        },
        Protocol {
            name: "align3r-tum",
            format: Format::Tum,
            sequences: TUM_SEQS,
            dir_prefix: "rgbd_dataset_freiburg3_",
            depth: Some((FrameSel::range(30, 80), align3r_depth())),
            pose: Some(PoseSel::Tum(TumPoseSel::Lines(FrameSel {
                start: 30,
                end: Some(80),
                stride: 1,
                max: Some(30),
            }))),
            note: "Align3R TUM: rgb_50 = [30:80]; pose GT = groundtruth.txt LINES [30:80][0:30] without association \
                   (known pitfall, docs/pipeline.md §5.2; prefer monst3r-tum for poses)",
        },
        Protocol {
            name: "bonn",
            format: Format::Bonn,
            sequences: &[],
            dir_prefix: "",
            depth: Some((all, monst3r_depth(Some(70.0)))),
            pose: Some(PoseSel::Tum(TumPoseSel::Lines(all))),
            note: "Bonn layout, all frames, 0<gt<70, lad2",
        },
        Protocol {
            name: "tum",
            format: Format::Tum,
            sequences: &[],
            dir_prefix: "",
            depth: Some((all, monst3r_depth(Some(70.0)))),
            pose: Some(PoseSel::Tum(TumPoseSel::Associated {
                max_diff: 0.02,
                sel: all,
            })),
            note: "TUM layout, all frames, 0<gt<70, lad2; pose GT associated to rgb.txt (0.02 s)",
        },
        Protocol {
            name: "gtaim",
            format: Format::GtaIm,
            sequences: &[],
            dir_prefix: "",
            depth: Some((all, monst3r_depth(Some(20.0)))),
            pose: Some(PoseSel::Frames(all)),
            note: "GTA-IM: scenes/frames VERIFY (not named by the paper); cap 20 m = the official viz's cut (VERIFY)",
        },
        Protocol {
            name: "behave",
            format: Format::Behave,
            sequences: &[],
            dir_prefix: "",
            depth: Some((all, monst3r_depth(None))),
            pose: None,
            note: "BEHAVE: depth only (static Kinects make pose metrics degenerate); camera k1 by default (VERIFY)",
        },
        Protocol {
            name: "bedlam",
            format: Format::Bedlam,
            sequences: &[],
            dir_prefix: "",
            depth: Some((all, monst3r_depth(Some(200.0)))),
            pose: Some(PoseSel::Frames(all)),
            note: "BEDLAM: cap 200 m as CUT3R-processed depth (VERIFY); depth as *_depth.npy, unit by --bedlam-depth-scale",
        },
    ]
}

/// The protocol called `name` (an error lists the known ones).
pub fn protocol(name: &str) -> Result<Protocol> {
    protocols().into_iter().find(|p| p.name == name).ok_or_else(|| {
        Error::Eval(format!(
            "unknown protocol `{name}` (known: {})",
            protocols().iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
        ))
    })
}

/// One located sequence: its name and ground-truth folder (BEDLAM: the scene folder).
#[derive(Debug, Clone, PartialEq)]
pub struct SeqRef {
    /// The sequence name.
    pub name: String,
    /// Its ground-truth folder.
    pub dir: PathBuf,
}

fn looks_like_sequence(format: Format, dir: &Path) -> bool {
    match format {
        Format::Tum | Format::Bonn => dir.join("depth").is_dir() || dir.join("groundtruth.txt").is_file(),
        Format::GtaIm => dir.join("info_frames.npz").is_file() || dir.join("00000.png").is_file(),
        Format::Behave => std::fs::read_dir(dir)
            .map(|r| {
                r.filter_map(|e| e.ok())
                    .any(|e| e.path().is_dir() && e.file_name().to_string_lossy().starts_with("t0"))
            })
            .unwrap_or(false),
        Format::Bedlam => false,
    }
}

/// The sequences of a protocol under `root` (or `root` itself when it is one sequence). `only`
/// overrides the protocol's list. A listed sequence that is missing is an error.
pub fn find_sequences(p: &Protocol, root: &Path, only: &[String]) -> Result<Vec<SeqRef>> {
    if !root.is_dir() {
        return Err(Error::Eval(format!("{}: not a folder", root.display())));
    }
    if p.format != Format::Bedlam && looks_like_sequence(p.format, root) {
        let name = root
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        return Ok(vec![SeqRef {
            name,
            dir: root.to_path_buf(),
        }]);
    }
    let names: Vec<String> = if !only.is_empty() {
        only.to_vec()
    } else if !p.sequences.is_empty() {
        p.sequences.iter().map(|s| s.to_string()).collect()
    } else {
        let base = if p.format == Format::Bedlam {
            root.join("depth")
        } else {
            root.to_path_buf()
        };
        let mut v: Vec<String> = std::fs::read_dir(&base)
            .map_err(|e| Error::Io {
                path: base.display().to_string(),
                source: e,
            })?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| p.format == Format::Bedlam || looks_like_sequence(p.format, &root.join(n)))
            .collect();
        v.sort();
        v
    };
    if names.is_empty() {
        return Err(Error::Eval(format!(
            "{}: no {:?} sequence found",
            root.display(),
            p.format
        )));
    }
    let mut out = Vec::new();
    for n in names {
        if p.format == Format::Bedlam {
            if !root.join("depth").join(&n).is_dir() {
                return Err(Error::Eval(format!("{}: no depth/{n}", root.display())));
            }
            out.push(SeqRef {
                name: n,
                dir: root.to_path_buf(),
            });
            continue;
        }
        let cands = [root.join(format!("{}{n}", p.dir_prefix)), root.join(&n)];
        let dir = cands.iter().find(|d| d.is_dir()).ok_or_else(|| {
            Error::Eval(format!(
                "sequence `{n}` not found under {} (looked for {})",
                root.display(),
                cands[0].display()
            ))
        })?;
        out.push(SeqRef {
            name: n,
            dir: dir.clone(),
        });
    }
    Ok(out)
}

/// Ground-truth depth of one sequence.
pub fn read_gt_depth(format: Format, s: &SeqRef, sel: FrameSel, o: &ReaderOptions) -> Result<DepthStack> {
    match format {
        Format::Tum | Format::Bonn => readers::read_tum_depth(&s.dir, sel),
        Format::GtaIm => readers::read_gta_depth(&s.dir, sel, o),
        Format::Behave => readers::read_behave_depth(&s.dir, sel, o),
        Format::Bedlam => readers::read_bedlam_depth(&s.dir, &s.name, sel, o),
    }
}

/// One sequence's frames with their ground truth (depth, human mask, intrinsics, poses), for
/// `eval run`; every file is read and checked, so a bad input fails here, before any work.
pub fn read_gt_sequence(format: Format, s: &SeqRef, sel: FrameSel, o: &ReaderOptions) -> Result<readers::GtSequence> {
    match format {
        Format::Tum | Format::Bonn => readers::read_tum_sequence(&s.dir, sel),
        Format::GtaIm => readers::read_gta_sequence(&s.dir, sel, o),
        Format::Behave => readers::read_behave_sequence(&s.dir, sel, o),
        Format::Bedlam => readers::read_bedlam_sequence(&s.dir, &s.name, sel, o),
    }
}

/// Ground-truth camera-to-world trajectory of one sequence.
pub fn read_gt_poses(format: Format, s: &SeqRef, sel: PoseSel) -> Result<pose::Trajectory> {
    match (format, sel) {
        (Format::Tum | Format::Bonn, PoseSel::Tum(t)) => readers::read_tum_pose_gt(&s.dir, t),
        (Format::Tum | Format::Bonn, PoseSel::Frames(f)) => readers::read_tum_pose_gt(&s.dir, TumPoseSel::Lines(f)),
        (Format::GtaIm, PoseSel::Frames(f)) => readers::read_gta_poses(&s.dir, f),
        (Format::Bedlam, PoseSel::Frames(f)) => readers::read_bedlam_poses(&s.dir, &s.name, f),
        (Format::Behave, _) => Err(Error::Eval(
            "BEHAVE cameras are static: camera-pose metrics are undefined (Umeyama is degenerate)".into(),
        )),
        (f, s) => Err(Error::Eval(format!("pose selection {s:?} does not apply to {f:?}"))),
    }
}

/// Resize every prediction frame to the ground-truth resolution (cv2 INTER_CUBIC) and evaluate.
/// Different frame counts are an error.
pub fn evaluate_depth_stacks(pred: &DepthStack, gt: &DepthStack, opts: &DepthOptions) -> Result<DepthMetrics> {
    Ok(evaluate_depth_stacks_in_region(pred, gt, None, opts)?.0)
}

/// [`evaluate_depth_stacks`], and with `region` (a `t·h·w` mask at the ground truth's resolution,
/// e.g. the human mask) also the metrics inside it at the whole frame's alignment
/// ([`depth::evaluate_region`]; `None` there when the region holds no valid pixel).
pub fn evaluate_depth_stacks_in_region(
    pred: &DepthStack,
    gt: &DepthStack,
    region: Option<&[bool]>,
    opts: &DepthOptions,
) -> Result<(DepthMetrics, Option<DepthMetrics>)> {
    if pred.t != gt.t {
        return Err(Error::Eval(format!(
            "prediction has {} frames but the ground truth {}",
            pred.t, gt.t
        )));
    }
    let mut resized = Vec::with_capacity(gt.data.len());
    for i in 0..pred.t {
        resized.extend(resize_cubic(pred.frame(i), pred.h, pred.w, gt.h, gt.w));
    }
    // A non-finite prediction at a valid pixel is the prediction's fault: say which frame.
    let px = gt.h * gt.w;
    for (k, (&a, &b)) in resized.iter().zip(&gt.data).enumerate() {
        let b = b as f64;
        if !a.is_finite() && b > opts.min_depth && opts.max_depth.is_none_or(|m| b < m) && b.is_finite() {
            return Err(Error::Eval(format!(
                "prediction frame {} has a non-finite value ({a}) at a valid ground-truth pixel ({}, {})",
                k / px.max(1),
                k % px.max(1) % gt.w.max(1),
                k % px.max(1) / gt.w.max(1)
            )));
        }
    }
    let whole = evaluate_sequence(&resized, &gt.data, opts)?;
    let inside = match region {
        None => None,
        Some(m) => depth::evaluate_region(
            &resized,
            &gt.data,
            m,
            opts,
            whole.scale.unwrap_or(1.0),
            whole.shift.unwrap_or(0.0),
        )?,
    };
    Ok((whole, inside))
}

/// Find the prediction of sequence `s` under `pred_root`: `<root>/<name>/`, `<root>/<dir name>/`,
/// `<root>/<name>.npy`, or `pred_root` itself when it holds frames directly.
pub fn find_prediction(pred_root: &Path, s: &SeqRef, single: bool) -> Result<PathBuf> {
    let dir_name = s
        .dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let cands = [
        pred_root.join(&s.name),
        pred_root.join(&dir_name),
        pred_root.join(format!("{}.npy", s.name)),
    ];
    if let Some(c) = cands.iter().find(|c| c.exists()) {
        return Ok(c.clone());
    }
    if single || pred_root.is_file() {
        return Ok(pred_root.to_path_buf());
    }
    Err(Error::Eval(format!(
        "no prediction for sequence `{}` under {} (looked for {}/, {}.npy)",
        s.name,
        pred_root.display(),
        cands[0].display(),
        cands[0].display()
    )))
}
