//! `huprior3r eval run` end to end with the tiny golden DUSt3R (random weights: what is tested is
//! that every stage runs on real layouts, the numbers are the scorer's, and bad input is an error).
//!
//! - TUM RGB-D: a sequence written by the test; the table and the JSON come out.
//! - GTA-IM, BEHAVE, BEDLAM: sequences in each dataset's own layout (tests/fixtures/eval_*, written
//!   by tools/reference/make_eval_datasets.py). Each fixture's `pred/` reconstruction folder scored
//!   against its sequence equals what numpy computed from the dataset files with the datasets' own
//!   readers (`expected.json`): depth over the frame and inside the human mask, Sim(3) ATE / RTE /
//!   RRE, the focal error. `eval run` then reconstructs each sequence and scores it: the pixel and
//!   pose counts and the frame order are numpy's, and the numbers are those of the files it wrote.
//! - Bad inputs: a missing mask folder or file, mismatched frame counts or sizes, unreadable
//!   intrinsics or archives: one error naming the file, before the device opens, and no output.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::eval::depth::Align;
use huprior3r::eval::readers::ReaderOptions;
use huprior3r::eval::run::score_reconstruction;
use huprior3r::eval::{find_sequences, protocol, read_gt_sequence};
use serde_json::Value;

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

// ---------------------------------------------------------------------------------------------
// GTA-IM, BEHAVE, BEDLAM

struct Case {
    fixture: &'static str,
    protocol: &'static str,
    /// The `--gt` argument inside the fixture (a sequence folder; BEDLAM: the scene folder).
    gt: &'static str,
}

const GTAIM: Case = Case {
    fixture: "eval_gtaim",
    protocol: "gtaim",
    gt: "2020-06-04-23-08-16",
};
const BEHAVE: Case = Case {
    fixture: "eval_behave",
    protocol: "behave",
    gt: "sequences/Date03_Sub03_boxlong",
};
const BEDLAM: Case = Case {
    fixture: "eval_bedlam",
    protocol: "bedlam",
    gt: "20221010_3-10_500_batch01hand_zoom_suburb_d",
};

fn expected(c: &Case) -> Value {
    serde_json::from_str(&fs::read_to_string(common::fixture(c.fixture).join("expected.json")).unwrap()).unwrap()
}

fn close(got: f64, want: &Value, what: &str) {
    let want = want.as_f64().unwrap_or_else(|| panic!("{what}: no expected value"));
    assert!(
        (got - want).abs() <= 1e-9 * want.abs().max(1e-3),
        "{what}: {got} vs numpy {want}"
    );
}

fn check_depth(got: &huprior3r::eval::depth::DepthMetrics, want: &Value, what: &str) {
    for (k, v) in [
        ("abs_rel", got.abs_rel),
        ("sq_rel", got.sq_rel),
        ("rmse", got.rmse),
        ("log_rmse", got.log_rmse),
        ("delta1", got.delta1),
        ("delta2", got.delta2),
        ("delta3", got.delta3),
    ] {
        close(v, &want[k], &format!("{what} {k}"));
    }
    assert_eq!(
        got.valid_pixels,
        want["valid_pixels"].as_u64().unwrap(),
        "{what} valid pixels"
    );
}

