//! Image preprocessing (docs/model.md §2.1): worked sizes, bit-exact no-resize path, error cases.
//! No GPU needed; images are generated into a temp dir.

use std::path::PathBuf;

use huprior3r::preprocess::{load_image, preprocess_rgb, target_size};
use huprior3r::Error;
use image::{Rgb, RgbImage};

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("huprior3r-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn pattern(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        Rgb([
            (x * 7 + y * 3) as u8,
            ((x * 13) ^ (y * 5)) as u8,
            255u32.wrapping_sub(x + y) as u8,
        ])
    })
}

fn crop_wh(w: usize, h: usize, size: usize) -> (usize, usize) {
    let (_, (l, t, r, b)) = target_size(w, h, size);
    (r - l, b - t)
}

#[test]
fn worked_sizes_512() {
    assert_eq!(crop_wh(1920, 1080, 512), (512, 288));
    assert_eq!(crop_wh(1280, 720, 512), (512, 288));
    assert_eq!(crop_wh(640, 480, 512), (512, 384));
    assert_eq!(crop_wh(4032, 3024, 512), (512, 384));
    assert_eq!(target_size(6000, 4000, 512).0, (512, 341));
    assert_eq!(crop_wh(6000, 4000, 512), (512, 336));
    assert_eq!(target_size(1024, 1024, 512).0, (512, 512));
    assert_eq!(target_size(1024, 1024, 512).1, (0, 64, 512, 448));
    assert_eq!(crop_wh(1080, 1920, 512), (288, 512));
    // 512×341: cy = 170, halfh = (340//16)*8 = 168 → rows 2..338.
    assert_eq!(target_size(6000, 4000, 512).1, (0, 2, 512, 338));
}

#[test]
fn worked_sizes_224_and_small_models() {
    // 640×480: long edge round(224·4/3) = 299 → 299×224 → centred 224² crop.
    assert_eq!(target_size(640, 480, 224), ((299, 224), (37, 0, 261, 224)));
    assert_eq!(crop_wh(1920, 1080, 224), (224, 224));
    assert_eq!(crop_wh(1080, 1920, 224), (224, 224));
    assert_eq!(crop_wh(500, 500, 224), (224, 224));
    // The tiny-model case: 64×48 at size 64 is untouched.
    assert_eq!(target_size(64, 48, 64), ((64, 48), (0, 0, 64, 48)));
    assert_eq!(target_size(64, 64, 64), ((64, 64), (0, 8, 64, 56)));
}

#[test]
fn png_64x48_loads_bit_exactly() {
    let dir = TempDir::new("pp-png");
    let img = pattern(64, 48);
    let p = dir.path("a.png");
    img.save(&p).unwrap();
    let pre = load_image(&p, 64).unwrap();
    assert_eq!(pre.true_shape, (48, 64));
    assert_eq!(pre.original, (64, 48));
    assert_eq!(pre.tensor.shape, vec![48, 64, 3]);
    let expect: Vec<f32> = img.as_raw().iter().map(|&p| (p as f32 / 255.0 - 0.5) / 0.5).collect();
    assert_eq!(pre.tensor.data, expect, "no-resize path must be bit-exact");
    assert_eq!(pre.tensor.data[0], -1.0 + 0.0);
    // The same through the in-memory entry point.
    assert_eq!(preprocess_rgb(&img, 64).unwrap(), pre);
}

#[test]
fn resized_values_in_range_and_shapes() {
    let img = pattern(100, 60);
    // Downscale (Lanczos3) to long side 64: 64×38 → crop 64×32.
    let pre = preprocess_rgb(&img, 64).unwrap();
    assert_eq!(pre.true_shape, (32, 64));
    assert!(pre.tensor.data.iter().all(|v| (-1.0..=1.0).contains(v)));
    // A real-size frame end to end: 1920×1080 → 512×288.
    let pre = preprocess_rgb(&pattern(1920, 1080), 512).unwrap();
    assert_eq!(
        (pre.true_shape, pre.tensor.shape.clone()),
        ((288, 512), vec![288, 512, 3])
    );
    // Upscale (bicubic) of a constant image stays constant.
    let grey = RgbImage::from_pixel(40, 30, Rgb([51, 102, 204]));
    let pre = preprocess_rgb(&grey, 64).unwrap();
    assert_eq!(pre.true_shape, (48, 64));
    for px in pre.tensor.data.chunks(3) {
        assert_eq!(
            px,
            [
                (51.0f32 / 255.0 - 0.5) / 0.5,
                (102.0f32 / 255.0 - 0.5) / 0.5,
                (204.0f32 / 255.0 - 0.5) / 0.5
            ]
        );
    }
}

