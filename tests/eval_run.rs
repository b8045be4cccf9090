//! `huprior3r eval run` end to end with the tiny golden models (random weights: what is tested is
//! that every stage runs on real layouts, the numbers are the scorer's, and bad input is an error).
//!
//! - TUM RGB-D: a sequence written by the test, through the command line with the tiny DUSt3R; the
//!   table and the JSON come out.
//! - GTA-IM, BEHAVE, BEDLAM: sequences in each dataset's own layout (tests/fixtures/eval_*, written
//!   by tools/reference/make_eval_datasets.py). Each fixture's `pred/` reconstruction folder scored
//!   against its sequence equals what numpy computed from the dataset files with the datasets' own
//!   readers (`expected.json`): depth over the frame and inside the human mask, Sim(3) ATE / RTE /
//!   RRE, the focal error. `eval run` then reconstructs each sequence with the tiny HuPrior3R
//!   model and `--priors` (the dataset's focals) and scores it: the pixel and pose counts and the
//!   frame order are numpy's, and the numbers are those of the files it wrote.
//! - Bad inputs: a missing mask folder or file or prior, mismatched frame counts or sizes,
//!   unreadable intrinsics or archives: one error naming the file, before the device opens, and no
//!   output.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::eval::depth::Align;
use huprior3r::eval::npy::write_npy_f32;
use huprior3r::eval::readers::{FrameSel, ReaderOptions};
use huprior3r::eval::run::{frame_stems, run_eval_on, score_reconstruction, RunOptions};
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

fn eval_run_dataset(gt: &Path, protocol: &str, out: &Path, json: &Path, extra: &[&str]) -> std::process::Output {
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
        .args(extra)
        .output()
        .unwrap()
}

