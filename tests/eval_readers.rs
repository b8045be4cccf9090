//! Dataset readers on fixtures written by the tests in each layout, and the `eval` CLI end to end.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::eval::npy::write_npy_f32;
use huprior3r::eval::pose::{rot, trans};
use huprior3r::eval::readers::*;
use huprior3r::eval::{find_sequences, protocol, read_gt_poses, PoseSel};
use image::{ImageBuffer, Luma, Rgb};
use nalgebra::{Matrix3, Matrix4, Vector3};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-eval-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

fn png16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}

/// A TUM/Bonn sequence with `n` frames of 4×3 depth; frame i pixel (x,y) = (1000 + 100 i + x + 4y) / 5000 m,
/// pixel (0,0) = 0 (missing). Camera moves along a curve.
fn write_tum_seq(dir: &Path, n: usize) {
    fs::create_dir_all(dir.join("depth")).unwrap();
    fs::create_dir_all(dir.join("rgb")).unwrap();
    let mut rgb = String::from("# color images\n");
    let mut dep = String::from("# depth maps\n");
    for i in 0..n {
        let ts = 100.0 + i as f64 / 30.0;
        png16(&dir.join(format!("depth/{ts:.6}.png")), 4, 3, |x, y| {
            if x == 0 && y == 0 {
                0
            } else {
                (1000 + 100 * i as u32 + x + 4 * y) as u16
            }
        });
        rgb.push_str(&format!("{ts:.6} rgb/{ts:.6}.png\n"));
        dep.push_str(&format!("{:.6} depth/{ts:.6}.png\n", ts + 0.001));
    }
    fs::write(dir.join("rgb.txt"), rgb).unwrap();
    fs::write(dir.join("depth.txt"), dep).unwrap();
    // mocap at 100 Hz
    let mut gt = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n");
    for k in 0..(n * 100 / 30 + 5) {
        let ts = 100.0 + k as f64 / 100.0;
        let a = k as f64 * 0.01;
        gt.push_str(&format!(
            "{ts:.4} {} {} {} 0 {} 0 {}\n",
            a.cos(),
            0.3 * a,
            a.sin() + 0.1 * a * a,
            (a / 2.0).sin(),
            (a / 2.0).cos()
        ));
    }
    fs::write(dir.join("groundtruth.txt"), gt).unwrap();
}

#[test]
fn tum_layout_depth_and_poses() {
    let d = tmp("tum");
    write_tum_seq(&d, 12);
    let s = read_tum_depth(&d, FrameSel::range(2, 5)).unwrap();
    assert_eq!((s.t, s.h, s.w), (3, 3, 4));
    assert_eq!(s.data[0], 0.0, "missing depth stays 0");
    assert!((s.frame(0)[1] - (1201.0 / 5000.0) as f32).abs() < 1e-7);
    assert!((s.frame(2)[11] - (1400.0 + 3.0 + 8.0) as f32 / 5000.0).abs() < 1e-7);
    // pose: associated to rgb stamps, every 3rd
    let t = read_tum_pose_gt(
        &d,
        TumPoseSel::Associated {
            max_diff: 0.02,
            sel: FrameSel {
                start: 0,
                end: None,
                stride: 3,
                max: Some(3),
            },
        },
    )
    .unwrap();
    assert_eq!(t.len(), 3);
    assert!((t.stamps[1] - (100.0 + 3.0 / 30.0)).abs() < 1e-9);
    // nearest mocap stamp to 100.1 is 100.10 (k = 10, a = 0.1)
    assert!((trans(&t.poses[1])[0] - 0.1f64.cos()).abs() < 1e-9);
    let lines = read_tum_pose_gt(&d, TumPoseSel::Lines(FrameSel::range(30, 33))).unwrap();
    assert_eq!(lines.len(), 3);
    assert!((lines.stamps[0] - 100.30).abs() < 1e-9);
    let l = read_stamp_list(&d.join("depth.txt")).unwrap();
    assert_eq!(l.len(), 12);
    // an 8-bit depth PNG is rejected
    ImageBuffer::<Luma<u8>, Vec<u8>>::from_fn(2, 2, |_, _| Luma([9]))
        .save(d.join("depth/zzz.png"))
        .unwrap();
    let e = read_tum_depth(&d, FrameSel::ALL).unwrap_err().to_string();
    assert!(e.contains("16-bit"), "{e}");
    let _ = fs::remove_dir_all(&d);
}

