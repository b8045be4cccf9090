//! `huprior3r demo`: a small synthetic human scene rendered in memory — a room (back wall and
//! floor with procedural textures), a person (an ellipsoid body with a head) walking sideways, a
//! camera moving along a short arc — with ground-truth depth, a mono depth that is an affine,
//! noisy distortion of it, the body's depth as the SMPL depth, and the focal. The whole pipeline
//! (`reconstruct` with priors) runs on it with a bundled tiny HuPrior3R model and the results are
//! scored against the ground truth (depth Abs Rel / δ<1.25 after median scaling, ATE / RTE / RRE).
//!
//! The bundled weights (`tests/fixtures/huprior3r_tiny_ffm`, compiled into the binary so an
//! installed `huprior3r demo` needs no source tree) are seeded random, not trained: the demo
//! exercises every stage and its outputs, but its metrics say nothing about accuracy yet.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::error::{Error, Result};
use crate::eval::depth::{evaluate_sequence, Align, DepthOptions};
use crate::eval::pose::{evaluate_poses, pose, read_tum, PoseOptions, Trajectory};
use crate::export::{ExportFormat, OutputOptions};
use crate::outputs::write_npy;
use crate::prior_job::PriorOptions;
use crate::reconstruct::{reconstruct_with, FramePriors, ReconstructOptions};
use huprior3r_core::{HostTensor, Rng};
use huprior3r_geometry::align::AlignOptions;
use huprior3r_geometry::prior::RansacParams;
use huprior3r_model::Network;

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

/// The bundled tiny HuPrior3R model's config and weights, compiled in (2.5 MB).
const BUNDLED_CONFIG: &[u8] = include_bytes!("../tests/fixtures/huprior3r_tiny_ffm/config.json");
const BUNDLED_WEIGHTS: &[u8] = include_bytes!("../tests/fixtures/huprior3r_tiny_ffm/model.safetensors");

/// A model folder holding the bundled tiny model, unpacked once into `cache_dir` (else the
/// system's temp folder) as `huprior3r_tiny_ffm-<digest>/`; a folder whose files differ from the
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
    let dir = base.join(format!("huprior3r_tiny_ffm-{hex}"));
    let same = |name: &str, bytes: &[u8]| std::fs::read(dir.join(name)).is_ok_and(|b| b == bytes);
    if same("config.json", BUNDLED_CONFIG) && same("model.safetensors", BUNDLED_WEIGHTS) {
        return Ok(dir);
    }
    // unpacked beside the target and renamed into place, so a concurrent run never sees half a model
    std::fs::create_dir_all(&base).map_err(|e| io(&base, e))?;
    let tmp = base.join(format!(".huprior3r_tiny_ffm-{hex}.partial-{}", std::process::id()));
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