/// `eval run` of fixture `c` in this process on `dev` (so the three datasets share one device and its
/// compiled kernels; the command line itself is the TUM test's and the bad-input tests'); checks
/// the counts and frame order against numpy's and the numbers against the files it wrote.
fn end_to_end(dev: &huprior3r::Device, c: &Case, model: &Path, priors: Option<&Path>, d: &Path) -> PathBuf {
    let want = expected(c);
    let out = d.join(format!("out-{}", c.protocol));
    let (table, scores) = run_eval_on(
        dev,
        &RunOptions {
            model: model.to_path_buf(),
            root: common::fixture(c.fixture).join(c.gt),
            protocol: c.protocol.into(),
            seqs: vec![],
            out: out.clone(),
            graph: "complete".into(),
            max_frames: None,
            align_iters: 5,
            image_size: Some(64),
            depth_align: None,
            readers: ReaderOptions::default(),
            priors: priors.map(Path::to_path_buf),
            device: Default::default(),
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e}", c.protocol));
    let name = want["sequence"].as_str().unwrap();
    assert!(table.contains(&format!("| {name} | 4 |")), "{table}");
    assert!(table.contains("Abs Rel human"), "{table}");
    let v = serde_json::to_value(&scores).unwrap();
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
        assert!(table.contains("| – | – | – |"), "{table}");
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
    out
}

/// Mono and SMPL depth priors of fixture `c` in `--priors` layout (`<dir>/<seq>/{mono,smpl}/<frame
/// stem>.npy`, at the frames' resolution): mono = 0.7 × the ground truth, SMPL = the ground truth
/// inside the human mask.
fn priors_of(c: &Case, dir: &Path) {
    let p = protocol(c.protocol).unwrap();
    let seqs = find_sequences(&p, &common::fixture(c.fixture).join(c.gt), &[]).unwrap();
    let g = read_gt_sequence(p.format, &seqs[0], FrameSel::ALL, &ReaderOptions::default()).unwrap();
    let (h, w) = (g.depth.h, g.depth.w);
    let human = g.human.as_ref().unwrap();
    let seq = dir.join(&seqs[0].name);
    fs::create_dir_all(seq.join("mono")).unwrap();
    fs::create_dir_all(seq.join("smpl")).unwrap();
    for (k, stem) in frame_stems(&g.frames).iter().enumerate() {
        let gt = g.depth.frame(k);
        let m: Vec<f32> = gt.iter().map(|v| if *v > 0.0 { 0.7 * v } else { 1.0 }).collect();
        let s: Vec<f32> = gt
            .iter()
            .zip(&human[k * h * w..(k + 1) * h * w])
            .map(|(v, &hu)| if hu { *v } else { 0.0 })
            .collect();
        write_npy_f32(&seq.join(format!("mono/{stem}.npy")), &[h, w], &m).unwrap();
        write_npy_f32(&seq.join(format!("smpl/{stem}.npy")), &[h, w], &s).unwrap();
    }
}

/// The three datasets with a HuPrior3R model (prior branch: `--priors` gives each frame its mono
/// and SMPL depth, and the dataset's focal); BEDLAM's focals are checked against the camera CSV
/// (fx = f/36·W, fy = f/20.25·H, their mean). One device for the three, so the model's kernels
/// compile once; the priorless DUSt3R path is the TUM test's.
#[test]
fn eval_run_datasets_end_to_end() {
    let d = common::scratch("eval-datasets", "e2e");
    let pri = d.join("priors");
    let model = common::fixture("huprior3r_tiny_ffm");
    let (_gpu, dev) = common::test_device();
    for c in [&GTAIM, &BEHAVE] {
        priors_of(c, &pri);
        end_to_end(&dev, c, &model, Some(&pri), &d);
    }
    priors_of(&BEDLAM, &pri);
    let out = end_to_end(&dev, &BEDLAM, &model, Some(&pri), &d);
    let (scene, seq) = (common::fixture(BEDLAM.fixture).join(BEDLAM.gt), "seq_000000");
    let focals: Value =
        serde_json::from_str(&fs::read_to_string(out.join(format!("{seq}.focals.json"))).unwrap()).unwrap();
    let csv = fs::read_to_string(scene.join(format!("ground_truth/camera/{seq}_camera.csv"))).unwrap();
    for (k, row) in csv.lines().skip(1).enumerate() {
        let f_mm: f64 = row.split(',').nth(7).unwrap().parse().unwrap();
        let f = (f_mm / 36.0 * 64.0 + f_mm / 20.25 * 36.0) / 2.0;
        let got = focals[format!("{seq}_{k:04}")].as_f64().unwrap();
        assert!((got - f).abs() < 1e-9, "frame {k}: focal {got}, the CSV's {f}");
    }
    assert_eq!(focals.as_object().unwrap().len(), 4);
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
    bad_with(c, tag, damage, want, &[])
}

fn bad_with(c: &Case, tag: &str, damage: impl FnOnce(&Path), want: &[&str], extra: &[&str]) {
    let d = common::scratch("eval-datasets-bad", tag);
    let root = d.join("data");
    copy_dir(&common::fixture(c.fixture), &root);
    damage(&root);
    let out = d.join("out");
    // `@` in an extra argument stands for the broken copy's root
    let extra: Vec<String> = extra.iter().map(|a| a.replace('@', root.to_str().unwrap())).collect();
    let extra: Vec<&str> = extra.iter().map(|a| a.as_str()).collect();
    let r = eval_run_dataset(&root.join(c.gt), c.protocol, &out, &d.join("j.json"), &extra);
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
    bad_with(
        &BEDLAM,
        "bedlam-no-priors",
        |r| fs::create_dir_all(r.join("priors/seq_000000/mono")).unwrap(),
        &["priors/seq_000000/mono/seq_000000_0000.npy", "no prior for this frame"],
        &["--priors", "@/priors"],
    );
    bad(
        &GTAIM,
        "gtaim-npz-unreadable",
        |r| fs::write(r.join(GTAIM.gt).join("info_frames.npz"), b"not a zip").unwrap(),
        &["info_frames.npz", "not a readable NPZ archive"],
    );
}