#[test]
fn jpeg_loads() {
    let dir = TempDir::new("pp-jpg");
    let p = dir.path("b.jpg");
    RgbImage::from_pixel(96, 64, Rgb([200, 100, 50])).save(&p).unwrap();
    let pre = load_image(&p, 64).unwrap();
    assert_eq!(pre.original, (96, 64));
    assert_eq!(pre.true_shape, (32, 64)); // 64×43 → halfh = (42//16)*8 = 16
    let (r, g, b) = (pre.tensor.data[0], pre.tensor.data[1], pre.tensor.data[2]);
    let near = |v: f32, p: f32| (v - (p / 255.0 * 2.0 - 1.0)).abs() < 0.05;
    assert!(near(r, 200.0) && near(g, 100.0) && near(b, 50.0), "{r} {g} {b}");
    // Content decides the format, not the extension.
    let q = dir.path("jpeg-named.png");
    std::fs::copy(&p, &q).unwrap();
    assert_eq!(load_image(&q, 64).unwrap(), pre);
}

#[test]
fn grey_and_rgba_pngs_convert_to_rgb() {
    let dir = TempDir::new("pp-modes");
    let p = dir.path("g.png");
    image::GrayImage::from_pixel(64, 48, image::Luma([77]))
        .save(&p)
        .unwrap();
    let pre = load_image(&p, 64).unwrap();
    assert!(pre.tensor.data.iter().all(|&v| v == (77.0f32 / 255.0 - 0.5) / 0.5));
    let p = dir.path("a.png");
    image::RgbaImage::from_pixel(64, 48, image::Rgba([1, 2, 3, 0]))
        .save(&p)
        .unwrap();
    let pre = load_image(&p, 64).unwrap();
    assert_eq!(
        &pre.tensor.data[..3],
        &[
            (1.0f32 / 255.0 - 0.5) / 0.5,
            (2.0f32 / 255.0 - 0.5) / 0.5,
            (3.0f32 / 255.0 - 0.5) / 0.5
        ]
    );
}

fn input_error_of(r: huprior3r::Result<huprior3r::preprocess::Preprocessed>) -> (String, String) {
    match r {
        Err(Error::Input { name, msg }) => (name, msg),
        Err(e) => panic!("expected Error::Input, got {e}"),
        Ok(p) => panic!("expected an error, got an image of {:?}", p.true_shape),
    }
}

#[test]
fn text_file_named_png_is_an_error_naming_it() {
    let dir = TempDir::new("pp-text");
    let p = dir.path("notes.png");
    std::fs::write(&p, "this is not an image\n").unwrap();
    let (name, msg) = input_error_of(load_image(&p, 512));
    assert!(name.contains("notes.png"), "{name}");
    assert!(msg.contains("not a PNG or JPEG"), "{msg}");
    let err = load_image(&p, 512).unwrap_err().to_string();
    assert!(err.contains("notes.png"), "{err}");
    // Empty file and missing file.
    let e = dir.path("empty.jpg");
    std::fs::write(&e, b"").unwrap();
    assert!(input_error_of(load_image(&e, 512)).0.contains("empty.jpg"));
    match load_image(&dir.path("missing.png"), 512) {
        Err(Error::Io { path, .. }) => assert!(path.contains("missing.png")),
        other => panic!("expected Error::Io, got {other:?}"),
    }
}

#[test]
fn truncated_png_is_an_error() {
    let dir = TempDir::new("pp-trunc");
    let p = dir.path("full.png");
    pattern(64, 48).save(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 20, 40, 8] {
        let t = dir.path("cut.png");
        std::fs::write(&t, &bytes[..keep]).unwrap();
        let (name, msg) = input_error_of(load_image(&t, 64));
        assert!(name.contains("cut.png"), "{name}");
        assert!(msg.contains("decode") || msg.contains("read"), "{keep}: {msg}");
    }
}

