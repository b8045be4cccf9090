//! `huprior3r demo` end to end on a few frames: the synthetic scene is consistent (SMPL depth =
//! ground truth on the body, zero elsewhere; mono depth an affine copy), every stage runs, and
//! the outputs and scores exist.

use std::path::Path;
use std::process::Command;

use huprior3r::demo::render;

#[test]
fn the_synthetic_scene_is_consistent() {
    let s = render(3, 64, 48, 1);
    assert_eq!(s.frames.len(), 3);
    for f in &s.frames {
        let body = f.smpl.iter().filter(|&&d| d > 0.0).count();
        assert!(body > 50 && body < 64 * 48 / 2, "{body} body pixels");
        for k in 0..64 * 48 {
            assert!(
                f.depth[k].is_finite() && f.depth[k] > 0.5 && f.depth[k] < 30.0,
                "depth {}",
                f.depth[k]
            );
            assert!(f.smpl[k] == 0.0 || f.smpl[k] == f.depth[k]);
            assert!((f.mono[k] - (0.45 * f.depth[k] + 0.3)).abs() <= 0.0101);
        }
    }
    // The camera moves.
    assert!((s.frames[0].c2w - s.frames[2].c2w).norm() > 0.1);
}

/// Run from a folder outside the source tree, as an installed binary would be: the tiny model is
/// compiled in and unpacked into the cache folder, nothing is read from the repository.
#[test]
fn the_demo_runs_and_writes_everything() {
    let dir = std::env::temp_dir().join(format!("huprior3r-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("demo_out");
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .current_dir(&dir)
        .env("XDG_CACHE_HOME", dir.join("cache"))
        .args(["demo", "--frames", "4", "--align-iters", "10"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    // NODEVICE_SELECT=1 silences Mesa's device-select layer (the test environment has no
    // XDG_RUNTIME_DIR either way)
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
    assert!(stderr.contains("compiling kernels"), "{stderr}");
    for s in ["Abs Rel", "ATE", "seeded random", "bundled tiny HuPrior3R"] {
        assert!(stdout.contains(s), "`{s}` not in {stdout}");
    }
    let unpacked: Vec<_> = std::fs::read_dir(dir.join("cache/huprior3r"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("huprior3r_tiny_ffm-")
        })
        .collect();
    assert_eq!(unpacked.len(), 1, "{unpacked:?}");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/huprior3r_tiny_ffm");
    for f in ["config.json", "model.safetensors"] {
        assert_eq!(
            std::fs::read(unpacked[0].join(f)).unwrap(),
            std::fs::read(fixture.join(f)).unwrap(),
            "{f}"
        );
    }
    let rec = out.join("reconstruction");
    for f in [
        "poses_tum.txt",
        "intrinsics.json",
        "fused.ply",
        "summary.json",
        "depth_0003.npy",
        "cloud_0000.ply",
        "scene.glb",
        "rgb_0003.png",
    ] {
        assert!(rec.join(f).is_file(), "{f}");
    }
    // one line names the device, not the 20-line limits report
    assert!(!stdout.contains("max_storage_buffer_binding_size"), "{stdout}");
    let glb = std::fs::read(rec.join("scene.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize, glb.len());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["priors"].as_array().unwrap().len(), 4);
    assert!(Path::new(&out.join("inputs/frames/frame_0000.png")).is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A smaller demo into a bigger one's folder reconstructs and keeps only its own frames.
#[test]
fn a_rerun_with_fewer_frames_replaces_the_inputs_and_results() {
    let out = std::env::temp_dir().join(format!("huprior3r-demo-rerun-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // the second run also drops scene.glb: the first run's copy goes with its other outputs
    for (n, glb) in [("5", None), ("3", Some("--no-glb"))] {
        let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("HUPRIOR3R_NO_AUTOTUNE", "1")
            .args(["demo", "--frames", n, "--align-iters", "5", "-o"])
            .arg(&out)
            .args(glb)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        assert_eq!(out.join("reconstruction/scene.glb").is_file(), glb.is_none());
    }
    let count = |d: &Path, ext: &str| {
        std::fs::read_dir(d)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count()
    };
    assert_eq!(count(&out.join("inputs/frames"), "png"), 3);
    assert_eq!(count(&out.join("inputs/mono"), "npy"), 3);
    assert_eq!(
        count(&out.join("reconstruction"), "npy"),
        6,
        "3 depth + 3 confidence maps"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reconstruction/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"].as_array().unwrap().len(), 3);
    assert!(summary["divergence"].is_null(), "{}", summary["divergence"]);
    let _ = std::fs::remove_dir_all(&out);
}
