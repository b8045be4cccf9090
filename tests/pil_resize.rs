//! The Pillow-exact resampler against Pillow itself: `tests/fixtures/pil_resize/` holds Pillow's
//! output for synthetic images (tools/reference/make_resize_cases.py); every byte must match.
//! No GPU needed.

mod common;

use std::path::PathBuf;

use common::fixture;

use huprior3r::pil_resize::{resize_crop_rgb8, resize_crop_rgb8_generic, resize_rgb8, Crop, PilFilter};
use huprior3r::preprocess::{crop_resize_normalised, load_image, preprocess_rgb};
use image::RgbImage;
use serde_json::Value;

const M32: u64 = 0xFFFF_FFFF;

/// The same image as `synth_rgb` in make_resize_cases.py (u32 hash in u64 arithmetic, as numpy does it).
fn synth_rgb(w: usize, h: usize, seed: u64) -> Vec<u8> {
    let (wm, hm) = ((w.max(2) - 1) as u64, (h.max(2) - 1) as u64);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h as u64 {
        for x in 0..w as u64 {
            for c in 0..3u64 {
                let mut s = ((x * 0x9E37_79B1) ^ (y * 0x85EB_CA77) ^ (c * 0xC2B2_AE3D) ^ (seed * 0x27D4_EB2F)) & M32;
                s ^= s >> 15;
                s = (s * 0x2C1B_3C6D) & M32;
                s ^= s >> 12;
                s = (s * 0x297A_2D39) & M32;
                s ^= s >> 15;
                let v = match ((x / 37) + (y / 23)) % 6 {
                    1 => s >> 24,
                    2 => ((x / 3 + y / 2 + c) % 2) * 255,
                    3 => 100 + (s >> 28) + c * 40,
                    _ => match c {
                        0 => x * 255 / wm,
                        1 => y * 255 / hm,
                        _ => (x + y) * 255 / (wm + hm),
                    },
                };
                out.push(v as u8);
            }
        }
    }
    out
}

fn fixtures() -> PathBuf {
    fixture("pil_resize")
}

