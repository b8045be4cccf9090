//! `huprior3r pair` end to end: PNG files in, `pair.safetensors` + `.npy` + previews out, compared
//! with the official forward's golden outputs; bad inputs exit non-zero and write nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

use huprior3r_engine::ops::cases::compare;
use huprior3r_model::weights::{SafetensorsFile, WeightSource};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dust3r_tiny_linear")
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-pair-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn pair(args: &[&str], out: &Path) -> std::process::Output {
    let f = fixture();
    let mut c = Command::new(env!("CARGO_BIN_EXE_huprior3r"));
    c.arg("pair").arg("--model").arg(&f);
    for a in args {
        c.arg(a.replace("{F}", &f.display().to_string()));
    }
    c.arg("-o").arg(out).output().unwrap()
}

#[test]
fn pair_from_png_files_matches_the_golden_outputs() {
    let out = out_dir("golden");
    let r = pair(&["{F}/imgA.png", "{F}/imgB.png", "--dump-intermediates"], &out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let got = SafetensorsFile::open(&out.join("pair.safetensors")).unwrap();
    let gold = SafetensorsFile::open(&fixture().join("outputs.safetensors")).unwrap();
    let names = [
        ("view1.pts3d", vec![48, 64, 3]),
        ("view1.conf", vec![48, 64]),
        ("view2.pts3d_in_other_view", vec![48, 64, 3]),
        ("view2.conf", vec![48, 64]),
        ("view1.enc.out", vec![12, 128]),
        ("view2.dec.block1", vec![12, 96]),
        ("view1.head.raw", vec![4, 48, 64]),
    ];
    for (n, shape) in names {
        let r = compare(n, &got.get(n, &shape).unwrap(), &gold.get(n, &shape).unwrap());
        assert!(r.max_rel() <= 1e-4, "{n}: {:.3e}", r.max_rel());
    }
    for f in [
        "view1.pts3d.npy",
        "view2.conf.npy",
        "view1_depth.png",
        "view2_conf.png",
        "view1.dec.block0.npy",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let npy = std::fs::read(out.join("view1.pts3d.npy")).unwrap();
    assert!(String::from_utf8_lossy(&npy[..128]).contains("'shape': (48, 64, 3)"));
}

#[test]
fn bad_inputs_exit_non_zero_and_write_nothing() {
    for (name, args) in [
        ("not-an-image", vec!["{F}/config.json", "{F}/imgB.png"]),
        ("missing", vec!["{F}/imgA.png", "{F}/nope.png"]),
        ("bad-dtype", vec!["{F}/imgA.png", "{F}/imgB.png", "--dtype", "f8"]),
    ] {
        let out = out_dir(name);
        let r = pair(&args, &out);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{name}: succeeded");
        assert!(err.contains("error:"), "{name}: {err}");
        assert!(!out.exists(), "{name}: wrote {}", out.display());
    }
}
