//! Plain DUSt3R pairs from real files that need resizing (a 320×240 JPEG pair and a 200×150 PNG pair
//! shrunk to 64×48, a 48×36 JPEG pair enlarged) through `huprior3r pair` with the official tiny
//! checkpoint, against tools/reference/make_e2e.py (Pillow decode + load_images, the PyTorch reference
//! network in float64): the network input bit-identical, every output within 1e-4 × max.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{fixture, max_err_and_ref, scratch};

use huprior3r::preprocess::load_image;
use huprior3r_model::weights::{SafetensorsFile, WeightSource};

const CASES: [(&str, &str); 3] = [("jpeg_320x240", "jpg"), ("png_200x150", "png"), ("jpeg_48x36", "jpg")];

fn dir(case: &str) -> PathBuf {
    fixture("e2e_pairs").join(case)
}

#[test]
fn network_inputs_are_bit_identical_to_pillow_load_images() {
    for (case, ext) in CASES {
        let exp = SafetensorsFile::open(&dir(case).join("expected.safetensors")).unwrap();
        for tag in ["a", "b"] {
            let pre = load_image(&dir(case).join(format!("{tag}.{ext}")), 64).unwrap();
            let want = exp.get(&format!("inputs.{tag}.img"), &[48, 64, 3]).unwrap();
            let bad = pre
                .tensor
                .data
                .iter()
                .zip(&want.data)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(
                bad, 0,
                "{case}/{tag}: {bad} input values differ from Pillow's load_images"
            );
        }
    }
}

#[test]
fn pairs_match_the_reference_end_to_end() {
    for (case, ext) in CASES {
        let scratch_dir = scratch("e2e-pairs", case);
        let out = scratch_dir.join("out");
        let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
            .arg("pair")
            .arg("--model")
            .arg(fixture("dust3r_tiny_linear"))
            .args([dir(case).join(format!("a.{ext}")), dir(case).join(format!("b.{ext}"))])
            .args(["--image-size", "64", "-o"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            r.status.success(),
            "{case}: pair failed: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let got = SafetensorsFile::open(&out.join("pair.safetensors")).unwrap();
        let exp = SafetensorsFile::open(&dir(case).join("expected.safetensors")).unwrap();
        for (name, shape) in [
            ("view1.pts3d", vec![48, 64, 3]),
            ("view1.conf", vec![48, 64]),
            ("view2.pts3d_in_other_view", vec![48, 64, 3]),
            ("view2.conf", vec![48, 64]),
        ] {
            let (a, e) = (got.get(name, &shape).unwrap(), exp.get(name, &shape).unwrap());
            let (err, max_ref) = max_err_and_ref(&a.data, &e.data);
            println!("{case} {name}: {:.2e} of max", err / max_ref);
            assert!(
                err <= 1e-4 * max_ref,
                "{case} {name}: max error {err:e} > 1e-4 × {max_ref:e}"
            );
        }
        let _ = std::fs::remove_dir_all(&scratch_dir);
    }
}
