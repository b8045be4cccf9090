//! `huprior3r pair` with depth priors and `huprior3r prior`: the files → hybrid prior → network
//! path, against the library computed step by step, and the bad inputs of the prior flags.

use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r::outputs::write_npy;
use huprior3r::preprocess::load_image;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_engine::ops::cases::test_device;
use huprior3r_geometry::prior::{hybrid_prior, resize_points_to_network, RansacParams};
use huprior3r_model::weights::{SafetensorsFile, WeightSource};
use huprior3r_model::{LoadOptions, Network, PairPriors};

fn fixture(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(case)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-prior-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two 64×48 images, mono depths (a tilted plane) and SMPL depths (an ellipse body at S·mono + B).
fn scene(dir: &Path, smpl_hw: (usize, usize)) -> [PathBuf; 6] {
    let mut rng = Rng::new(3);
    let mut paths = Vec::new();
    for v in 0..2 {
        let img = image::RgbImage::from_fn(64, 48, |_, _| {
            image::Rgb([
                rng.range(0.0, 255.0) as u8,
                rng.range(0.0, 255.0) as u8,
                rng.range(0.0, 255.0) as u8,
            ])
        });
        let p = dir.join(format!("img{v}.png"));
        img.save(&p).unwrap();
        paths.push(p);
    }
    for v in 0..2 {
        let mono = HostTensor::new(
            &[48, 64],
            (0..48 * 64)
                .map(|i| 1.0 + (i % 64) as f32 * 0.01 + v as f32 * 0.1)
                .collect(),
        )
        .unwrap();
        let p = dir.join(format!("mono{v}.npy"));
        write_npy(&p, &mono).unwrap();
        paths.push(p);
    }
    for v in 0..2 {
        let (h, w) = smpl_hw;
        let d: Vec<f32> = (0..h * w)
            .map(|i| {
                let (y, x) = ((i / w) as f32 / h as f32 - 0.5, (i % w) as f32 / w as f32 - 0.5);
                if x * x / 0.04 + y * y / 0.16 < 1.0 {
                    1.5 * (1.0 + (i % w) as f32 * 0.01 + v as f32 * 0.1) + 0.2
                } else {
                    0.0
                }
            })
            .collect();
        let p = dir.join(format!("smpl{v}.npy"));
        write_npy(&p, &HostTensor::new(&[h, w], d).unwrap()).unwrap();
        paths.push(p);
    }
    paths.try_into().unwrap()
}

fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_huprior3r"));
    for a in args {
        c.arg(a);
    }
    c.output().unwrap()
}

#[test]
fn pair_with_priors_equals_the_library_step_by_step() {
    let dir = scratch("pair");
    let [i0, i1, m0, m1, s0, s1] = scene(&dir, (48, 64));
    let out = dir.join("out");
    let model = fixture("huprior3r_tiny_ffm");
    let r = run(&[
        &"pair",
        &"--model",
        &model,
        &i0,
        &i1,
        &"--mono-depth",
        &m0,
        &m1,
        &"--smpl-depth",
        &s0,
        &s1,
        &"--focal",
        &"60",
        &"70",
        &"-o",
        &out,
    ]);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        stdout.contains("view1 prior: S=1.5") && stdout.contains("B=0.2"),
        "{stdout}"
    );
    // The same through the library.
    let (_g, device) = test_device();
    let m = Network::load(&device, &model, LoadOptions::default()).unwrap();
    let load = |p: &Path| {
        let f = std::fs::read(p).unwrap();
        let n = u16::from_le_bytes([f[8], f[9]]) as usize;
        HostTensor::new(&[48, 64], bytemuck::pod_collect_to_vec(&f[10 + n..])).unwrap()
    };
    let mut maps = Vec::new();
    for (md, sd, f) in [(&m0, &s0, 60.0), (&m1, &s1, 70.0)] {
        let hp = hybrid_prior(&load(md), &load(sd), f, &RansacParams::default()).unwrap();
        assert!(
            (hp.fit.s - 1.5).abs() < 1e-4 && (hp.fit.b - 0.2).abs() < 1e-4,
            "{:?}",
            hp.fit
        );
        maps.push((
            resize_points_to_network(&hp.pts_mono, 64).unwrap(),
            resize_points_to_network(&hp.pts_smpl, 64).unwrap(),
        ));
    }
    let priors = PairPriors {
        pts_mono: [maps[0].0.clone(), maps[1].0.clone()],
        pts_smpl: [maps[0].1.clone(), maps[1].1.clone()],
    };
    let (a, b) = (load_image(&i0, 64).unwrap(), load_image(&i1, 64).unwrap());
    let want = m.pair_with_priors(&a.tensor, &b.tensor, Some(&priors), false).unwrap();
    let got = SafetensorsFile::open(&out.join("pair.safetensors")).unwrap();
    assert_eq!(got.get("view1.pts3d", &[48, 64, 3]).unwrap().data, want.pts3d.data);
    assert_eq!(got.get("view2.conf", &[48, 64]).unwrap().data, want.conf2.data);
}

