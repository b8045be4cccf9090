//! The synthetic generator's on-disk layout, one folder per scene, readable by `reconstruct` (frames,
//! `--mono-depth`, `--smpl-depth`, `--focals`) and by `eval` as a TUM RGB-D sequence:
//!
//! ```text
//! scene_0000/
//!   rgb/000000.png        8-bit RGB frames
//!   depth/000000.png      ground-truth camera-z depth, 16-bit, metres × 5000 (TUM's unit)
//!   mask/000000.png       8-bit human mask (255 = a person, 0 = the room)
//!   mono/000000.npy       the "monocular depth" (f32 [H, W], unknown scale and shift per frame)
//!   smpl/000000.npy       the "SMPL depth" (f32 [H, W], metres, 0 = no body)
//!   rgb.txt depth.txt     TUM stamp lists (t = k / 10 s)
//!   groundtruth.txt       camera-to-world poses, TUM `t tx ty tz qx qy qz qw`, OpenCV axes
//!   focals.json           {"000000": f, …} the SMPL focal of each frame (= the true focal)
//!   intrinsics.json       {"000000": [[fx,0,cx],[0,fy,cy],[0,0,1]], …}
//!   scene.json            the scene's seed, motion, people, mono corruption per frame
//! ```
//!
//! A scene folder is written under a staging name and renamed into place when complete.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};

use super::priors::{mono_model, smpl_depth, MonoFrame, MonoParams};
use super::render::{render, render_smpl};
use super::scene::{Scene, FPS};
use crate::error::{Error, Result};
use crate::eval::pose::{format_tum, pose, Trajectory};
use crate::outputs::write_npy;
use huprior3r_core::{HostTensor, Rng};

/// TUM depth PNG unit: stored value = metres × 5000.
pub const DEPTH_PNG_SCALE: f64 = 5000.0;

/// Everything written for one frame.
pub struct FrameData {
    /// RGB bytes, row-major.
    pub rgb: Vec<u8>,
    /// Ground-truth camera-z depth, metres.
    pub depth: Vec<f32>,
    /// Person index + 1 per pixel, 0 = room.
    pub person: Vec<u8>,
    /// The mono depth.
    pub mono: Vec<f32>,
    /// The SMPL depth.
    pub smpl: Vec<f32>,
    /// The mono corruption's scale and shift of this frame.
    pub mono_frame: MonoFrame,
    /// Camera-to-world pose.
    pub c2w: nalgebra::Matrix4<f64>,
}

/// Renders frame `k` with its priors (deterministic in the scene and k).
pub fn frame(scene: &Scene, k: usize) -> FrameData {
    let view = render(scene, k, true);
    let mut rng = Rng::new(scene.noise_seed ^ (k as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03));
    let rgb = view
        .color
        .iter()
        .map(|&c| {
            // display gamma, then a little sensor noise
            let v = 255.0 * (c as f64).powf(1.0 / 2.2) + 1.5 * super::scene::gauss(&mut rng);
            v.round().clamp(0.0, 255.0) as u8
        })
        .collect();
    let (mono, mono_frame) = mono_model(scene, MonoParams::default()).apply(&view.depth, scene.w, scene.h, k, &mut rng);
    let smpl = smpl_depth(&render_smpl(scene, k), &mut rng);
    let (r, c) = scene.camera(k);
    let a = r.to_cols_array_2d();
    let rm = Matrix3::from_fn(|i, j| a[j][i]);
    FrameData {
        rgb,
        depth: view.depth,
        person: view.person,
        mono,
        smpl,
        mono_frame,
        c2w: pose(&rm, &Vector3::new(c.x, c.y, c.z)),
    }
}

/// Frame `k`'s file stem.
pub fn stem(k: usize) -> String {
    format!("{k:06}")
}

fn png_err(p: &Path, e: impl std::fmt::Display) -> Error {
    Error::output(p, e)
}

