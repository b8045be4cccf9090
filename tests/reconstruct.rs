//! `huprior3r reconstruct` end to end on a few frames with the tiny golden DUSt3R: every output
//! exists and re-reads, the TUM file is in standard order, the PLY parses back, a second run
//! resumes from the pair cache; and the bad inputs.

use std::path::Path;
use std::process::Command;

use huprior3r::reconstruct::natural_cmp;
mod common;
use common::{run_reconstruct as run, scratch, tiny_linear_model as model, write_frames};

#[test]
fn frames_reconstruct_and_a_rerun_resumes_from_the_cache() {
    let dir = scratch("reconstruct", "ok");
    let fr = dir.join("frames");
    std::fs::create_dir_all(&fr).unwrap();
    write_frames(&fr, 4, (64, 48));
    let out = dir.join("out");
    let r = run(&fr, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for k in 0..4 {
        for f in [
            "depth_{k}.npy",
            "depth_{k}.png",
            "conf_{k}.npy",
            "cloud_{k}.ply",
            "depth_{k}_preview.png",
        ] {
            let f = f.replace("{k}", &format!("{k:04}"));
            assert!(out.join(&f).is_file(), "{f} missing");
        }
    }
    // TUM: "timestamp tx ty tz qx qy qz qw", unit quaternions.
    let tum = std::fs::read_to_string(out.join("poses_tum.txt")).unwrap();
    let lines: Vec<Vec<f64>> = tum
        .lines()
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(lines.len(), 4);
    for (k, l) in lines.iter().enumerate() {
        assert_eq!(l.len(), 8);
        assert_eq!(l[0], k as f64);
        let qn = (l[4] * l[4] + l[5] * l[5] + l[6] * l[6] + l[7] * l[7]).sqrt();
        assert!((qn - 1.0).abs() < 1e-6, "quaternion norm {qn}");
    }
    // PLY parses back: header vertex count × 19 bytes (x y z, RGB, confidence) = body.
    let ply = std::fs::read(out.join("fused.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = String::from_utf8_lossy(&ply[..end]);
    let nv: usize = header.lines().find(|l| l.starts_with("element vertex")).unwrap()[15..]
        .trim()
        .parse()
        .unwrap();
    assert!(
        header.contains("property uchar blue\nproperty float confidence\n"),
        "{header}"
    );
    assert_eq!(ply.len() - end, nv * 19);
    // 16-bit depth PNG with the documented scale.
    let png = image::open(out.join("depth_0000.png")).unwrap().into_luma16();
    assert_eq!(png.dimensions(), (64, 48));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["pairs"], 12);
    assert_eq!(summary["pairs_computed"], 12);
    assert_eq!(summary["depth_png_scale"], 0.001);
    // A second run resumes.
    let r = run(&fr, &out, &[]);
    assert!(r.status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["pairs_cached"], 12);
    assert_eq!(summary["pairs_computed"], 0);
    assert_eq!(
        std::fs::read_to_string(out.join("poses_tum.txt")).unwrap(),
        tum,
        "same input, same bits"
    );
}

#[test]
fn reconstruct_bad_inputs() {
    let dir = scratch("reconstruct", "bad");
    let one = dir.join("one");
    std::fs::create_dir_all(&one).unwrap();
    write_frames(&one, 1, (64, 48));
    let out = dir.join("out");
    let r = run(&one, &out, &[]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("at least 2"));
    let mixed = dir.join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    write_frames(&mixed, 2, (64, 48));
    image::RgbImage::new(48, 64).save(mixed.join("frame9.png")).unwrap();
    let r = run(&mixed, &out, &[]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("frame9.png") && e.contains("one size"),
        "{e}"
    );
    let file = dir.join("a_file");
    std::fs::write(&file, "x").unwrap();
    let ok = dir.join("ok");
    std::fs::create_dir_all(&ok).unwrap();
    write_frames(&ok, 2, (64, 48));
    let r = run(&ok, &file, &[]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("not a folder"));
    // A video file: decoded with ffmpeg when it is on PATH, otherwise a clear error.
    let video = dir.join("clip.mp4");
    std::fs::write(&video, b"not really a video").unwrap();
    let r = run(&video, &dir.join("vout"), &[]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("clip.mp4") && e.contains("ffmpeg"),
        "{e}"
    );
    // Priors given to a model without a prior branch.
    let r = run(&ok, &out, &["--mono-depth", ok.to_str().unwrap()]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("no depth-prior branch"));
    // An unreadable frame is named.
    let corrupt = dir.join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    write_frames(&corrupt, 3, (64, 48));
    std::fs::write(corrupt.join("frame1.png"), b"not a png").unwrap();
    let cout = dir.join("cout");
    let r = run(&corrupt, &cout, &[]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("frame1.png"), "{e}");
    assert!(!cout.join("summary.json").exists());
    // A prior model whose mono-depth folder lacks one frame's file: the frame and the file are named.
    let mono = dir.join("mono");
    std::fs::create_dir_all(&mono).unwrap();
    for k in [0, 2] {
        image::ImageBuffer::<image::Luma<u16>, _>::from_fn(64, 48, |x, y| image::Luma([1000 + (x + y) as u16]))
            .save(mono.join(format!("frame{k}.png")))
            .unwrap();
    }
    let pout = dir.join("pout");
    let three = dir.join("three");
    std::fs::create_dir_all(&three).unwrap();
    write_frames(&three, 3, (64, 48));
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .arg("reconstruct")
        .arg("--model")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/huprior3r_tiny_ffm"))
        .arg("--frames")
        .arg(&three)
        .arg("-o")
        .arg(&pout)
        .arg("--mono-depth")
        .arg(&mono)
        .args(["--depth-scale", "0.001", "--quiet"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("frame1.png") && e.contains("no mono depth `frame1.npy` or `frame1.png`"),
        "{e}"
    );
    assert!(!pout.join("summary.json").exists());
}

#[test]
fn natural_sort() {
    let mut v = vec!["f10.png", "f2.png", "f1.png", "f02.png", "a.png"];
    v.sort_by(|a, b| natural_cmp(a, b));
    assert_eq!(v, ["a.png", "f1.png", "f2.png", "f02.png", "f10.png"]);
}

/// `--quiet` prints nothing on stderr; `--log-level debug` prints the phase lines and one line per
/// computed batch; `--align-store f32` is recorded and changes nothing but precision; a bad store
/// name is an error naming the flag, with nothing written.
#[test]
fn log_levels_and_the_alignment_store() {
    let dir = scratch("reconstruct", "log");
    let fr = dir.join("frames");
    std::fs::create_dir_all(&fr).unwrap();
    write_frames(&fr, 3, (64, 48));
    let out = dir.join("quiet");
    let r = run(&fr, &out, &[]);
    assert!(r.status.success());
    // (the Vulkan loader may print its own lines; ours are tagged with their level)
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!err.contains("INFO") && !err.contains("pairs"), "--quiet: {err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["align"]["store"], "F16");

    let out = dir.join("debug");
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["--log-level", "debug", "reconstruct", "--model"])
        .arg(model())
        .arg("--frames")
        .arg(&fr)
        .arg("-o")
        .arg(&out)
        .args(["--graph", "complete", "--align-iters", "5", "--align-store", "f32"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("3 frames at 64×48"), "{err}");
    assert!(err.contains("pairs: 6 computed, 0 read from the cache"), "{err}");
    assert!(err.contains("alignment: initialisation"), "{err}");
    assert_eq!(
        err.matches("DEBUG").count(),
        6,
        "one debug line per computed pair: {err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["align"]["store"], "F32");
    // the same predictions (from the first run's network) align to nearly the same depths
    let d16 = huprior3r::npy::read_npy(&dir.join("quiet/depth_0001.npy")).unwrap();
    let d32 = huprior3r::npy::read_npy(&out.join("depth_0001.npy")).unwrap();
    assert_eq!(d16.shape, d32.shape);
    let rel = d16
        .data
        .iter()
        .zip(&d32.data)
        .map(|(a, b)| ((a - b) / b).abs())
        .fold(0f64, f64::max);
    eprintln!("f16 vs f32 store: worst relative depth difference {rel:.2e}");
    assert!(rel < 5e-3, "f16 vs f32 store depth {rel}");

    let bad = dir.join("bad");
    let r = run(&fr, &bad, &["--align-store", "f8"]);
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("--align-store"), "{err}");
    assert!(!bad.join("summary.json").exists());
}
