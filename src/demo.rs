//! `huprior3r demo`: one held-out scene of the synthetic generator the bundled model was trained
//! on (`huprior3r synth`, docs/training.md §1, set seed [`HELDOUT_SEED`], which no training run
//! used), reconstructed by the whole pipeline (`reconstruct` with the mono and SMPL priors) at the
//! model's training resolution, and scored against the ground truth beside the two prior
//! baselines: the row of docs/training.md §3's table for this scene. It also writes a contact sheet
//! (frame | ground-truth depth | depth | confidence | error per frame) and a trajectory plot
//! (the estimate after Sim(3) alignment against the ground truth).
//!
//! The scene comes from the training generator, not a scene of its own, because the bundled model
//! knows that distribution and nothing else: on any other input its numbers would say nothing.
//!
//! The bundled model (`models/huprior3r_tiny_synth`, compiled into the binary so an installed
//! `huprior3r demo` needs no source tree) is a 1.8 M-parameter HuPrior3R trained for 9 minutes on
//! one CPU core on synthetic scenes only (its model card there says how).
//!
//! [`render`] is the earlier demo's hand-made scene (an ellipsoid person before a checkered wall);
//! the Python package's `demo_scene` still serves it.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::eval::depth::{evaluate_sequence, Align, DepthMetrics, DepthOptions};
use crate::eval::pose::{evaluate_poses, pose, PoseMetrics, PoseOptions, Trajectory};
use crate::export::{ExportFormat, OutputOptions};
use crate::prior_job::PriorOptions;
use crate::reconstruct::{reconstruct_with, FramePriors, ReconstructOptions, Reconstruction};
use crate::synth;
use huprior3r_core::Rng;
use huprior3r_geometry::align::AlignOptions;
use huprior3r_geometry::prior::{fit_scale_shift, RansacParams};
use huprior3r_model::Network;

/// The `huprior3r synth` set seed the demo's scenes come from: docs/training.md §3's held-out set
/// (training used seed 1).
pub const HELDOUT_SEED: u64 = 1000;
/// The held-out scene the demo shows by default: one whose people are small in frame, where the
/// network beats its mono-depth input (on scenes where people fill the frame it does not; the
/// demo's `--scene` shows any of them).
pub const DEFAULT_SCENE: usize = 2;
/// The frames of docs/training.md §3's held-out scenes: with this count (and the training
/// resolution) the demo's scene is exactly that table's scene (a scene depends on its frame count).
pub const HELDOUT_FRAMES: usize = 12;

/// The bundled model's config and weights, compiled in (3.6 MB, f16).
const BUNDLED_CONFIG: &[u8] = include_bytes!("../models/huprior3r_tiny_synth/config.json");
const BUNDLED_WEIGHTS: &[u8] = include_bytes!("../models/huprior3r_tiny_synth/model.safetensors");
/// The bundled model's folder name (in `models/` and in the unpack cache).
pub const BUNDLED_NAME: &str = "huprior3r_tiny_synth";

/// What the bundled model is, in one line (the demo prints it beside the model's path).
pub const BUNDLED_NOTE: &str = "the bundled tiny HuPrior3R (ffm fusion, 1.8 M parameters, f16; \
models/huprior3r_tiny_synth/README.md),\n  trained for 9 minutes on one CPU core on `huprior3r synth` scenes only; \
on docs/training.md §3's 8 held-out scenes its depth\n  Abs Rel is 0.092 against 0.097 for its mono-depth input \
and 0.247 for the hybrid prior. It knows synthetic rooms and\n  capsule people, nothing else: real footage needs \
the official HuPrior3R checkpoints, loaded with --model";

