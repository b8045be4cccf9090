//! Decoded frames are byte-identical to Pillow's `exif_transpose(Image.open(p)).convert('RGB')`
//! (the references in tests/fixtures/decode, made by tools/reference/make_decode_cases.py), and
//! every refused file gives one error naming the file and the reason.

mod common;

use std::path::PathBuf;

use huprior3r::decode::decode_image_bytes;
use serde_json::Value;
use sha2::{Digest, Sha256};

fn dir() -> PathBuf {
    common::fixture("decode")
}

fn cases() -> Vec<Value> {
    let text = std::fs::read_to_string(dir().join("cases.json")).expect("cases.json");
    let v: Value = serde_json::from_str(&text).expect("cases.json parses");
    v["cases"].as_array().expect("cases array").clone()
}

fn read(file: &str) -> Vec<u8> {
    std::fs::read(dir().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compare one decodable case; returns a description of the mismatch, if any.
fn check(case: &Value) -> Option<String> {
    let file = case["file"].as_str().unwrap();
    let img = match decode_image_bytes(&read(file), file) {
        Ok(i) => i,
        Err(e) => return Some(format!("{file}: engine refused it: {e}")),
    };
    let (w, h) = (
        case["width"].as_u64().unwrap() as u32,
        case["height"].as_u64().unwrap() as u32,
    );
    if img.dimensions() != (w, h) {
        return Some(format!("{file}: engine {:?}, Pillow {w}×{h}", img.dimensions()));
    }
    if let Some(reference) = case["reference"].as_str() {
        let want = image::load_from_memory(&read(reference)).unwrap().into_rgb8();
        let (got, want) = (img.as_raw(), want.as_raw());
        let bad: Vec<usize> = (0..got.len()).filter(|&i| got[i] != want[i]).collect();
        if !bad.is_empty() {
            let i = bad[0];
            let max = bad.iter().map(|&i| got[i].abs_diff(want[i])).max().unwrap();
            return Some(format!(
                "{file}: {} of {} bytes differ (max {max}); first at pixel ({}, {}) ch {}: engine {} Pillow {}",
                bad.len(),
                got.len(),
                (i / 3) % w as usize,
                (i / 3) / w as usize,
                i % 3,
                got[i],
                want[i]
            ));
        }
    }
    let sha = hex(&Sha256::digest(img.as_raw()));
    if sha != case["sha256"].as_str().unwrap() {
        return Some(format!("{file}: SHA-256 of the RGB8 bytes differs from Pillow's"));
    }
    None
}

#[test]
fn every_decodable_case_is_byte_identical_to_pillow() {
    let cases = cases();
    let decodable: Vec<&Value> = cases.iter().filter(|c| c.get("error").is_none()).collect();
    assert!(decodable.len() >= 50, "only {} decodable cases", decodable.len());
    let failures: Vec<String> = decodable.iter().filter_map(|c| check(c)).collect();
    assert!(
        failures.is_empty(),
        "{} of {} cases differ:\n{}",
        failures.len(),
        decodable.len(),
        failures.join("\n")
    );
}

#[test]
fn refused_cases_name_the_file_and_the_reason() {
    let cases = cases();
    let refused: Vec<&Value> = cases.iter().filter(|c| c.get("error").is_some()).collect();
    assert!(refused.len() >= 7, "only {} refused cases", refused.len());
    for case in refused {
        let file = case["file"].as_str().unwrap();
        let reason = case["error"].as_str().unwrap();
        let name = format!("frames/{file}");
        match decode_image_bytes(&read(file), &name) {
            Ok(i) => panic!(
                "{file}: decoded to {:?}, expected an error containing {reason:?}",
                i.dimensions()
            ),
            Err(e) => {
                let msg = e.to_string();
                assert!(matches!(e, huprior3r::Error::Input { .. }), "{file}: {msg}");
                assert!(msg.contains(&name), "{file}: error does not name the file: {msg}");
                assert!(msg.contains(reason), "{file}: error lacks {reason:?}: {msg}");
            }
        }
    }
}

#[test]
fn the_large_frames_are_checked_through_decode_image() {
    // The public path the CLI uses: read the file, decode, orient.
    let path = dir().join("phone_4032x3024_exif6.jpg");
    let img = huprior3r::preprocess::decode_image(&path).unwrap();
    assert_eq!(
        img.dimensions(),
        (3024, 4032),
        "EXIF 6 turns the landscape sensor frame to portrait"
    );
    let case = cases()
        .into_iter()
        .find(|c| c["file"] == "phone_4032x3024_exif6.jpg")
        .unwrap();
    assert_eq!(hex(&Sha256::digest(img.as_raw())), case["sha256"].as_str().unwrap());
    // The diagnostic crop at (1500, 2000) matches too, so a hash mismatch could be localised.
    let crop = image::load_from_memory(&read("phone_4032x3024_exif6.crop_1500_2000.rgb.png"))
        .unwrap()
        .into_rgb8();
    let sub = image::imageops::crop_imm(&img, 1500, 2000, 64, 64).to_image();
    assert_eq!(sub.as_raw(), crop.as_raw());
}

#[test]
fn decoding_the_same_bytes_twice_gives_the_same_bits() {
    for file in [
        "pil_1920x1080.jpg",
        "pil_progressive_333x197.jpg",
        "png_rgb16.png",
        "pil_cmyk.jpg",
    ] {
        let bytes = read(file);
        let a = decode_image_bytes(&bytes, file).unwrap();
        let b = decode_image_bytes(&bytes, file).unwrap();
        assert_eq!(a.as_raw(), b.as_raw(), "{file}");
    }
}

#[test]
fn non_images_and_empty_files_are_refused_by_name() {
    for (bytes, reason) in [
        (&b""[..], "empty"),
        (&b"GIF89a\x01\x00\x01\x00"[..], "not supported"),
        (&b"hello world, not an image"[..], "not a PNG or JPEG"),
        (&b"\xff\xd8\xff"[..], "truncated"),
    ] {
        let e = decode_image_bytes(bytes, "x/frame_0001.jpg").unwrap_err().to_string();
        assert!(e.contains("x/frame_0001.jpg") && e.contains(reason), "{e}");
    }
}

/// Decode time of the 1080p JPEG (median of 20): `cargo test --release --test decode -- --ignored
/// --nocapture`. Compare with `python3 -m timeit -s "from PIL import Image; p='…/pil_1920x1080.jpg'"
/// "Image.open(p).convert('RGB')"`.
#[test]
#[ignore = "timing, run on demand in release"]
fn time_1080p_jpeg_decode() {
    let bytes = read("pil_1920x1080.jpg");
    let mut t: Vec<f64> = (0..20)
        .map(|_| {
            let s = std::time::Instant::now();
            std::hint::black_box(decode_image_bytes(&bytes, "pil_1920x1080.jpg").unwrap());
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    println!("1920×1080 JPEG decode: median {:.2} ms (min {:.2})", t[10], t[0]);
}
