//! `huprior3r reconstruct --window N --overlap K` end to end with the tiny DUSt3R (docs/pipeline.md
//! §10): the windows and their chaining in summary.json, every frame's outputs, a fused cloud that
//! is exactly the per-frame clouds, a re-run that reads every window back, a run killed after a
//! window that resumes without aligning that window again and ends byte-identical, and the
//! window options' bad inputs refused before the output folder exists.

use std::path::Path;
use std::process::Command;

mod common;
use common::{
    reconstruct_command, result_files as results, scratch, spawn_paused, summary_json as summary, write_frames,
};

const N: usize = 14;

fn command(frames: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = reconstruct_command(frames, out);
    c.env("HUPRIOR3R_NO_AUTOTUNE", "1")
        .args(["--align-iters", "20", "--quiet"])
        .args(extra);
    if !extra.contains(&"--graph") {
        c.args(["--graph", "swin-2-noncyclic"]);
    }
    c
}

fn run(frames: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    command(frames, out, extra).output().unwrap()
}

/// The vertex count of a PLY and its body's bytes.
fn ply(bytes: &[u8]) -> (usize, &[u8]) {
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let head = std::str::from_utf8(&bytes[..end]).unwrap();
    let n = head
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    (n, &bytes[end..])
}

fn frames(dir: &Path) -> std::path::PathBuf {
    let f = dir.join("frames");
    std::fs::create_dir_all(&f).unwrap();
    write_frames(&f, N, (64, 48));
    f
}

#[test]
fn windows_are_chained_cached_and_resumed() {
    let dir = scratch("windowed", "run");
    let fr = frames(&dir);
    let out = dir.join("out");
    let args = ["--window", "6", "--overlap", "2"];
    let r = run(&fr, &out, &args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = summary(&out);
    let win = &s["windows"];
    assert_eq!(win["window"], 6);
    assert_eq!(win["overlap"], 2);
    assert_eq!(win["frames"], serde_json::json!([[0, 5], [4, 9], [8, 13]]));
    assert_eq!(win["aligned"], 3);
    assert_eq!(win["read_from_cache"], 0);
    let chain = &win["chain"];
    assert!(chain["rms_after_chaining"].as_f64().unwrap().is_finite());
    assert!(
        chain["rms_after_pose_graph"].as_f64().unwrap() <= chain["rms_after_chaining"].as_f64().unwrap() * (1.0 + 1e-9)
    );
    // swin-2 on each 6-frame window: 2·(5 + 4) directed pairs; the 2 shared frames' pair is in
    // two windows and computed once
    assert_eq!(s["pairs"], 3 * 18 - 2 * 2);
    assert_eq!(s["pairs_computed"], 3 * 18 - 2 * 2);
    for k in 0..N {
        for f in [
            format!("depth_{k:04}.npy"),
            format!("cloud_{k:04}.ply"),
            format!("rgb_{k:04}.png"),
        ] {
            assert!(out.join(&f).is_file(), "{f} missing");
        }
    }
    let poses = std::fs::read_to_string(out.join("poses_tum.txt")).unwrap();
    assert_eq!(poses.lines().count(), N);
    // fused.ply is the frames' clouds one after the other, byte for byte
    let got = results(&out);
    let (n_fused, body) = ply(&got["fused.ply"]);
    let mut cat = Vec::new();
    let mut total = 0;
    for k in 0..N {
        let (n, b) = ply(&got[&format!("cloud_{k:04}.ply")]);
        total += n;
        cat.extend_from_slice(b);
    }
    assert!(total > 0);
    assert_eq!(n_fused, total);
    assert_eq!(body, &cat[..]);

    // a re-run reads every window back: no pair is read or computed, the same bytes come out
    let r = run(&fr, &out, &args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s2 = summary(&out);
    assert_eq!(s2["windows"]["read_from_cache"], 3);
    assert_eq!(s2["pairs_computed"], 0);
    assert_eq!(results(&out), got);

    // killed right after window 1 is cached: the re-run aligns window 2 only and ends identical
    let out2 = dir.join("out_killed");
    let marker = dir.join("paused");
    let mut child = spawn_paused(command(&fr, &out2, &args), "window-1", &marker);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out2.join("summary.json").exists(), "a killed run left a result");
    let r = run(&fr, &out2, &args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s3 = summary(&out2);
    assert_eq!(s3["windows"]["read_from_cache"], 2, "{}", s3["windows"]);
    assert_eq!(s3["windows"]["aligned"], 1);
    assert_eq!(
        s3["pairs_computed"],
        18 - 2,
        "window 2's pairs but the one window 1 cached"
    );
    assert_eq!(results(&out2), got);

    // other alignment options: no window is reused
    let r = run(&fr, &out, &["--window", "6", "--overlap", "2", "--align-store", "f32"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s4 = summary(&out);
    assert_eq!(s4["windows"]["read_from_cache"], 0);
    assert_eq!(s4["windows"]["recomputed_stale_or_damaged"], 3);
    assert_eq!(s4["pairs_computed"], 0, "the pairs themselves are still valid");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_video_no_longer_than_the_window_is_the_global_alignment() {
    let dir = scratch("windowed", "single");
    let fr = frames(&dir);
    let (a, b) = (dir.join("a"), dir.join("b"));
    let r = run(&fr, &a, &["--window", "20", "--overlap", "5"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = run(&fr, &b, &["--window", "off"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(summary(&a)["windows"].is_null());
    assert_eq!(results(&a), results(&b));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_window_options_are_refused_before_any_work() {
    let dir = scratch("windowed", "bad");
    let fr = frames(&dir);
    let cases: [(&[&str], &str); 5] = [
        (&["--window", "6", "--overlap", "6"], "smaller than the window"),
        (&["--window", "6", "--overlap", "0"], "could not be chained"),
        (&["--window", "1"], "at least 2 frames"),
        (
            &["--window", "auto", "--overlap", "3"],
            "--overlap needs a numeric --window",
        ),
        (
            &["--window", "6", "--overlap", "2", "--graph", "oneref-9"],
            "window 0 (frames 0..5)",
        ),
    ];
    for (k, (args, want)) in cases.iter().enumerate() {
        let out = dir.join(format!("out{k}"));
        let r = run(&fr, &out, args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: one error line, got {err}");
        assert!(!out.exists(), "{args:?} touched the output folder");
    }
    std::fs::remove_dir_all(&dir).ok();
}