/// A model folder holding the bundled model, unpacked once into `cache_dir` (else the system's
/// temp folder) as `huprior3r_tiny_synth-<digest>/`; a folder whose files differ from the
/// compiled-in bytes is rewritten. The loader reads model folders from disk, so the bytes go there
/// rather than being parsed in memory.
pub fn bundled_model(cache_dir: Option<&Path>) -> Result<PathBuf> {
    use sha2::{Digest, Sha256};
    let io = |p: &Path, e| Error::Io {
        path: p.display().to_string(),
        source: e,
    };
    let digest = Sha256::new()
        .chain_update(BUNDLED_CONFIG)
        .chain_update(BUNDLED_WEIGHTS)
        .finalize();
    let hex: String = digest.iter().take(8).map(|b| format!("{b:02x}")).collect();
    let base = cache_dir.map_or_else(std::env::temp_dir, Path::to_path_buf);
    let dir = base.join(format!("{BUNDLED_NAME}-{hex}"));
    let same = |name: &str, bytes: &[u8]| std::fs::read(dir.join(name)).is_ok_and(|b| b == bytes);
    if same("config.json", BUNDLED_CONFIG) && same("model.safetensors", BUNDLED_WEIGHTS) {
        return Ok(dir);
    }
    // unpacked beside the target and renamed into place, so a concurrent run never sees half a model
    std::fs::create_dir_all(&base).map_err(|e| io(&base, e))?;
    let tmp = base.join(format!(".{BUNDLED_NAME}-{hex}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    for (name, bytes) in [("config.json", BUNDLED_CONFIG), ("model.safetensors", BUNDLED_WEIGHTS)] {
        let p = tmp.join(name);
        std::fs::write(&p, bytes).map_err(|e| io(&p, e))?;
    }
    let _ = std::fs::remove_dir_all(&dir);
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => Ok(dir),
        // another run unpacked it first
        Err(_) if same("config.json", BUNDLED_CONFIG) && same("model.safetensors", BUNDLED_WEIGHTS) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok(dir)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(io(&dir, e))
        }
    }
}

/// The fewest frames the demo scores: Sim(3) pose alignment needs three poses.
pub const MIN_DEMO_FRAMES: usize = 3;
/// The most frames the demo renders.
pub const MAX_DEMO_FRAMES: usize = 100_000;
/// The most scenes a set may hold (`huprior3r synth --scenes`), so the largest scene index.
pub const MAX_DEMO_SCENE: usize = 99_999;

/// The demo's flags and output folder, checked before anything is rendered or written.
pub fn check_demo_args(out: &Path, n_frames: usize) -> Result<()> {
    if !(MIN_DEMO_FRAMES..=MAX_DEMO_FRAMES).contains(&n_frames) {
        return Err(Error::input(
            "--frames",
            format!(
                "must be between {MIN_DEMO_FRAMES} (the pose metrics need three poses) and {MAX_DEMO_FRAMES}, got {n_frames}"
            ),
        ));
    }
    crate::validate::out_dir(out)?;
    for sub in ["inputs", "reconstruction"] {
        crate::validate::out_dir(&out.join(sub))?;
    }
    Ok(())
}

/// Renders the scene into `out/inputs`, reconstructs it into `out/reconstruction`, scores it.
pub fn run_demo(model: &Network, out: &Path, n_frames: usize, align_iters: usize) -> Result<String> {
    run_demo_from(model, None, out, n_frames, align_iters)
}

/// How the demo runs: its scene and size, whether it shows progress, and what it writes beyond
/// the reconstruction's fixed outputs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Which scene of the held-out set ([`HELDOUT_SEED`]).
    pub scene: usize,
    /// Frames rendered and reconstructed (≥ [`MIN_DEMO_FRAMES`]).
    pub frames: usize,
    /// Adam iterations of the global alignment.
    pub align_iters: usize,
    /// No progress bars.
    pub quiet: bool,
    /// The reconstruction's extra outputs; the default writes `scene.glb`.
    pub outputs: OutputOptions,
}

impl DemoOptions {
    /// Scene [`DEFAULT_SCENE`], `frames` frames, `align_iters` iterations, progress shown,
    /// `scene.glb` written.
    pub fn new(frames: usize, align_iters: usize) -> DemoOptions {
        DemoOptions {
            scene: DEFAULT_SCENE,
            frames,
            align_iters,
            quiet: false,
            outputs: OutputOptions::default().with(ExportFormat::Glb),
        }
    }
}

