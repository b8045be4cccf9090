//! Binary glTF 2.0 (`.glb`) of a reconstruction: the fused coloured point cloud as one POINTS
//! primitive and each camera's frustum as a LINES primitive, in the axes DUSt3R's demo gives its
//! `scene.glb` (docs/pipeline.md §7.3), so the scene opens in a browser viewer, Blender or trimesh.
//!
//! The container is small enough to write by hand (glTF 2.0 spec §4.4): a 12-byte header
//! (`glTF`, version 2, total length), a JSON chunk padded with spaces and a BIN chunk padded with
//! zeros, both to 4 bytes. Every buffer view starts at a multiple of 4 and every vertex element is
//! 4-byte sized (colours are RGBA8), as the spec requires of vertex attributes.

use serde_json::{json, Value};

use crate::error::{Error, Result};

/// `glTF` little-endian.
pub const MAGIC: u32 = 0x4654_6C67;
/// The JSON chunk's type, `JSON`.
pub const CHUNK_JSON: u32 = 0x4E4F_534A;
/// The BIN chunk's type, `BIN\0`.
pub const CHUNK_BIN: u32 = 0x004E_4942;

const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const ARRAY_BUFFER: u32 = 34962;
/// glTF primitive modes.
const MODE_POINTS: u32 = 0;
const MODE_LINES: u32 = 1;

/// One camera of the scene: pose, intrinsics and image size at network resolution.
#[derive(Clone, Copy, Debug)]
pub struct GlbCamera {
    /// Camera-to-world, OpenCV camera axes, row-major.
    pub c2w: [[f64; 4]; 4],
    /// K at network resolution (pixel centres at integer coordinates, as the aligner's).
    pub k: [[f64; 3]; 3],
    /// `(W, H)` in pixels.
    pub wh: (usize, usize),
}

/// The OpenCV world → glTF world map of DUSt3R's demo, `inv(c2w₀ · diag(1, −1, −1) · R_y(180°))`
/// = `diag(−1, −1, 1) · w2c₀`: the scene in camera 0's frame with x and y negated, so that y is
/// up and camera 0 sits at the origin looking along +z.
pub fn dust3r_gl_transform(c2w0: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let w2c = invert_rigid(c2w0);
    let mut t = w2c;
    for row in t.iter_mut().take(2) {
        for v in row.iter_mut() {
            *v = -*v;
        }
    }
    t
}

/// The inverse of a rigid (rotation + translation) 4×4.
fn invert_rigid(m: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut o = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = m[j][i];
        }
        o[i][3] = -(0..3).map(|j| m[j][i] * m[j][3]).sum::<f64>();
    }
    o[3][3] = 1.0;
    o
}

fn apply(t: &[[f64; 4]; 4], p: [f64; 3]) -> [f32; 3] {
    let mut o = [0f32; 3];
    for (r, v) in o.iter_mut().enumerate() {
        *v = (t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]) as f32;
    }
    o
}

/// The 16 vertices (8 segments) of a camera's frustum in OpenCV world coordinates: apex to each
/// image corner, and the image rectangle, at camera depth `depth`.
pub fn frustum_segments(cam: &GlbCamera, depth: f64) -> Vec<[f64; 3]> {
    let (w, h) = (cam.wh.0 as f64, cam.wh.1 as f64);
    let (fx, fy, cx, cy) = (cam.k[0][0], cam.k[1][1], cam.k[0][2], cam.k[1][2]);
    let to_world = |c: [f64; 3]| -> [f64; 3] {
        let p = &cam.c2w;
        [0, 1, 2].map(|r| p[r][0] * c[0] + p[r][1] * c[1] + p[r][2] * c[2] + p[r][3])
    };
    // Pixel edges: the image spans [-0.5, W - 0.5] around the integer pixel centres.
    let corner = |u: f64, v: f64| to_world([depth * (u - cx) / fx, depth * (v - cy) / fy, depth]);
    let apex = to_world([0.0; 3]);
    let c = [
        corner(-0.5, -0.5),
        corner(w - 0.5, -0.5),
        corner(w - 0.5, h - 0.5),
        corner(-0.5, h - 0.5),
    ];
    let mut v = Vec::with_capacity(16);
    for k in 0..4 {
        v.extend([apex, c[k]]);
    }
    for k in 0..4 {
        v.extend([c[k], c[(k + 1) % 4]]);
    }
    v
}

/// A categorical colour per camera (matplotlib's tab10), so frustums tell cameras apart.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// Builds the JSON and binary buffer: buffer views and accessors appended in order.
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8]) -> usize {
        debug_assert_eq!(self.bin.len() % 4, 0);
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views
            .push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": ARRAY_BUFFER}));
        self.views.len() - 1
    }

    /// A VEC3 float POSITION accessor (with the min/max the spec requires of positions).
    fn positions(&mut self, p: &[[f32; 3]]) -> usize {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut bytes = Vec::with_capacity(p.len() * 12);
        for q in p {
            for c in 0..3 {
                lo[c] = lo[c].min(q[c]);
                hi[c] = hi[c].max(q[c]);
                bytes.extend_from_slice(&q[c].to_le_bytes());
            }
        }
        let view = self.view(&bytes);
        self.accessors
            .push(json!({"bufferView": view, "componentType": FLOAT, "count": p.len(),
                                   "type": "VEC3", "min": lo, "max": hi}));
        self.accessors.len() - 1
    }

    /// A normalised RGBA8 COLOR_0 accessor (alpha 255).
    fn colours(&mut self, c: impl ExactSizeIterator<Item = [u8; 3]>) -> usize {
        let count = c.len();
        let bytes: Vec<u8> = c.flat_map(|[r, g, b]| [r, g, b, 255]).collect();
        let view = self.view(&bytes);
        self.accessors.push(
            json!({"bufferView": view, "componentType": UNSIGNED_BYTE, "normalized": true,
                                   "count": count, "type": "VEC4"}),
        );
        self.accessors.len() - 1
    }
}

