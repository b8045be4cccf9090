//! End to end on real files: a JPEG with EXIF rotation (192×144 displayed) and a PNG (200×150), their
//! mono/SMPL depths at original resolution, through `huprior3r pair` with priors and `--refine on`,
//! against tools/reference/make_e2e.py (Pillow decode + resize, RANSAC/normalisation in numpy, cv2
//! resize of the priors, the PyTorch reference network in float64, the refinement geometry from the
//! spec). Each preprocessing stage must be bit-identical; every network output within 1e-4 × max.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{fixture, max_err_and_ref, scratch};

use huprior3r::preprocess::{crop_resize_normalised, decode_image, load_image};
use huprior3r::prior_job::{prepare_view, PriorOptions, ViewPriorFiles};
use huprior3r::HostTensor;
use huprior3r_geometry::prior::crop_priors;
use huprior3r_model::weights::{SafetensorsFile, WeightSource};
use serde_json::Value;

const SIZE: usize = 64;

fn case_dir() -> PathBuf {
    fixture("e2e_refine")
}

fn expected() -> SafetensorsFile {
    SafetensorsFile::open(&case_dir().join("expected.safetensors")).unwrap()
}

fn meta() -> Value {
    serde_json::from_str(&std::fs::read_to_string(case_dir().join("case.json")).unwrap()).unwrap()
}

fn image_file(v: usize) -> PathBuf {
    case_dir().join(if v == 1 { "view1.jpg" } else { "view2.png" })
}

fn focal(v: usize) -> f64 {
    meta()["focals"][v - 1].as_f64().unwrap()
}

fn ints(v: &Value) -> [usize; 4] {
    let a: Vec<usize> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    [a[0], a[1], a[2], a[3]]
}

fn assert_bits(name: &str, got: &HostTensor, want: &HostTensor) {
    assert_eq!(got.shape, want.shape, "{name}: shape");
    let diff: Vec<usize> = (0..got.data.len())
        .filter(|&i| got.data[i].to_bits() != want.data[i].to_bits())
        .collect();
    if let Some(&i) = diff.first() {
        let worst = diff
            .iter()
            .map(|&j| (got.data[j] - want.data[j]).abs())
            .fold(0f32, f32::max);
        panic!(
            "{name}: {} of {} values differ from the reference pipeline (largest by {worst:e}); first at {i}: {} vs {}",
            diff.len(),
            got.data.len(),
            got.data[i],
            want.data[i]
        );
    }
}

fn view_prior(v: usize, original: (usize, usize)) -> huprior3r::prior_job::ViewPrior {
    let files = ViewPriorFiles {
        mono: case_dir().join(format!("mono{v}.npy")),
        smpl: Some(case_dir().join(format!("smpl{v}.npy"))),
        focal: Some(focal(v)),
    };
    let opts = PriorOptions {
        depth_scale: None,
        resize_priors: false,
        ransac: Default::default(),
    };
    prepare_view(&files, original, SIZE, &opts).unwrap()
}

#[test]
fn network_inputs_are_bit_identical_to_the_reference_pipeline() {
    let exp = expected();
    for v in 1..=2 {
        let pre = load_image(&image_file(v), SIZE).unwrap();
        let want = exp.get(&format!("inputs.view{v}.img"), &[48, 64, 3]).unwrap();
        assert_bits(&format!("view{v} image"), &pre.tensor, &want);
        let vp = view_prior(v, pre.original);
        for (k, got) in [("pts_mono", &vp.pts_mono_net), ("pts_smpl", &vp.pts_smpl_net)] {
            let want = exp.get(&format!("inputs.view{v}.{k}"), &[48, 64, 3]).unwrap();
            assert_bits(&format!("view{v} {k}"), got, &want);
        }
    }
}

#[test]
fn refinement_crop_inputs_are_bit_identical_to_the_reference_pipeline() {
    let exp = expected();
    let m = meta();
    for v in 1..=2 {
        let rgb = decode_image(&image_file(v)).unwrap();
        let original = (rgb.width() as usize, rgb.height() as usize);
        let box_orig = ints(&m[format!("view{v}")]["box_orig"]);
        let img = crop_resize_normalised(&rgb, box_orig, (64, 48)).unwrap();
        let want = exp.get(&format!("inputs.crop.view{v}.img"), &[48, 64, 3]).unwrap();
        assert_bits(&format!("view{v} crop image"), &img, &want);
        let vp = view_prior(v, original);
        let (cm, cs) = crop_priors(&vp.aligned, &vp.d_smpl, focal(v), box_orig, (64, 48)).unwrap();
        for (k, got) in [("pts_mono", &cm), ("pts_smpl", &cs)] {
            let want = exp.get(&format!("inputs.crop.view{v}.{k}"), &[48, 64, 3]).unwrap();
            assert_bits(&format!("view{v} crop {k}"), got, &want);
        }
    }
}

#[test]
fn pair_with_priors_and_refinement_matches_the_reference_end_to_end() {
    let dir = scratch("e2e-refine", "pair");
    let out = dir.join("out");
    let d = case_dir();
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .arg("pair")
        .arg("--model")
        .arg(fixture("huprior3r_tiny_ffm_refine"))
        .args([image_file(1), image_file(2)])
        .arg("--mono-depth")
        .args([d.join("mono1.npy"), d.join("mono2.npy")])
        .arg("--smpl-depth")
        .args([d.join("smpl1.npy"), d.join("smpl2.npy")])
        .arg("--focal")
        .args([focal(1).to_string(), focal(2).to_string()])
        .args(["--refine", "on", "--image-size", "64", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        r.status.success(),
        "pair failed: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    let got = SafetensorsFile::open(&out.join("pair.safetensors")).unwrap();
    let exp = expected();
    let m = meta();
    for v in 1..=2 {
        for key in ["box_net", "box_orig"] {
            let b = got.get(&format!("refine.view{v}.{key}"), &[4]).unwrap();
            let b: Vec<usize> = b.data.iter().map(|&x| x as usize).collect();
            assert_eq!(b, ints(&m[format!("view{v}")][key]).to_vec(), "view{v} {key}");
        }
    }
    let names = [
        ("view1.pts3d", vec![48, 64, 3]),
        ("view1.conf", vec![48, 64]),
        ("view2.pts3d_in_other_view", vec![48, 64, 3]),
        ("view2.conf", vec![48, 64]),
        ("refine.view1.pts3d_crop", vec![48, 64, 3]),
        ("refine.view1.conf_crop", vec![48, 64]),
        ("refine.view2.pts3d_in_other_view_crop", vec![48, 64, 3]),
        ("refine.view2.conf_crop", vec![48, 64]),
        ("view1.pts3d_pasted", vec![48, 64, 3]),
        ("view1.conf_pasted", vec![48, 64]),
        ("view2.pts3d_in_other_view_pasted", vec![48, 64, 3]),
        ("view2.conf_pasted", vec![48, 64]),
    ];
    let mut report = Vec::new();
    for (name, shape) in names {
        let a = got.get(name, &shape).unwrap();
        let e = exp.get(name, &shape).unwrap();
        let (max_err, max_ref) = max_err_and_ref(&a.data, &e.data);
        let rel = max_err / max_ref;
        report.push(format!("{name}: {rel:.2e}"));
        assert!(a.data.iter().all(|x| x.is_finite()), "{name}: non-finite output");
        assert!(
            rel <= 1e-4,
            "{name}: max error {max_err:e} is {rel:.2e} of max|ref| {max_ref:e} (> 1e-4)"
        );
    }
    println!("{}", report.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}