#[test]
fn prior_flags_reject_bad_inputs_and_document_the_rest() {
    let dir = scratch("bad");
    let [i0, i1, m0, m1, _, _] = scene(&dir, (48, 64));
    let [_, _, _, _, s0, s1] = scene(&scratch("bad-smpl"), (24, 32));
    let model = fixture("huprior3r_tiny_ffm");
    let out = dir.join("out");
    let fail = |args: &[&dyn AsRef<std::ffi::OsStr>], want: &[&str]| {
        let r = run(args);
        let e = String::from_utf8_lossy(&r.stderr).to_string();
        assert!(!r.status.success(), "succeeded: {e}");
        for w in want {
            assert!(e.contains(w), "`{w}` not in: {e}");
        }
        assert!(!out.exists());
    };
    // A SMPL depth of another size than its image.
    fail(
        &[
            &"pair",
            &"--model",
            &model,
            &i0,
            &i1,
            &"--mono-depth",
            &m0,
            &m1,
            &"--smpl-depth",
            &s0,
            &s1,
            &"-o",
            &out,
        ],
        &["smpl0.npy", "32×24", "64×48", "--resize-priors"],
    );
    // …accepted with --resize-priors.
    let r = run(&[
        &"pair",
        &"--model",
        &model,
        &i0,
        &i1,
        &"--mono-depth",
        &m0,
        &m1,
        &"--smpl-depth",
        &s0,
        &s1,
        &"--resize-priors",
        &"-o",
        &out,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    std::fs::remove_dir_all(&out).unwrap();
    // Focal ≤ 0.
    fail(
        &[
            &"pair",
            &"--model",
            &model,
            &i0,
            &i1,
            &"--mono-depth",
            &m0,
            &m1,
            &"--focal",
            &"0",
            &"60",
            &"-o",
            &out,
        ],
        &["focal"],
    );
    // A HuPrior3R model without priors.
    fail(
        &[&"pair", &"--model", &model, &i0, &i1, &"-o", &out],
        &["needs its priors"],
    );
    // No body in the SMPL depth: the documented fallback (S = 1, B = 0), not an error.
    let empty = dir.join("empty.npy");
    write_npy(&empty, &HostTensor::zeros(&[48, 64])).unwrap();
    let r = run(&[
        &"prior",
        &"--image",
        &i0,
        &"--mono-depth",
        &m0,
        &"--smpl-depth",
        &empty,
        &"--image-size",
        &"64",
        &"-o",
        &out,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("prior.json")).unwrap()).unwrap();
    assert_eq!(rep["fallback"], "no_prior");
    assert_eq!(rep["S"], 1.0);
    assert_eq!(rep["focal_defaulted"], true);
    for f in [
        "aligned_depth.npy",
        "pts_mono.npy",
        "pts_smpl.npy",
        "pts_mono_net.npy",
        "pts_smpl_net.npy",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}