/// [`run_demo`] with the model's path, whose weights' digest keys the pair cache (no progress
/// bars; `scene.glb` written).
pub fn run_demo_from(
    model: &Network,
    model_path: Option<&Path>,
    out: &Path,
    n_frames: usize,
    align_iters: usize,
) -> Result<String> {
    let opts = DemoOptions {
        quiet: true,
        ..DemoOptions::new(n_frames, align_iters)
    };
    run_demo_with(model, model_path, out, &opts)
}

/// One method's scores on the demo's scene: a row of docs/training.md §3's table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// `model`, `mono prior` or `hybrid prior`.
    pub method: String,
    /// Depth Abs Rel over the frame, one median scale per sequence.
    pub abs_rel: f64,
    /// δ<1.25 over the frame.
    pub delta1: f64,
    /// Abs Rel inside the true human mask at the whole-frame scale (None: no person in view).
    pub abs_rel_human: Option<f64>,
    /// δ<1.25 inside the mask.
    pub delta1_human: Option<f64>,
    /// Sim(3) ATE RMSE, metres (the priors give no poses).
    pub ate: Option<f64>,
    /// RTE RMSE, metres.
    pub rte: Option<f64>,
    /// RRE RMSE, degrees.
    pub rre: Option<f64>,
}

/// What the demo measured and wrote.
#[derive(Clone, Debug, Serialize)]
pub struct DemoReport {
    /// `huprior3r synth` set seed and scene index.
    pub seed: u64,
    /// The scene's index in the set.
    pub scene: usize,
    /// Frames, width, height.
    pub frames: usize,
    /// Frame width = network width, pixels.
    pub width: usize,
    /// Frame height = network height, pixels.
    pub height: usize,
    /// The model, then the mono and the hybrid prior.
    pub rows: Vec<Row>,
    /// The contact sheet PNG.
    pub contact_sheet: PathBuf,
    /// The trajectory SVG.
    pub trajectory: PathBuf,
    /// The printed report.
    #[serde(skip)]
    pub text: String,
}

/// The demo with its options: renders, reconstructs, scores; returns the printed report.
pub fn run_demo_with(model: &Network, model_path: Option<&Path>, out: &Path, demo: &DemoOptions) -> Result<String> {
    Ok(run_demo_report(model, model_path, out, demo)?.text)
}

/// The network resolution of a model's training size `size` for 4:3 frames: `size` wide, the
/// height 3/4 of it down to a multiple of the 16-pixel patch, so the engine's resize and crop are
/// the identity and the frames are the network's input as they were in training.
fn frame_size(size: usize) -> (usize, usize) {
    (size, (size * 3 / 4) / 16 * 16)
}

