//! The synthetic scene generator (`huprior3r synth`, src/synth/): deterministic per seed, its
//! depth, poses and intrinsics geometrically consistent as written to disk (read back here with
//! the image crate and a hand-written TUM parser, not the engine's readers), the mono depth's error
//! after the best affine fit in the intended band, and the human mask equal to where the bodies
//! change the depth.

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::synth::{render, scene_seed, Scene};

const BIN: &str = env!("CARGO_BIN_EXE_huprior3r");

fn synth(out: &Path, args: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .arg("synth")
        .arg("-o")
        .arg(out)
        .args(args)
        .output()
        .unwrap()
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.insert(rel, fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn set(test: &str, seed: &str, scenes: &str, frames: &str, size: &str) -> PathBuf {
    let d = common::scratch("synth", test);
    let o = synth(
        &d,
        &["--scenes", scenes, "--frames", frames, "--size", size, "--seed", seed],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    d
}

#[test]
fn same_seed_same_bytes_other_seed_other_scene() {
    let a = set("det-a", "11", "2", "3", "64x48");
    let b = set("det-b", "11", "2", "3", "64x48");
    let c = set("det-c", "12", "2", "3", "64x48");
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    let strip = |m: &BTreeMap<String, Vec<u8>>| -> BTreeMap<String, Vec<u8>> {
        m.iter()
            .filter(|(k, _)| k.as_str() != "synth.json")
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    };
    assert!(fa.len() > 30, "{} files", fa.len());
    assert_eq!(strip(&fa), strip(&fb), "same seed, different bytes");
    let frame = "scene_0000/rgb/000000.png";
    assert_ne!(fa[frame], fc[frame], "another seed rendered the same frame");
    // a scene does not depend on how many scenes the set has
    let one = set("det-one", "11", "1", "3", "64x48");
    assert_eq!(
        files(&one)["scene_0000/depth/000002.png"],
        fa["scene_0000/depth/000002.png"]
    );
}

/// A TUM line `t tx ty tz qx qy qz qw` → (R, t) camera-to-world.
fn tum_pose(line: &str) -> ([[f64; 3]; 3], [f64; 3]) {
    let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
    let (x, y, z, w) = (v[4], v[5], v[6], v[7]);
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    (r, [v[1], v[2], v[3]])
}

fn read_depth(p: &Path) -> (usize, usize, Vec<f64>) {
    let img = image::open(p).unwrap().into_luma16();
    let (w, h) = img.dimensions();
    (
        w as usize,
        h as usize,
        img.as_raw().iter().map(|&v| v as f64 / 5000.0).collect(),
    )
}

fn read_mask(p: &Path) -> Vec<bool> {
    image::open(p)
        .unwrap()
        .into_luma8()
        .as_raw()
        .iter()
        .map(|&v| v > 127)
        .collect()
}

#[test]
fn static_pixels_reproject_between_frames() {
    let d = set("geo", "3", "3", "8", "96x72");
    let mut checked = 0;
    for s in 0..3 {
        let sc = d.join(format!("scene_{s:04}"));
        let gt: Vec<String> = fs::read_to_string(sc.join("groundtruth.txt"))
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        let intr: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(sc.join("intrinsics.json")).unwrap()).unwrap();
        let (a, b) = (0usize, 7usize);
        let k = &intr[format!("{a:06}")];
        let (f, cx, cy) = (
            k[0][0].as_f64().unwrap(),
            k[0][2].as_f64().unwrap(),
            k[1][2].as_f64().unwrap(),
        );
        let (w, h, da) = read_depth(&sc.join(format!("depth/{a:06}.png")));
        let (_, _, db) = read_depth(&sc.join(format!("depth/{b:06}.png")));
        let (ma, mb) = (
            read_mask(&sc.join(format!("mask/{a:06}.png"))),
            read_mask(&sc.join(format!("mask/{b:06}.png"))),
        );
        let (ra, ta) = tum_pose(&gt[a]);
        let (rb, tb) = tum_pose(&gt[b]);
        let (mut agree, mut total, mut moved) = (0, 0, 0.0f64);
        for v in 0..h {
            for u in 0..w {
                let z = da[v * w + u];
                if ma[v * w + u] || z <= 0.0 {
                    continue;
                }
                let pc = [(u as f64 - cx) * z / f, (v as f64 - cy) * z / f, z];
                let pw: Vec<f64> = (0..3)
                    .map(|i| (0..3).map(|j| ra[i][j] * pc[j]).sum::<f64>() + ta[i])
                    .collect();
                let rel: Vec<f64> = (0..3).map(|i| pw[i] - tb[i]).collect();
                // world → camera b: Rᵀ (p − t)
                let q: Vec<f64> = (0..3).map(|j| (0..3).map(|i| rb[i][j] * rel[i]).sum()).collect();
                if q[2] <= 0.05 {
                    continue;
                }
                let (x, y) = (q[0] / q[2] * f + cx, q[1] / q[2] * f + cy);
                let (xi, yi) = (x.round(), y.round());
                if xi < 1.0 || yi < 1.0 || xi > (w - 2) as f64 || yi > (h - 2) as f64 {
                    continue;
                }
                let (xi, yi) = (xi as usize, yi as usize);
                // bilinear depth of frame b around the landing point, static pixels only
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let nb = [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)];
                if nb.iter().any(|&(i, j)| mb[j * w + i]) || mb[yi * w + xi] {
                    continue;
                }
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                let zb = db[y0 * w + x0] * (1.0 - fx) * (1.0 - fy)
                    + db[y0 * w + x0 + 1] * fx * (1.0 - fy)
                    + db[(y0 + 1) * w + x0] * (1.0 - fx) * fy
                    + db[(y0 + 1) * w + x0 + 1] * fx * fy;
                total += 1;
                moved += ((x - u as f64).powi(2) + (y - v as f64).powi(2)).sqrt();
                if (zb - q[2]).abs() < 0.01 * q[2] {
                    agree += 1;
                }
            }
        }
        assert!(
            total > w * h / 4,
            "scene {s}: only {total} static pixels land in frame {b}"
        );
        let frac = agree as f64 / total as f64;
        // the camera really moved (else agreement is trivial), and all but the depth edges agree
        assert!(
            moved / total as f64 > 1.0,
            "scene {s}: mean flow {:.2} px",
            moved / total as f64
        );
        assert!(frac > 0.95, "scene {s}: {agree}/{total} static pixels agree within 1 %");
        checked += 1;
    }
    assert_eq!(checked, 3);
}

/// Least-squares gt ≈ a·m + b → (a, b).
fn affine_fit(m: &[f64], g: &[f64]) -> (f64, f64) {
    let n = m.len() as f64;
    let (mm, mg) = (m.iter().sum::<f64>() / n, g.iter().sum::<f64>() / n);
    let cov: f64 = m.iter().zip(g).map(|(x, y)| (x - mm) * (y - mg)).sum();
    let var: f64 = m.iter().map(|x| (x - mm) * (x - mm)).sum();
    let a = cov / var;
    (a, mg - a * mm)
}

fn read_npy_f32(p: &Path) -> Vec<f64> {
    let (descr, _, _, data) = common::read_npy(p);
    assert_eq!(descr, "<f4", "{}", p.display());
    data.into_iter().map(f64::from).collect()
}

#[test]
fn mono_depth_is_affine_up_to_the_intended_error() {
    let d = set("mono", "21", "4", "6", "96x72");
    let mut errs = Vec::new();
    for s in 0..4 {
        let sc = d.join(format!("scene_{s:04}"));
        let meta: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(sc.join("scene.json")).unwrap()).unwrap();
        let mut log_a = Vec::new();
        for k in 0..6 {
            let (_, _, gt) = read_depth(&sc.join(format!("depth/{k:06}.png")));
            let mono = read_npy_f32(&sc.join(format!("mono/{k:06}.npy")));
            assert_eq!(mono.len(), gt.len());
            assert!(mono.iter().all(|&x| x > 0.0 && x.is_finite()));
            let (a, b) = affine_fit(&mono, &gt);
            let abs_rel = mono
                .iter()
                .zip(&gt)
                .map(|(m, g)| (a * m + b - g).abs() / g)
                .sum::<f64>()
                / gt.len() as f64;
            errs.push(abs_rel);
            // the fitted scale undoes the frame's own scale s_k (up to the power law's share)
            let sk = meta["mono"]["frames"][k]["scale"].as_f64().unwrap();
            assert!(
                (a * sk).ln().abs() < 0.5,
                "scene {s} frame {k}: fit scale {a} vs 1/s_k {}",
                1.0 / sk
            );
            log_a.push(a.ln());
        }
        // the scale is not one per sequence: it moves from frame to frame
        let mean = log_a.iter().sum::<f64>() / 6.0;
        let sd = (log_a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 6.0).sqrt();
        assert!(sd > 0.01, "scene {s}: per-frame scale spread {sd}");
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    // the intended band: a few percent after the best per-frame affine fit (docs/training.md §1)
    assert!((0.015..0.08).contains(&mean), "mean affine-fit Abs Rel {mean}");
    assert!(errs.iter().all(|&e| e < 0.12), "{errs:?}");
}

#[test]
fn mask_is_where_the_bodies_change_the_depth() {
    let mut seen_small = false;
    for i in 0..6 {
        let sc = Scene::generate(scene_seed(5, i), 80, 60, 4);
        for k in [0, 3] {
            let with = render::render(&sc, k, true);
            let without = render::render(&sc, k, false);
            let f = huprior3r::synth::frame(&sc, k);
            let mut n_mask = 0;
            for p in 0..80 * 60 {
                let nearer = with.depth[p] < without.depth[p];
                assert_eq!(f.person[p] > 0, nearer, "scene {i} frame {k} pixel {p}");
                assert_eq!(f.depth[p], with.depth[p]);
                n_mask += nearer as usize;
            }
            // the SMPL depth: metric, near the true bodies' depth where both are
            let both: Vec<f64> = (0..80 * 60)
                .filter(|&p| f.person[p] > 0 && f.smpl[p] > 0.0)
                .map(|p| (f.smpl[p] - f.depth[p]).abs() as f64)
                .collect();
            let smpl_px = f.smpl.iter().filter(|&&z| z > 0.0).count();
            if n_mask > 20 {
                assert!(
                    both.len() as f64 > 0.5 * n_mask as f64,
                    "scene {i}: SMPL covers {} of {n_mask}",
                    both.len()
                );
                let mut s = both.clone();
                s.sort_by(f64::total_cmp);
                assert!(s[s.len() / 2] < 0.1, "scene {i}: median SMPL error {}", s[s.len() / 2]);
                // slightly wrong silhouette: not the mask itself
                let union = (0..80 * 60).filter(|&p| f.person[p] > 0 || f.smpl[p] > 0.0).count();
                let iou = both.len() as f64 / union as f64;
                assert!((0.4..0.99).contains(&iou), "scene {i}: SMPL/mask IoU {iou}");
                seen_small |= (smpl_px as f64) < 0.05 * (80 * 60) as f64;
            }
        }
    }
    assert!(seen_small, "no scene with a small person");
}

#[test]
fn bad_arguments_are_refused_naming_the_flag() {
    let d = common::scratch("synth", "bad");
    for (args, want) in [
        (vec!["--size", "12x9"], "--size"),
        (vec!["--size", "wide"], "--size"),
        (vec!["--frames", "1"], "--frames"),
        (vec!["--scenes", "0"], "--scenes"),
    ] {
        let o = synth(&d.join("out"), &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{args:?}: {err}");
        assert!(!d.join("out").join("scene_0000").exists());
    }
    // a folder that is not a synthetic scene is not replaced
    let out = d.join("keep");
    fs::create_dir_all(out.join("scene_0000")).unwrap();
    fs::write(out.join("scene_0000/notes.txt"), "mine").unwrap();
    let o = synth(&out, &["--frames", "2", "--size", "32x32"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("scene.json"));
    assert_eq!(fs::read_to_string(out.join("scene_0000/notes.txt")).unwrap(), "mine");
}
