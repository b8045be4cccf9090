//! `huprior3r synth`: the synthetic human-scene generator shared by training (tools/train/) and
//! evaluation — textured rooms, one to three walking capsule people, moving cameras — with, per
//! frame, RGB, ground-truth depth, the camera pose and intrinsics, a human mask, a monocular depth
//! that errs like a real estimator and an SMPL depth on the bodies (docs/training.md §1).
//!
//! [`scene`] draws a scene from a seed, [`render`] ray-casts it, [`priors`] corrupts the depth
//! into the two priors, [`write`] lays a scene out on disk. Scene i of `--seed S` depends on
//! (S, i) and the frame size and count only, so a held-out set is just another seed.

pub mod priors;
pub mod render;
pub mod scene;
pub mod write;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use huprior3r_core::Rng;

pub use scene::Scene;
pub use write::{frame, write_scene, FrameData};

/// The most pixels of a synthetic frame (the engine's decode limit is far above; this keeps a
/// mistyped size from rendering for hours).
pub const MAX_PIXELS: usize = 4096 * 4096;

/// What `huprior3r synth` generates.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Output folder (scene folders go inside).
    pub out: PathBuf,
    /// Number of scenes.
    pub scenes: usize,
    /// Frames per scene.
    pub frames: usize,
    /// Frame width, pixels.
    pub w: usize,
    /// Frame height, pixels.
    pub h: usize,
    /// The set's seed.
    pub seed: u64,
}

/// The seed of scene `i` of a set seeded `seed`.
pub fn scene_seed(seed: u64, i: usize) -> u64 {
    let mut r = Rng::new(seed ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407));
    r.next_u64()
}

/// Parses `WxH`.
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = crate::validate::size_wxh("--size", s)?;
    if w < 16 || h < 16 {
        return Err(Error::input(
            "--size",
            format!("{w}x{h}: each side must be at least 16 pixels"),
        ));
    }
    if w * h > MAX_PIXELS {
        return Err(Error::input(
            "--size",
            format!("{w}x{h}: more than {MAX_PIXELS} pixels"),
        ));
    }
    Ok((w, h))
}

/// Scene `i`'s folder name.
pub fn scene_name(i: usize) -> String {
    format!("scene_{i:04}")
}

/// Generates the set; returns a one-line-per-scene summary.
pub fn run(o: &SynthOptions) -> Result<String> {
    if o.scenes == 0 || o.scenes > 100_000 {
        return Err(Error::input(
            "--scenes",
            format!("must be 1..=100000, got {}", o.scenes),
        ));
    }
    if o.frames < 2 || o.frames > 100_000 {
        return Err(Error::input(
            "--frames",
            format!("must be 2..=100000 (pairs need two frames), got {}", o.frames),
        ));
    }
    if o.out.exists() && !o.out.is_dir() {
        return Err(Error::input(o.out.display().to_string(), "exists and is not a folder"));
    }
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let mut lines = Vec::new();
    for i in 0..o.scenes {
        let sc = Scene::generate(scene_seed(o.seed, i), o.w, o.h, o.frames);
        let dir = o.out.join(scene_name(i));
        let frac = write_scene(&sc, &dir)?;
        lines.push(format!(
            "{}: {} people, {} camera{}, refinement would trigger on {:.0} % of frames",
            dir.display(),
            sc.people.len(),
            sc.camera.motion.name(),
            if sc.far { ", far" } else { "" },
            100.0 * frac
        ));
    }
    write_index(o)?;
    Ok(lines.join("\n"))
}

fn write_index(o: &SynthOptions) -> Result<()> {
    let p: &Path = &o.out.join("synth.json");
    let v = serde_json::json!({
        "scenes": (0..o.scenes).map(scene_name).collect::<Vec<_>>(),
        "frames": o.frames, "width": o.w, "height": o.h, "seed": o.seed,
        "command": format!("huprior3r synth -o {} --scenes {} --frames {} --size {}x{} --seed {}",
                           o.out.display(), o.scenes, o.frames, o.w, o.h, o.seed),
    });
    std::fs::write(p, serde_json::to_string_pretty(&v).unwrap_or_default() + "\n").map_err(|e| Error::io(p, e))
}