/// The demo, returning its numbers as well as its text. Writes `out/inputs` (the scene folder
/// `huprior3r synth` writes), `out/reconstruction`, `out/contact_sheet.png`,
/// `out/trajectory.svg` and `out/demo_metrics.json`.
pub fn run_demo_report(
    model: &Network,
    model_path: Option<&Path>,
    out: &Path,
    demo: &DemoOptions,
) -> Result<DemoReport> {
    let (n_frames, align_iters) = (demo.frames, demo.align_iters);
    check_demo_args(out, n_frames)?;
    if demo.scene > MAX_DEMO_SCENE {
        return Err(Error::input(
            "--scene",
            format!(
                "must be at most {MAX_DEMO_SCENE} (a set holds at most 100000 scenes), got {}",
                demo.scene
            ),
        ));
    }
    if model.prior_config().is_none() {
        return Err(Error::input(
            "--model",
            "the demo needs a HuPrior3R model (with a prior branch)",
        ));
    }
    let size = model.cfg.img_size.0;
    let (w, h) = frame_size(size);
    if h < 16 {
        return Err(Error::input(
            "--model",
            format!("image size {size} is too small for a 4:3 demo frame"),
        ));
    }
    let scene = synth::Scene::generate(synth::scene_seed(HELDOUT_SEED, demo.scene), w, h, n_frames);
    let inp = out.join("inputs");
    // An earlier demo version wrote frames/ and focals.json here, no scene.json; that layout is
    // the demo's own and is replaced (synth::write_scene refuses any folder but a scene's).
    if inp.join("focals.json").is_file() && inp.join("frames").is_dir() && !inp.join("scene.json").exists() {
        std::fs::remove_dir_all(&inp).map_err(|e| Error::io(&inp, e))?;
    }
    synth::write_scene(&scene, &inp)?;
    let rec_dir = out.join("reconstruction");
    let opts = ReconstructOptions {
        frames: inp.join("rgb"),
        frame_list: None,
        out: rec_dir.clone(),
        model_path: model_path.map(Path::to_path_buf),
        graph: "swinstride-3-noncyclic".into(),
        stride: 1,
        max_frames: None,
        image_size: Some(size),
        priors: Some(FramePriors {
            mono_dir: inp.join("mono"),
            smpl_dir: Some(inp.join("smpl")),
            focals: Some(inp.join("focals.json")),
            default_focal: None,
            // the engine's RANSAC defaults (τ = 1 mm), as in training and docs/training.md §3
            opts: PriorOptions {
                depth_scale: None,
                resize_priors: false,
                ransac: RansacParams::default(),
            },
        }),
        align: AlignOptions {
            iters: align_iters,
            ..AlignOptions::default()
        },
        quiet: demo.quiet,
        batch_size: 1,
        windowing: crate::reconstruct::Windowing::Off,
    };
    let rec = reconstruct_with(model, &opts, &demo.outputs)?;
    let frames: Vec<synth::FrameData> = (0..n_frames).map(|k| synth::frame(&scene, k)).collect();
    let scores = score(&scene, &frames, &rec)?;
    let sheet = out.join("contact_sheet.png");
    write_contact_sheet(&sheet, &frames, &rec, &scores, (w, h))?;
    let traj = out.join("trajectory.svg");
    let title = format!(
        "held-out scene {} (synth seed {HELDOUT_SEED}): camera path, ATE {:.3} m",
        demo.scene, scores.poses.ate.rmse
    );
    crate::outputs::write_bytes(
        &traj,
        crate::eval::plot::trajectory_svg(&scores.poses.gt, &scores.poses.aligned_est, &title).as_bytes(),
    )?;
    let rows = scores.rows.clone();
    let table = format_table(&rows);
    let is_table_scene = n_frames == HELDOUT_FRAMES && size == 128 && demo.scene < 8;
    let text = format!(
        "demo: scene {} of `huprior3r synth --seed {HELDOUT_SEED}` (held out: no training used this seed), {n_frames} frames \
         {w}×{h} = the network's input, {} {}, {} camera{}, focal {:.1} px\n{}\n\
         depth: one median scale per sequence; human: inside the true person mask at that scale; poses: Sim(3)-aligned\n\
         {table}\n{}\
         contact sheet (per frame: frame | ground-truth depth | depth | confidence | error |d−d*|/d*, black 0 → white ≥ 30 %): {}\n\
         trajectory (ground truth black, estimate blue): {}\n\
         inputs in {}, results in {}",
        demo.scene,
        scene.people.len(),
        if scene.people.len() == 1 { "person" } else { "people" },
        scene.camera.motion.name(),
        if scene.far { ", people small in frame" } else { "" },
        scene.focal,
        rec.summary(),
        if is_table_scene {
            "(this is the scene's row in docs/training.md §3, whose means are over 8 such scenes)\n".to_string()
        } else {
            format!(
                "(docs/training.md §3 scores scenes 0–7 with {HELDOUT_FRAMES} frames at 128×96; this scene is another draw)\n"
            )
        },
        sheet.display(),
        traj.display(),
        inp.display(),
        rec_dir.display()
    );
    let report = DemoReport {
        seed: HELDOUT_SEED,
        scene: demo.scene,
        frames: n_frames,
        width: w,
        height: h,
        rows,
        contact_sheet: sheet,
        trajectory: traj,
        text,
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| Error::output(&out.join("demo_metrics.json"), e))?;
    crate::outputs::write_bytes(&out.join("demo_metrics.json"), (json + "\n").as_bytes())?;
    Ok(report)
}