#[test]
fn truncated_jpeg_is_an_error() {
    let dir = TempDir::new("pp-truncj");
    let p = dir.path("full.jpg");
    pattern(64, 48).save(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let t = dir.path("cut.jpg");
    std::fs::write(&t, &bytes[..bytes.len() / 3]).unwrap();
    let (name, msg) = input_error_of(load_image(&t, 64));
    assert!(name.contains("cut.jpg") && msg.contains("truncated"), "{name}: {msg}");
    // Cut just before the end-of-image marker.
    std::fs::write(&t, &bytes[..bytes.len() - 2]).unwrap();
    assert!(input_error_of(load_image(&t, 64)).1.contains("truncated"));
    // Bytes after EOI (seen in the wild) are accepted, as PIL does.
    let mut padded = bytes.clone();
    padded.extend_from_slice(b"trailing");
    std::fs::write(&t, &padded).unwrap();
    assert_eq!(load_image(&t, 64).unwrap().true_shape, (48, 64));
}

#[test]
fn too_small_images_are_errors() {
    let dir = TempDir::new("pp-small");
    let p = dir.path("tiny.png");
    pattern(10, 10).save(&p).unwrap();
    // At size 16 the 10×10 image upscales to 16×16 and crops to 16×12: too small.
    let (name, msg) = input_error_of(load_image(&p, 16));
    assert!(name.contains("tiny.png"), "{name}");
    assert!(msg.contains("too small"), "{msg}");
    // A sliver: 600×10 at 512 → 512×9 → empty crop.
    let q = dir.path("sliver.png");
    pattern(600, 10).save(&q).unwrap();
    let (name, msg) = input_error_of(load_image(&q, 512));
    assert!(
        name.contains("sliver.png") && msg.contains("too small"),
        "{name}: {msg}"
    );
    // A sliver at 224 would resize to 448000×224: refused, not allocated. 1×1 at 224 upscales to 224².
    assert!(input_error_of(preprocess_rgb(&pattern(4000, 2), 224))
        .1
        .contains("too extreme"));
    assert_eq!(preprocess_rgb(&pattern(1, 1), 224).unwrap().true_shape, (224, 224));
    // size < 16.
    assert!(input_error_of(preprocess_rgb(&pattern(64, 48), 8)).1.contains("16"));
    // The reference rule upscales any image to the long side, so 10×10 at 512 is legal (512×384).
    assert_eq!(load_image(&p, 512).unwrap().true_shape, (384, 512));
}

#[test]
fn crop_not_multiple_of_16_is_an_error() {
    // Square 40×40 at size 40: halfw = 16, halfh = 12 → 32×24, which the patch embed rejects.
    let (_, msg) = input_error_of(preprocess_rgb(&pattern(40, 40), 40));
    assert!(msg.contains("multiple"), "{msg}");
}

#[test]
fn exif_orientation_is_applied() {
    // A 64×48 JPEG with an EXIF APP1 saying "rotate 90° CW" (orientation 6) loads as 48×64.
    let dir = TempDir::new("pp-exif");
    let p = dir.path("plain.jpg");
    pattern(64, 48).save(&p).unwrap();
    let jpg = std::fs::read(&p).unwrap();
    // Big-endian TIFF with one IFD entry: tag 0x0112 (Orientation), SHORT, count 1, value 6.
    let tiff: [u8; 26] = [
        b'M', b'M', 0, 42, 0, 0, 0, 8, 0, 1, 0x01, 0x12, 0, 3, 0, 0, 0, 1, 0, 6, 0, 0, 0, 0, 0, 0,
    ];
    let mut app1 = b"Exif\0\0".to_vec();
    app1.extend_from_slice(&tiff);
    let mut out = jpg[..2].to_vec(); // SOI
    out.extend_from_slice(&[0xFF, 0xE1]);
    out.extend_from_slice(&((app1.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&app1);
    out.extend_from_slice(&jpg[2..]);
    let q = dir.path("rot.jpg");
    std::fs::write(&q, out).unwrap();
    let pre = load_image(&q, 64).unwrap();
    assert_eq!(pre.original, (48, 64));
    assert_eq!(pre.true_shape, (64, 48));
}
