//! `huprior3r eval depth|pose|gt-traj` command lines.

// The argument docs are clap's `--help` text, written for the terminal, not as rustdoc markdown.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::invalid_html_tags)]

use std::fmt::Write as _;
use std::fs;
use std::path::PathBuf;

use clap::Subcommand;
use serde_json::{json, Value};

use super::depth::{weighted_average, Align, DepthMetrics, DepthOptions};
use super::pose::{evaluate_poses, read_tum, write_tum, PoseAlign, PoseOptions, Trajectory};
use super::readers::{read_npy_stack, read_prediction, Format, FrameSel, ReaderOptions};
use super::{evaluate_depth_stacks, find_prediction, find_sequences, protocol, read_gt_depth, read_gt_poses, Protocol};
use crate::{Error, Result};

/// The dataset readers' flags, shared by `eval depth` and `eval run`.
#[derive(clap::Args, Debug)]
pub struct ReaderFlags {
    /// GTA-IM near clip (when no info_frames.json).
    #[arg(long)]
    gta_near: Option<f64>,
    /// BEHAVE Kinect index.
    #[arg(long, default_value_t = 1)]
    behave_camera: u32,
    /// BEDLAM: stored depth × this = metres (0.01: the EXR's centimetres, kept by the .npy).
    #[arg(long, default_value_t = 0.01)]
    bedlam_depth_scale: f64,
}

impl ReaderFlags {
    fn options(&self) -> ReaderOptions {
        ReaderOptions {
            gta_near: self.gta_near,
            behave_camera: self.behave_camera,
            bedlam_depth_scale: self.bedlam_depth_scale,
            ..ReaderOptions::default()
        }
    }
}

