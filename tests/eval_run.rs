//! `huprior3r eval run`: reconstruct a TUM-layout sequence with the tiny golden DUSt3R and score
//! it against its ground truth (the numbers are those of random weights; what is tested is that
//! every stage runs, the table and the JSON come out, and bad input is an error).

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-eval-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A TUM RGB-D sequence of `n` 64×48 frames (rgb, 16-bit depth ÷ 5000, 100 Hz mocap).
fn tum_seq(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let (mut rgb, mut dep) = (String::new(), String::new());
    for i in 0..n {
        let ts = 100.0 + i as f64 / 30.0;
        image::RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4 + i as u32 * 9) as u8, (y * 5) as u8, ((x ^ y) * 3) as u8])
        })
        .save(dir.join(format!("rgb/{ts:.6}.png")))
        .unwrap();
        let d = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 48, |x, y| {
            image::Luma([(8000 + 20 * x + 10 * y) as u16])
        });
        d.save(dir.join(format!("depth/{ts:.6}.png"))).unwrap();
        rgb.push_str(&format!("{ts:.6} rgb/{ts:.6}.png\n"));
        dep.push_str(&format!("{ts:.6} depth/{ts:.6}.png\n"));
    }
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
    std::fs::write(dir.join("depth.txt"), dep).unwrap();
    let mut gt = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for k in 0..(n * 100 / 30 + 5) {
        let (ts, a) = (100.0 + k as f64 / 100.0, k as f64 * 0.01);
        gt.push_str(&format!(
            "{ts:.4} {} {} {} 0 {} 0 {}\n",
            a.cos(),
            0.3 * a,
            a.sin(),
            (a / 2.0).sin(),
            (a / 2.0).cos()
        ));
    }
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
}

fn eval_run(seq: &Path, out: &Path, json: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["eval", "run", "--model"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dust3r_tiny_linear"))
        .arg("--gt")
        .arg(seq)
        .args(["--protocol", "tum", "--graph", "complete", "--align-iters", "5", "-o"])
        .arg(out)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap()
}

#[test]
fn eval_run_reconstructs_and_scores_a_tum_sequence() {
    let d = scratch("ok");
    let seq = d.join("walking_xyz");
    tum_seq(&seq, 5);
    let json = d.join("scores.json");
    let r = eval_run(&seq, &d.join("out"), &json);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(stdout.contains("| walking_xyz | 5 |"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let s = &v[0];
    assert!(s["depth"]["abs_rel"].as_f64().unwrap().is_finite());
    assert_eq!(s["depth"]["valid_pixels"], 5 * 64 * 48);
    assert!(s["pose"]["ate"]["rmse"].as_f64().unwrap().is_finite());
    assert_eq!(s["pose"]["poses"], 5);
    let svg = std::fs::read_to_string(d.join("out/walking_xyz/trajectory.svg")).unwrap();
    assert!(svg.starts_with("<svg") || svg.contains("<svg"));
}

#[test]
fn eval_run_bad_inputs() {
    let d = scratch("bad");
    let seq = d.join("short");
    tum_seq(&seq, 2);
    let r = eval_run(&seq, &d.join("out"), &d.join("j.json"));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("at least 3"), "{e}");
}
