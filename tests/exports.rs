//! The standard-format exports of `reconstruct` read back with each format's own convention: the
//! GLB container, chunks and accessors parsed from the glTF 2.0 layout (and, for a fixed scene,
//! against what trimesh reads, `tools/reference/check_glb.py`); COLMAP's text model (quaternion
//! `QW QX QY QZ` world-to-camera, pixel centres at +0.5, tracks pointing at `POINTS2D` entries)
//! reprojected; nerfstudio's `transforms.json` (OpenGL camera-to-world); TUM stamps from frame
//! stems; `intrinsics.json`'s mapping to the original frame; depth at the input resolution; the PLY
//! confidence property and `--min-conf`.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

mod common;
use common::{run_reconstruct, scratch, tiny_linear_model as model};

/// Frames named by TUM-style timestamps, 100×60 so that size 64 resizes (0.64) and crops (3 rows);
/// three, so the complete graph is 6 pairs (CI runs this in the dev profile).
const STAMPS: [&str; 3] = ["1305031102.175304", "1305031102.211214", "1305031102.243211"];

fn write_stamped_frames(dir: &Path) {
    let mut rng = huprior3r::core::Rng::new(5);
    for (k, s) in STAMPS.iter().enumerate() {
        let img = image::RgbImage::from_fn(100, 60, |x, y| {
            let t = rng.range(0.0, 40.0) as u8;
            image::Rgb([(x * 2 + k as u32 * 7) as u8 ^ t, (y * 4) as u8, (x + 3 * y) as u8])
        });
        img.save(dir.join(format!("{s}.png"))).unwrap();
    }
}

/// The shared tiny-model run at image size 64 (so the 100×60 frames resize and crop).
fn reconstruct(frames: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let args: Vec<&str> = ["--image-size", "64"]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    run_reconstruct(frames, out, &args)
}

type M3 = [[f64; 3]; 3];

fn transpose(m: &M3) -> M3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[j][i]))
}

/// COLMAP's `qvec2rotmat` (w, x, y, z).
fn colmap_rot(q: [f64; 4]) -> M3 {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * y * y - 2.0 * z * z,
            2.0 * x * y - 2.0 * w * z,
            2.0 * z * x + 2.0 * w * y,
        ],
        [
            2.0 * x * y + 2.0 * w * z,
            1.0 - 2.0 * x * x - 2.0 * z * z,
            2.0 * y * z - 2.0 * w * x,
        ],
        [
            2.0 * z * x - 2.0 * w * y,
            2.0 * y * z + 2.0 * w * x,
            1.0 - 2.0 * x * x - 2.0 * y * y,
        ],
    ]
}

/// A TUM line `stamp tx ty tz qx qy qz qw` → (stamp text, R, t) camera-to-world.
fn tum_pose(line: &str) -> (String, M3, [f64; 3]) {
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(f.len(), 8, "{line}");
    let v: Vec<f64> = f[1..].iter().map(|x| x.parse().unwrap()).collect();
    (
        f[0].to_string(),
        colmap_rot([v[6], v[3], v[4], v[5]]),
        [v[0], v[1], v[2]],
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// A binary PLY with `x y z` float, RGB uchar and `confidence` float.
fn read_ply(path: &Path) -> Vec<([f32; 3], [u8; 3], f32)> {
    let b = std::fs::read(path).unwrap();
    let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&b[..end]).unwrap();
    let props: Vec<&str> = header.lines().filter(|l| l.starts_with("property ")).collect();
    assert_eq!(
        props,
        [
            "property float x",
            "property float y",
            "property float z",
            "property uchar red",
            "property uchar green",
            "property uchar blue",
            "property float confidence"
        ]
    );
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(b.len() - end, n * 19);
    b[end..]
        .chunks_exact(19)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap());
            ([f(0), f(4), f(8)], [c[12], c[13], c[14]], f(15))
        })
        .collect()
}

/// A `<f4` C-order NPY: (shape, data).
fn read_npy(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let (descr, fortran, shape, data) = common::read_npy(path);
    assert!(
        descr == "<f4" && !fortran,
        "{}: {descr}, fortran {fortran}",
        path.display()
    );
    (shape, data)
}

/// A GLB read from its layout (glTF 2.0 §4.4): the JSON and the binary chunk, checked.
struct Glb {
    json: Value,
    bin: Vec<u8>,
}

