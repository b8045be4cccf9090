//! The bad-input suite: one table of hostile or broken inputs and flags, each run as the real
//! command line. Every case states its exit code and the message fragments its stderr must hold
//! (the file, flag or frame at fault), and that the output folder is as before: absent when it
//! was absent, byte for byte the same when it held an earlier run. No case may panic, die of a
//! signal, run past its time bound or leave partial output. The cache-damage cases succeed,
//! recompute the damaged pairs and say so.
//!
//! Inputs are tiny (64×48 frames, the tiny fixture models), and the cases whose memory a bad
//! header would blow up run under a 1 GiB address-space limit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use huprior3r::outputs::write_npy;
use huprior3r_core::HostTensor;
mod common;
use common::{fixture, scratch, write_frames};

/// What the output folder must look like after the case.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Out {
    /// It did not exist and must still not exist.
    Absent,
    /// It holds a finished earlier run (a copy per case) that must be unchanged, byte for byte.
    Previous,
    /// The run succeeds (cache damage): the pairs named are recomputed, none read damaged, and
    /// the results are the undamaged run's.
    Recomputed { damaged: u64, stale: u64 },
    /// The run succeeds on other inputs over an earlier run's cache: `stale` pairs are
    /// recomputed, none taken from the old inputs.
    Rekeyed { stale: u64, pairs: u64 },
}

struct Case {
    name: &'static str,
    args: Vec<String>,
    exit: i32,
    msg: Vec<&'static str>,
    out: Out,
    /// Run under a 1 GiB address-space limit (the case must fail before allocating).
    mem_capped: bool,
    /// Prepare the case's output folder (after the `Previous` copy).
    prepare: Option<fn(&Path)>,
}

/// The shared inputs, made once.
struct Fx {
    dir: PathBuf,
    /// A finished reconstruction (dust3r_tiny_linear, 3 frames, complete graph).
    previous: PathBuf,
    /// A finished prior reconstruction (huprior3r_tiny_ffm, 3 frames).
    previous_prior: PathBuf,
}

const FRAMES: usize = 3;

fn p(fx: &Fx, rel: &str) -> String {
    fx.dir.join(rel).display().to_string()
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_huprior3r"));
    // the tuner would measure kernels on each new shape; the cases do not time anything
    c.env("HUPRIOR3R_NO_AUTOTUNE", "1");
    c
}

fn npy(path: &Path, shape: &[usize], f: impl Fn(usize) -> f32) {
    let n: usize = shape.iter().product();
    write_npy(path, &HostTensor::new(shape, (0..n).map(f).collect()).unwrap()).unwrap();
}

/// A PNG whose IHDR declares `w × h` (8-bit RGB) and whose IDAT is empty: 65 bytes.
fn png_header_only(w: u32, h: u32, depth: u8, colour: u8) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut c = kind.to_vec();
        c.extend_from_slice(data);
        out.extend_from_slice(&c);
        out.extend_from_slice(&crc32(&c).to_be_bytes());
    }
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[depth, colour, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(&mut out, b"IEND", &[]);
    out
}

fn crc32(b: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &x in b {
        c ^= x as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A real small JPEG whose SOF0 is patched to declare `w × h`.
fn jpeg_declaring(w: u16, h: u16) -> Vec<u8> {
    let img = image::RgbImage::from_fn(16, 16, |x, y| image::Rgb([(x * 16) as u8, (y * 16) as u8, 90]));
    let mut b = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut b, 50)
        .encode_image(&img)
        .unwrap();
    let i = b.windows(2).position(|m| m == [0xFF, 0xC0]).expect("baseline SOF0");
    b[i + 5..i + 7].copy_from_slice(&h.to_be_bytes());
    b[i + 7..i + 9].copy_from_slice(&w.to_be_bytes());
    b
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}

/// Every file under `dir` (relative path → bytes); `None` when `dir` does not exist.
fn snapshot(dir: &Path) -> Option<BTreeMap<String, Vec<u8>>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let e = e.unwrap();
            let rel = e.path().strip_prefix(root).unwrap().display().to_string();
            if e.file_type().unwrap().is_dir() {
                out.insert(format!("{rel}/"), Vec::new());
                walk(root, &e.path(), out);
            } else {
                out.insert(rel, std::fs::read(e.path()).unwrap());
            }
        }
    }
    if !dir.exists() {
        return None;
    }
    let mut m = BTreeMap::new();
    walk(dir, dir, &mut m);
    Some(m)
}