/// The scores of the model and the two priors, with the pose evaluation (for the plot).
struct Scores {
    rows: Vec<Row>,
    poses: PoseMetrics,
    /// The model's whole-frame median scale.
    scale: f64,
}

/// Depth over the frame (one median scale per sequence) and inside the person mask at that scale,
/// as tools/train/eval_heldout.py scores it.
fn depth_scores(pred: &[f32], gt: &[f32], human: &[bool]) -> Result<(DepthMetrics, Option<DepthMetrics>)> {
    let all = evaluate_sequence(
        pred,
        gt,
        &DepthOptions {
            align: Align::Median,
            ..DepthOptions::default()
        },
    )?;
    if !human.iter().any(|&m| m) {
        return Ok((all, None));
    }
    let s = all.scale.unwrap_or(1.0);
    let scaled: Vec<f32> = pred.iter().map(|&p| (p as f64 * s) as f32).collect();
    // ground truth 0 is not valid (min_depth 0 < gt), so zeroing it outside the mask scores the mask
    let gt_h: Vec<f32> = gt.iter().zip(human).map(|(&g, &m)| if m { g } else { 0.0 }).collect();
    let hum = evaluate_sequence(
        &scaled,
        &gt_h,
        &DepthOptions {
            align: Align::None,
            ..DepthOptions::default()
        },
    )?;
    Ok((all, Some(hum)))
}

fn score(scene: &synth::Scene, frames: &[synth::FrameData], rec: &Reconstruction) -> Result<Scores> {
    let (w, h) = (scene.w, scene.h);
    let check = |job: &str, msg: String| Error::Check { job: job.into(), msg };
    if rec.depths.len() != frames.len() || rec.poses_c2w.len() != frames.len() {
        return Err(check(
            "demo",
            format!(
                "{} frames rendered, {} depth maps and {} poses reconstructed",
                frames.len(),
                rec.depths.len(),
                rec.poses_c2w.len()
            ),
        ));
    }
    let mut pred = Vec::with_capacity(frames.len() * w * h);
    for (k, d) in rec.depths.iter().enumerate() {
        if d.shape != [h, w] {
            return Err(check(
                "demo",
                format!("depth map {k} is {:?}, expected the frame's [{h}, {w}]", d.shape),
            ));
        }
        pred.extend_from_slice(&d.data);
    }
    let gt: Vec<f32> = frames.iter().flat_map(|f| f.depth.iter().copied()).collect();
    let human: Vec<bool> = frames.iter().flat_map(|f| f.person.iter().map(|&p| p > 0)).collect();
    let mono: Vec<f32> = frames.iter().flat_map(|f| f.mono.iter().copied()).collect();
    // the hybrid prior alone: each frame's mono depth RANSAC-aligned to its SMPL depth, as the
    // engine's prior computes it (docs/model.md §11)
    let mut hybrid = Vec::with_capacity(mono.len());
    for f in frames {
        let fit = fit_scale_shift(&f.mono, &f.smpl, &RansacParams::default());
        hybrid.extend(f.mono.iter().map(|&m| (fit.s * m as f64 + fit.b) as f32));
    }
    let gt_traj = Trajectory {
        stamps: (0..frames.len()).map(|k| k as f64).collect(),
        poses: frames.iter().map(|f| f.c2w).collect(),
    };
    let est = Trajectory {
        stamps: gt_traj.stamps.clone(),
        poses: rec.poses_c2w.iter().map(|m| Matrix4::from_fn(|i, j| m[i][j])).collect(),
    };
    let poses = evaluate_poses(
        &gt_traj,
        &est,
        &PoseOptions {
            max_diff: None,
            ..PoseOptions::default()
        },
    )?;
    let row = |method: &str, (all, hum): (DepthMetrics, Option<DepthMetrics>), p: Option<&PoseMetrics>| Row {
        method: method.into(),
        abs_rel: all.abs_rel,
        delta1: all.delta1,
        abs_rel_human: hum.as_ref().map(|m| m.abs_rel),
        delta1_human: hum.as_ref().map(|m| m.delta1),
        ate: p.map(|p| p.ate.rmse),
        rte: p.map(|p| p.rte.rmse),
        rre: p.map(|p| p.rre.rmse),
    };
    let model = depth_scores(&pred, &gt, &human)?;
    let scale = model.0.scale.unwrap_or(1.0);
    let rows = vec![
        row("mono prior", depth_scores(&mono, &gt, &human)?, None),
        row("hybrid prior", depth_scores(&hybrid, &gt, &human)?, None),
        row("model", model, Some(&poses)),
    ];
    Ok(Scores { rows, poses, scale })
}