/// Write an uncompressed zip (what np.savez writes) with one member.
fn write_npz(path: &Path, name: &str, npy: &[u8]) {
    let mut z = Vec::new();
    let fname = format!("{name}.npy");
    z.extend_from_slice(&[0x50, 0x4b, 0x03, 0x04, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    z.extend_from_slice(&0u32.to_le_bytes()); // crc (unchecked)
    z.extend_from_slice(&(npy.len() as u32).to_le_bytes());
    z.extend_from_slice(&(npy.len() as u32).to_le_bytes());
    z.extend_from_slice(&(fname.len() as u16).to_le_bytes());
    z.extend_from_slice(&0u16.to_le_bytes());
    z.extend_from_slice(fname.as_bytes());
    z.extend_from_slice(npy);
    fs::write(path, z).unwrap();
}

#[test]
fn gtaim_layout() {
    let d = tmp("gta");
    let (near, far) = (0.15f64, 800.0f64);
    // depth 3 m and 7 m encoded: v = 50 / ndc, ndc = (near·far/depth − near)/(far − near)
    let enc = |depth: f64| {
        let ndc = (near * far / depth - near) / (far - near);
        (50.0 / ndc).round() as u32
    };
    for i in 0..3 {
        let vals = [enc(3.0), enc(7.0 + i as f64), 0];
        ImageBuffer::<Rgb<u8>, Vec<u8>>::from_fn(3, 1, |x, _| {
            let v = vals[x as usize];
            Rgb([(v >> 16) as u8, (v >> 8) as u8, v as u8]) // stored B,G,R → R holds the high byte
        })
        .save(d.join(format!("{i:05}.png")))
        .unwrap();
        ImageBuffer::<Rgb<u8>, Vec<u8>>::from_fn(3, 1, |_, _| Rgb([1, 2, 3]))
            .save(d.join(format!("{i:05}_id.png")))
            .unwrap();
    }
    fs::write(d.join("info_frames.json"), r#"[{"cam_near_clip":0.15,"cam_far_clip":800},{"cam_near_clip":0.15},{"cam_near_clip":0.15,"cam_far_clip":800}]"#).unwrap();
    let s = read_gta_depth(&d, FrameSel::ALL, &ReaderOptions::default()).unwrap();
    assert_eq!((s.t, s.h, s.w), (3, 1, 3));
    assert!((s.data[0] - 3.0).abs() < 3e-3, "{}", s.data[0]); // v is quantised
    assert!((s.frame(2)[1] - 9.0).abs() < 1e-2, "{}", s.frame(2)[1]);
    assert_eq!(s.data[2], 0.0, "v = 0 → invalid");
    // poses: world2cam_trans in row-vector convention; c2w = inv(W)ᵀ
    let c2w: Vec<Matrix4<f64>> = (0..3)
        .map(|i| {
            let r = nalgebra::Rotation3::from_euler_angles(0.1 * i as f64, 0.2, 0.3).into_inner();
            huprior3r::eval::pose::pose(&r, &Vector3::new(i as f64, 2.0, 3.0))
        })
        .collect();
    let mut flat = Vec::new();
    for m in &c2w {
        let w = m.try_inverse().unwrap().transpose(); // p_cam_row = p_world_row · W
        for r in 0..4 {
            for c in 0..4 {
                flat.push(w[(r, c)] as f32);
            }
        }
    }
    let mut npy = huprior3r::outputs::npy_header(&[3, 4, 4]);
    for v in &flat {
        npy.extend_from_slice(&v.to_le_bytes());
    }
    write_npz(&d.join("info_frames.npz"), "world2cam_trans", &npy);
    let t = read_gta_poses(&d, FrameSel::ALL).unwrap();
    for (a, b) in t.poses.iter().zip(&c2w) {
        assert!((a - b).norm() < 1e-5);
    }
    assert!(
        huprior3r::eval::npy::read_npz_member(&d.join("info_frames.npz"), "nope")
            .unwrap_err()
            .to_string()
            .contains("world2cam_trans.npy")
    );
    // without the sidecar and without --gta-near: a clear error
    fs::remove_file(d.join("info_frames.json")).unwrap();
    let e = read_gta_depth(&d, FrameSel::ALL, &ReaderOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("near clip"), "{e}");
    let _ = fs::remove_dir_all(&d);
}

#[test]
fn behave_layout() {
    let d = tmp("behave");
    for (i, t) in ["t0003.000", "t0001.000", "t0002.000"].iter().enumerate() {
        fs::create_dir_all(d.join(t)).unwrap();
        png16(&d.join(t).join("k1.depth.png"), 2, 2, |x, _| {
            if x == 0 {
                0
            } else {
                1500 + i as u16
            }
        });
        png16(&d.join(t).join("k0.depth.png"), 2, 2, |_, _| 9999);
    }
    let s = read_behave_depth(&d, FrameSel::ALL, &ReaderOptions::default()).unwrap();
    assert_eq!(s.names, vec!["t0001.000", "t0002.000", "t0003.000"]);
    assert_eq!(s.data[0], 0.0);
    assert!(
        (s.frame(0)[1] - 1.501).abs() < 1e-6,
        "mm / 1000, sorted: {}",
        s.frame(0)[1]
    );
    let p = protocol("behave").unwrap();
    let seqs = find_sequences(&p, &d, &[]).unwrap();
    assert_eq!(seqs.len(), 1);
    assert!(read_gt_poses(p.format, &seqs[0], PoseSel::Frames(FrameSel::ALL))
        .unwrap_err()
        .to_string()
        .contains("static"));
    let _ = fs::remove_dir_all(&d);
}

#[test]
fn bedlam_layout() {
    let scene = tmp("bedlam");
    let seq = "seq_000001";
    let dd = scene.join("depth").join(seq);
    fs::create_dir_all(&dd).unwrap();
    for i in 0..3 {
        write_npy_f32(
            &dd.join(format!("seq_000001_{i:04}_depth.npy")),
            &[2, 2],
            &[1.0, 2.0, 3.0, i as f32],
        )
        .unwrap();
    }
    let o = ReaderOptions {
        bedlam_depth_scale: 0.01,
        ..ReaderOptions::default()
    };
    let s = read_bedlam_depth(&scene, seq, FrameSel::ALL, &o).unwrap();
    assert_eq!((s.t, s.h, s.w), (3, 2, 2));
    assert!((s.frame(2)[3] - 0.02).abs() < 1e-7);
    fs::create_dir_all(scene.join("ground_truth/camera")).unwrap();
    fs::write(
        scene.join(format!("ground_truth/camera/{seq}_camera.csv")),
        "name,x,y,z,yaw,pitch,roll,focal_length\nf0,100,200,300,0,0,0,50\nf1,0,0,0,90,0,0,50\nf2,0,0,0,0,30,0,50\n",
    )
    .unwrap();
    let t = read_bedlam_poses(&scene, seq, FrameSel::ALL).unwrap();
    assert_eq!(t.len(), 3);
    // no rotation: R = I, t_cv = (y, −z, x)/100
    assert!((rot(&t.poses[0]) - Matrix3::identity()).norm() < 1e-12);
    assert!((trans(&t.poses[0]) - Vector3::new(2.0, -3.0, 1.0)).norm() < 1e-12);
    // yaw 90° is a rotation about the OpenCV y axis (Unreal z up → OpenCV −y)
    let r = rot(&t.poses[1]);
    assert!((r * Vector3::y() - Vector3::y()).norm() < 1e-12, "{r}");
    assert!((r.determinant() - 1.0).abs() < 1e-12);
    // EXR only: clear error
    let d2 = scene.join("depth").join("seq_exr");
    fs::create_dir_all(&d2).unwrap();
    fs::write(d2.join("seq_exr_0000_depth.exr"), b"x").unwrap();
    let e = read_bedlam_depth(&scene, "seq_exr", FrameSel::ALL, &o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("EXR"), "{e}");
    let _ = fs::remove_dir_all(&scene);
}

#[test]
fn prediction_folder_and_stack() {
    let d = tmp("pred");
    for i in 0..3 {
        write_npy_f32(&d.join(format!("frame_{i:04}.npy")), &[2, 3], &[i as f32; 6]).unwrap();
        write_npy_f32(&d.join(format!("conf_{i}.npy")), &[2, 3], &[0.0; 6]).unwrap();
    }
    let p = read_prediction(&d).unwrap();
    assert_eq!((p.t, p.h, p.w), (3, 2, 3));
    assert_eq!(p.frame(2)[0], 2.0);
    write_npy_f32(&d.join("stack.npy"), &[2, 1, 2], &[1.0, 2.0, 3.0, 4.0]).unwrap();
    let s = read_npy_stack(&d.join("stack.npy")).unwrap();
    assert_eq!((s.t, s.h, s.w), (2, 1, 2));
    write_npy_f32(&d.join("bad.npy"), &[2], &[1.0, 2.0]).unwrap();
    assert!(read_npy_stack(&d.join("bad.npy")).is_err());
    let _ = fs::remove_dir_all(&d);
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_huprior3r"))
}

#[test]
fn cli_depth_protocol_bonn_and_npy_stacks() {
    let root = tmp("cli-bonn");
    let gt = root.join("gt");
    let pred = root.join("pred");
    let seqs = ["balloon2", "crowd2", "crowd3", "person_tracking2", "synchronous"];
    for (k, s) in seqs.iter().enumerate() {
        write_tum_seq(&gt.join(format!("rgbd_bonn_{s}")), 142);
        // prediction at half resolution (2×2 → resized to 4×3): a constant times the frame index ramp
        let pd = pred.join(s);
        fs::create_dir_all(&pd).unwrap();
        for i in 0..110 {
            let v = (1000.0 + 100.0 * (i + 30) as f32) / 5000.0 * (k as f32 + 1.0);
            write_npy_f32(&pd.join(format!("frame_{i:04}.npy")), &[2, 2], &[v; 4]).unwrap();
        }
    }
    let json = root.join("d.json");
    let out = bin()
        .args([
            "eval",
            "depth",
            "--protocol",
            "monst3r-bonn",
            "--align",
            "median",
            "--json",
        ])
        .arg(&json)
        .arg("--pred")
        .arg(&pred)
        .arg("--gt")
        .arg(&gt)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| crowd3 |") && stdout.contains("average"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    for k in [
        "abs_rel",
        "sq_rel",
        "rmse",
        "log_rmse",
        "delta1",
        "delta2",
        "delta3",
        "scale",
        "shift",
        "valid_pixels",
    ] {
        assert!(v.get(k).is_some(), "missing key {k}");
    }
    // 5 sequences × 110 frames × 11 valid pixels (pixel (0,0) is missing)
    assert_eq!(v["valid_pixels"], 5 * 110 * 11);
    assert!(v["abs_rel"].as_f64().unwrap() < 0.01, "{v}");
    let s0 = v["sequences"][1]["scale"].as_f64().unwrap();
    assert!((s0 - 0.5).abs() < 0.01, "crowd2 prediction is 2× → scale ½: {s0}");
    // one fewer prediction frame → an error naming the sequence
    fs::remove_file(pred.join("crowd3/frame_0109.npy")).unwrap();
    let out = bin()
        .args(["eval", "depth", "--protocol", "monst3r-bonn", "--pred"])
        .arg(&pred)
        .arg("--gt")
        .arg(&gt)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("crowd3") && err.contains("109 frames but the ground truth 110"),
        "{err}"
    );
    // npy stacks
    write_npy_f32(&root.join("p.npy"), &[2, 1, 3], &[1.0, 2.0, 3.0, 1.0, 2.0, 3.0]).unwrap();
    write_npy_f32(&root.join("g.npy"), &[2, 1, 3], &[2.0, 4.0, 6.0, 2.0, 4.0, 0.0]).unwrap();
    let json2 = root.join("s.json");
    let out = bin()
        .args(["eval", "depth", "--align", "lstsq", "--max-depth", "70", "--pred-npy"])
        .arg(root.join("p.npy"))
        .arg("--gt-npy")
        .arg(root.join("g.npy"))
        .arg("--json")
        .arg(&json2)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json2).unwrap()).unwrap();
    assert_eq!(v["valid_pixels"], 5);
    assert!((v["scale"].as_f64().unwrap() - 2.0).abs() < 1e-9);
    assert!(v["abs_rel"].as_f64().unwrap() < 1e-9);
    // ground truth with no valid pixel
    write_npy_f32(&root.join("z.npy"), &[2, 1, 3], &[0.0; 6]).unwrap();
    let out = bin()
        .args(["eval", "depth", "--pred-npy"])
        .arg(root.join("p.npy"))
        .arg("--gt-npy")
        .arg(root.join("z.npy"))
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no valid pixel"));
    let _ = fs::remove_dir_all(&root);
}

