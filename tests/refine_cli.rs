//! `huprior3r pair` with refinement end to end: trigger, crop boxes, the pasted maps (unchanged
//! outside box ∩ dilated mask), the crop outputs, `refine_boxes.json`, and the bad inputs.

use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::outputs::write_npy;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_model::weights::{SafetensorsFile, WeightSource};

fn fixture(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(case)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-refine-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// 128×96 frames (network 64×48) with a small body (an ellipse around `(cx, cy)`) in each view's
/// SMPL depth; `body[v] = false` leaves view v without a person.
fn scene(dir: &Path, body: [bool; 2]) -> Vec<PathBuf> {
    let (w, h) = (128usize, 96usize);
    let mut rng = Rng::new(12);
    let mut p = Vec::new();
    for v in 0..2 {
        let img = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
            let t = rng.range(0.0, 40.0) as u8;
            image::Rgb([(x * 2) as u8 ^ t, (y * 2) as u8, (x + y) as u8])
        });
        let f = dir.join(format!("img{v}.png"));
        img.save(&f).unwrap();
        p.push(f);
    }
    for v in 0..2 {
        let mono: Vec<f32> = (0..w * h)
            .map(|i| 2.0 + (i % w) as f32 * 0.01 + (i / w) as f32 * 0.005)
            .collect();
        let f = dir.join(format!("mono{v}.npy"));
        write_npy(&f, &HostTensor::new(&[h, w], mono.clone()).unwrap()).unwrap();
        p.push(f);
    }
    for v in 0..2 {
        let (cx, cy) = (40.0 + 30.0 * v as f32, 50.0);
        let d: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let inside = ((x - cx) / 8.0).powi(2) + ((y - cy) / 16.0).powi(2) < 1.0;
                if body[v] && inside {
                    1.2 * (2.0 + x * 0.01 + y * 0.005) + 0.1
                } else {
                    0.0
                }
            })
            .collect();
        let f = dir.join(format!("smpl{v}.npy"));
        write_npy(&f, &HostTensor::new(&[h, w], d).unwrap()).unwrap();
        p.push(f);
    }
    p
}

fn pair(model: &Path, s: &[PathBuf], out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .arg("pair")
        .arg("--model")
        .arg(model)
        .args([&s[0], &s[1]])
        .arg("--mono-depth")
        .args([&s[2], &s[3]])
        .arg("--smpl-depth")
        .args([&s[4], &s[5]])
        .args(["--focal", "100", "100"])
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn small_people_are_refined_and_pasted_only_inside_box_and_mask() {
    let dir = scratch("auto");
    let s = scene(&dir, [true, true]);
    let out = dir.join("out");
    let r = pair(&fixture("huprior3r_tiny_ffm_refine"), &s, &out, &[]);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(stdout.contains("refined:"), "{stdout}");
    let f = SafetensorsFile::open(&out.join("pair.safetensors")).unwrap();
    let boxes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("refine_boxes.json")).unwrap()).unwrap();
    for (v, (pn, cn)) in [
        ("view1.pts3d", "view1.conf"),
        ("view2.pts3d_in_other_view", "view2.conf"),
    ]
    .into_iter()
    .enumerate()
    {
        let global = f.get(pn, &[48, 64, 3]).unwrap();
        let pasted = f.get(&format!("{pn}_pasted"), &[48, 64, 3]).unwrap();
        let gc = f.get(cn, &[48, 64]).unwrap();
        let pc = f.get(&format!("{cn}_pasted"), &[48, 64]).unwrap();
        f.get(&format!("refine.{pn}_crop"), &[48, 64, 3]).unwrap();
        let bx = f.get(&format!("refine.view{}.box_net", v + 1), &[4]).unwrap();
        let b: Vec<usize> = bx.data.iter().map(|&x| x as usize).collect();
        assert_eq!(boxes["views"][v]["box_net"], serde_json::json!(b));
        // The body (x ∈ [cx−8, cx+8] at 128 px → [cx/2−4, cx/2+4] at 64 px) is inside the box.
        let cxn = (40 + 30 * v) / 2;
        assert!(
            b[0] <= cxn - 4 && b[2] >= cxn + 4 && b[1] <= 17 && b[3] >= 33,
            "box {b:?}"
        );
        let mut changed = 0;
        for y in 0..48 {
            for x in 0..64 {
                let i = y * 64 + x;
                let inside_box = x >= b[0] && x < b[2] && y >= b[1] && y < b[3];
                let same = global.data[3 * i..3 * i + 3] == pasted.data[3 * i..3 * i + 3] && gc.data[i] == pc.data[i];
                if !inside_box {
                    assert!(same, "view{} pixel ({x}, {y}) outside the box changed", v + 1);
                }
                // Far from the body (|dx| > 4 + dilation + 2 in network px) nothing changes either.
                if (x as i64 - cxn as i64).abs() > 8 {
                    assert!(same, "view{} pixel ({x}, {y}) outside the dilated mask changed", v + 1);
                }
                changed += !same as usize;
            }
        }
        assert!(changed > 20, "view{}: only {changed} pixels pasted", v + 1);
    }
    // Off: the global result alone.
    let out2 = dir.join("off");
    let r = pair(&fixture("huprior3r_tiny_ffm_refine"), &s, &out2, &["--refine", "off"]);
    assert!(r.status.success());
    let g = SafetensorsFile::open(&out2.join("pair.safetensors")).unwrap();
    assert!(!g.contains("view1.pts3d_pasted"));
    assert_eq!(
        g.get("view1.pts3d", &[48, 64, 3]).unwrap().data,
        f.get("view1.pts3d", &[48, 64, 3]).unwrap().data
    );
}

#[test]
fn refinement_bad_inputs() {
    let dir = scratch("bad");
    let s = scene(&dir, [true, false]);
    // Only one view has a person: auto does not refine (documented), on is an error.
    let out = dir.join("auto");
    let r = pair(&fixture("huprior3r_tiny_ffm_refine"), &s, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(!out.join("refine_boxes.json").exists());
    let out = dir.join("on");
    let r = pair(&fixture("huprior3r_tiny_ffm_refine"), &s, &out, &["--refine", "on"]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("view2") && e.contains("no body"),
        "{e}"
    );
    assert!(!out.exists());
    // --refine on with a checkpoint without ref.* weights.
    let s = scene(&scratch("bad2"), [true, true]);
    let r = pair(&fixture("huprior3r_tiny_ffm"), &s, &out, &["--refine", "on"]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("no refinement network"), "{e}");
    assert!(!out.exists());
}
