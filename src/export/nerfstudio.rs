//! A reconstruction as nerfstudio's `transforms.json` (the keys of its `nerfstudio` data parser):
//! intrinsics `fl_x fl_y cx cy w h` with `camera_model` OPENCV and zero distortion, and per frame
//! `file_path` (the `rgb_KKKK.png` beside it), `depth_file_path` (the 16-bit `depth_KKKK.png`,
//! whose 0.001 scale is the parser's default `depth_unit_scale_factor`) and `transform_matrix`:
//! camera-to-world in OpenGL camera axes (x right, y up, z backward), i.e. our OpenCV pose times
//! `diag(1, −1, −1, 1)`. `ply_file_path` names `fused.ply` (splatfacto's initial points).
//!
//! nerfstudio puts pixel centres at +0.5, the aligner at integer coordinates: `cx = K[0][2] + 0.5`.
//! The parser reads top-level intrinsics for every frame when they are there, so they are written
//! at the top when all frames share them (the aligner's default shared focal), else per frame.

use serde_json::{json, Map, Value};

use super::ExportFrame;

/// The OpenCV → OpenGL camera-axes flip applied on the right of a camera-to-world pose.
pub fn opencv_to_opengl(c2w: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut m = *c2w;
    for row in m.iter_mut() {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    m
}

fn intrinsics(f: &ExportFrame) -> [f64; 4] {
    [f.k[0][0], f.k[1][1], f.k[0][2] + 0.5, f.k[1][2] + 0.5]
}

/// The `transforms.json` document of `frames` at network size `wh` = (W, H).
pub fn transforms(frames: &[ExportFrame], wh: (usize, usize)) -> Value {
    let shared = frames.windows(2).all(|p| intrinsics(&p[0]) == intrinsics(&p[1]));
    let put = |m: &mut Map<String, Value>, f: &ExportFrame| {
        let [fx, fy, cx, cy] = intrinsics(f);
        for (k, v) in [("fl_x", fx), ("fl_y", fy), ("cx", cx), ("cy", cy)] {
            m.insert(k.into(), json!(v));
        }
    };
    let mut top = Map::new();
    top.insert("camera_model".into(), json!("OPENCV"));
    if shared {
        if let Some(f) = frames.first() {
            put(&mut top, f);
        }
    }
    top.insert("w".into(), json!(wh.0));
    top.insert("h".into(), json!(wh.1));
    for k in ["k1", "k2", "p1", "p2"] {
        top.insert(k.into(), json!(0.0));
    }
    let list: Vec<Value> = frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let mut m = Map::new();
            m.insert("file_path".into(), json!(f.image));
            m.insert("depth_file_path".into(), json!(format!("depth_{k:04}.png")));
            m.insert("transform_matrix".into(), json!(opencv_to_opengl(&f.c2w)));
            m.insert("colmap_im_id".into(), json!(k + 1));
            m.insert("frame".into(), json!(f.stem));
            if !shared {
                put(&mut m, f);
            }
            Value::Object(m)
        })
        .collect();
    top.insert("ply_file_path".into(), json!("fused.ply"));
    top.insert("frames".into(), Value::Array(list));
    Value::Object(top)
}