fn reconstruct_args(model: &str, frames: &str, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = ["reconstruct", "--model", model, "--frames", frames]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if !extra.contains(&"--graph") {
        v.extend(["--graph", "complete"].map(String::from));
    }
    v.extend(["--align-iters", "3", "--quiet"].map(String::from));
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

fn fixtures() -> &'static Fx {
    static FX: OnceLock<Fx> = OnceLock::new();
    FX.get_or_init(|| {
        let dir = scratch("bad-inputs", "fx");
        let d = |r: &str| {
            let p = dir.join(r);
            std::fs::create_dir_all(&p).unwrap();
            p
        };
        // Frames and their priors.
        write_frames(&d("frames"), FRAMES, (64, 48));
        let (mono, smpl) = (d("mono"), d("smpl"));
        let mut focals = serde_json::Map::new();
        for k in 0..FRAMES {
            npy(&mono.join(format!("frame{k}.npy")), &[48, 64], |i| {
                1.0 + (i % 64) as f32 * 0.01
            });
            npy(&smpl.join(format!("frame{k}.npy")), &[48, 64], |i| {
                let (x, y) = (i % 64, i / 64);
                if (24..40).contains(&x) && (10..40).contains(&y) {
                    1.6 + x as f32 * 0.015
                } else {
                    0.0
                }
            });
            focals.insert(format!("frame{k}"), serde_json::json!(60.0));
        }
        std::fs::write(dir.join("focals.json"), serde_json::Value::Object(focals).to_string()).unwrap();
        // Bad focals files.
        std::fs::write(dir.join("focals_array.json"), "[60, 60, 60]").unwrap();
        std::fs::write(
            dir.join("focals_string.json"),
            r#"{"frame0": "60", "frame1": 60, "frame2": 60}"#,
        )
        .unwrap();
        std::fs::write(dir.join("focals_missing.json"), r#"{"frame0": 60, "frame2": 60}"#).unwrap();
        std::fs::write(
            dir.join("focals_negative.json"),
            r#"{"frame0": 60, "frame1": -5, "frame2": 60}"#,
        )
        .unwrap();
        std::fs::write(dir.join("focals_broken.json"), r#"{"frame0": 60, "#).unwrap();
        std::fs::write(dir.join("focals_huge.json"), vec![b' '; (16 << 20) + 10]).unwrap();
        // Bad mono-depth folders (all of frame1's values unusable, or the wrong shape / format).
        for (name, f) in [
            ("mono_nan", f32::NAN),
            ("mono_zero", 0.0),
            ("mono_negative", -2.0),
            ("mono_inf", f32::INFINITY),
        ] {
            let m = d(name);
            for k in 0..FRAMES {
                let v = if k == 1 { f } else { 1.5 };
                npy(&m.join(format!("frame{k}.npy")), &[48, 64], |_| v);
            }
        }
        let m = d("mono_shape");
        for k in 0..FRAMES {
            npy(&m.join(format!("frame{k}.npy")), &[24, 32], |_| 1.5);
        }
        let m = d("mono_garbage");
        for k in 0..FRAMES {
            std::fs::write(m.join(format!("frame{k}.npy")), b"\x93NUMPY\x01\x00\xff\xffgarbage").unwrap();
        }
        let m = d("mono_png");
        for k in 0..FRAMES {
            image::ImageBuffer::<image::Luma<u16>, _>::from_fn(64, 48, |x, _| image::Luma([1000 + x as u16]))
                .save(m.join(format!("frame{k}.png")))
                .unwrap();
        }
        let m = d("mono_huge_png");
        for k in 0..FRAMES {
            std::fs::write(
                m.join(format!("frame{k}.png")),
                png_header_only(100_000, 100_000, 16, 0),
            )
            .unwrap();
        }
        let m = d("mono_partial");
        npy(&m.join("frame0.npy"), &[48, 64], |_| 1.5);
        npy(&m.join("frame2.npy"), &[48, 64], |_| 1.5);
        // Bad images.
        std::fs::write(dir.join("huge.png"), png_header_only(100_000, 100_000, 8, 2)).unwrap();
        std::fs::write(dir.join("huge.jpg"), jpeg_declaring(65_000, 65_000)).unwrap();
        std::fs::write(dir.join("empty.png"), b"").unwrap();
        std::fs::write(dir.join("text.png"), b"this is not an image at all").unwrap();
        std::fs::write(dir.join("gif.png"), b"GIF89a\x01\x00\x01\x00\x00\x00\x00;").unwrap();
        let good = std::fs::read(dir.join("frames/frame0.png")).unwrap();
        std::fs::write(dir.join("truncated.png"), &good[..good.len() / 2]).unwrap();
        let jpg = jpeg_declaring(16, 16);
        std::fs::write(dir.join("truncated.jpg"), &jpg[..jpg.len() - 40]).unwrap();
        image::RgbImage::new(256, 2).save(dir.join("sliver.png")).unwrap();
        std::fs::write(dir.join("zero_width.png"), png_header_only(0, 48, 8, 2)).unwrap();
        // Frame folders.
        d("frames_empty");
        write_frames(&d("frames_one"), 1, (64, 48));
        let fh = d("frames_huge");
        write_frames(&fh, 2, (64, 48));
        std::fs::write(fh.join("frame9.png"), png_header_only(100_000, 100_000, 8, 2)).unwrap();
        let fj = d("frames_huge_jpeg");
        write_frames(&fj, 2, (64, 48));
        std::fs::write(fj.join("frame9.jpg"), jpeg_declaring(65_000, 65_000)).unwrap();
        let fm = d("frames_mixed");
        write_frames(&fm, 2, (64, 48));
        image::RgbImage::new(48, 64).save(fm.join("frame9.png")).unwrap();
        let fd = d("frames_dup");
        write_frames(&fd, 2, (64, 48));
        std::fs::copy(dir.join("truncated.jpg"), fd.join("frame1.jpg")).unwrap();
        let fc = d("frames_corrupt");
        write_frames(&fc, 3, (64, 48));
        std::fs::write(fc.join("frame1.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
        std::fs::write(dir.join("a_file"), b"x").unwrap();
        // Models.
        let mb = d("model_no_config");
        std::fs::copy(
            fixture("dust3r_tiny_linear/model.safetensors"),
            mb.join("model.safetensors"),
        )
        .unwrap();
        let mb = d("model_no_weights");
        std::fs::copy(fixture("dust3r_tiny_linear/config.json"), mb.join("config.json")).unwrap();
        let mb = d("model_bad_config");
        std::fs::copy(
            fixture("dust3r_tiny_linear/model.safetensors"),
            mb.join("model.safetensors"),
        )
        .unwrap();
        std::fs::write(mb.join("config.json"), b"{ not json").unwrap();
        let mb = d("model_huge_config");
        std::fs::copy(
            fixture("dust3r_tiny_linear/model.safetensors"),
            mb.join("model.safetensors"),
        )
        .unwrap();
        std::fs::write(mb.join("config.json"), vec![b' '; (16 << 20) + 1]).unwrap();
        let mb = d("model_garbage_weights");
        std::fs::copy(fixture("dust3r_tiny_linear/config.json"), mb.join("config.json")).unwrap();
        std::fs::write(mb.join("model.safetensors"), b"not a safetensors file at all").unwrap();
        let mb = d("model_huge_header");
        std::fs::copy(fixture("dust3r_tiny_linear/config.json"), mb.join("config.json")).unwrap();
        let mut st = (u64::MAX / 2).to_le_bytes().to_vec();
        st.extend_from_slice(b"{}");
        std::fs::write(mb.join("model.safetensors"), st).unwrap();
        let mb = d("model_truncated");
        std::fs::copy(fixture("dust3r_tiny_linear/config.json"), mb.join("config.json")).unwrap();
        let w = std::fs::read(fixture("dust3r_tiny_linear/model.safetensors")).unwrap();
        std::fs::write(mb.join("model.safetensors"), &w[..w.len() / 3]).unwrap();
        // Eval files.
        let tum = |rows: &[f64]| -> String { rows.iter().map(|t| format!("{t} 0 0 {t} 0 0 0 1\n")).collect() };
        std::fs::write(dir.join("gt.txt"), tum(&[0.0, 1.0, 2.0, 3.0])).unwrap();
        std::fs::write(dir.join("dup.txt"), tum(&[0.0, 1.0, 1.0, 3.0])).unwrap();
        std::fs::write(dir.join("nan.txt"), "0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n").unwrap();
        std::fs::write(dir.join("short.txt"), "0 0 0 0 0 0 1\n").unwrap();
        std::fs::write(dir.join("zeroq.txt"), "0 0 0 0 0 0 0 0\n").unwrap();
        std::fs::write(dir.join("empty.txt"), "# nothing\n").unwrap();
        npy(&dir.join("gt_stack.npy"), &[2, 8, 8], |_| 2.0);
        npy(&dir.join("pred_nan.npy"), &[2, 8, 8], |i| {
            if i == 70 {
                f32::NAN
            } else {
                1.0
            }
        });
        npy(&dir.join("pred_3.npy"), &[3, 8, 8], |_| 1.0);
        // Finished earlier runs, for the cases that must leave one unchanged.
        let previous = dir.join("previous");
        let r = bin()
            .args(reconstruct_args(
                &fixture("dust3r_tiny_linear").display().to_string(),
                &p_dir(&dir, "frames"),
                &[],
            ))
            .arg("-o")
            .arg(&previous)
            .output()
            .unwrap();
        assert!(
            r.status.success(),
            "previous run: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let previous_prior = dir.join("previous_prior");
        let r = bin()
            .args(reconstruct_args(
                &fixture("huprior3r_tiny_ffm").display().to_string(),
                &p_dir(&dir, "frames"),
                &[
                    "--mono-depth",
                    &p_dir(&dir, "mono"),
                    "--smpl-depth",
                    &p_dir(&dir, "smpl"),
                    "--focals",
                    &p_dir(&dir, "focals.json"),
                    "--ransac-tau",
                    "0.01",
                ],
            ))
            .arg("-o")
            .arg(&previous_prior)
            .output()
            .unwrap();
        assert!(
            r.status.success(),
            "previous prior run: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        Fx {
            dir,
            previous,
            previous_prior,
        }
    })
}

fn p_dir(dir: &Path, rel: &str) -> String {
    dir.join(rel).display().to_string()
}

/// The cache file of pair (0, 1).
fn cache01(out: &Path) -> PathBuf {
    out.join("cache/pair_00000_00001.safetensors")
}

fn cases(fx: &Fx) -> Vec<Case> {
    let lin = fixture("dust3r_tiny_linear").display().to_string();
    let ffm = fixture("huprior3r_tiny_ffm").display().to_string();
    let f = |r: &str| p(fx, r);
    let frames = f("frames");
    let img = format!("{frames}/frame0.png");
    let img1 = format!("{frames}/frame1.png");
    let mono0 = f("mono/frame0.npy");
    let rec = |extra: &[&str]| reconstruct_args(&lin, &frames, extra);
    let rec_on = |dir: &str, extra: &[&str]| reconstruct_args(&lin, &f(dir), extra);
    let rec_model = |model: &str, extra: &[&str]| reconstruct_args(model, &frames, extra);
    let prior_rec = |mono: &str, extra: &[&str]| {
        let mut e = vec!["--mono-depth".to_string(), f(mono)];
        e.extend(extra.iter().map(|s| s.to_string()));
        let e: Vec<&str> = e.iter().map(String::as_str).collect();
        reconstruct_args(&ffm, &frames, &e)
    };
    let focals = f("focals.json");
    let pair = |a: &str, b: &str, extra: &[&str]| -> Vec<String> {
        let mut v = vec![
            "pair".to_string(),
            "--model".into(),
            lin.clone(),
            a.to_string(),
            b.to_string(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let prior_pair = |extra: &[&str]| -> Vec<String> {
        let mut v = vec![
            "pair".to_string(),
            "--model".into(),
            ffm.clone(),
            img.clone(),
            img1.clone(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let prior_cmd = |image: &str, mono: &str, extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["prior", "--image", image, "--mono-depth", mono, "--image-size", "64"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let s = |v: &[&str]| -> Vec<String> { v.iter().map(|s| s.to_string()).collect() };
    let c = |name, args, msg: &[&'static str]| Case {
        name,
        args,
        exit: 1,
        msg: msg.to_vec(),
        out: Out::Absent,
        mem_capped: false,
        prepare: None,
    };
    let capped = |name, args, msg: &[&'static str]| Case {
        mem_capped: true,
        ..c(name, args, msg)
    };
    let prev = |name, args, msg: &[&'static str]| Case {
        out: Out::Previous,
        ..c(name, args, msg)
    };
    let usage = |name, args, msg: &[&'static str]| Case {
        exit: 2,
        ..c(name, args, msg)
    };
    let damage = |name, prepare: fn(&Path), damaged, stale, msg: &[&'static str]| Case {
        name,
        args: rec(&[]),
        exit: 0,
        msg: msg.to_vec(),
        out: Out::Recomputed { damaged, stale },
        mem_capped: false,
        prepare: Some(prepare),
    };
    let gt = f("gt.txt");
    vec![
        // Images: decoders refuse what the header declares before allocating it.
        capped(
            "pair: 65-byte PNG declaring 100000×100000",
            pair(&f("huge.png"), &img, &[]),
            &["huge.png", "100000×100000", "decode limit"],
        ),
        capped(
            "pair: tiny JPEG declaring 65000×65000",
            pair(&img, &f("huge.jpg"), &[]),
            &["huge.jpg", "65000×65000", "decode limit"],
        ),
        capped(
            "reconstruct: a frame declaring 100000×100000",
            rec_on("frames_huge", &[]),
            &["frame9.png", "100000×100000"],
        ),
        capped(
            "reconstruct: a JPEG frame declaring 65000×65000",
            rec_on("frames_huge_jpeg", &[]),
            &["frame9.jpg", "65000×65000"],
        ),
        capped(
            "prior: image declaring 100000×100000",
            prior_cmd(&f("huge.png"), &mono0, &[]),
            &["huge.png", "100000×100000"],
        ),
        capped(
            "prior: mono-depth PNG declaring 100000×100000",
            prior_cmd(&img, &f("mono_huge_png/frame0.png"), &["--depth-scale", "0.001"]),
            &["frame0.png", "100000×100000"],
        ),
        c(
            "reconstruct: mono-depth PNGs declaring 100000×100000",
            prior_rec("mono_huge_png", &["--depth-scale", "0.001", "--focals", &focals]),
            &["mono_huge_png", "100000×100000"],
        ),
        c(
            "pair: empty image file",
            pair(&f("empty.png"), &img, &[]),
            &["empty.png", "empty"],
        ),
        c(
            "pair: text file named .png",
            pair(&f("text.png"), &img, &[]),
            &["text.png", "not a PNG or JPEG"],
        ),
        c(
            "pair: GIF named .png",
            pair(&f("gif.png"), &img, &[]),
            &["gif.png", "not supported"],
        ),
        c(
            "pair: truncated PNG",
            pair(&f("truncated.png"), &img, &[]),
            &["truncated.png"],
        ),
        c(
            "pair: truncated JPEG",
            pair(&img, &f("truncated.jpg"), &[]),
            &["truncated.jpg", "truncated"],
        ),
        c(
            "pair: 256×2 sliver",
            pair(&f("sliver.png"), &img, &[]),
            &["sliver.png", "too small"],
        ),
        c(
            "pair: PNG declaring width 0",
            pair(&f("zero_width.png"), &img, &[]),
            &["zero_width.png"],
        ),
        c("pair: missing image", pair(&f("nope.png"), &img, &[]), &["nope.png"]),
        c(
            "pair: image is a folder",
            pair(&frames, &img, &[]),
            &["frames", "folder"],
        ),
        // Models.
        c(
            "reconstruct: model path missing",
            rec_model(&f("no_model"), &[]),
            &["no_model", "no such model"],
        ),
        c(
            "reconstruct: model folder without config.json",
            rec_model(&f("model_no_config"), &[]),
            &["model_no_config", "config.json"],
        ),
        c(
            "reconstruct: model folder without weights",
            rec_model(&f("model_no_weights"), &[]),
            &["model_no_weights", "model.safetensors"],
        ),
        c(
            "reconstruct: config.json not JSON",
            rec_model(&f("model_bad_config"), &[]),
            &["config.json"],
        ),
        c(
            "reconstruct: config.json over the JSON cap",
            rec_model(&f("model_huge_config"), &[]),
            &["config.json", "MiB limit"],
        ),
        c(
            "reconstruct: weights not safetensors",
            rec_model(&f("model_garbage_weights"), &[]),
            &["model.safetensors"],
        ),
        c(
            "reconstruct: safetensors header length 2^63",
            rec_model(&f("model_huge_header"), &[]),
            &["model.safetensors"],
        ),
        c(
            "reconstruct: truncated weights",
            rec_model(&f("model_truncated"), &[]),
            &["model.safetensors"],
        ),
        c(
            "pair: model is a text file",
            s(&["pair", "--model", &f("a_file"), &img, &img1]),
            &["a_file"],
        ),
        // Frames folders.
        c(
            "reconstruct: empty frames folder",
            rec_on("frames_empty", &[]),
            &["frames_empty", "0 frame(s)"],
        ),
        c(
            "reconstruct: one frame",
            rec_on("frames_one", &[]),
            &["frames_one", "at least 2"],
        ),
        c(
            "reconstruct: frames is a missing path",
            rec_on("frames_nope", &[]),
            &["frames_nope", "not a folder"],
        ),
        c(
            "reconstruct: frames of two sizes",
            rec_on("frames_mixed", &[]),
            &["frame9.png", "one size"],
        ),
        c(
            "reconstruct: frame1.png and frame1.jpg",
            rec_on("frames_dup", &[]),
            &["frame1", "same name"],
        ),
        c(
            "reconstruct: a corrupt frame",
            rec_on("frames_corrupt", &[]),
            &["frame1.png"],
        ),
        c(
            "reconstruct: --stride 0",
            rec(&["--stride", "0"]),
            &["--stride", "at least 1"],
        ),
        c(
            "reconstruct: --stride leaves one frame",
            rec(&["--stride", "5"]),
            &["1 frame(s)", "at least 2"],
        ),
        c(
            "reconstruct: --max-frames 1",
            rec(&["--max-frames", "1"]),
            &["--max-frames", "at least 2"],
        ),
        c(
            "reconstruct: --max-frames 0",
            rec(&["--max-frames", "0"]),
            &["--max-frames"],
        ),
        // Priors.
        c(
            "reconstruct: priors for a model without a prior branch",
            rec(&["--mono-depth", &f("mono")]),
            &["no depth-prior branch"],
        ),
        c(
            "reconstruct: prior model without priors",
            rec_model(&ffm, &[]),
            &["--mono-depth", "prior branch"],
        ),
        c(
            "reconstruct: mono depth all NaN in frame1",
            prior_rec("mono_nan", &["--focals", &focals]),
            &["mono_nan", "frame1.npy", "no finite positive value"],
        ),
        c(
            "reconstruct: mono depth all zero in frame1",
            prior_rec("mono_zero", &["--focals", &focals]),
            &["frame1.npy", "no finite positive value"],
        ),
        c(
            "reconstruct: mono depth all negative in frame1",
            prior_rec("mono_negative", &["--focals", &focals]),
            &["frame1.npy", "no finite positive value"],
        ),
        c(
            "reconstruct: mono depth all +inf in frame1",
            prior_rec("mono_inf", &["--focals", &focals]),
            &["frame1.npy", "no finite positive value"],
        ),
        c(
            "reconstruct: mono depth of another size",
            prior_rec("mono_shape", &["--focals", &focals]),
            &["frame0.npy", "--resize-priors"],
        ),
        c(
            "reconstruct: mono depth not NPY",
            prior_rec("mono_garbage", &["--focals", &focals]),
            &["frame0.npy"],
        ),
        c(
            "reconstruct: PNG mono depth without --depth-scale",
            prior_rec("mono_png", &["--focals", &focals]),
            &["frame0.png", "depth scale"],
        ),
        c(
            "reconstruct: --depth-scale 0",
            prior_rec("mono_png", &["--depth-scale", "0", "--focals", &focals]),
            &["--depth-scale", "> 0"],
        ),
        c(
            "reconstruct: --depth-scale -1",
            prior_rec("mono", &["--depth-scale", "-1", "--focals", &focals]),
            &["--depth-scale", "got -1"],
        ),
        c(
            "reconstruct: --depth-scale NaN",
            prior_rec("mono", &["--depth-scale", "NaN", "--focals", &focals]),
            &["--depth-scale", "NaN"],
        ),
        c(
            "reconstruct: mono folder lacks frame1",
            prior_rec("mono_partial", &["--focals", &focals]),
            &["frame1.png", "no mono depth"],
        ),
        c(
            "reconstruct: SMPL folder missing",
            prior_rec("mono", &["--smpl-depth", &f("smpl_nope"), "--focals", &focals]),
            &["smpl_nope", "--smpl-depth"],
        ),
        c(
            "reconstruct: --smpl-depth without --mono-depth",
            rec(&["--smpl-depth", &f("smpl")]),
            &["--smpl-depth", "need --mono-depth"],
        ),
        c(
            "pair: mono depth file missing",
            prior_pair(&["--mono-depth", &mono0, &f("mono/nope.npy")]),
            &["nope.npy", "no such mono depth"],
        ),
        c(
            "pair: --focal 0",
            prior_pair(&["--mono-depth", &mono0, &mono0, "--focal", "0", "60"]),
            &["--focal", "focal 0"],
        ),
        c(
            "pair: --focal NaN",
            prior_pair(&["--mono-depth", &mono0, &mono0, "--focal", "60", "NaN"]),
            &["--focal", "NaN"],
        ),
        c(
            "prior: mono depth all NaN",
            prior_cmd(&img, &f("mono_nan/frame1.npy"), &[]),
            &["frame1.npy", "no finite positive value"],
        ),
        c(
            "prior: --depth-scale 0",
            prior_cmd(&img, &mono0, &["--depth-scale", "0"]),
            &["--depth-scale"],
        ),
        c(
            "prior: --image-size 0",
            s(&["prior", "--image", &img, "--mono-depth", &mono0, "--image-size", "0"]),
            &["--image-size"],
        ),
        // Focals.
        c(
            "reconstruct: focals file is an array",
            prior_rec("mono", &["--focals", &f("focals_array.json")]),
            &["focals_array.json", "JSON object", "an array"],
        ),
        c(
            "reconstruct: focal as a string",
            prior_rec("mono", &["--focals", &f("focals_string.json")]),
            &["focals_string.json", "frame0", "number"],
        ),
        c(
            "reconstruct: focals file lacks frame1",
            prior_rec("mono", &["--focals", &f("focals_missing.json")]),
            &["focals_missing.json", "frame1", "--default-focal"],
        ),
        c(
            "reconstruct: a negative focal",
            prior_rec("mono", &["--focals", &f("focals_negative.json")]),
            &["focals_negative.json", "frame1", "-5"],
        ),
        c(
            "reconstruct: focals file not JSON",
            prior_rec("mono", &["--focals", &f("focals_broken.json")]),
            &["focals_broken.json", "not valid JSON"],
        ),
        c(
            "reconstruct: focals file over the JSON cap",
            prior_rec("mono", &["--focals", &f("focals_huge.json")]),
            &["focals_huge.json", "MiB limit"],
        ),
        c(
            "reconstruct: focals file missing",
            prior_rec("mono", &["--focals", &f("nope.json")]),
            &["nope.json", "no such focals file"],
        ),
        c(
            "reconstruct: focals path is a folder",
            prior_rec("mono", &["--focals", &f("mono")]),
            &["mono", "folder"],
        ),
        c(
            "reconstruct: --default-focal 0",
            prior_rec("mono", &["--focals", &f("focals_missing.json"), "--default-focal", "0"]),
            &["--default-focal"],
        ),
        // Flags.
        c(
            "reconstruct: --ransac-tau -1",
            prior_rec("mono", &["--ransac-tau", "-1", "--focals", &focals]),
            &["--ransac-tau", "got -1"],
        ),
        c(
            "reconstruct: --ransac-tau 0",
            prior_rec("mono", &["--ransac-tau", "0", "--focals", &focals]),
            &["--ransac-tau"],
        ),
        c(
            "reconstruct: --ransac-tau inf",
            prior_rec("mono", &["--ransac-tau", "inf", "--focals", &focals]),
            &["--ransac-tau"],
        ),
        c(
            "reconstruct: --ransac-iters 0",
            prior_rec("mono", &["--ransac-iters", "0", "--focals", &focals]),
            &["--ransac-iters", "at least 1"],
        ),
        c(
            "pair: --refine-area-frac 0",
            prior_pair(&["--mono-depth", &mono0, &mono0, "--refine-area-frac", "0"]),
            &["--refine-area-frac"],
        ),
        c(
            "pair: --refine-margin -1",
            prior_pair(&["--mono-depth", &mono0, &mono0, "--refine-margin", "-1"]),
            &["--refine-margin"],
        ),
        // enum-like flags are clap value enums: a usage error listing the values
        usage(
            "pair: --refine sideways",
            prior_pair(&["--mono-depth", &mono0, &mono0, "--refine", "sideways"]),
            &["sideways"],
        ),
        c(
            "reconstruct: --batch-size 0",
            rec(&["--batch-size", "0"]),
            &["--batch-size", "at least 1"],
        ),
        c(
            "reconstruct: --image-size 8",
            rec(&["--image-size", "8"]),
            &["--image-size", "between 16"],
        ),
        c(
            "reconstruct: --image-size 100000",
            rec(&["--image-size", "100000"]),
            &["--image-size"],
        ),
        usage("reconstruct: --dtype f8", rec(&["--dtype", "f8"]), &["f8", "f16"]),
        c("reconstruct: --graph bogus", rec(&["--graph", "bogus-3"]), &["bogus-3"]),
        usage(
            "reconstruct: --align-store f8",
            rec(&["--align-store", "f8"]),
            &["--align-store", "f32"],
        ),
        usage(
            "reconstruct: --stride -1 (not a number)",
            rec(&["--stride", "-1"]),
            &["--stride"],
        ),
        usage(
            "reconstruct: no --model",
            s(&["reconstruct", "--frames", &frames]),
            &["--model"],
        ),
        c(
            "reconstruct: -o is a file",
            {
                let mut a = rec(&[]);
                a.extend(s(&["-o", &f("a_file")]));
                a
            },
            &["a_file", "not a folder"],
        ),
        c(
            "demo: --frames 0",
            s(&["demo", "--frames", "0"]),
            &["--frames", "between 3"],
        ),
        c("demo: --frames 1", s(&["demo", "--frames", "1"]), &["--frames"]),
        c(
            "demo: --frames 2",
            s(&["demo", "--frames", "2"]),
            &["--frames", "three poses"],
        ),
        c(
            "demo: model without a prior branch",
            s(&["demo", "--frames", "3", "--model", &lin]),
            &["--model", "prior branch"],
        ),
        // Earlier results stay as they were when a re-run fails.
        prev(
            "re-run with a bad flag leaves the earlier run",
            rec(&["--ransac-tau", "-1", "--mono-depth", &f("mono")]),
            &["--ransac-tau"],
        ),
        prev(
            "re-run with a corrupt frame leaves the earlier run",
            rec_on("frames_corrupt", &[]),
            &["frame1.png"],
        ),
        prev(
            "re-run with a bad model leaves the earlier run",
            rec_model(&f("model_garbage_weights"), &[]),
            &["model.safetensors"],
        ),
        Case {
            prepare: Some(held_lock),
            ..prev(
                "a second run while the folder is locked",
                rec(&[]),
                &["in use by another run", "pid"],
            )
        },
        Case {
            prepare: Some(held_lock),
            ..c(
                "pair into a locked folder",
                pair(&img, &img1, &[]),
                &["in use by another run", "pid"],
            )
        },
        Case {
            prepare: Some(held_lock),
            ..c(
                "prior into a locked folder",
                prior_cmd(&img, &mono0, &[]),
                &["in use by another run", "pid"],
            )
        },
        // Cache damage: recomputed, said so, counted.
        damage(
            "cache: a payload byte flipped",
            |out| {
                let p = cache01(out);
                let mut b = std::fs::read(&p).unwrap();
                let n = b.len();
                b[n - 5] ^= 0x40;
                std::fs::write(&p, b).unwrap();
            },
            1,
            0,
            &["pair_00000_00001", "checksum", "recomputing"],
        ),
        damage(
            "cache: a file cut in half",
            |out| {
                let p = cache01(out);
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 2]).unwrap();
            },
            1,
            0,
            &["pair_00000_00001", "damaged"],
        ),
        damage(
            "cache: garbage bytes",
            |out| {
                std::fs::write(cache01(out), vec![0x5a; 4000]).unwrap();
            },
            1,
            0,
            &["pair_00000_00001", "damaged"],
        ),
        damage(
            "cache: another pair's file in its place",
            |out| {
                std::fs::copy(out.join("cache/pair_00001_00002.safetensors"), cache01(out)).unwrap();
            },
            0,
            1,
            &["1 cached pair(s) were made from other inputs"],
        ),
        damage(
            "cache: every file from another model",
            |out| {
                for e in std::fs::read_dir(out.join("cache")).unwrap() {
                    let p = e.unwrap().path();
                    let other = fixtures().previous_prior.join("cache").join(p.file_name().unwrap());
                    std::fs::copy(other, p).unwrap();
                }
            },
            0,
            6,
            &["6 cached pair(s) were made from other inputs"],
        ),
        Case {
            out: Out::Rekeyed { stale: 2, pairs: 2 },
            exit: 0,
            ..c(
                "cache: re-run with --stride 2 (pair (0, 1) is now frames 0 and 2)",
                rec(&["--stride", "2"]),
                &["2 cached pair(s) were made from other inputs"],
            )
        },
        Case {
            out: Out::Rekeyed { stale: 6, pairs: 6 },
            exit: 0,
            ..c(
                "cache: re-run with --dtype f16",
                rec(&["--dtype", "f16"]),
                &["6 cached pair(s) were made from other inputs"],
            )
        },
        // Eval files.
        c(
            "eval pose: duplicate timestamp",
            s(&["eval", "pose", "--est", &f("dup.txt"), "--gt", &gt]),
            &["dup.txt", "timestamp 1", "twice", "lines 2 and 3"],
        ),
        c(
            "eval pose: NaN in the estimate",
            s(&["eval", "pose", "--est", &f("nan.txt"), "--gt", &gt]),
            &["nan.txt", ":2"],
        ),
        c(
            "eval pose: 7 values on a line",
            s(&["eval", "pose", "--est", &f("short.txt"), "--gt", &gt]),
            &["short.txt", "8 values"],
        ),
        c(
            "eval pose: zero quaternion",
            s(&["eval", "pose", "--est", &f("zeroq.txt"), "--gt", &gt]),
            &["zeroq.txt", "zero quaternion"],
        ),
        c(
            "eval pose: no pose",
            s(&["eval", "pose", "--est", &f("empty.txt"), "--gt", &gt]),
            &["empty.txt", "no pose"],
        ),
        c(
            "eval pose: ground truth missing",
            s(&["eval", "pose", "--est", &gt, "--gt", &f("nope.txt")]),
            &["nope.txt"],
        ),
        c(
            "eval depth: NaN in the prediction blames the prediction",
            s(&[
                "eval",
                "depth",
                "--pred-npy",
                &f("pred_nan.npy"),
                "--gt-npy",
                &f("gt_stack.npy"),
            ]),
            &["pred_nan.npy", "prediction frame 1", "non-finite"],
        ),
        c(
            "eval depth: frame counts differ",
            s(&[
                "eval",
                "depth",
                "--pred-npy",
                &f("pred_3.npy"),
                "--gt-npy",
                &f("gt_stack.npy"),
            ]),
            &["3 frames", "ground truth 2"],
        ),
        c(
            "eval depth: prediction not NPY",
            s(&[
                "eval",
                "depth",
                "--pred-npy",
                &f("a_file"),
                "--gt-npy",
                &f("gt_stack.npy"),
            ]),
            &["a_file"],
        ),
        c(
            "eval run: model missing",
            s(&[
                "eval",
                "run",
                "--model",
                &f("no_model"),
                "--gt",
                &f("frames"),
                "--protocol",
                "tum",
            ]),
            &["no_model"],
        ),
    ]
}

fn limit_memory(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: 1 << 30,
                rlim_max: 1 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Runs a case; returns what went wrong, if anything.
/// A case's output folder holding a lock of this (live) test process.
fn held_lock(out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    std::fs::write(out.join(".lock"), format!("{} 0\n", std::process::id())).unwrap();
}

fn run_case(fx: &Fx, k: usize, case: &Case) -> Option<String> {
    let out = fx.dir.join(format!("out_{k:03}"));
    let _ = std::fs::remove_dir_all(&out);
    match case.out {
        Out::Absent => {}
        Out::Previous => copy_dir(&fx.previous, &out),
        Out::Recomputed { .. } | Out::Rekeyed { .. } => copy_dir(&fx.previous, &out),
    }
    if let Some(prep) = case.prepare {
        prep(&out);
    }
    let before = snapshot(&out);
    let mut cmd = bin();
    cmd.args(&case.args);
    // demo writes into ./demo_out by default: give it the case's folder
    if !case.args.iter().any(|a| a == "-o") && case.args[0] != "eval" {
        cmd.arg("-o").arg(&out);
    }
    if case.mem_capped {
        limit_memory(&mut cmd);
    }
    let t = Instant::now();
    let mut child = cmd
        .current_dir(&fx.dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bound = Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > bound {
            let _ = child.kill();
            let _ = child.wait();
            return Some(format!("ran past its {bound:?} bound"));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "[{k:3}] {:<58} exit {:?} {secs:5.2} s  {}",
        case.name,
        status.code(),
        err.lines()
            .rev()
            .find(|l| l.starts_with("error:") || l.contains("WARN"))
            .unwrap_or("")
            .trim()
    );
    let Some(code) = status.code() else {
        return Some(format!("died of a signal ({status}); stderr: {err}"));
    };
    if err.contains("panicked") || err.contains("RUST_BACKTRACE") {
        return Some(format!("panicked: {err}"));
    }
    if code != case.exit {
        return Some(format!("exit {code}, expected {}; stderr: {err}", case.exit));
    }
    for m in &case.msg {
        if !err.contains(m) {
            return Some(format!("stderr lacks {m:?}: {err}"));
        }
    }
    match case.out {
        Out::Absent | Out::Previous => {
            if snapshot(&out) != before {
                return Some(format!(
                    "the output folder changed: before {:?}, after {:?}",
                    before.map(|m| m.keys().cloned().collect::<Vec<_>>()),
                    snapshot(&out).map(|m| m.keys().cloned().collect::<Vec<_>>())
                ));
            }
        }
        Out::Rekeyed { stale, pairs } => {
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
            if s["cache"]["key_mismatch_recomputed"] != stale || s["pairs"] != pairs {
                return Some(format!(
                    "summary cache {} pairs {}, expected stale {stale} of {pairs}",
                    s["cache"], s["pairs"]
                ));
            }
            if s["pairs_computed"] != pairs || s["pairs_cached"] != 0 {
                return Some(format!(
                    "{} pairs computed and {} cached: a pair of the old inputs was used",
                    s["pairs_computed"], s["pairs_cached"]
                ));
            }
        }
        Out::Recomputed { damaged, stale } => {
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
            if s["cache"]["damaged_recomputed"] != damaged || s["cache"]["key_mismatch_recomputed"] != stale {
                return Some(format!(
                    "summary cache counts {}, expected damaged {damaged} stale {stale}",
                    s["cache"]
                ));
            }
            if s["pairs_computed"] != damaged + stale {
                return Some(format!(
                    "{} pairs computed, expected {}",
                    s["pairs_computed"],
                    damaged + stale
                ));
            }
            // the recomputed outputs are the earlier run's, bit for bit
            for name in ["poses_tum.txt", "depth_0001.npy", "fused.ply"] {
                if std::fs::read(out.join(name)).unwrap() != std::fs::read(fx.previous.join(name)).unwrap() {
                    return Some(format!("{name} differs from the undamaged run"));
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    None
}

#[test]
fn every_bad_input_fails_cleanly_naming_its_cause() {
    let fx = fixtures();
    let cases = cases(fx);
    assert!(cases.len() >= 60, "{} cases", cases.len());
    let t = Instant::now();
    let failures: Vec<String> = cases
        .iter()
        .enumerate()
        .filter_map(|(k, c)| run_case(fx, k, c).map(|e| format!("[{k}] {}: {e}", c.name)))
        .collect();
    eprintln!("{} cases in {:.1} s", cases.len(), t.elapsed().as_secs_f64());
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n\n")
    );
}

/// `--default-focal` is the explicit fallback: each frame without a focal is warned about and
/// counted in the summary, and the run succeeds.
#[test]
fn default_focal_warns_per_frame_and_counts() {
    let fx = fixtures();
    let out = fx.dir.join("default_focal");
    let _ = std::fs::remove_dir_all(&out);
    let r = bin()
        .args(reconstruct_args(
            &fixture("huprior3r_tiny_ffm").display().to_string(),
            &p(fx, "frames"),
            &[
                "--mono-depth",
                &p(fx, "mono"),
                "--focals",
                &p(fx, "focals_missing.json"),
                "--default-focal",
                "70",
            ],
        ))
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("no focal for frame `frame1`; using --default-focal 70"),
        "{err}"
    );
    assert_eq!(err.matches("no focal for frame").count(), 1, "{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["focals_defaulted"], 1);
    assert_eq!(s["config"]["default_focal"], 70.0);
    assert_eq!(s["priors"][1]["report"]["focal"], 70.0);
    assert_eq!(s["priors"][1]["report"]["focal_defaulted"], true);
    assert_eq!(s["priors"][0]["report"]["focal"], 60.0);
}
