//! A reconstruction as a COLMAP text model (`cameras.txt`, `images.txt`, `points3D.txt`, the layout
//! of COLMAP's `Reconstruction::WriteText`), so COLMAP, pycolmap and every tool that reads a
//! sparse model (gaussian splatting, nerfstudio's `colmap` parser) take the cameras as they are.
//!
//! - One PINHOLE camera per frame, at network resolution (the `rgb_KKKK.png` images beside it).
//!   COLMAP puts pixel centres at +0.5 (the top-left pixel's centre is (0.5, 0.5)), the aligner at
//!   integer coordinates, so `cx = K[0][2] + 0.5`, `cy = K[1][2] + 0.5`.
//! - `images.txt`: world-to-camera rotation as a unit quaternion `QW QX QY QZ` (w ≥ 0) and
//!   translation `TX TY TZ`, then a line of the image's 2-D points `X Y POINT3D_ID`.
//! - `points3D.txt`: the fused cloud, thinned to at most [`MAX_POINTS`] by a fixed stride; each
//!   point's track is its one source pixel (the `POINTS2D` entry of its frame), its error the
//!   reprojection error there in pixels.
//!
//! Numbers are written in Rust's shortest round-trip form, so they read back bit-exact.

use std::fmt::Write;

use super::ExportFrame;
use huprior3r_geometry::align::rot_to_quat;

/// At most this many points go into `points3D.txt` (text costs ~60 bytes a point).
pub const MAX_POINTS: usize = 200_000;

/// `(cameras.txt, images.txt, points3D.txt)` of `frames` at network size `wh` = (W, H).
pub fn model_text(frames: &[ExportFrame], wh: (usize, usize)) -> (String, String, String) {
    let total: usize = frames.iter().map(|f| f.samples.len()).sum();
    let stride = total.div_ceil(MAX_POINTS).max(1);
    let mut cameras = format!(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: {}\n",
        frames.len()
    );
    let mut images = String::new();
    let mut points = String::new();
    let mut n_points = 0usize;
    let mut obs_total = 0usize;
    let mut global = 0usize;
    for (k, f) in frames.iter().enumerate() {
        let id = k + 1;
        let (fx, fy, cx, cy) = (f.k[0][0], f.k[1][1], f.k[0][2] + 0.5, f.k[1][2] + 0.5);
        let _ = writeln!(cameras, "{id} PINHOLE {} {} {fx} {fy} {cx} {cy}", wh.0, wh.1);
        // world-to-camera: R = Rc2wᵀ, t = −Rᵀ·C
        let p = &f.c2w;
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| p[j][i]));
        // (0 − x rather than −x: an identity pose reads `0 0 0`, not `-0 -0 -0`)
        let t = [0, 1, 2].map(|i| 0.0 - (0..3).map(|j| r[i][j] * p[j][3]).sum::<f64>());
        let [qx, qy, qz, qw] = rot_to_quat(&r);
        let s = if qw < 0.0 { -1.0 } else { 1.0 };
        let _ = writeln!(
            images,
            "{id} {} {} {} {} {} {} {} {id} {}",
            s * qw,
            s * qx,
            s * qy,
            s * qz,
            t[0],
            t[1],
            t[2],
            f.image
        );
        let mut line = String::new();
        let mut idx = 0usize;
        for smp in f.samples {
            let keep = global % stride == 0;
            global += 1;
            if !keep {
                continue;
            }
            n_points += 1;
            obs_total += 1;
            let (u, v) = (
                (smp.px as usize % wh.0) as f64 + 0.5,
                (smp.px as usize / wh.0) as f64 + 0.5,
            );
            let x = smp.pos.map(f64::from);
            let c = [0, 1, 2].map(|i| r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2] + t[i]);
            let err = if c[2] > 0.0 {
                let (pu, pv) = (fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy);
                ((pu - u).powi(2) + (pv - v).powi(2)).sqrt()
            } else {
                f64::INFINITY
            };
            if !line.is_empty() {
                line.push(' ');
            }
            let _ = write!(line, "{u} {v} {n_points}");
            let _ = writeln!(
                points,
                "{n_points} {} {} {} {} {} {} {:.6} {id} {idx}",
                smp.pos[0],
                smp.pos[1],
                smp.pos[2],
                smp.rgb[0],
                smp.rgb[1],
                smp.rgb[2],
                if err.is_finite() { err } else { -1.0 }
            );
            idx += 1;
        }
        images.push_str(&line);
        images.push('\n');
    }
    let images = format!(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: {}, mean observations per image: {}\n{images}",
        frames.len(),
        obs_total as f64 / frames.len().max(1) as f64
    );
    let points = format!(
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n# Number of points: {n_points}, mean track length: 1\n{points}"
    );
    (cameras, images, points)
}