fn score_fixture(c: &Case) {
    let want = expected(c);
    let p = protocol(c.protocol).unwrap();
    let (sel, mut opts) = p.depth.unwrap();
    opts.align = Align::Median;
    assert_eq!(opts.max_depth, want["max_depth"].as_f64(), "the protocol's cap");
    let root = common::fixture(c.fixture).join(c.gt);
    let seqs = find_sequences(&p, &root, &[]).unwrap();
    assert_eq!(seqs.len(), 1);
    assert_eq!(seqs[0].name, want["sequence"].as_str().unwrap());
    let g = read_gt_sequence(p.format, &seqs[0], sel, &ReaderOptions::default()).unwrap();
    assert_eq!(g.frames.len(), 4);
    assert_eq!(
        g.human.as_ref().unwrap().iter().filter(|&&m| m).count() as u64,
        want["human_pixels"].as_u64().unwrap(),
        "human mask pixels"
    );
    let s = score_reconstruction(&seqs[0].name, &g, &common::fixture(c.fixture).join("pred"), &opts).unwrap();
    check_depth(&s.depth, &want["depth"], "depth");
    close(s.depth.scale.unwrap(), &want["depth"]["scale"], "median scale");
    check_depth(s.depth_human.as_ref().unwrap(), &want["depth_human"], "depth (human)");
    close(s.focal_rel_err.unwrap(), &want["focal_rel_err"], "focal error");
    match (&s.pose, want["pose"].is_null()) {
        (Some(m), false) => {
            close(m.ate.rmse, &want["pose"]["ate"], "ATE");
            close(m.rte.rmse, &want["pose"]["rte"], "RTE");
            close(m.rre.rmse, &want["pose"]["rre"], "RRE");
            close(m.scale, &want["pose"]["scale"], "Sim(3) scale");
            assert_eq!(m.poses as u64, want["pose"]["poses"].as_u64().unwrap());
        }
        (None, true) => assert!(s.pose_note.as_deref().unwrap().contains("static"), "{:?}", s.pose_note),
        (got, _) => panic!("pose metrics {:?} but numpy has {}", got.is_some(), want["pose"]),
    }
}

#[test]
fn gtaim_scores_match_numpy() {
    score_fixture(&GTAIM);
}

#[test]
fn behave_scores_match_numpy() {
    score_fixture(&BEHAVE);
}

#[test]
fn bedlam_scores_match_numpy() {
    score_fixture(&BEDLAM);
}

fn eval_run_dataset(gt: &Path, protocol: &str, out: &Path, json: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["eval", "run", "--model"])
        .arg(common::tiny_linear_model())
        .arg("--gt")
        .arg(gt)
        .args([
            "--protocol",
            protocol,
            "--graph",
            "complete",
            "--align-iters",
            "5",
            "--image-size",
            "64",
        ])
        .arg("-o")
        .arg(out)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap()
}

fn end_to_end(c: &Case) {
    let want = expected(c);
    let d = common::scratch("eval-datasets", c.protocol);
    let (out, json) = (d.join("out"), d.join("scores.json"));
    let r = eval_run_dataset(&common::fixture(c.fixture).join(c.gt), c.protocol, &out, &json);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let name = want["sequence"].as_str().unwrap();
    assert!(stdout.contains(&format!("| {name} | 4 |")), "{stdout}");
    assert!(stdout.contains("Abs Rel human"), "{stdout}");
    let v: Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    let s = &v[0];
    assert_eq!(s["sequence"], name);
    assert_eq!(s["frames"], 4);
    // the pixels numpy counted: valid ground truth, and valid inside the human mask
    assert_eq!(s["depth"]["valid_pixels"], want["depth"]["valid_pixels"]);
    assert_eq!(s["depth_human"]["valid_pixels"], want["depth_human"]["valid_pixels"]);
    assert!(s["depth_human"]["abs_rel"].as_f64().unwrap().is_finite());
    assert!(s["focal_rel_err"].as_f64().unwrap().is_finite());
    if want["pose"].is_null() {
        assert!(
            s["pose"].is_null() && s["pose_note"].as_str().unwrap().contains("static"),
            "{s}"
        );
        assert!(stdout.contains("| – | – | – |"), "{stdout}");
    } else {
        assert_eq!(s["pose"]["poses"], 4);
        assert!(s["pose"]["ate"]["rmse"].as_f64().unwrap().is_finite());
        assert!(out.join(name).join("trajectory.svg").is_file());
    }
    // the reconstruction's frames, in order, are the ground truth's
    let intr: Value =
        serde_json::from_str(&fs::read_to_string(out.join(name).join("intrinsics.json")).unwrap()).unwrap();
    let stems: Vec<&str> = intr
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["frame"].as_str().unwrap())
        .collect();
    let want_stems: Vec<&str> = want["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(stems, want_stems);
    // the table's numbers are those of the reconstruction it wrote, scored again from the files
    let p = protocol(c.protocol).unwrap();
    let (sel, opts) = p.depth.unwrap();
    let seqs = find_sequences(&p, &common::fixture(c.fixture).join(c.gt), &[]).unwrap();
    let g = read_gt_sequence(p.format, &seqs[0], sel, &ReaderOptions::default()).unwrap();
    let again = score_reconstruction(name, &g, &out.join(name), &opts).unwrap();
    assert_eq!(s["depth"]["abs_rel"].as_f64().unwrap(), again.depth.abs_rel);
    assert_eq!(
        s["depth_human"]["abs_rel"].as_f64().unwrap(),
        again.depth_human.unwrap().abs_rel
    );
    let _ = fs::remove_dir_all(&d);
}