fn meta() -> Value {
    let text = std::fs::read_to_string(fixtures().join("cases.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn pair(v: &Value) -> (usize, usize) {
    (v[0].as_u64().unwrap() as usize, v[1].as_u64().unwrap() as usize)
}

fn expected(name: &str) -> RgbImage {
    image::open(fixtures().join(format!("{name}.png"))).unwrap().into_rgb8()
}

fn filter(v: &Value) -> PilFilter {
    match v.as_str().unwrap() {
        "lanczos" => PilFilter::Lanczos,
        "bicubic" => PilFilter::Bicubic,
        f => panic!("unknown filter {f}"),
    }
}

/// Byte equality with a useful message: how many bytes differ, the first one and the largest gap.
fn assert_bytes_eq(name: &str, got: &[u8], want: &[u8], w: usize) {
    assert_eq!(got.len(), want.len(), "{name}: output size");
    let diffs: Vec<usize> = (0..got.len()).filter(|&i| got[i] != want[i]).collect();
    if let Some(&i) = diffs.first() {
        let worst = diffs
            .iter()
            .map(|&j| (got[j] as i32 - want[j] as i32).abs())
            .max()
            .unwrap();
        let px = i / 3;
        panic!(
            "{name}: {} of {} bytes differ from Pillow (largest by {worst}); first at pixel ({}, {}) channel {}: {} vs {}",
            diffs.len(),
            got.len(),
            px % w,
            px / w,
            i % 3,
            got[i],
            want[i]
        );
    }
}

fn cases(kind: &str) -> Vec<Value> {
    let m = meta();
    let all: Vec<Value> = m["cases"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["kind"] == kind)
        .cloned()
        .collect();
    assert!(!all.is_empty(), "no {kind} cases in cases.json");
    all
}

fn source(c: &Value) -> (Vec<u8>, (usize, usize)) {
    let (w, h) = pair(&c["src"]);
    (synth_rgb(w, h, c["seed"].as_u64().unwrap()), (w, h))
}

#[test]
fn synthetic_input_matches_the_python_generator() {
    let m = meta();
    let p = &m["synth_probe"];
    let img = synth_rgb(
        p["w"].as_u64().unwrap() as usize,
        p["h"].as_u64().unwrap() as usize,
        p["seed"].as_u64().unwrap(),
    );
    let sum: u64 = img.iter().map(|&v| v as u64).sum();
    assert_eq!(sum, p["sum"].as_u64().unwrap());
    let first: Vec<u64> = p["first"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(img[..12].iter().map(|&v| v as u64).collect::<Vec<_>>(), first);
}

#[test]
fn resize_is_byte_identical_to_pillow() {
    for c in cases("resize") {
        let name = c["name"].as_str().unwrap();
        let (src, wh) = source(&c);
        let dwh = pair(&c["dst"]);
        let got = resize_rgb8(&src, wh, dwh, filter(&c["filter"])).unwrap();
        let want = expected(name);
        assert_eq!(
            (want.width() as usize, want.height() as usize),
            dwh,
            "{name}: fixture size"
        );
        assert_bytes_eq(name, &got, want.as_raw(), dwh.0);
    }
}

#[test]
fn simd_and_plain_builds_agree_and_crops_match_the_full_resize() {
    for c in cases("resize") {
        let name = c["name"].as_str().unwrap();
        let (src, wh) = source(&c);
        let dwh = pair(&c["dst"]);
        let f = filter(&c["filter"]);
        let full = resize_rgb8(&src, wh, dwh, f).unwrap();
        assert_eq!(
            resize_crop_rgb8_generic(&src, wh, dwh, f, Crop::whole(dwh)).unwrap(),
            full,
            "{name}: generic build"
        );
        // An interior crop: same bytes as cropping the full result.
        let crop = Crop {
            left: dwh.0 / 3,
            top: dwh.1 / 4,
            right: dwh.0 - dwh.0 / 5,
            bottom: dwh.1 - dwh.1 / 3,
        };
        if crop.left >= crop.right || crop.top >= crop.bottom {
            continue;
        }
        let got = resize_crop_rgb8(&src, wh, dwh, f, crop).unwrap();
        let mut want = Vec::new();
        for y in crop.top..crop.bottom {
            want.extend_from_slice(&full[(y * dwh.0 + crop.left) * 3..(y * dwh.0 + crop.right) * 3]);
        }
        assert_bytes_eq(name, &got, &want, crop.right - crop.left);
    }
}

/// Pillow bytes → DUSt3R's tensor values: ToTensor (/255 in f32) then Normalize(0.5, 0.5).
fn normalised(bytes: &[u8]) -> Vec<f32> {
    bytes.iter().map(|&p| (p as f32 / 255.0 - 0.5) / 0.5).collect()
}

fn assert_tensor_bits(name: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{name}: tensor size");
    let bad = got.iter().zip(want).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(bad, 0, "{name}: {bad} tensor values differ from the Pillow pipeline");
}

#[test]
fn load_images_rule_is_byte_identical_to_pillow() {
    for c in cases("load_images") {
        let name = c["name"].as_str().unwrap();
        let (src, (w, h)) = source(&c);
        let img = RgbImage::from_raw(w as u32, h as u32, src).unwrap();
        let pre = preprocess_rgb(&img, c["size"].as_u64().unwrap() as usize).unwrap();
        let want = expected(name);
        let (dw, dh) = pair(&c["dst"]);
        assert_eq!(pre.true_shape, (dh, dw), "{name}: crop size");
        assert_eq!(pre.tensor.shape, vec![dh, dw, 3], "{name}: tensor shape");
        assert_tensor_bits(name, &pre.tensor.data, &normalised(want.as_raw()));
    }
}

#[test]
fn files_load_as_pillow_load_images_does() {
    // Real JPEGs (EXIF rotation, progressive, grey, 4:2:2) decoded, rotated, resized and cropped.
    let decode = fixture("decode");
    for c in cases("load_file") {
        let name = c["name"].as_str().unwrap();
        let pre = load_image(
            &decode.join(c["file"].as_str().unwrap()),
            c["size"].as_u64().unwrap() as usize,
        )
        .unwrap();
        let (dw, dh) = pair(&c["dst"]);
        assert_eq!(pre.true_shape, (dh, dw), "{name}: crop size");
        assert_tensor_bits(name, &pre.tensor.data, &normalised(expected(name).as_raw()));
    }
}

#[test]
fn refinement_crop_resize_is_byte_identical_to_pillow() {
    for c in cases("crop_resize") {
        let name = c["name"].as_str().unwrap();
        let (src, (w, h)) = source(&c);
        let img = RgbImage::from_raw(w as u32, h as u32, src).unwrap();
        let b: Vec<usize> = c["box"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let dwh = pair(&c["dst"]);
        let t = crop_resize_normalised(&img, [b[0], b[1], b[2], b[3]], dwh).unwrap();
        assert_eq!(t.shape, vec![dwh.1, dwh.0, 3], "{name}: shape");
        assert_tensor_bits(name, &t.data, &normalised(expected(name).as_raw()));
    }
}

#[test]
fn bad_sizes_are_errors_not_panics() {
    let src = vec![0u8; 4 * 3 * 3];
    for (wh, dwh) in [((0, 3), (2, 2)), ((4, 3), (0, 2)), ((4, 3), (2, 0)), ((5, 3), (2, 2))] {
        let e = resize_rgb8(&src, wh, dwh, PilFilter::Lanczos).unwrap_err().to_string();
        assert!(e.contains("resize"), "{e}");
    }
    let outside = Crop {
        left: 1,
        top: 0,
        right: 3,
        bottom: 2,
    };
    let e = resize_crop_rgb8(&src, (4, 3), (2, 2), PilFilter::Bicubic, outside)
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside"), "{e}");
}
