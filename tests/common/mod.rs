//! Helpers shared by the tests: fixture paths, the golden files' NCHW images, scratch folders,
//! synthetic frame folders, the tiny model's `reconstruct` run, the relative error used against
//! references, and the one test device.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::MutexGuard;

use huprior3r_core::HostTensor;
use huprior3r_engine::{Device, DeviceOptions};

/// The process-wide test device and the lock that serialises GPU work between test threads (hold
/// the guard while using the device). Opened with [`test_device_options`]; no adapter = panic
/// with the install hint, so GPU tests fail rather than skip.
pub fn test_device() -> (MutexGuard<'static, ()>, Device) {
    huprior3r_engine::ops::cases::test_device()
}

/// The options the test device is opened with (`HUPRIOR3R_ADAPTER`, `HUPRIOR3R_TUNING`), for tests
/// that open a device of their own, e.g. with a lowered binding limit.
pub fn test_device_options() -> DeviceOptions {
    huprior3r_engine::ops::cases::test_device_options().expect("HUPRIOR3R_ADAPTER / HUPRIOR3R_TUNING")
}

/// `tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// The tiny DUSt3R (linear head) the CLI tests reconstruct with.
pub fn tiny_linear_model() -> PathBuf {
    fixture("dust3r_tiny_linear")
}

/// `huprior3r reconstruct --model <the tiny model> --frames frames -o out`; callers add the rest.
pub fn reconstruct_command(frames: &Path, out: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_huprior3r"));
    c.arg("reconstruct")
        .arg("--model")
        .arg(tiny_linear_model())
        .arg("--frames")
        .arg(frames)
        .arg("-o")
        .arg(out);
    c
}

/// `huprior3r reconstruct` of `frames` into `out` with the tiny model, the complete graph, 5 Adam
/// iterations and no progress bars, then `extra`.
pub fn run_reconstruct(frames: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    reconstruct_command(frames, out)
        .args(["--graph", "complete", "--align-iters", "5", "--quiet"])
        .args(extra)
        .output()
        .unwrap()
}

/// A reconstruction folder's `summary.json`.
pub fn summary_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The files of a reconstruction folder (not the cache, not summary.json, whose timings differ
/// run to run), by name, with their bytes.
pub fn result_files(out: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n != "summary.json")
        .map(|n| {
            let b = std::fs::read(out.join(&n)).unwrap();
            (n, b)
        })
        .collect()
}

/// A minimal NPY v1.0 reader, independent of the library's writer: (descr, fortran_order, shape,
/// data read as little-endian f32).
pub fn read_npy(path: &Path) -> (String, bool, Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!((10 + hlen) % 64, 0, "data must start 64-byte aligned");
    let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(header.ends_with('\n'));
    let field = |key: &str| {
        let start = header.find(&format!("'{key}': ")).unwrap() + key.len() + 4;
        &header[start..]
    };
    let descr = field("descr")[1..].split('\'').next().unwrap().to_string();
    let fortran = field("fortran_order").starts_with("True");
    let shape_str = &field("shape")[1..];
    let shape_str = &shape_str[..shape_str.find(')').unwrap()];
    let shape: Vec<usize> = shape_str
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let data: Vec<f32> = b[10 + hlen..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (descr, fortran, shape, data)
}

/// A golden image `[1, 3, H, W]` (NCHW) → the engine's `[H, W, 3]`.
pub fn nchw_to_hwc(t: &HostTensor) -> HostTensor {
    let (h, w) = (t.shape[2], t.shape[3]);
    let mut d = vec![0f32; h * w * 3];
    for c in 0..3 {
        for i in 0..h * w {
            d[i * 3 + c] = t.data[c * h * w + i];
        }
    }
    HostTensor::new(&[h, w, 3], d).unwrap()
}

/// A fresh empty folder `$TMP/huprior3r-<test>-<pid>-<name>`.
pub fn scratch(test: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("huprior3r-{test}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `n` seeded noisy gradient frames `frame{k}.png` of `size` (w, h) in `dir`.
pub fn write_frames(dir: &Path, n: usize, size: (u32, u32)) {
    let mut rng = huprior3r_core::Rng::new(31);
    for k in 0..n {
        let img = image::RgbImage::from_fn(size.0, size.1, |x, y| {
            let t = rng.range(0.0, 30.0) as u8;
            image::Rgb([(x * 3 + k as u32 * 5) as u8 ^ t, (y * 4) as u8, (x + 2 * y) as u8])
        });
        img.save(dir.join(format!("frame{k}.png"))).unwrap();
    }
}

/// `(max |got − want|, max |want|)`, the two sides of the "within k × max|ref|" checks.
pub fn max_err_and_ref(got: &[f32], want: &[f32]) -> (f32, f32) {
    assert_eq!(got.len(), want.len(), "compared tensors differ in length");
    let max_ref = want.iter().fold(0f32, |m, x| m.max(x.abs()));
    let max_err = got.iter().zip(want).fold(0f32, |m, (x, y)| m.max((x - y).abs()));
    (max_err, max_ref)
}

/// `cmd` spawned with the `HUPRIOR3R_PAUSE_AT` hook at `point`, returned once it is paused there
/// (it has created `marker`); panics if it exits first or takes over two minutes.
pub fn spawn_paused(mut cmd: std::process::Command, point: &str, marker: &Path) -> std::process::Child {
    let _ = std::fs::remove_file(marker);
    let mut child = cmd
        .env("HUPRIOR3R_PAUSE_AT", point)
        .env("HUPRIOR3R_PAUSE_FILE", marker)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while !marker.exists() {
        if let Some(s) = child.try_wait().unwrap() {
            panic!("the child exited ({s}) before reaching `{point}`");
        }
        assert!(
            t.elapsed() < std::time::Duration::from_secs(120),
            "`{point}` not reached"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child
}