#[test]
fn cli_pose_json_plot_and_errors() {
    let root = tmp("cli-pose");
    let mut gt = String::new();
    let mut est = String::new();
    let mut est_short = String::new();
    for i in 0..40 {
        let a = i as f64 * 0.1;
        let (x, y, z) = (a.cos(), 0.2 * a, a.sin());
        gt.push_str(&format!("{} {x} {y} {z} 0 0 0 1\n", 1000.0 + i as f64 * 0.033));
        // est = gt scaled by 0.5, at frame-index stamps
        est.push_str(&format!("{i} {} {} {} 0 0 0 1\n", 0.5 * x, 0.5 * y, 0.5 * z));
        if i < 39 {
            est_short.push_str(&format!("{i} {} {} {} 0 0 0 1\n", 0.5 * x, 0.5 * y, 0.5 * z));
        }
    }
    fs::write(root.join("gt.txt"), gt).unwrap();
    fs::write(root.join("est.txt"), est).unwrap();
    fs::write(root.join("short.txt"), est_short).unwrap();
    let json = root.join("p.json");
    let svg = root.join("p.svg");
    let out = bin()
        .args(["eval", "pose", "--no-timestamps", "--est"])
        .arg(root.join("est.txt"))
        .arg("--gt")
        .arg(root.join("gt.txt"))
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    for k in ["ate", "rte", "rre"] {
        for s in ["rmse", "mean", "median", "max"] {
            assert!(v[k][s].is_number(), "{k}.{s}");
        }
    }
    assert!((v["scale"].as_f64().unwrap() - 2.0).abs() < 1e-9);
    assert!(v["ate"]["rmse"].as_f64().unwrap() < 1e-9);
    assert!(fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    // with timestamps the frame-index stamps do not associate with the mocap clock
    let out = bin()
        .args(["eval", "pose", "--est"])
        .arg(root.join("est.txt"))
        .arg("--gt")
        .arg(root.join("gt.txt"))
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no matching timestamps"));
    // different lengths without timestamps
    let out = bin()
        .args(["eval", "pose", "--no-timestamps", "--est"])
        .arg(root.join("short.txt"))
        .arg("--gt")
        .arg(root.join("gt.txt"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("same length"), "{err}");
    let _ = fs::remove_dir_all(&root);
}