impl Glb {
    fn parse(b: &[u8]) -> Glb {
        let u = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
        assert_eq!(&b[0..4], b"glTF");
        assert_eq!(u(4), 2, "version");
        assert_eq!(u(8), b.len(), "total length");
        let jl = u(12);
        assert_eq!(&b[16..20], b"JSON");
        assert_eq!(jl % 4, 0);
        let js = std::str::from_utf8(&b[20..20 + jl]).unwrap();
        let json: Value = serde_json::from_str(js.trim_end_matches(' ')).unwrap();
        let o = 20 + jl;
        let bl = u(o);
        assert_eq!(&b[o + 4..o + 8], b"BIN\0");
        assert_eq!(bl % 4, 0);
        assert_eq!(o + 8 + bl, b.len(), "BIN is the last chunk");
        let bin = b[o + 8..o + 8 + bl].to_vec();
        assert!(json["buffers"][0]["byteLength"].as_u64().unwrap() as usize <= bl);
        assert_eq!(json["asset"]["version"], "2.0");
        Glb { json, bin }
    }

    /// The bytes of accessor `a` (tightly packed: no byteStride is written).
    fn accessor(&self, a: usize) -> (&Value, &[u8]) {
        let acc = &self.json["accessors"][a];
        let view = &self.json["bufferViews"][acc["bufferView"].as_u64().unwrap() as usize];
        assert!(view.get("byteStride").is_none());
        let off = view["byteOffset"].as_u64().unwrap() as usize;
        let len = view["byteLength"].as_u64().unwrap() as usize;
        assert_eq!(off % 4, 0, "buffer views start 4-byte aligned");
        let n = acc["count"].as_u64().unwrap() as usize;
        let size = match (acc["componentType"].as_u64().unwrap(), acc["type"].as_str().unwrap()) {
            (5126, "VEC3") => 12,
            (5121, "VEC4") => 4,
            other => panic!("unexpected accessor {other:?}"),
        };
        assert_eq!(len, n * size);
        (acc, &self.bin[off..off + len])
    }

    fn positions(&self, a: usize) -> Vec<[f32; 3]> {
        let (acc, b) = self.accessor(a);
        let p: Vec<[f32; 3]> = b
            .chunks_exact(12)
            .map(|c| [0, 4, 8].map(|i| f32::from_le_bytes(c[i..i + 4].try_into().unwrap())))
            .collect();
        for c in 0..3 {
            let lo = p.iter().map(|x| x[c]).fold(f32::INFINITY, f32::min);
            let hi = p.iter().map(|x| x[c]).fold(f32::NEG_INFINITY, f32::max);
            assert_eq!(acc["min"][c].as_f64().unwrap() as f32, lo);
            assert_eq!(acc["max"][c].as_f64().unwrap() as f32, hi);
        }
        p
    }

    fn colours(&self, a: usize) -> Vec<[u8; 4]> {
        let (acc, b) = self.accessor(a);
        assert_eq!(acc["normalized"], true);
        b.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
    }

    /// (name, mode, POSITION accessor, COLOR_0 accessor) of each node's mesh.
    fn nodes(&self) -> Vec<(String, u64, usize, usize)> {
        let scene = &self.json["scenes"][self.json["scene"].as_u64().unwrap() as usize];
        scene["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| {
                let node = &self.json["nodes"][n.as_u64().unwrap() as usize];
                let mesh = &self.json["meshes"][node["mesh"].as_u64().unwrap() as usize];
                let p = &mesh["primitives"][0];
                (
                    node["name"].as_str().unwrap().to_string(),
                    p["mode"].as_u64().unwrap(),
                    p["attributes"]["POSITION"].as_u64().unwrap() as usize,
                    p["attributes"]["COLOR_0"].as_u64().unwrap() as usize,
                )
            })
            .collect()
    }
}

/// DUSt3R's glTF world: `diag(−1, −1, 1) · w2c₀` applied to an OpenCV world point.
fn gl_world(r0: &M3, t0: &[f64; 3], p: [f64; 3]) -> [f64; 3] {
    let rt = transpose(r0);
    let d = [p[0] - t0[0], p[1] - t0[1], p[2] - t0[2]];
    let c = [0, 1, 2].map(|i| rt[i][0] * d[0] + rt[i][1] * d[1] + rt[i][2] * d[2]);
    [-c[0], -c[1], c[2]]
}

