//! The whole pipeline's accuracy, end to end: a held-out `huprior3r synth` scene (set seed 1000,
//! scene 2, 12 frames at 128×96: the demo's scene, and a row of docs/training.md §3's table) through
//! `huprior3r reconstruct` with the bundled model (models/huprior3r_tiny_synth) and both priors,
//! scored here against the scene's ground truth. Each stage has tests of its own; this one fails
//! when prior → network → alignment → outputs together stop reconstructing the scene.
//!
//! The bounds come from docs/training.md §3 and §5, measured on lavapipe. On this scene the mono
//! prior's depth Abs Rel is 0.074 (the hybrid prior's 0.334, random weights 1.10). The model's is
//! 0.048 with both the f32 and the f16 weights, and identical with and without kernel tuning. Its
//! ATE is 0.036 m (f16) or 0.037 m (f32), against 0.067 m for random weights. The bounds leave
//! about 25 % and 40 % of margin: Abs Rel ≤ 0.060 (still below the mono prior's) and
//! ATE ≤ 0.050 m.

mod common;

use std::path::Path;
use std::process::Command;

use huprior3r::eval::pose::{evaluate_poses, read_tum, PoseOptions};
use huprior3r::synth;

/// The model's depth Abs Rel must stay at or below this (measured 0.048; the mono prior 0.074).
const MAX_ABS_REL: f64 = 0.060;
/// The model's ATE must stay at or below this, metres (measured 0.036–0.037; random weights 0.067).
const MAX_ATE: f64 = 0.050;
/// The mono prior's Abs Rel on this scene (docs/training.md §3). If it moves, the generator changed
/// and the bounds above must be measured again.
const MONO_ABS_REL: f64 = 0.074;

/// torch.median: the lower of the two middle values.
fn lower_median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

/// Abs Rel after one median scale over the whole sequence (MonST3R's video-depth protocol), over
/// the pixels with ground truth, computed here independently of the library's evaluator.
fn abs_rel_median(pred: &[f32], gt: &[f32]) -> f64 {
    let valid: Vec<(f64, f64)> = pred
        .iter()
        .zip(gt)
        .filter(|(_, &g)| g > 0.0)
        .map(|(&p, &g)| (p as f64, g as f64))
        .collect();
    let s = lower_median(valid.iter().map(|v| v.1).collect()) / lower_median(valid.iter().map(|v| v.0).collect());
    valid.iter().map(|&(p, g)| (s * p - g).abs() / g).sum::<f64>() / valid.len() as f64
}

/// The TUM ground-truth depth PNG (16-bit, metres × 5000) as metres.
fn depth_png(p: &Path) -> Vec<f32> {
    let img = image::open(p).unwrap().to_luma16();
    img.pixels().map(|px| px.0[0] as f32 / 5000.0).collect()
}

#[test]
fn a_held_out_scene_beats_the_mono_prior_and_stays_within_the_measured_ate() {
    let dir = std::env::temp_dir().join(format!("huprior3r-e2e-accuracy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let n = 12;
    // the scene `huprior3r synth -o DIR --scenes 3 --frames 12 --size 128x96 --seed 1000` writes as
    // DIR/scene_0002
    let scene = synth::Scene::generate(synth::scene_seed(1000, 2), 128, 96, n);
    let sd = dir.join("scene_0002");
    synth::write_scene(&scene, &sd).unwrap();
    let rec = dir.join("rec");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/huprior3r_tiny_synth");
    // tools/train/eval_heldout.py's command
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .env("HUPRIOR3R_NO_AUTOTUNE", "1")
        .arg("reconstruct")
        .arg("--model")
        .arg(&model)
        .arg("--frames")
        .arg(sd.join("rgb"))
        .arg("-o")
        .arg(&rec)
        .arg("--mono-depth")
        .arg(sd.join("mono"))
        .arg("--smpl-depth")
        .arg(sd.join("smpl"))
        .arg("--focals")
        .arg(sd.join("focals.json"))
        .args([
            "--graph",
            "swinstride-3-noncyclic",
            "--align-iters",
            "300",
            "--image-size",
            "128",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    let (mut pred, mut gt, mut mono) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..n {
        let (descr, _, shape, d) = common::read_npy(&rec.join(format!("depth_{k:04}.npy")));
        assert_eq!(
            (descr.as_str(), shape.as_slice()),
            ("<f4", &[96, 128][..]),
            "depth_{k:04}.npy"
        );
        pred.extend(d);
        gt.extend(depth_png(&sd.join(format!("depth/{k:06}.png"))));
        mono.extend(common::read_npy(&sd.join(format!("mono/{k:06}.npy"))).3);
    }
    let model_abs_rel = abs_rel_median(&pred, &gt);
    let mono_abs_rel = abs_rel_median(&mono, &gt);
    assert!(
        (mono_abs_rel - MONO_ABS_REL).abs() < 0.001,
        "the mono prior's Abs Rel is {mono_abs_rel:.4}, not {MONO_ABS_REL}: the generator changed, so the scene is not the one the bounds were measured on"
    );
    assert!(
        model_abs_rel < mono_abs_rel,
        "model depth Abs Rel {model_abs_rel:.4} does not beat its mono-depth input's {mono_abs_rel:.4}"
    );
    assert!(
        model_abs_rel <= MAX_ABS_REL,
        "model depth Abs Rel {model_abs_rel:.4} > {MAX_ABS_REL} (measured 0.048)"
    );

    let est = read_tum(&rec.join("poses_tum.txt")).unwrap();
    let truth = read_tum(&sd.join("groundtruth.txt")).unwrap();
    let poses = evaluate_poses(
        &truth,
        &est,
        &PoseOptions {
            max_diff: None,
            ..PoseOptions::default()
        },
    )
    .unwrap();
    assert_eq!(poses.poses, n);
    let ate = poses.ate.rmse;
    assert!(ate <= MAX_ATE, "ATE {ate:.4} m > {MAX_ATE} m (measured 0.036)");
    eprintln!("depth Abs Rel: model {model_abs_rel:.4}, mono prior {mono_abs_rel:.4}; ATE {ate:.4} m");
    let _ = std::fs::remove_dir_all(&dir);
}