#[test]
fn eval_run_gtaim_end_to_end() {
    end_to_end(&GTAIM);
}

#[test]
fn eval_run_behave_end_to_end() {
    end_to_end(&BEHAVE);
}

#[test]
fn eval_run_bedlam_end_to_end() {
    end_to_end(&BEDLAM);
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for e in fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            fs::copy(e.path(), t).unwrap();
        }
    }
}

/// A copy of fixture `c` broken by `damage`; `eval run` on it must fail with a message containing
/// every one of `want`, and leave no output folder.
fn bad(c: &Case, tag: &str, damage: impl FnOnce(&Path), want: &[&str]) {
    let d = common::scratch("eval-datasets-bad", tag);
    let root = d.join("data");
    copy_dir(&common::fixture(c.fixture), &root);
    damage(&root);
    let out = d.join("out");
    let r = eval_run_dataset(&root.join(c.gt), c.protocol, &out, &d.join("j.json"));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{tag}: accepted");
    for w in want {
        assert!(e.contains(w), "{tag}: `{w}` not in: {e}");
    }
    assert!(!out.exists() && !d.join("j.json").exists(), "{tag}: partial output");
    let _ = fs::remove_dir_all(&d);
}

fn rm(p: PathBuf) {
    if p.is_dir() {
        fs::remove_dir_all(p).unwrap()
    } else {
        fs::remove_file(p).unwrap()
    }
}

#[test]
fn eval_run_bad_dataset_inputs() {
    let scene = BEDLAM.gt;
    bad(
        &BEDLAM,
        "bedlam-no-masks",
        |r| rm(r.join(scene).join("masks/seq_000000")),
        &["masks/seq_000000", "no BEDLAM masks folder"],
    );
    bad(
        &BEDLAM,
        "bedlam-extra-csv-row",
        |r| {
            let p = r.join(scene).join("ground_truth/camera/seq_000000_camera.csv");
            let mut t = fs::read_to_string(&p).unwrap();
            t.push_str("seq_000000_0004,0,0,0,0,0,0,50\n");
            fs::write(p, t).unwrap();
        },
        &["seq_000000_camera.csv", "5 rows", "4 frames"],
    );
    bad(
        &BEHAVE,
        "behave-no-mask",
        |r| rm(r.join(BEHAVE.gt).join("t0003.067/k1.person_mask.jpg")),
        &["t0003.067/k1.person_mask.jpg", "person mask not found"],
    );
    bad(
        &BEHAVE,
        "behave-bad-intrinsics",
        |r| {
            fs::write(
                r.join("calibs/intrinsics/1/calibration.json"),
                "{\"color\": {\"fx\": 61.3,",
            )
            .unwrap()
        },
        &["calibs/intrinsics/1/calibration.json"],
    );
    bad(
        &BEHAVE,
        "behave-intrinsics-without-fy",
        |r| {
            fs::write(
                r.join("calibs/intrinsics/1/calibration.json"),
                r#"{"color": {"fx": 61.3, "cx": 31.7, "cy": 24.4}}"#,
            )
            .unwrap()
        },
        &["calibration.json", "color.fy"],
    );
    bad(
        &GTAIM,
        "gtaim-frame-count",
        |r| {
            for f in ["00003.png", "00003.jpg", "00003_id.png"] {
                rm(r.join(GTAIM.gt).join(f));
            }
        },
        &["info_frames.npz", "3 frames", "has 4"],
    );
    bad(
        &GTAIM,
        "gtaim-no-instance-map",
        |r| rm(r.join(GTAIM.gt).join("00002_id.png")),
        &["00002_id.png", "instance map"],
    );
    bad(
        &GTAIM,
        "gtaim-mask-size",
        |r| {
            image::RgbImage::from_pixel(32, 18, image::Rgb([1, 2, 3]))
                .save(r.join(GTAIM.gt).join("00001_id.png"))
                .unwrap()
        },
        &["00001_id.png", "mask is 32×18 but its depth frame is 64×36"],
    );
    bad(
        &GTAIM,
        "gtaim-npz-unreadable",
        |r| fs::write(r.join(GTAIM.gt).join("info_frames.npz"), b"not a zip").unwrap(),
        &["info_frames.npz", "not a readable NPZ archive"],
    );
}