#[derive(Subcommand, Debug)]
pub enum EvalCmd {
    /// Reconstruct dataset sequences (TUM, Bonn, GTA-IM, BEHAVE, BEDLAM layouts) with a model and
    /// score them; prints a Markdown table (Abs Rel and δ<1.25 over the frame and inside the human
    /// masks, ATE, RTE, RRE, focal error).
    Run {
        #[arg(long)]
        model: PathBuf,
        /// Dataset root (or one sequence folder; BEDLAM: the scene folder).
        #[arg(long)]
        gt: PathBuf,
        /// Protocol preset: monst3r-bonn, align3r-bonn, align3r-tum, tum, bonn, gtaim, behave, bedlam.
        #[arg(long)]
        protocol: String,
        /// Sequences (comma separated; default: the protocol's).
        #[arg(long, value_delimiter = ',')]
        seq: Vec<String>,
        #[arg(short = 'o', long = "out", default_value = "eval_out")]
        out: PathBuf,
        #[arg(long, default_value = "swinstride-5-noncyclic")]
        graph: String,
        #[arg(long)]
        max_frames: Option<usize>,
        #[arg(long, default_value_t = 300)]
        align_iters: usize,
        /// Preprocessing size of the reconstructions (default: the model's).
        #[arg(long)]
        image_size: Option<usize>,
        /// Depth alignment: median, lstsq, l1, monst3r (or none); overrides the protocol's.
        #[arg(long)]
        align: Option<String>,
        #[command(flatten)]
        readers: ReaderFlags,
        /// Depth priors for a model with a prior branch: DIR/<seq>/mono/<frame>.npy|.png and
        /// optionally DIR/<seq>/smpl/; the focals are the dataset's intrinsics.
        #[arg(long, value_name = "DIR")]
        priors: Option<PathBuf>,
        /// Also write the numbers as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Video depth metrics (Abs Rel, Sq Rel, RMSE, log RMSE, δ<1.25^k), one alignment per sequence.
    Depth {
        /// Prediction root: <seq>/frame_%04d.npy (or <seq>.npy stacks); a single sequence's folder.
        #[arg(long)]
        pred: Option<PathBuf>,
        /// Ground-truth dataset root (or one sequence folder).
        #[arg(long)]
        gt: Option<PathBuf>,
        /// Protocol preset: monst3r-bonn, align3r-bonn, align3r-tum, tum, bonn, gtaim, behave, bedlam.
        #[arg(long)]
        protocol: Option<String>,
        /// Only these sequences (comma-separated), overriding the protocol's list.
        #[arg(long, value_delimiter = ',')]
        seq: Vec<String>,
        /// Prediction stack [T,H,W] .npy (with --gt-npy instead of --pred/--gt).
        #[arg(long)]
        pred_npy: Option<PathBuf>,
        /// Ground-truth stack [T,H,W] .npy in metres.
        #[arg(long)]
        gt_npy: Option<PathBuf>,
        /// Alignment: median, lstsq, l1, monst3r (or none); overrides the protocol's.
        #[arg(long)]
        align: Option<String>,
        /// Valid pixels: gt < max-depth (overrides the protocol's cap; 0 or negative = no cap).
        #[arg(long)]
        max_depth: Option<f64>,
        /// Valid pixels: gt > min-depth (default: the protocol's, else 0).
        #[arg(long)]
        min_depth: Option<f64>,
        /// Clamp the aligned prediction to at most this.
        #[arg(long)]
        post_clip_max: Option<f64>,
        /// monst3r alignment: float32 loss (Sintel-like float32 GT) instead of float64 (Bonn/TUM PNG).
        #[arg(long)]
        lad2_f32_loss: bool,
        #[command(flatten)]
        readers: ReaderFlags,
        /// Write the numbers as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Camera pose metrics as evo: ATE (APE translation after Umeyama), RTE, RRE (RPE Δ=1 frame).
    Pose {
        /// Estimated trajectory (TUM: t tx ty tz qx qy qz qw).
        #[arg(long)]
        est: PathBuf,
        /// Ground-truth trajectory (TUM).
        #[arg(long)]
        gt: PathBuf,
        /// sim3 (default, evo correct_scale), se3 or none.
        #[arg(long, default_value = "sim3")]
        align: String,
        /// Pair the poses by index (equal lengths required) instead of by timestamp.
        #[arg(long)]
        no_timestamps: bool,
        /// Timestamp association max difference in seconds.
        #[arg(long, default_value_t = 0.02)]
        max_diff: f64,
        /// The estimate is MonST3R's pred_traj.txt order (t x y z qw qx qy qz).
        #[arg(long)]
        est_wxyz: bool,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write an SVG plot of ground truth vs aligned estimate.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Write the aligned estimate as a TUM file.
        #[arg(long)]
        aligned_out: Option<PathBuf>,
    },
    /// Write a protocol's ground-truth trajectory of one sequence as a TUM file.
    GtTraj {
        /// The sequence folder (BEDLAM: the scene folder, with --seq).
        #[arg(long)]
        gt: PathBuf,
        #[arg(long)]
        protocol: String,
        #[arg(long)]
        seq: Option<String>,
        #[arg(long)]
        out: PathBuf,
    },
}

fn other(m: impl Into<String>) -> Error {
    Error::Eval(m.into())
}

fn write_json(path: &PathBuf, v: &Value) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| other(e.to_string()))?;
    fs::write(path, s + "\n").map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: e,
    })
}

fn metrics_json(m: &DepthMetrics) -> Value {
    serde_json::to_value(m).unwrap_or(Value::Null)
}

/// A Markdown table of depth results (one row per sequence + the weighted average).
pub fn depth_table(rows: &[(String, DepthMetrics)], avg: Option<&DepthMetrics>) -> String {
    let mut s = String::from(
        "| sequence | Abs Rel ↓ | Sq Rel ↓ | RMSE ↓ | log RMSE ↓ | δ<1.25 ↑ | δ<1.25² ↑ | δ<1.25³ ↑ | scale | shift | valid px |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let fmt_opt = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or("–".into());
    let mut row = |n: &str, m: &DepthMetrics| {
        let _ = writeln!(
            s,
            "| {n} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {} | {} |",
            m.abs_rel,
            m.sq_rel,
            m.rmse,
            m.log_rmse,
            m.delta1,
            m.delta2,
            m.delta3,
            fmt_opt(m.scale),
            fmt_opt(m.shift),
            m.valid_pixels
        );
    };
    for (n, m) in rows {
        row(n, m);
    }
    if let Some(a) = avg {
        row("**average (pixel-weighted)**", a);
    }
    s
}

/// Swap a MonST3R wxyz trajectory (read as if xyzw) back into proper order.
fn reread_wxyz(path: &std::path::Path) -> Result<Trajectory> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_BYTES, "TUM trajectory")?;
    let mut out = String::new();
    for l in text.lines() {
        let t = l.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let v: Vec<&str> = t.split_whitespace().collect();
        if v.len() != 8 {
            return Err(other(format!(
                "{}: want 8 values per line (t x y z qw qx qy qz): `{t}`",
                path.display()
            )));
        }
        let _ = writeln!(
            out,
            "{} {} {} {} {} {} {} {}",
            v[0], v[1], v[2], v[3], v[5], v[6], v[7], v[4]
        );
    }
    super::pose::parse_tum(&out, &path.display().to_string())
}

