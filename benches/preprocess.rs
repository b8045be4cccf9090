//! `cargo bench --bench preprocess [FILE] [ITERS]`: one frame file → the 512-px network tensor, as
//! `load_images` does it (decode, EXIF orientation, Pillow-exact resize, centre crop, normalise), with
//! Pillow timed on the same file in the same run when `python3` with Pillow is on PATH.
//! Default FILE: both 1920×1080 JPEGs — `benches/data/ffmpeg_testsrc2_1920x1080.jpg` (117 KB, a video
//! frame: `ffmpeg -f lavfi -i testsrc2=size=1920x1080:rate=1 -frames:v 1 -q:v 2`) and the noise-heavy
//! `tests/fixtures/decode/pil_1920x1080.jpg` (925 KB, a worst case for the entropy decoder); default
//! ITERS 30 (after one warm-up).
//! Reports wall ms and process CPU ms per frame for decoding alone, preprocessing a decoded image
//! alone, and the whole `load_image`. CPU ms above wall ms means the resize ran on several threads.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use huprior3r::bench::{cpu_description, process_cpu_seconds};
use huprior3r::preprocess::{decode_image, load_image, preprocess_rgb};

const SIZE: usize = 512;

/// Wall ms and CPU ms per call of `f`, over `iters` calls after one warm-up.
fn time<T>(iters: usize, mut f: impl FnMut() -> T) -> (f64, f64) {
    std::hint::black_box(f());
    let (t0, c0) = (Instant::now(), process_cpu_seconds());
    for _ in 0..iters {
        std::hint::black_box(f());
    }
    let n = iters as f64;
    (
        t0.elapsed().as_secs_f64() * 1e3 / n,
        (process_cpu_seconds() - c0) * 1e3 / n,
    )
}

/// Pillow on the same file: `Image.open(p).convert('RGB').resize(..)` (what the issue's anchor names)
/// and the full load_images path including `exif_transpose`, the crop and the float tensor.
const PILLOW: &str = r#"
import sys, time
import numpy as np
from PIL import Image, ImageOps
p, n, size = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
def resize_only():
    im = Image.open(p).convert('RGB')
    W, H = im.size
    S = max(W, H)
    return im.resize((round(W * size / S), round(H * size / S)), Image.LANCZOS if S > size else Image.BICUBIC)
def decode_only():
    return ImageOps.exif_transpose(Image.open(p)).convert('RGB')
def load_images():
    im = resize_only()
    W, H = im.size
    cx, cy = W // 2, H // 2
    hw, hh = ((2 * cx) // 16) * 8, ((2 * cy) // 16) * 8
    im = im.crop((cx - hw, cy - hh, cx + hw, cy + hh))
    return (np.asarray(im, dtype=np.float32) / 255 - 0.5) / 0.5
for name, f in (("decode", decode_only), ("open+convert+resize", resize_only), ("load_images", load_images)):
    f()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        f()
    print(f"{name} {(time.perf_counter() - t0) * 1e3 / n:.2f} {(time.process_time() - c0) * 1e3 / n:.2f}")
import PIL
print("version", PIL.__version__)
"#;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let files = match args.first() {
        Some(f) => vec![PathBuf::from(f)],
        None => vec![
            root.join("benches/data/ffmpeg_testsrc2_1920x1080.jpg"),
            root.join("tests/fixtures/decode/pil_1920x1080.jpg"),
        ],
    };
    let iters: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    println!("CPU: {}", cpu_description());
    for file in files {
        bench_file(&file, iters);
    }
}

fn bench_file(file: &Path, iters: usize) {
    let img = match decode_image(file) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let pre = preprocess_rgb(&img, SIZE).unwrap();
    println!(
        "\n{}: {}×{} → {}×{} (size {SIZE}), {iters} iterations; decoding on one thread, resizing on up to 4",
        file.display(),
        img.width(),
        img.height(),
        pre.true_shape.1,
        pre.true_shape.0
    );
    println!("{:<34} {:>9} {:>9}", "engine", "wall ms", "CPU ms");
    let rows = [
        (
            "decode (libjpeg-turbo / png)",
            time(iters, || decode_image(file).unwrap()),
        ),
        (
            "resize + crop + normalise",
            time(iters, || preprocess_rgb(&img, SIZE).unwrap()),
        ),
        (
            "load_image (all of it)",
            time(iters, || load_image(file, SIZE).unwrap()),
        ),
    ];
    for (name, (wall, cpu)) in rows {
        println!("{name:<34} {wall:>9.2} {cpu:>9.2}");
    }
    let out = Command::new("python3")
        .args(["-c", PILLOW])
        .arg(file)
        .arg(iters.to_string())
        .arg(SIZE.to_string())
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let version = text.lines().find_map(|l| l.strip_prefix("version ")).unwrap_or("?");
            println!(
                "{:<34} {:>9} {:>9}",
                format!("Pillow {version} (same run)"),
                "wall ms",
                "CPU ms"
            );
            for l in text.lines().filter(|l| !l.starts_with("version")) {
                let p: Vec<&str> = l.rsplitn(3, ' ').collect();
                if p.len() == 3 {
                    println!("{:<34} {:>9} {:>9}", p[2], p[1], p[0]);
                }
            }
        }
        _ => println!("Pillow: not timed (python3 with Pillow and numpy not found)"),
    }
}