/// How the demo runs: its size, whether it shows progress, and what it writes beyond the
/// reconstruction's fixed outputs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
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
    /// `frames` frames, `align_iters` iterations, progress shown, `scene.glb` written.
    pub fn new(frames: usize, align_iters: usize) -> DemoOptions {
        DemoOptions {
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

/// The demo with its options: renders, reconstructs, scores.
pub fn run_demo_with(model: &Network, model_path: Option<&Path>, out: &Path, demo: &DemoOptions) -> Result<String> {
    let (n_frames, align_iters) = (demo.frames, demo.align_iters);
    let io = |p: &Path, e| Error::Io {
        path: p.display().to_string(),
        source: e,
    };
    check_demo_args(out, n_frames)?;
    if model.prior_config().is_none() {
        return Err(Error::input(
            "--model",
            "the demo needs a HuPrior3R model (with a prior branch)",
        ));
    }
    let size = model.cfg.img_size.0;
    let (w, h) = (2 * size, 2 * size * 3 / 4);
    let scene = render(n_frames, w, h, 7);
    let inp = out.join("inputs");
    if inp.exists() && !inp.join("focals.json").is_file() {
        return Err(Error::input(
            inp.display().to_string(),
            "exists and is not a demo's inputs folder (no focals.json): not replacing it",
        ));
    }
    // The inputs are rendered into a staging folder that then replaces the last run's, so a
    // smaller run does not reconstruct a bigger one's leftover frames.
    let staged = out.join(format!(".inputs.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staged);
    let dirs: Vec<PathBuf> = ["frames", "mono", "smpl", "gt_depth"]
        .iter()
        .map(|d| staged.join(d))
        .collect();
    for d in &dirs {
        std::fs::create_dir_all(d).map_err(|e| io(d, e))?;
    }
    let mut focals = serde_json::Map::new();
    for (k, f) in scene.frames.iter().enumerate() {
        let name = format!("frame_{k:04}");
        let p = dirs[0].join(format!("{name}.png"));
        f.rgb.save(&p).map_err(|e| Error::output(&p, e))?;
        write_npy(
            &dirs[1].join(format!("{name}.npy")),
            &HostTensor::new(&[h, w], f.mono.clone())?,
        )?;
        write_npy(
            &dirs[2].join(format!("{name}.npy")),
            &HostTensor::new(&[h, w], f.smpl.clone())?,
        )?;
        write_npy(
            &dirs[3].join(format!("{name}.npy")),
            &HostTensor::new(&[h, w], f.depth.clone())?,
        )?;
        focals.insert(name, serde_json::json!(scene.focal));
    }
    let staged_focals = staged.join("focals.json");
    std::fs::write(&staged_focals, serde_json::Value::Object(focals).to_string()).map_err(|e| io(&staged_focals, e))?;
    if inp.exists() {
        std::fs::remove_dir_all(&inp).map_err(|e| io(&inp, e))?;
    }
    std::fs::rename(&staged, &inp).map_err(|e| io(&inp, e))?;
    let dirs: Vec<PathBuf> = ["frames", "mono", "smpl", "gt_depth"]
        .iter()
        .map(|d| inp.join(d))
        .collect();
    let focals_path = inp.join("focals.json");
    let rec = out.join("reconstruction");
    let opts = ReconstructOptions {
        frames: dirs[0].clone(),
        frame_list: None,
        out: rec.clone(),
        model_path: model_path.map(Path::to_path_buf),
        graph: "swinstride-3-noncyclic".into(),
        stride: 1,
        max_frames: None,
        image_size: Some(size),
        priors: Some(FramePriors {
            mono_dir: dirs[1].clone(),
            smpl_dir: Some(dirs[2].clone()),
            focals: Some(focals_path),
            default_focal: None,
            opts: PriorOptions {
                depth_scale: None,
                resize_priors: false,
                ransac: RansacParams {
                    tau: 0.01,
                    ..RansacParams::default()
                },
            },
        }),
        align: AlignOptions {
            iters: align_iters,
            ..AlignOptions::default()
        },
        quiet: demo.quiet,
        batch_size: 1,
    };
    let text = reconstruct_with(model, &opts, &demo.outputs)?.summary();
    // Depth: ground truth downsampled to the network resolution (the demo's frames are 2× it,
    // no crop), median-scaled over the sequence.
    let (nw, nh) = (w / 2, h / 2);
    let mut pred = Vec::new();
    let mut gt = Vec::new();
    for (k, f) in scene.frames.iter().enumerate() {
        let d = crate::depth_io::load_depth(&rec.join(format!("depth_{k:04}.npy")), None)?;
        if d.shape != [nh, nw] {
            return Err(Error::Check {
                job: "demo".into(),
                msg: format!("depth_{k:04}.npy is {:?}, expected [{nh}, {nw}]", d.shape),
            });
        }
        pred.extend_from_slice(&d.data);
        for y in 0..nh {
            for x in 0..nw {
                let s = (f.depth[2 * y * w + 2 * x]
                    + f.depth[2 * y * w + 2 * x + 1]
                    + f.depth[(2 * y + 1) * w + 2 * x]
                    + f.depth[(2 * y + 1) * w + 2 * x + 1])
                    / 4.0;
                gt.push(s);
            }
        }
    }
    let dm = evaluate_sequence(
        &pred,
        &gt,
        &DepthOptions {
            align: Align::Median,
            ..DepthOptions::default()
        },
    )?;
    let est = read_tum(&rec.join("poses_tum.txt"))?;
    let gt_traj = Trajectory {
        stamps: (0..scene.frames.len()).map(|k| k as f64).collect(),
        poses: scene.frames.iter().map(|f| f.c2w).collect(),
    };
    let pm = evaluate_poses(
        &gt_traj,
        &est,
        &PoseOptions {
            max_diff: None,
            ..PoseOptions::default()
        },
    )?;
    Ok(format!(
        "demo: {n_frames} synthetic frames {w}×{h} (person walking, camera moving), focal {:.1} px\n{text}\n\
         depth vs ground truth (median scale): Abs Rel {:.3}, δ<1.25 {:.3} ({} px)\n\
         poses vs ground truth (Sim(3)): ATE {:.4}, RTE {:.4}, RRE {:.3}°\n\
         note: the bundled tiny HuPrior3R weights are seeded random (the tiny models trained so far, docs/training.md,\n\
         do not beat their mono-depth input), so these numbers exercise the pipeline and say nothing about accuracy.\n\
         inputs in {}, results in {}",
        scene.focal,
        dm.abs_rel,
        dm.delta1,
        dm.valid_pixels,
        pm.ate.rmse,
        pm.rte.rmse,
        pm.rre.rmse,
        inp.display(),
        rec.display()
    ))
}
