//! `huprior3r demo` on a few frames, run as an installed binary would be: the compiled-in model
//! is unpacked, every stage runs, the report's table is the metrics file's, the contact sheet's
//! tiles are the frames and the reconstruction's previews, the trajectory plot has every pose,
//! and a rerun with fewer frames replaces the first run's inputs and results. (Its accuracy is
//! tests/e2e_accuracy.rs's.) Also the earlier demo scene the Python package's `demo_scene` serves.

use std::path::Path;
use std::process::Command;

use huprior3r::demo::{render, sheet_frames};

/// The earlier demo scene: SMPL depth = ground truth on the body, zero elsewhere; mono depth an
/// affine copy.
#[test]
fn the_earlier_demo_scene_is_consistent() {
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

fn run_demo(dir: &Path, args: &[&str]) -> (String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_huprior3r"));
    // Mesa keeps its shader cache under XDG_CACHE_HOME as well: pointed back at the usual one, so
    // that lavapipe does not compile every kernel afresh (20 s here) for a cache folder whose
    // point is the unpacked model
    let usual = std::env::var_os("XDG_CACHE_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache")));
    if let (None, Some(usual)) = (std::env::var_os("MESA_SHADER_CACHE_DIR"), usual) {
        cmd.env("MESA_SHADER_CACHE_DIR", usual);
    }
    let r = cmd
        .current_dir(dir)
        .env("XDG_CACHE_HOME", dir.join("cache"))
        // tuning a fresh cache costs a minute on lavapipe and is tests/tune.rs's subject
        .env("HUPRIOR3R_NO_AUTOTUNE", "1")
        .arg("demo")
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&r.stderr).into_owned();
    assert!(r.status.success(), "{stderr}");
    (stdout, stderr)
}

fn rgb_png(p: &Path) -> image::RgbImage {
    image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgb8()
}

/// Whether `tile` (w × h) sits in `sheet` at (x0, y0), each pixel drawn 2×2.
fn tile_is(sheet: &image::RgbImage, x0: u32, y0: u32, tile: &image::RgbImage) -> bool {
    (0..tile.height()).all(|y| {
        (0..tile.width()).all(|x| {
            let p = tile.get_pixel(x, y);
            (0..2).all(|dy| (0..2).all(|dx| sheet.get_pixel(x0 + 2 * x + dx, y0 + 2 * y + dy) == p))
        })
    })
}