/// The rows as docs/training.md §3's Markdown table.
fn format_table(rows: &[Row]) -> String {
    let f = |v: Option<f64>, d: usize| v.map_or("–".to_string(), |v| format!("{v:.d$}"));
    let mut s = String::from(
        "| method | Abs Rel ↓ | δ<1.25 ↑ | Abs Rel human ↓ | δ<1.25 human ↑ | ATE ↓ | RTE ↓ | RRE (°) ↓ |\n\
         |---|---|---|---|---|---|---|---|",
    );
    for r in rows {
        s += &format!(
            "\n| {} | {:.3} | {:.3} | {} | {} | {} | {} | {} |",
            r.method,
            r.abs_rel,
            r.delta1,
            f(r.abs_rel_human, 3),
            f(r.delta1_human, 3),
            f(r.ate, 3),
            f(r.rte, 3),
            f(r.rre, 2)
        );
    }
    s
}

/// At most this many frames (rows) in the contact sheet, spread over the sequence.
const SHEET_ROWS: usize = 4;
/// Each tile is the network-resolution map drawn this many times larger (nearest neighbour).
const SHEET_ZOOM: usize = 2;
/// Pixels of white between tiles.
const SHEET_GAP: usize = 4;
/// The error that maps to white.
const SHEET_MAX_ERR: f64 = 0.3;

/// The frames a contact sheet shows: up to [`SHEET_ROWS`], first and last included.
pub fn sheet_frames(n: usize) -> Vec<usize> {
    let r = SHEET_ROWS.min(n);
    if r <= 1 {
        return (0..r).collect();
    }
    (0..r).map(|i| i * (n - 1) / (r - 1)).collect()
}