fn pose_json(m: &super::pose::PoseMetrics) -> Value {
    let st = |s: &super::pose::Stats| json!({"rmse": s.rmse, "mean": s.mean, "median": s.median, "max": s.max, "min": s.min, "std": s.std});
    json!({"ate": st(&m.ate), "rte": st(&m.rte), "rre": st(&m.rre), "scale": m.scale, "align": m.align, "poses": m.poses})
}

pub fn run(cmd: &EvalCmd, device: &huprior3r_engine::DeviceOptions) -> Result<()> {
    match cmd {
        EvalCmd::Depth {
            pred,
            gt,
            protocol: proto,
            seq,
            pred_npy,
            gt_npy,
            align,
            max_depth,
            min_depth,
            post_clip_max,
            lad2_f32_loss,
            readers,
            json: json_out,
        } => {
            let p: Option<Protocol> = proto.as_deref().map(protocol).transpose()?;
            let (sel, mut opts) = match &p {
                Some(p) => p
                    .depth
                    .ok_or_else(|| other(format!("protocol `{}` has no depth part", p.name)))?,
                None => (FrameSel::ALL, DepthOptions::default()),
            };
            if let Some(a) = align {
                opts.align = Align::parse(a)?;
            }
            if let Some(m) = max_depth {
                opts.max_depth = if *m > 0.0 { Some(*m) } else { None };
            }
            if let Some(m) = min_depth {
                opts.min_depth = *m;
            }
            if let Some(c) = post_clip_max {
                opts.post_clip_max = Some(*c);
            }
            opts.lad2_f32_loss |= *lad2_f32_loss;
            let ro = readers.options();
            let mut rows = Vec::new();
            if let (Some(pn), Some(gn)) = (pred_npy, gt_npy) {
                let pr = read_npy_stack(pn)?;
                let g = read_npy_stack(gn)?;
                // blame the file the fault is in: the prediction's, unless the ground truth's
                let m = evaluate_depth_stacks(&pr, &g, &opts).map_err(|e| {
                    let msg = e.to_string();
                    let at = if msg.starts_with("prediction") { pn } else { gn };
                    other(format!("{}: {msg}", at.display()))
                })?;
                rows.push(("stack".to_string(), m));
            } else {
                let (Some(pred), Some(gt)) = (pred, gt) else {
                    return Err(other(
                        "eval depth needs --pred and --gt (with --protocol), or --pred-npy and --gt-npy",
                    ));
                };
                let p =
                    p.ok_or_else(|| other("eval depth --gt DIR needs --protocol (see `huprior3r eval depth --help`)"))?;
                let seqs = find_sequences(&p, gt, seq)?;
                let single = seqs.len() == 1;
                for s in &seqs {
                    let r = (|| {
                        let g = read_gt_depth(p.format, s, sel, &ro)?;
                        let pp = find_prediction(pred, s, single)?;
                        let pr = read_prediction(&pp)?;
                        evaluate_depth_stacks(&pr, &g, &opts).map_err(|e| match e {
                            Error::Eval(m) if m.starts_with("prediction") => {
                                Error::Eval(format!("{}: {m}", pp.display()))
                            }
                            other => other,
                        })
                    })();
                    match r {
                        Ok(m) => rows.push((s.name.clone(), m)),
                        Err(e) => return Err(other(format!("sequence `{}`: {e}", s.name))),
                    }
                }
            }
            let ms: Vec<DepthMetrics> = rows.iter().map(|r| r.1.clone()).collect();
            let avg = if rows.len() > 1 {
                Some(weighted_average(&ms)?)
            } else {
                None
            };
            if let Some(p) = proto {
                println!("protocol {p}, alignment {}", opts.align.name());
            } else {
                println!("alignment {}", opts.align.name());
            }
            print!("{}", depth_table(&rows, avg.as_ref()));
            if let Some(path) = json_out {
                let mut v = match &avg {
                    Some(a) => metrics_json(a),
                    None => metrics_json(&rows[0].1),
                };
                if let Value::Object(o) = &mut v {
                    o.insert("align".into(), json!(opts.align.name()));
                    if let Some(p) = proto {
                        o.insert("protocol".into(), json!(p));
                    }
                    let seqs: Vec<Value> = rows
                        .iter()
                        .map(|(n, m)| {
                            let mut j = metrics_json(m);
                            if let Value::Object(o) = &mut j {
                                o.insert("sequence".into(), json!(n));
                            }
                            j
                        })
                        .collect();
                    o.insert("sequences".into(), Value::Array(seqs));
                }
                write_json(path, &v)?;
            }
            Ok(())
        }
        EvalCmd::Pose {
            est,
            gt,
            align,
            no_timestamps,
            max_diff,
            est_wxyz,
            json: json_out,
            plot,
            aligned_out,
        } => {
            let g = read_tum(gt)?;
            let e = if *est_wxyz { reread_wxyz(est)? } else { read_tum(est)? };
            let opts = PoseOptions {
                align: PoseAlign::parse(align)?,
                max_diff: if *no_timestamps { None } else { Some(*max_diff) },
            };
            let m = evaluate_poses(&g, &e, &opts)?;
            println!(
                "| poses | align | scale | ATE rmse (m) | RTE rmse (m) | RRE rmse (deg) |\n|---|---|---|---|---|---|"
            );
            println!(
                "| {} | {} | {:.6} | {:.6} | {:.6} | {:.6} |",
                m.poses, m.align, m.scale, m.ate.rmse, m.rte.rmse, m.rre.rmse
            );
            for (n, s) in [("ATE (m)", &m.ate), ("RTE (m)", &m.rte), ("RRE (deg)", &m.rre)] {
                println!(
                    "{n}: rmse {:.6} mean {:.6} median {:.6} max {:.6}",
                    s.rmse, s.mean, s.median, s.max
                );
            }
            if let Some(path) = json_out {
                write_json(path, &pose_json(&m))?;
            }
            if let Some(path) = plot {
                let title = format!(
                    "{} vs {} ({}, ATE {:.4} m)",
                    est.display(),
                    gt.display(),
                    m.align,
                    m.ate.rmse
                );
                fs::write(path, super::plot::trajectory_svg(&m.gt, &m.aligned_est, &title)).map_err(|e| Error::Io {
                    path: path.display().to_string(),
                    source: e,
                })?;
            }
            if let Some(path) = aligned_out {
                write_tum(path, &m.aligned_est)?;
            }
            Ok(())
        }
        EvalCmd::Run {
            model,
            gt,
            protocol,
            seq,
            out,
            graph,
            max_frames,
            align_iters,
            image_size,
            align,
            readers,
            priors,
            json,
        } => {
            let (table, scores) = super::run::run_eval(&super::run::RunOptions {
                model: model.clone(),
                root: gt.clone(),
                protocol: protocol.clone(),
                seqs: seq.clone(),
                out: out.clone(),
                graph: graph.clone(),
                max_frames: *max_frames,
                align_iters: *align_iters,
                image_size: *image_size,
                depth_align: align.as_deref().map(Align::parse).transpose()?,
                readers: readers.options(),
                priors: priors.clone(),
                device: device.clone(),
            })?;
            print!("{table}");
            if let Some(j) = json {
                let v = serde_json::to_string_pretty(&scores).map_err(|e| other(e.to_string()))?;
                crate::outputs::write_bytes(j, (v + "\n").as_bytes())?;
            }
            Ok(())
        }
        EvalCmd::GtTraj {
            gt,
            protocol: proto,
            seq,
            out,
        } => {
            let p = protocol(proto)?;
            let sel = p
                .pose
                .ok_or_else(|| other(format!("protocol `{}` has no pose part", p.name)))?;
            let only: Vec<String> = seq.iter().cloned().collect();
            let seqs = find_sequences(&p, gt, &only)?;
            if seqs.len() != 1 {
                return Err(other(format!(
                    "{}: {} sequences found; pass one sequence folder or --seq NAME",
                    gt.display(),
                    seqs.len()
                )));
            }
            if p.format == Format::Behave {
                return Err(other("BEHAVE has static cameras: no pose ground truth"));
            }
            let t = read_gt_poses(p.format, &seqs[0], sel)?;
            write_tum(out, &t)?;
            println!("{}: {} poses → {}", seqs[0].name, t.len(), out.display());
            Ok(())
        }
    }
}