/// From a folder outside the source tree with an empty cache folder: the model is compiled in and
/// unpacked there, nothing is read from the repository. Then a rerun with fewer frames into the
/// same folder (and without the GLB) keeps only its own frames.
#[test]
fn the_demo_writes_everything_and_a_rerun_replaces_it() {
    let dir = std::env::temp_dir().join(format!("huprior3r-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("demo_out");
    let n = 5;
    let (stdout, stderr) = run_demo(&dir, &["--frames", "5", "--align-iters", "10"]);
    // NODEVICE_SELECT=1 silences Mesa's device-select layer (the test environment has no
    // XDG_RUNTIME_DIR either way)
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
    assert!(stderr.contains("compiling kernels"), "{stderr}");
    for s in [
        "bundled tiny HuPrior3R",
        "trained",
        "official HuPrior3R checkpoints",
        "scene 2 of `huprior3r synth --seed 1000`",
        "5 frames 128×96",
        "this scene is another draw",
    ] {
        assert!(stdout.contains(s), "`{s}` not in {stdout}");
    }
    // one line names the device, not the 20-line limits report
    assert!(!stdout.contains("max_storage_buffer_binding_size"), "{stdout}");
    let unpacked: Vec<_> = std::fs::read_dir(dir.join("cache/huprior3r"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("huprior3r_tiny_synth-")
        })
        .collect();
    assert_eq!(unpacked.len(), 1, "{unpacked:?}");
    let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/huprior3r_tiny_synth");
    for f in ["config.json", "model.safetensors"] {
        assert_eq!(
            std::fs::read(unpacked[0].join(f)).unwrap(),
            std::fs::read(bundle.join(f)).unwrap(),
            "{f}"
        );
    }
    let rec = out.join("reconstruction");
    for f in [
        "poses_tum.txt",
        "intrinsics.json",
        "fused.ply",
        "summary.json",
        "depth_0004.npy",
        "cloud_0000.ply",
        "scene.glb",
        "rgb_0004.png",
    ] {
        assert!(rec.join(f).is_file(), "{f}");
    }
    let glb = std::fs::read(rec.join("scene.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize, glb.len());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["priors"].as_array().unwrap().len(), n);
    // the inputs are the scene folder `huprior3r synth` writes, frames at the network resolution
    let inp = out.join("inputs");
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(inp.join("scene.json")).unwrap()).unwrap();
    assert_eq!(
        (scene["width"].as_u64(), scene["height"].as_u64()),
        (Some(128), Some(96))
    );
    assert_eq!(scene["frames"].as_u64(), Some(n as u64));
    assert_eq!(summary["network_hw"], serde_json::json!([96, 128]));

    // The printed table is the metrics file's, rounded; the model's row has poses, the priors' not.
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("demo_metrics.json")).unwrap()).unwrap();
    let rows = metrics["rows"].as_array().unwrap();
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["mono prior", "hybrid prior", "model"]);
    for r in rows {
        let v = |k: &str| r[k].as_f64();
        let line = format!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} |",
            r["method"].as_str().unwrap(),
            v("abs_rel").unwrap(),
            v("delta1").unwrap(),
            v("abs_rel_human").unwrap(),
            v("delta1_human").unwrap()
        );
        assert!(stdout.contains(&line), "`{line}` not in {stdout}");
        assert!(v("abs_rel").unwrap() > 0.0 && v("delta1").unwrap() <= 1.0, "{r}");
        assert_eq!(v("ate").is_some(), r["method"] == "model", "{r}");
    }

    // Contact sheet: per shown frame, five 2×-enlarged 128×96 tiles with 4-pixel gaps; the first
    // is the input frame, the third and fourth the reconstruction's previews.
    let sheet = rgb_png(&out.join("contact_sheet.png"));
    let shown = sheet_frames(n);
    assert_eq!(shown, [0, 1, 2, 4]);
    assert_eq!(sheet.dimensions(), (5 * 256 + 6 * 4, 4 * 192 + 5 * 4));
    for (row, &k) in shown.iter().enumerate() {
        let y0 = 4 + row as u32 * (192 + 4);
        let col = |c: u32| 4 + c * (256 + 4);
        let frame = rgb_png(&inp.join(format!("rgb/{k:06}.png")));
        assert!(tile_is(&sheet, col(0), y0, &frame), "frame {k}");
        let depth = rgb_png(&rec.join(format!("depth_{k:04}_preview.png")));
        assert!(tile_is(&sheet, col(2), y0, &depth), "depth {k}");
        let conf = rgb_png(&rec.join(format!("conf_{k:04}_preview.png")));
        assert!(tile_is(&sheet, col(3), y0, &conf), "confidence {k}");
    }
    // the error tile is not blank: some pixels err more than others
    let err: std::collections::HashSet<_> = (0..192u32)
        .map(|y| *sheet.get_pixel(4 + 4 * 260 + 100, 4 + y))
        .collect();
    assert!(err.len() > 5, "{err:?}");

    // The trajectory plot: two polylines (ground truth, estimate), one point per frame.
    let svg = std::fs::read_to_string(out.join("trajectory.svg")).unwrap();
    let lines: Vec<usize> = svg
        .lines()
        .filter(|l| l.starts_with("<polyline"))
        .map(|l| {
            l.split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .split(' ')
                .count()
        })
        .collect();
    assert_eq!(lines, [n, n], "{svg}");

    // A rerun with fewer frames, without the GLB: the first run's copy goes with its other outputs.
    run_demo(&dir, &["--frames", "3", "--align-iters", "5", "--no-glb"]);
    assert!(!rec.join("scene.glb").exists());
    let count = |d: &Path, ext: &str| {
        std::fs::read_dir(d)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count()
    };
    assert_eq!(count(&inp.join("rgb"), "png"), 3);
    assert_eq!(count(&inp.join("mono"), "npy"), 3);
    assert_eq!(count(&rec, "npy"), 6, "3 depth + 3 confidence maps");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"].as_array().unwrap().len(), 3);
    assert!(summary["divergence"].is_null(), "{}", summary["divergence"]);
    let sheet = rgb_png(&out.join("contact_sheet.png"));
    assert_eq!(sheet.dimensions().1, 3 * 192 + 4 * 4);
    let _ = std::fs::remove_dir_all(&dir);
}