#[test]
fn every_export_reads_back_with_its_own_convention() {
    let dir = scratch("exports", "all");
    let fr = dir.join("frames");
    std::fs::create_dir_all(&fr).unwrap();
    write_stamped_frames(&fr);
    let out = dir.join("out");
    let r = reconstruct(
        &fr,
        &out,
        &[
            "--export",
            "colmap,nerfstudio",
            "--glb",
            "--depth-at-input-res",
            "--min-conf",
            "1.5",
        ],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["config"]["min_conf"], 1.5);
    assert_eq!(
        summary["config"]["exports"],
        serde_json::json!(["colmap", "nerfstudio", "glb"])
    );
    assert_eq!(summary["tum_timestamps"], "frame stems");
    for f in [
        "scene.glb",
        "cameras.txt",
        "images.txt",
        "points3D.txt",
        "transforms.json",
        "rgb_0002.png",
        "depth_0002_input.npy",
        "depth_0002_input.png",
    ] {
        assert!(summary["files"][f].is_string(), "{f} not in the manifest");
    }

    // TUM: the stems are the stamps, verbatim.
    let tum: Vec<(String, M3, [f64; 3])> = std::fs::read_to_string(out.join("poses_tum.txt"))
        .unwrap()
        .lines()
        .map(tum_pose)
        .collect();
    assert_eq!(tum.iter().map(|p| p.0.as_str()).collect::<Vec<_>>(), STAMPS);

    // intrinsics.json: 100×60 → resized 64×38 (scale 0.64, 38/60) → crop rows 3..35 → 64×32.
    let intr: Value = serde_json::from_str(&std::fs::read_to_string(out.join("intrinsics.json")).unwrap()).unwrap();
    let intr = intr.as_array().unwrap();
    assert_eq!(intr.len(), 3);
    for (k, e) in intr.iter().enumerate() {
        assert_eq!(e["frame"], STAMPS[k]);
        assert_eq!((e["width"].as_u64(), e["height"].as_u64()), (Some(64), Some(32)));
        assert_eq!(
            (e["original_width"].as_u64(), e["original_height"].as_u64()),
            (Some(100), Some(60))
        );
        assert_eq!(e["crop_offset"], serde_json::json!([0, 3]));
        let (sx, sy) = (e["scale"][0].as_f64().unwrap(), e["scale"][1].as_f64().unwrap());
        assert!(close(sx, 0.64, 1e-12) && close(sy, 38.0 / 60.0, 1e-12), "{sx} {sy}");
        // a network pixel centre u and the original pixel centre it maps to, (u + 0 + 0.5)/sx − 0.5,
        // are the same ray through K and K_original
        let kv = |m: &Value, i: usize, j: usize| m[i][j].as_f64().unwrap();
        let (kk, ko) = (&e["K"], &e["K_original"]);
        for (u, v) in [(0.0, 0.0), (17.0, 9.0), (63.0, 31.0)] {
            let (xo, yo) = ((u + 0.5) / sx - 0.5, (v + 3.0 + 0.5) / sy - 0.5);
            let ray_n = ((u - kv(kk, 0, 2)) / kv(kk, 0, 0), (v - kv(kk, 1, 2)) / kv(kk, 1, 1));
            let ray_o = ((xo - kv(ko, 0, 2)) / kv(ko, 0, 0), (yo - kv(ko, 1, 2)) / kv(ko, 1, 1));
            assert!(
                close(ray_n.0, ray_o.0, 1e-9) && close(ray_n.1, ray_o.1, 1e-9),
                "{ray_n:?} {ray_o:?}"
            );
        }
    }

    // The network-resolution RGB frames.
    for k in 0..3 {
        let img = image::open(out.join(format!("rgb_{k:04}.png"))).unwrap().into_rgb8();
        assert_eq!(img.dimensions(), (64, 32));
    }

    // Depth at the input resolution: [60, 100]; the rows the crop cut off are NaN, and each value
    // lies within the network depths around the pixel it maps to.
    for k in 0..3 {
        let (shape, full) = read_npy(&out.join(format!("depth_{k:04}_input.npy")));
        assert_eq!(shape, [60, 100]);
        let (nshape, net) = read_npy(&out.join(format!("depth_{k:04}.npy")));
        assert_eq!(nshape, [32, 64]);
        let sy = 38.0 / 60.0;
        for y in 0..60 {
            let yn = (y as f64 + 0.5) * sy - 0.5 - 3.0;
            for x in 0..100 {
                let v = full[y * 100 + x];
                if !(-0.5..=31.5).contains(&yn) {
                    assert!(v.is_nan(), "({x}, {y}) is cropped off, got {v}");
                    continue;
                }
                let xn = ((x as f64 + 0.5) * 0.64 - 0.5).clamp(0.0, 63.0);
                let yc = yn.clamp(0.0, 31.0);
                let taps: Vec<f32> = [yc.floor(), yc.ceil()]
                    .iter()
                    .flat_map(|&a| [xn.floor(), xn.ceil()].map(|b| net[a as usize * 64 + b as usize]))
                    .collect();
                let lo = taps.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = taps.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                assert!(v >= lo - 1e-5 && v <= hi + 1e-5, "({x}, {y}): {v} outside [{lo}, {hi}]");
            }
        }
        let png = image::open(out.join(format!("depth_{k:04}_input.png")))
            .unwrap()
            .into_luma16();
        assert_eq!(png.dimensions(), (100, 60));
        assert_eq!(png.get_pixel(50, 0)[0], 0, "cropped rows hold no depth");
    }

    // PLY: every point above --min-conf, and every such pixel present.
    let mut per_frame = Vec::new();
    let mut expected = 0usize;
    for k in 0..3 {
        let cloud = read_ply(&out.join(format!("cloud_{k:04}.ply")));
        let (_, conf) = read_npy(&out.join(format!("conf_{k:04}.npy")));
        let above = conf.iter().filter(|&&c| c as f64 > 1.5).count();
        assert_eq!(cloud.len(), above, "frame {k}");
        assert!(cloud.iter().all(|p| p.2 as f64 > 1.5));
        expected += above;
        per_frame.push(cloud);
    }
    let fused = read_ply(&out.join("fused.ply"));
    assert_eq!(fused.len(), expected);
    assert!(
        expected > 100,
        "{expected} points: the threshold kept too few to test with"
    );
    assert_eq!(fused, per_frame.concat());

    // COLMAP text model.
    let data_lines = |name: &str| -> Vec<String> {
        std::fs::read_to_string(out.join(name))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(str::to_string)
            .collect()
    };
    let cams = data_lines("cameras.txt");
    assert_eq!(cams.len(), 3);
    let mut cam_params = Vec::new();
    for (k, l) in cams.iter().enumerate() {
        let f: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(f[..4], [&(k + 1).to_string()[..], "PINHOLE", "64", "32"]);
        let p: Vec<f64> = f[4..].iter().map(|x| x.parse().unwrap()).collect();
        let kk = &intr[k]["K"];
        assert!(close(p[0], kk[0][0].as_f64().unwrap(), 1e-9));
        assert!(
            close(p[2], kk[0][2].as_f64().unwrap() + 0.5, 1e-9),
            "COLMAP pixel centres are at +0.5"
        );
        assert!(close(p[3], kk[1][2].as_f64().unwrap() + 0.5, 1e-9));
        cam_params.push([p[0], p[1], p[2], p[3]]);
    }
    let imgs = data_lines("images.txt");
    assert_eq!(imgs.len(), 6, "two lines per image");
    let mut poses = Vec::new();
    let mut points2d: Vec<Vec<(f64, f64, i64)>> = Vec::new();
    for k in 0..3 {
        let f: Vec<&str> = imgs[2 * k].split_whitespace().collect();
        assert_eq!(f.len(), 10);
        assert_eq!(f[0], (k + 1).to_string());
        assert_eq!(f[8], (k + 1).to_string());
        assert_eq!(f[9], format!("rgb_{k:04}.png"));
        let v: Vec<f64> = f[1..8].iter().map(|x| x.parse().unwrap()).collect();
        let q = [v[0], v[1], v[2], v[3]];
        assert!(close(q.iter().map(|x| x * x).sum::<f64>(), 1.0, 1e-9) && q[0] >= 0.0);
        let r = colmap_rot(q);
        let t = [v[4], v[5], v[6]];
        // the camera centre −Rᵀt and the rotation Rᵀ are TUM's camera-to-world pose
        let rt = transpose(&r);
        let c = [0, 1, 2].map(|i| -(0..3).map(|j| rt[i][j] * t[j]).sum::<f64>());
        for i in 0..3 {
            assert!(close(c[i], tum[k].2[i], 1e-6), "centre {c:?} vs {:?}", tum[k].2);
            for j in 0..3 {
                assert!((rt[i][j] - tum[k].1[i][j]).abs() < 1e-6);
            }
        }
        let p2: Vec<f64> = imgs[2 * k + 1].split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert_eq!(p2.len() % 3, 0);
        points2d.push(p2.chunks_exact(3).map(|c| (c[0], c[1], c[2] as i64)).collect());
        poses.push((r, t));
    }
    let pts = data_lines("points3D.txt");
    assert_eq!(pts.len(), fused.len(), "under the cap every fused point is a 3-D point");
    for (n, l) in pts.iter().enumerate() {
        let f: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert_eq!(f.len(), 10, "one observation per track");
        let id = f[0] as i64;
        assert_eq!(id, n as i64 + 1);
        assert_eq!([f[4] as u8, f[5] as u8, f[6] as u8], fused[n].1);
        let (img, idx) = (f[8] as usize, f[9] as usize);
        let (u, v, pid) = points2d[img - 1][idx];
        assert_eq!(pid, id, "the track's POINTS2D entry points back at the point");
        assert!(u.fract() == 0.5 && v.fract() == 0.5, "a pixel centre: ({u}, {v})");
        let (r, t) = &poses[img - 1];
        let x = [f[1], f[2], f[3]];
        let c = [0, 1, 2].map(|i| r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2] + t[i]);
        let [fx, fy, cx, cy] = cam_params[img - 1];
        let (pu, pv) = (fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy);
        // the points are f32: allow their rounding (of x, y through f and of the depth through
        // the offset from the principal point), magnified by the distance over the depth (the
        // random tiny model's alignment puts points 1e4 away at depth 1, with a focal of 0.002)
        let norm = |a: &[f64]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
        let tol = 1e-6
            + 4.0 * f32::EPSILON as f64 * (norm(&x) + norm(t)) / c[2].abs()
                * (fx.max(fy) + (u - cx).abs() + (v - cy).abs());
        assert!(
            (pu - u).abs() < tol && (pv - v).abs() < tol,
            "({pu}, {pv}) vs ({u}, {v}), tolerance {tol}"
        );
        assert!(f[7] >= 0.0 && f[7] < tol, "error {} over {tol}", f[7]);
    }

    // nerfstudio.
    let ns: Value = serde_json::from_str(&std::fs::read_to_string(out.join("transforms.json")).unwrap()).unwrap();
    assert_eq!((ns["w"].as_u64(), ns["h"].as_u64()), (Some(64), Some(32)));
    assert!(close(ns["fl_x"].as_f64().unwrap(), cam_params[0][0], 1e-12));
    assert!(close(ns["cx"].as_f64().unwrap(), cam_params[0][2], 1e-12));
    assert!(out.join(ns["ply_file_path"].as_str().unwrap()).is_file());
    let frames = ns["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for (k, f) in frames.iter().enumerate() {
        let img = image::open(out.join(f["file_path"].as_str().unwrap())).unwrap();
        assert_eq!((img.width(), img.height()), (64, 32));
        assert!(out.join(f["depth_file_path"].as_str().unwrap()).is_file());
        let m = &f["transform_matrix"];
        for i in 0..3 {
            // OpenGL camera axes: x right, y up, z backward = OpenCV's x, −y, −z
            let sign = [1.0, -1.0, -1.0];
            for j in 0..3 {
                assert!((m[i][j].as_f64().unwrap() * sign[j] - tum[k].1[i][j]).abs() < 1e-6);
            }
            assert!(close(m[i][3].as_f64().unwrap(), tum[k].2[i], 1e-6));
        }
        assert_eq!(m[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    }

    // GLB: the fused points and one frustum per camera, in DUSt3R's glTF world.
    let glb = Glb::parse(&std::fs::read(out.join("scene.glb")).unwrap());
    let nodes = glb.nodes();
    assert_eq!(nodes.len(), 4);
    assert_eq!((nodes[0].0.as_str(), nodes[0].1), ("points", 0));
    let p = glb.positions(nodes[0].2);
    let c = glb.colours(nodes[0].3);
    assert_eq!((p.len(), c.len()), (fused.len(), fused.len()));
    let (r0, t0) = (&tum[0].1, &tum[0].2);
    for (n, (q, col)) in p.iter().zip(&c).enumerate() {
        let w = gl_world(r0, t0, fused[n].0.map(f64::from));
        for i in 0..3 {
            assert!(close(q[i] as f64, w[i], 1e-4), "point {n}: {q:?} vs {w:?}");
        }
        assert_eq!(col[..3], fused[n].1);
        assert_eq!(col[3], 255);
    }
    for (k, node) in nodes[1..].iter().enumerate() {
        assert_eq!(node.0, format!("camera_{k:04}"));
        assert_eq!(node.1, 1, "LINES");
        let v = glb.positions(node.2);
        assert_eq!(v.len(), 16, "8 segments");
        let apex = gl_world(r0, t0, tum[k].2);
        for s in 0..4 {
            for i in 0..3 {
                assert!(
                    close(v[2 * s][i] as f64, apex[i], 1e-5),
                    "segment {s} starts at the camera centre"
                );
            }
        }
        assert_eq!(glb.colours(node.3).len(), 16);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resampling_to_the_input_size_reproduces_a_linear_map() {
    // a depth linear in the network pixel coordinates is sampled exactly at the mapped centres
    let m = huprior3r::export::InputMapping::of((100, 60), 64);
    assert_eq!((m.resized, m.crop_offset), ((64, 38), (0, 3)));
    let (h, w) = (32, 64);
    let f = |u: f64, v: f64| 2.0 + 0.03 * u + 0.05 * v;
    let net = huprior3r::HostTensor::new(
        &[h, w],
        (0..h * w).map(|i| f((i % w) as f64, (i / w) as f64) as f32).collect(),
    )
    .unwrap();
    let full = m.resample_to_original(&net).unwrap();
    assert_eq!(full.shape, [60, 100]);
    let mut inside = 0;
    for y in 0..60 {
        for x in 0..100 {
            let (u, v) = (
                (x as f64 + 0.5) * 0.64 - 0.5,
                (y as f64 + 0.5) * (38.0 / 60.0) - 0.5 - 3.0,
            );
            let got = full.data[y * 100 + x];
            if !(-0.5..=31.5).contains(&v) {
                assert!(got.is_nan());
                continue;
            }
            inside += 1;
            let want = f(u.clamp(0.0, 63.0), v.clamp(0.0, 31.0));
            assert!((got as f64 - want).abs() < 1e-5, "({x}, {y}): {got} vs {want}");
        }
    }
    assert_eq!(inside, 50 * 100, "rows 5..=54 are inside the crop");
}

#[test]
fn a_bad_min_conf_or_format_is_refused_before_the_device_opens() {
    let dir = scratch("exports", "bad");
    let fr = dir.join("frames");
    std::fs::create_dir_all(&fr).unwrap();
    write_stamped_frames(&fr);
    for bad in ["nan", "-1", "inf"] {
        let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
            .env("HUPRIOR3R_ADAPTER", "no-such-adapter")
            .args(["reconstruct", "--model"])
            .arg(model())
            .arg("--frames")
            .arg(&fr)
            .arg("-o")
            .arg(dir.join("out"))
            .args(["--min-conf", bad])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && e.contains("--min-conf"), "{bad}: {e}");
        assert!(!e.contains("adapter"), "checked before the device: {e}");
    }
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args([
            "reconstruct",
            "--model",
            "m",
            "--frames",
            "f",
            "-o",
            "o",
            "--export",
            "ply",
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("colmap") && e.contains("nerfstudio"),
        "{e}"
    );
    assert!(!dir.join("out").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fixed scene: its GLB is byte-identical to the committed `tests/fixtures/glb/small.glb`, and
/// what trimesh read from that file (`small_trimesh.json`, written by
/// `tools/reference/check_glb.py`) is what this test parses: vertices and colours of every geometry.
/// `HUPRIOR3R_BLESS=1` rewrites `small.glb` (then rerun the script).
#[test]
fn a_fixed_scene_reads_back_as_trimesh_reads_it() {
    use huprior3r::export::glb::{scene_glb, GlbCamera};
    let points: Vec<([f32; 3], [u8; 3])> = (0..7)
        .map(|i| {
            let f = i as f32;
            (
                [0.1 * f - 0.3, 0.05 * f, 2.0 + 0.2 * f],
                [30 * i as u8, 200 - 20 * i as u8, 7 * i as u8],
            )
        })
        .collect();
    let yaw = 0.3f64;
    let cams = [
        GlbCamera {
            c2w: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            k: [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]],
            wh: (64, 48),
        },
        GlbCamera {
            c2w: [
                [yaw.cos(), 0.0, yaw.sin(), 0.5],
                [0.0, 1.0, 0.0, -0.1],
                [-yaw.sin(), 0.0, yaw.cos(), 0.2],
                [0.0, 0.0, 0.0, 1.0],
            ],
            k: [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]],
            wh: (64, 48),
        },
    ];
    let bytes = scene_glb(&points, &cams, 0.25).unwrap();
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/glb");
    if std::env::var_os("HUPRIOR3R_BLESS").is_some() {
        std::fs::create_dir_all(&fx).unwrap();
        std::fs::write(fx.join("small.glb"), &bytes).unwrap();
    }
    assert_eq!(
        bytes,
        std::fs::read(fx.join("small.glb")).unwrap(),
        "the writer's bytes changed: rerun with HUPRIOR3R_BLESS=1 and tools/reference/check_glb.py"
    );
    let ours = Glb::parse(&bytes);
    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(fx.join("small_trimesh.json")).unwrap()).unwrap();
    let geoms = reference["geometry"].as_object().unwrap();
    let nodes = ours.nodes();
    assert_eq!(geoms.len(), nodes.len());
    for (name, mode, pos, col) in nodes {
        let g = &geoms[&name];
        assert_eq!(g["kind"], if mode == 0 { "PointCloud" } else { "Path3D" }, "{name}");
        let want = g["vertices"].as_array().unwrap();
        let got = ours.positions(pos);
        assert_eq!(got.len(), want.len(), "{name}");
        for (a, b) in got.iter().zip(want) {
            for i in 0..3 {
                // trimesh hands Path3D vertices back as float64 after its own processing
                assert_eq!(a[i], b[i].as_f64().unwrap() as f32, "{name}");
            }
        }
        if mode == 0 {
            let cols = ours.colours(col);
            let want = g["colors"].as_array().unwrap();
            for (a, b) in cols.iter().zip(want) {
                for i in 0..4 {
                    assert_eq!(a[i] as u64, b[i].as_u64().unwrap(), "{name}");
                }
            }
        }
    }
    // trimesh's view of the scene: camera 0 at the origin, its frustum in front along +z
    assert_eq!(reference["camera_0000_apex"], serde_json::json!([0.0, 0.0, 0.0]));
    assert!(reference["camera_0000_far_z"].as_f64().unwrap() > 0.0);
}

/// A fixed two-frame scene: its COLMAP text model is byte-identical to the committed
/// `tests/fixtures/colmap/*.txt`, and what pycolmap read from those files (`pycolmap.json`, written
/// by `tools/reference/check_colmap.py`: COLMAP's reader, its world-to-camera poses and its PINHOLE
/// projection) agrees with this test's parse: cameras, rotations from the quaternions, and every
/// point projecting onto its `POINTS2D` entry. `HUPRIOR3R_BLESS=1` rewrites the text files.
#[test]
fn a_fixed_colmap_model_reads_back_as_pycolmap_reads_it() {
    use huprior3r::export::{colmap::model_text, CloudSample, ExportFrame};
    let (w, h) = (8usize, 6usize);
    let k = [[7.5, 0.0, 4.0], [0.0, 7.5, 3.0], [0.0, 0.0, 1.0]];
    let yaw = 0.4f64;
    let c2w = [
        [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        [
            [yaw.cos(), 0.0, yaw.sin(), 0.3],
            [0.0, 1.0, 0.0, -0.05],
            [-yaw.sin(), 0.0, yaw.cos(), 0.1],
            [0.0, 0.0, 0.0, 1.0],
        ],
    ];
    // points unprojected from a few pixels at known depths, so each sits on its pixel's ray
    let samples: Vec<Vec<CloudSample>> = (0..2)
        .map(|f| {
            [(1usize, 1usize, 1.5f64), (6, 2, 2.0), (3, 5, 2.5)]
                .iter()
                .map(|&(u, v, d)| {
                    let c = [
                        d * (u as f64 - k[0][2]) / k[0][0],
                        d * (v as f64 - k[1][2]) / k[1][1],
                        d,
                    ];
                    let p = &c2w[f];
                    CloudSample {
                        px: (v * w + u) as u32,
                        pos: [0, 1, 2].map(|r| (p[r][0] * c[0] + p[r][1] * c[1] + p[r][2] * c[2] + p[r][3]) as f32),
                        rgb: [(40 * u) as u8, (30 * v) as u8, (100 * f) as u8],
                        conf: 2.0 + d as f32,
                    }
                })
                .collect()
        })
        .collect();
    let frames: Vec<ExportFrame> = (0..2)
        .map(|f| ExportFrame {
            stem: format!("f{f}"),
            image: format!("rgb_{f:04}.png"),
            c2w: c2w[f],
            k,
            samples: &samples[f],
        })
        .collect();
    let (cameras, images, points) = model_text(&frames, (w, h));
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/colmap");
    if std::env::var_os("HUPRIOR3R_BLESS").is_some() {
        std::fs::create_dir_all(&fx).unwrap();
        for (n, t) in [
            ("cameras.txt", &cameras),
            ("images.txt", &images),
            ("points3D.txt", &points),
        ] {
            std::fs::write(fx.join(n), t).unwrap();
        }
    }
    for (n, t) in [
        ("cameras.txt", &cameras),
        ("images.txt", &images),
        ("points3D.txt", &points),
    ] {
        assert_eq!(
            *t,
            std::fs::read_to_string(fx.join(n)).unwrap(),
            "{n} changed: rerun with HUPRIOR3R_BLESS=1 and tools/reference/check_colmap.py"
        );
    }
    let reference: Value = serde_json::from_str(&std::fs::read_to_string(fx.join("pycolmap.json")).unwrap()).unwrap();
    let f64s = |v: &Value| -> Vec<f64> { v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect() };
    // cameras: PINHOLE fx fy cx cy with COLMAP's +0.5 pixel centres
    for id in ["1", "2"] {
        let c = &reference["cameras"][id];
        assert_eq!(c["model"], "PINHOLE");
        assert_eq!((c["width"].as_u64(), c["height"].as_u64()), (Some(8), Some(6)));
        assert_eq!(f64s(&c["params"]), [7.5, 7.5, 4.5, 3.5]);
    }
    // images: our parse of QW QX QY QZ TX TY TZ is pycolmap's cam_from_world
    let lines: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
    for f in 0..2 {
        let v: Vec<f64> = lines[2 * f]
            .split_whitespace()
            .skip(1)
            .take(7)
            .map(|x| x.parse().unwrap())
            .collect();
        let r = colmap_rot([v[0], v[1], v[2], v[3]]);
        let im = &reference["images"][&(f + 1).to_string()];
        assert_eq!(im["name"], format!("rgb_{f:04}.png"));
        for i in 0..3 {
            let row = f64s(&im["R"][i]);
            for j in 0..3 {
                assert!(
                    (r[i][j] - row[j]).abs() < 1e-12,
                    "image {f} R[{i}][{j}]: {} vs {}",
                    r[i][j],
                    row[j]
                );
            }
            assert!((v[4 + i] - im["t"][i].as_f64().unwrap()).abs() < 1e-12);
        }
        assert_eq!(im["points2D"].as_array().unwrap().len(), 3);
    }
    // points: pycolmap's projection into the track's image lands on the POINTS2D entry (f32 points)
    let pts = reference["points3D"].as_object().unwrap();
    assert_eq!(pts.len(), 6);
    for (id, p) in pts {
        let track = &p["track"][0];
        let (img, idx) = (track[0].as_u64().unwrap(), track[1].as_u64().unwrap() as usize);
        let obs = &reference["images"][&img.to_string()]["points2D"][idx];
        assert_eq!(obs[2].as_u64().unwrap().to_string(), *id);
        let xy = f64s(&p["projected"]);
        assert!((xy[0] - obs[0].as_f64().unwrap()).abs() < 1e-5, "{id}: {xy:?} vs {obs}");
        assert!((xy[1] - obs[1].as_f64().unwrap()).abs() < 1e-5, "{id}: {xy:?} vs {obs}");
        assert!(obs[0].as_f64().unwrap().fract() == 0.5);
    }
}