/// A HuPrior3R model (prior branch) on BEDLAM: `--priors` gives each frame its mono and SMPL depth,
/// and the focals the prior uses are the camera CSV's (fx = f/36·W, fy = f/20.25·H, their mean).
#[test]
fn eval_run_with_priors_uses_the_dataset_focals() {
    let want = expected(&BEDLAM);
    let d = common::scratch("eval-datasets", "priors");
    let scene = common::fixture(BEDLAM.fixture).join(BEDLAM.gt);
    let seq = "seq_000000";
    let pri = d.join("priors").join(seq);
    fs::create_dir_all(pri.join("mono")).unwrap();
    fs::create_dir_all(pri.join("smpl")).unwrap();
    for k in 0..4 {
        let stem = format!("{seq}_{k:04}");
        let (_, _, shape, cm) = common::read_npy(&scene.join(format!("depth/{seq}/{stem}_depth.npy")));
        let env = image::open(scene.join(format!("masks/{seq}/{stem}_env.png")))
            .unwrap()
            .to_luma8();
        let m: Vec<f32> = cm.iter().map(|v| 0.7 * v / 100.0).collect();
        let s: Vec<f32> = cm
            .iter()
            .zip(env.as_raw())
            .map(|(v, &e)| if e <= 127 { v / 100.0 } else { 0.0 })
            .collect();
        huprior3r::eval::npy::write_npy_f32(&pri.join(format!("mono/{stem}.npy")), &shape, &m).unwrap();
        huprior3r::eval::npy::write_npy_f32(&pri.join(format!("smpl/{stem}.npy")), &shape, &s).unwrap();
    }
    let out = d.join("out");
    let run = |model: &Path, priors: &Path| {
        Command::new(env!("CARGO_BIN_EXE_huprior3r"))
            .args(["eval", "run", "--model"])
            .arg(model)
            .arg("--gt")
            .arg(&scene)
            .args([
                "--protocol",
                "bedlam",
                "--graph",
                "complete",
                "--align-iters",
                "5",
                "--image-size",
                "64",
            ])
            .arg("--priors")
            .arg(priors)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap()
    };
    // a missing prior is refused before the device opens, with nothing written
    let r = run(&common::fixture("huprior3r_tiny_ffm"), &d.join("nowhere"));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("nowhere/seq_000000/mono"), "{e}");
    assert!(!out.exists());
    let r = run(&common::fixture("huprior3r_tiny_ffm"), &d.join("priors"));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains(&format!("| {seq} | 4 |")), "{stdout}");
    let focals: Value =
        serde_json::from_str(&fs::read_to_string(out.join(format!("{seq}.focals.json"))).unwrap()).unwrap();
    let csv = fs::read_to_string(scene.join(format!("ground_truth/camera/{seq}_camera.csv"))).unwrap();
    for (k, row) in csv.lines().skip(1).enumerate() {
        let f_mm: f64 = row.split(',').nth(7).unwrap().parse().unwrap();
        let f = (f_mm / 36.0 * 64.0 + f_mm / 20.25 * 36.0) / 2.0;
        let got = focals[format!("{seq}_{k:04}")].as_f64().unwrap();
        assert!((got - f).abs() < 1e-9, "frame {k}: focal {got}, the CSV's {f}");
    }
    assert_eq!(
        want["frames"].as_array().unwrap().len(),
        focals.as_object().unwrap().len()
    );
    // every frame's prior took its focal from that file
    let summary: Value =
        serde_json::from_str(&fs::read_to_string(out.join(seq).join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["focals_defaulted"], 0, "{summary}");
    assert_eq!(
        summary["priors"].as_array().map(|a| a.len()),
        Some(4),
        "{}",
        summary["priors"]
    );
    let _ = fs::remove_dir_all(&d);
}