/// A black → red → yellow → white ramp of the relative depth error (0 → black, ≥
/// [`SHEET_MAX_ERR`] → white); pixels without ground truth are blue.
fn error_colour(err: Option<f64>) -> [u8; 3] {
    let Some(e) = err else { return [40, 60, 160] };
    let u = (e / SHEET_MAX_ERR).clamp(0.0, 1.0) * 3.0;
    [u, u - 1.0, u - 2.0].map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// The contact sheet: one row per shown frame, five tiles — the frame, the ground-truth depth
/// preview, the reconstruction's own depth and confidence previews (`depth_KKKK_preview.png`,
/// `conf_KKKK_preview.png`, the same viridis colouring), and the relative error of the depth after
/// the sequence's median scale.
fn write_contact_sheet(
    path: &Path,
    frames: &[synth::FrameData],
    rec: &Reconstruction,
    scores: &Scores,
    (w, h): (usize, usize),
) -> Result<()> {
    let shown = sheet_frames(frames.len());
    let cols = 5;
    let (tw, th) = (w * SHEET_ZOOM, h * SHEET_ZOOM);
    let sw = cols * tw + (cols + 1) * SHEET_GAP;
    let sh = shown.len() * th + (shown.len() + 1) * SHEET_GAP;
    let mut sheet = vec![255u8; sw * sh * 3];
    let mut put = |row: usize, col: usize, tile: &[[u8; 3]]| {
        let (x0, y0) = (SHEET_GAP + col * (tw + SHEET_GAP), SHEET_GAP + row * (th + SHEET_GAP));
        for y in 0..th {
            for x in 0..tw {
                let c = tile[(y / SHEET_ZOOM) * w + x / SHEET_ZOOM];
                let o = ((y0 + y) * sw + x0 + x) * 3;
                sheet[o..o + 3].copy_from_slice(&c);
            }
        }
    };
    let read_png = |p: &Path| -> Result<Vec<[u8; 3]>> {
        let img = image::open(p).map_err(|e| Error::output(p, e))?.to_rgb8();
        if img.dimensions() != (w as u32, h as u32) {
            return Err(Error::output(
                p,
                format!("preview is {:?}, expected {w}×{h}", img.dimensions()),
            ));
        }
        Ok(img.pixels().map(|p| p.0).collect())
    };
    // The ground-truth preview goes through the engine's own preview writer (the same colouring
    // as the reconstruction's) via a temp file, read back and removed.
    let gt_tmp = path.with_file_name(format!(".gt_preview.partial-{}.png", std::process::id()));
    for (row, &k) in shown.iter().enumerate() {
        let f = &frames[k];
        let rgb: Vec<[u8; 3]> = f.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        put(row, 0, &rgb);
        let gt_map = huprior3r_core::HostTensor::new(&[h, w], f.depth.clone())?;
        let gt_tile = crate::outputs::depth_preview_png(&gt_tmp, &gt_map).and_then(|()| read_png(&gt_tmp));
        let _ = std::fs::remove_file(&gt_tmp);
        put(row, 1, &gt_tile?);
        put(row, 2, &read_png(&rec.out.join(format!("depth_{k:04}_preview.png")))?);
        put(row, 3, &read_png(&rec.out.join(format!("conf_{k:04}_preview.png")))?);
        let err: Vec<[u8; 3]> = rec.depths[k]
            .data
            .iter()
            .zip(&f.depth)
            .map(|(&p, &g)| {
                error_colour((g > 0.0 && p.is_finite()).then(|| (p as f64 * scores.scale - g as f64).abs() / g as f64))
            })
            .collect();
        put(row, 4, &err);
    }
    crate::outputs::write_rgb_png(path, sw, sh, sheet)
}

// ---------------------------------------------------------------------------------------------
// The earlier demo's scene (crates/python's demo_scene)
// ---------------------------------------------------------------------------------------------

/// One rendered frame: RGB, ground-truth depth, mono depth, SMPL depth, camera-to-world pose.
pub struct Frame {
    /// The image.
    pub rgb: image::RgbImage,
    /// Ground-truth depth (camera z), row-major.
    pub depth: Vec<f32>,
    /// The mono depth: an affine, noisy distortion of the ground truth.
    pub mono: Vec<f32>,
    /// The body's depth, 0 elsewhere.
    pub smpl: Vec<f32>,
    /// Camera-to-world pose, OpenCV axes.
    pub c2w: Matrix4<f64>,
}

/// The rendered sequence.
pub struct Scene {
    /// Frame width, pixels.
    pub w: usize,
    /// Frame height, pixels.
    pub h: usize,
    /// The focal, pixels.
    pub focal: f64,
    /// The frames, in time order.
    pub frames: Vec<Frame>,
}

/// The camera-to-world pose of rotation `r` and centre `cam`, as the evaluation's 4×4 matrix.
fn camera_to_world(r: DMat3, cam: DVec3) -> Matrix4<f64> {
    let a = r.to_cols_array_2d();
    let rm = Matrix3::from_fn(|i, j| a[j][i]);
    pose(&rm, &Vector3::new(cam.x, cam.y, cam.z))
}

/// Renders `n` frames of `w × h` by ray casting (deterministic for a seed).
pub fn render(n: usize, w: usize, h: usize, seed: u64) -> Scene {
    let focal = 0.9 * w as f64;
    let mut rng = Rng::new(seed);
    let mut frames = Vec::new();
    for k in 0..n {
        let t = k as f64 / n.max(1) as f64;
        // Camera: a sideways arc looking at the room centre, slight yaw.
        let yaw = -0.15 + 0.3 * t;
        let (s, c) = yaw.sin_cos();
        // glam is column-major: the columns of the yaw rotation [[c, 0, s], [0, 1, 0], [-s, 0, c]].
        let r = DMat3::from_cols(DVec3::new(c, 0.0, -s), DVec3::Y, DVec3::new(s, 0.0, c));
        let cam = DVec3::new(-0.4 + 0.8 * t, -0.1, 0.1 * (t * 3.0).sin());
        let c2w = camera_to_world(r, cam);
        // The person walks right to left at depth ~2.6 m.
        let body = DVec3::new(0.5 - 0.6 * t, 0.35, 2.6);
        let head = body + DVec3::new(0.0, -0.75, 0.0);
        let mut rgb = image::RgbImage::new(w as u32, h as u32);
        let (mut depth, mut smpl) = (vec![0f32; w * h], vec![0f32; w * h]);
        for v in 0..h {
            for u in 0..w {
                let dc = DVec3::new(
                    (u as f64 + 0.5 - w as f64 / 2.0) / focal,
                    (v as f64 + 0.5 - h as f64 / 2.0) / focal,
                    1.0,
                );
                let d = r * dc;
                let (mut best, mut col, mut is_body) = (f64::INFINITY, [0u8; 3], false);
                // Back wall z = 4.5 (world), floor y = 1.2.
                if d.z > 1e-9 {
                    let tw = (4.5 - cam.z) / d.z;
                    let p = cam + d * tw;
                    let chk = ((p.x * 2.0).floor() as i64 + (p.y * 2.0).floor() as i64).rem_euclid(2) as u8;
                    best = tw;
                    col = [
                        120 + 60 * chk,
                        110 + (p.y * 20.0).clamp(-50.0, 50.0) as u8 / 2,
                        90 + 40 * chk,
                    ];
                }
                if d.y > 1e-9 {
                    let tf = (1.2 - cam.y) / d.y;
                    if tf < best {
                        let p = cam + d * tf;
                        let stripe = ((p.x * 3.0).floor() as i64).rem_euclid(2) as u8;
                        best = tf;
                        col = [70 + 50 * stripe, 60, 40 + 30 * stripe];
                    }
                }
                // Body and head ellipsoids.
                for (ctr, rad, tone) in [
                    (body, DVec3::new(0.22, 0.55, 0.18), [200u8, 80, 60]),
                    (head, DVec3::new(0.13, 0.15, 0.13), [230, 180, 150]),
                ] {
                    let o = (cam - ctr) / rad;
                    let dd = d / rad;
                    let (a, b, cc) = (dd.dot(dd), 2.0 * o.dot(dd), o.dot(o) - 1.0);
                    let disc = b * b - 4.0 * a * cc;
                    if disc >= 0.0 {
                        let te = (-b - disc.sqrt()) / (2.0 * a);
                        if te > 0.0 && te < best {
                            best = te;
                            let shade = (0.6 + 0.4 * (-(o + dd * te).y).clamp(-1.0, 1.0)) as f32;
                            col = tone.map(|x| (x as f32 * shade) as u8);
                            is_body = true;
                        }
                    }
                }
                // Depth along the camera's z axis: t · dc.z = t.
                let z = best as f32;
                depth[v * w + u] = z;
                if is_body {
                    smpl[v * w + u] = z;
                }
                rgb.put_pixel(u as u32, v as u32, image::Rgb(col));
            }
        }
        let mono = depth.iter().map(|&z| 0.45 * z + 0.3 + rng.range(-0.01, 0.01)).collect();
        frames.push(Frame {
            rgb,
            depth,
            mono,
            smpl,
            c2w,
        });
    }
    Scene { w, h, focal, frames }
}