/// Writes scene folder `dir` (replacing an earlier synthetic scene there; anything else there is
/// an error). Returns the fraction of frames whose human-mask box covers under 25 % of the frame.
pub fn write_scene(scene: &Scene, dir: &Path) -> Result<f64> {
    if dir.exists() && !dir.join("scene.json").is_file() {
        return Err(Error::input(
            dir.display().to_string(),
            "exists and is not a synthetic scene folder (no scene.json): not replacing it",
        ));
    }
    let parent = dir.parent().unwrap_or(Path::new("."));
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let staged = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = fs::remove_dir_all(&staged);
    let r = write_into(scene, &staged);
    if r.is_err() {
        let _ = fs::remove_dir_all(&staged);
        return r;
    }
    if dir.exists() {
        fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    fs::rename(&staged, dir).map_err(|e| Error::io(dir, e))?;
    r
}

fn write_into(scene: &Scene, root: &Path) -> Result<f64> {
    let sub: Vec<PathBuf> = ["rgb", "depth", "mask", "mono", "smpl"]
        .iter()
        .map(|s| root.join(s))
        .collect();
    for d in &sub {
        fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let (w, h) = (scene.w, scene.h);
    let mut traj = Trajectory {
        stamps: Vec::new(),
        poses: Vec::new(),
    };
    let (mut rgb_txt, mut depth_txt) = (
        String::from("# timestamp filename\n"),
        String::from("# timestamp filename\n"),
    );
    let mut focals = serde_json::Map::new();
    let mut intr = serde_json::Map::new();
    let mut mono_frames = Vec::new();
    let mut small = 0usize;
    let mut mask_px = Vec::new();
    for k in 0..scene.frames {
        let f = frame(scene, k);
        let s = stem(k);
        let t = k as f64 / FPS;
        let p = sub[0].join(format!("{s}.png"));
        image::RgbImage::from_raw(w as u32, h as u32, f.rgb)
            .ok_or_else(|| png_err(&p, "frame buffer size"))?
            .save(&p)
            .map_err(|e| png_err(&p, e))?;
        let p = sub[1].join(format!("{s}.png"));
        let d16: Vec<u16> = f
            .depth
            .iter()
            .map(|&z| (z as f64 * DEPTH_PNG_SCALE).round().clamp(0.0, 65535.0) as u16)
            .collect();
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, d16)
            .ok_or_else(|| png_err(&p, "depth buffer size"))?
            .save(&p)
            .map_err(|e| png_err(&p, e))?;
        let p = sub[2].join(format!("{s}.png"));
        let mask: Vec<u8> = f.person.iter().map(|&i| if i > 0 { 255 } else { 0 }).collect();
        let mask_bool: Vec<bool> = f.smpl.iter().map(|&z| z > 0.0).collect();
        // the refinement trigger's rule (docs/model.md §13.1) on the SMPL mask the engine sees
        if let Ok(true) = huprior3r_geometry::refine_geom::triggers(
            &mask_bool,
            w,
            h,
            &huprior3r_geometry::refine_geom::RefineParams::default(),
        ) {
            small += 1;
        }
        mask_px.push(mask_bool.iter().filter(|&&m| m).count());
        image::GrayImage::from_raw(w as u32, h as u32, mask)
            .ok_or_else(|| png_err(&p, "mask buffer size"))?
            .save(&p)
            .map_err(|e| png_err(&p, e))?;
        write_npy(&sub[3].join(format!("{s}.npy")), &HostTensor::new(&[h, w], f.mono)?)?;
        write_npy(&sub[4].join(format!("{s}.npy")), &HostTensor::new(&[h, w], f.smpl)?)?;
        let _ = writeln!(rgb_txt, "{t:.6} rgb/{s}.png");
        let _ = writeln!(depth_txt, "{t:.6} depth/{s}.png");
        traj.stamps.push(t);
        traj.poses.push(f.c2w);
        focals.insert(s.clone(), json!(scene.focal));
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        intr.insert(
            s,
            json!([[scene.focal, 0.0, cx], [0.0, scene.focal, cy], [0.0, 0.0, 1.0]]),
        );
        mono_frames.push(json!({"scale": f.mono_frame.scale, "shift": f.mono_frame.shift}));
    }
    let text = |name: &str, s: String| -> Result<()> {
        let p = root.join(name);
        fs::write(&p, s).map_err(|e| Error::io(&p, e))
    };
    text("rgb.txt", rgb_txt)?;
    text("depth.txt", depth_txt)?;
    text("groundtruth.txt", format_tum(&traj))?;
    text("focals.json", Value::Object(focals).to_string())?;
    text("intrinsics.json", Value::Object(intr).to_string())?;
    let frac = small as f64 / scene.frames.max(1) as f64;
    let m = mono_model(scene, MonoParams::default());
    let meta = json!({
        "seed": scene.seed,
        "width": w,
        "height": h,
        "frames": scene.frames,
        "fps": FPS,
        "focal": scene.focal,
        "principal_point": [w as f64 / 2.0, h as f64 / 2.0],
        "pixel_convention": "pixel (u, v), integer indices, looks along ((u - cx)/f, (v - cy)/f, 1)",
        "motion": scene.camera.motion.name(),
        "people": scene.people.len(),
        "people_heights": scene.people.iter().map(|p| p.height).collect::<Vec<_>>(),
        "far": scene.far,
        "refine_trigger_fraction": frac,
        "smpl_mask_pixels": mask_px,
        "room": {"half_width": scene.room.half_w, "depth": scene.room.z1 - scene.room.z0,
                 "height": scene.room.floor_y - scene.room.ceil_y},
        "mono": {"gamma": m.gamma, "blur_px": m.params.blur, "warp": m.params.warp, "noise": m.params.noise,
                 "frames": mono_frames},
    });
    text(
        "scene.json",
        serde_json::to_string_pretty(&meta).map_err(|e| Error::output(&root.join("scene.json"), e))? + "\n",
    )?;
    Ok(frac)
}