/// The `.glb` bytes of `points` (OpenCV world coordinates, RGB) and `cameras`, all mapped by
/// [`dust3r_gl_transform`] of the first camera. Each frustum is `frustum_depth` deep (world
/// units). Nodes: `points` (absent when there are no points), then `camera_KKKK` per camera.
pub fn scene_glb(points: &[([f32; 3], [u8; 3])], cameras: &[GlbCamera], frustum_depth: f64) -> Result<Vec<u8>> {
    let Some(first) = cameras.first() else {
        return Err(Error::output(
            std::path::Path::new("scene.glb"),
            "a scene needs at least one camera",
        ));
    };
    let t = dust3r_gl_transform(&first.c2w);
    let mut b = Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let mut meshes = Vec::new();
    let mut nodes = Vec::new();
    if !points.is_empty() {
        let p: Vec<[f32; 3]> = points.iter().map(|(x, _)| apply(&t, x.map(f64::from))).collect();
        let pos = b.positions(&p);
        let col = b.colours(points.iter().map(|(_, c)| *c));
        meshes.push(json!({"name": "points", "primitives": [{"attributes": {"POSITION": pos, "COLOR_0": col}, "mode": MODE_POINTS}]}));
        nodes.push(json!({"name": "points", "mesh": meshes.len() - 1}));
    }
    for (k, cam) in cameras.iter().enumerate() {
        let seg: Vec<[f32; 3]> = frustum_segments(cam, frustum_depth)
            .into_iter()
            .map(|p| apply(&t, p))
            .collect();
        let pos = b.positions(&seg);
        let colour = PALETTE[k % PALETTE.len()];
        let col = b.colours(std::iter::repeat_n(colour, seg.len()));
        let name = format!("camera_{k:04}");
        meshes.push(json!({"name": name, "primitives": [{"attributes": {"POSITION": pos, "COLOR_0": col}, "mode": MODE_LINES}]}));
        nodes.push(json!({"name": name, "mesh": meshes.len() - 1}));
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": concat!("huprior3r ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": "reconstruction", "nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": meshes,
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    Ok(container(&doc.to_string(), &b.bin))
}

/// The GLB container of a JSON document and a binary buffer.
pub fn container(json_text: &str, bin: &[u8]) -> Vec<u8> {
    let mut js = json_text.as_bytes().to_vec();
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let mut bn = bin.to_vec();
    while bn.len() % 4 != 0 {
        bn.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + bn.len();
    let mut out = Vec::with_capacity(total);
    for v in [MAGIC, 2, total as u32, js.len() as u32, CHUNK_JSON] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&js);
    for v in [bn.len() as u32, CHUNK_BIN] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&bn);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gl_transform_puts_camera_zero_at_the_origin_looking_along_z_with_y_up() {
        // a camera at (1, 2, 3) turned 90° about y
        let c2w = [
            [0.0, 0.0, 1.0, 1.0],
            [0.0, 1.0, 0.0, 2.0],
            [-1.0, 0.0, 0.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let t = dust3r_gl_transform(&c2w);
        let o = apply(&t, [1.0, 2.0, 3.0]);
        assert!(o.iter().all(|v| v.abs() < 1e-6), "{o:?}");
        // one unit along the camera's forward axis (its third column) → +z
        let f = apply(&t, [2.0, 2.0, 3.0]);
        assert!(
            (f[2] - 1.0).abs() < 1e-6 && f[0].abs() < 1e-6 && f[1].abs() < 1e-6,
            "{f:?}"
        );
        // one unit along the camera's image-down axis (OpenCV +y) → −y (glTF y is up)
        let d = apply(&t, [1.0, 3.0, 3.0]);
        assert!((d[1] + 1.0).abs() < 1e-6, "{d:?}");
    }

    #[test]
    fn the_container_pads_its_chunks_to_four_bytes() {
        let g = container("{\"a\":1}", &[1, 2, 3, 4, 5]);
        assert_eq!(g.len() % 4, 0);
        assert_eq!(u32::from_le_bytes(g[8..12].try_into().unwrap()) as usize, g.len());
        let jl = u32::from_le_bytes(g[12..16].try_into().unwrap()) as usize;
        assert_eq!(jl, 8);
        assert_eq!(&g[20..28], b"{\"a\":1} ");
        let bl = u32::from_le_bytes(g[28..32].try_into().unwrap()) as usize;
        assert_eq!(bl, 8);
        assert_eq!(&g[36..44], &[1, 2, 3, 4, 5, 0, 0, 0]);
    }
}
