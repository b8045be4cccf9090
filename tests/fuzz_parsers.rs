//! Property and fuzz tests of every parser and writer we own, on stable Rust with the project's
//! seeded RNG (fixed seeds, an iteration cap and a time bound per parser, so a run is repeatable
//! and fast): random valid inputs round-trip (NPY, NPZ members, TUM, focals, PLY, depth NPY and
//! 16-bit PNG), and random mutations of valid files (byte flips, cuts, splices, header fields set
//! to extremes) are either parsed or refused with an error, never a panic, for NPY, NPZ,
//! safetensors headers, config JSON with `Infinity` tokens, TUM text, focals JSON and PNG/JPEG
//! image bytes.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use huprior3r::eval::npy::parse_npz_member;
use huprior3r::eval::pose::{format_tum, parse_tum};
use huprior3r::npy::parse_npy;
use huprior3r::outputs::{npy_header, write_npy};
use huprior3r::validate::parse_focals;
use huprior3r_core::{HostTensor, Rng};
mod common;
use common::{fixture, scratch};

/// Iterations per fuzz loop, and the loop's time bound.
const ITERS: usize = 2000;
const BOUND: Duration = Duration::from_secs(3);

/// Runs `f` on `ITERS` inputs from `make` (or until `BOUND`); a panic fails with the input.
fn fuzz<T: std::fmt::Debug>(what: &str, seed: u64, mut make: impl FnMut(&mut Rng) -> T, f: impl Fn(&T)) {
    let mut rng = Rng::new(seed);
    let t = Instant::now();
    let mut n = 0;
    while n < ITERS && t.elapsed() < BOUND {
        let input = make(&mut rng);
        if catch_unwind(AssertUnwindSafe(|| f(&input))).is_err() {
            let shown = format!("{input:?}");
            panic!("{what}: panicked on input {}", &shown[..shown.len().min(2000)]);
        }
        n += 1;
    }
    eprintln!("{what}: {n} inputs in {:.2} s", t.elapsed().as_secs_f64());
    assert!(n >= 50, "{what}: only {n} inputs within the bound");
}

/// A mutation of `base`: flipped bytes, a cut, a splice of random bytes, or a duplicated run.
fn mutate(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            b.push(rng.below(256) as u8);
            continue;
        }
        let i = rng.below(b.len());
        match rng.below(5) {
            0 => b[i] ^= 1 << rng.below(8),
            1 => b[i] = [0, 0xff, 0x7f, 0x80, b'9', b'-'][rng.below(6)],
            2 => b.truncate(i),
            3 => {
                let extra: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.below(256) as u8).collect();
                b.splice(i..i, extra);
            }
            _ => {
                let end = (i + 1 + rng.below(32)).min(b.len());
                let run = b[i..end].to_vec();
                b.splice(i..i, run);
            }
        }
    }
    b
}

fn random_tensor(rng: &mut Rng) -> HostTensor {
    let rank = 1 + rng.below(3);
    let shape: Vec<usize> = (0..rank).map(|_| rng.below(7)).collect();
    let n: usize = shape.iter().product();
    let data = (0..n)
        .map(|_| match rng.below(10) {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => -0.0,
            3 => f32::MIN_POSITIVE / 4.0,
            _ => rng.range(-1e6, 1e6),
        })
        .collect();
    HostTensor::new(&shape, data).unwrap()
}

fn npy_bytes(t: &HostTensor) -> Vec<u8> {
    let mut b = npy_header(&t.shape);
    for x in &t.data {
        b.extend_from_slice(&x.to_le_bytes());
    }
    b
}

#[test]
fn npy_round_trips_and_survives_mutation() {
    let dir = scratch("fuzz", "npy");
    fuzz("npy round trip", 1, random_tensor, |t| {
        let p = dir.join("t.npy");
        write_npy(&p, t).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(bytes, npy_bytes(t), "the writer's bytes");
        let a = parse_npy(&bytes, "t.npy").unwrap();
        assert_eq!(a.shape, t.shape);
        for (x, y) in a.data.iter().zip(&t.data) {
            assert_eq!((*x as f32).to_bits(), y.to_bits());
        }
    });
    let base = npy_bytes(&HostTensor::new(&[3, 4], (0..12).map(|i| i as f32).collect()).unwrap());
    fuzz(
        "npy mutations",
        2,
        |rng| mutate(rng, &base),
        |b| {
            if let Ok(a) = parse_npy(b, "m.npy") {
                assert_eq!(a.data.len(), a.shape.iter().product::<usize>());
            }
        },
    );
    // Header dictionaries with extreme shapes and odd dtypes: refused or parsed, never allocated.
    let shapes = [
        "(18446744073709551615,)",
        "(4294967296, 4294967296)",
        "()",
        "(0,)",
        "(-1,)",
        "(3,4",
        "(1,2,3,4,5,6,7,8,9)",
    ];
    let dtypes = ["<f4", "<f8", "|u1", ">f4", "<c8", "<U3", "|O", "<f2", "<i8", "|b1"];
    fuzz(
        "npy headers",
        3,
        |rng| {
            let dict = format!(
                "{{'descr': '{}', 'fortran_order': {}, 'shape': {}, }}",
                dtypes[rng.below(dtypes.len())],
                ["False", "True", "0"][rng.below(3)],
                shapes[rng.below(shapes.len())]
            );
            let mut b = b"\x93NUMPY".to_vec();
            b.push([1u8, 2, 3, 9][rng.below(4)]);
            b.push(0);
            if b[6] == 1 {
                b.extend_from_slice(&(dict.len() as u16).to_le_bytes());
            } else {
                b.extend_from_slice(&(dict.len() as u32).to_le_bytes());
            }
            b.extend_from_slice(dict.as_bytes());
            b.extend((0..rng.below(64)).map(|_| rng.below(256) as u8));
            b
        },
        |b| {
            let _ = parse_npy(b, "h.npy");
        },
    );
}

/// An uncompressed zip of NPY members, as `np.savez` writes it (local headers only, which is
/// what the reader walks).
fn npz(members: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut z = Vec::new();
    for (name, data) in members {
        z.extend_from_slice(&[0x50, 0x4b, 0x03, 0x04, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        z.extend_from_slice(&[0; 4]); // crc (not checked)
        z.extend_from_slice(&(data.len() as u32).to_le_bytes());
        z.extend_from_slice(&(data.len() as u32).to_le_bytes());
        z.extend_from_slice(&(name.len() as u16 + 4).to_le_bytes());
        z.extend_from_slice(&0u16.to_le_bytes());
        z.extend_from_slice(name.as_bytes());
        z.extend_from_slice(b".npy");
        z.extend_from_slice(data);
    }
    z
}

#[test]
fn npz_members_round_trip_and_survive_mutation() {
    fuzz(
        "npz round trip",
        4,
        |rng| (random_tensor(rng), random_tensor(rng)),
        |(a, b)| {
            let z = npz(&[("depth", npy_bytes(a)), ("mask", npy_bytes(b))]);
            for (name, t) in [("depth", a), ("mask", b)] {
                let got = parse_npz_member(&z, "x.npz", name).unwrap();
                assert_eq!(got.shape, t.shape);
                assert!(got
                    .data
                    .iter()
                    .zip(&t.data)
                    .all(|(x, y)| (*x as f32).to_bits() == y.to_bits()));
            }
            let e = parse_npz_member(&z, "x.npz", "nope").unwrap_err().to_string();
            assert!(e.contains("x.npz") && e.contains("depth.npy"), "{e}");
        },
    );
    let base = npz(&[
        ("depth", npy_bytes(&HostTensor::new(&[2, 3], vec![1.0; 6]).unwrap())),
        ("mask", npy_bytes(&HostTensor::new(&[2], vec![0.0; 2]).unwrap())),
    ]);
    fuzz(
        "npz mutations",
        5,
        |rng| {
            let mut b = mutate(rng, &base);
            if rng.below(4) == 0 && b.len() > 30 {
                // the 32-bit size field set to the zip64 marker, with or without an extra field
                b[18..22].copy_from_slice(&[0xff; 4]);
                // and an extra field that may run past the end of the file
                let elen = rng.below(64) as u16;
                b[28..30].copy_from_slice(&elen.to_le_bytes());
                b.truncate(30 + rng.below(b.len() - 29));
            }
            b
        },
        |b| {
            let _ = parse_npz_member(b, "m.npz", "depth");
            let _ = parse_npz_member(b, "m.npz", "mask");
        },
    );
}

#[test]
fn safetensors_headers_survive_mutation() {
    use huprior3r_model::weights::{SafetensorsFile, WeightSource};
    let dir = scratch("fuzz", "safetensors");
    let base = std::fs::read(fixture("dust3r_tiny_linear/outputs.safetensors")).unwrap();
    let hlen = u64::from_le_bytes(base[..8].try_into().unwrap()) as usize;
    let header = base[..8 + hlen].to_vec();
    fuzz(
        "safetensors headers",
        6,
        |rng| {
            let mut b = match rng.below(3) {
                // mutate the header only, then the payload follows unchanged
                0 => {
                    let mut h = mutate(rng, &header[8..]);
                    let mut b = (h.len() as u64).to_le_bytes().to_vec();
                    b.append(&mut h);
                    b.extend_from_slice(&base[8 + hlen..]);
                    b
                }
                // a length field that lies
                1 => {
                    let mut b = base.clone();
                    let lie = [u64::MAX, u64::MAX / 2, (base.len() * 2) as u64, 0, 1][rng.below(5)];
                    b[..8].copy_from_slice(&lie.to_le_bytes());
                    b
                }
                _ => mutate(rng, &base[..(8 + hlen + 64).min(base.len())]),
            };
            b.truncate(b.len().min(1 << 20));
            b
        },
        |b| {
            let p = dir.join("m.safetensors");
            std::fs::write(&p, b).unwrap();
            if let Ok(f) = SafetensorsFile::open(&p) {
                for n in f.names() {
                    let _ = f.get(&n, &[1]);
                }
            }
        },
    );
}

#[test]
fn config_json_with_infinity_tokens_survives_mutation() {
    let base = std::fs::read_to_string(fixture("dust3r_tiny_linear/config.json")).unwrap();
    assert!(huprior3r_model::Config::from_json(&base, "config.json").is_ok());
    let tokens = [
        "Infinity",
        "-Infinity",
        "NaN",
        "1e999",
        "-1",
        "0",
        "\"Infinity\"",
        "null",
        "[]",
        "{}",
    ];
    fuzz(
        "config JSON",
        7,
        |rng| {
            if rng.below(2) == 0 {
                String::from_utf8_lossy(&mutate(rng, base.as_bytes())).to_string()
            } else {
                // a number or string value replaced by a special token
                let mut s = base.clone();
                let starts: Vec<usize> = s.match_indices(": ").map(|(i, _)| i + 2).collect();
                let i = starts[rng.below(starts.len())];
                let end = s[i..].find([',', '}', '\n']).map_or(s.len(), |e| i + e);
                s.replace_range(i..end, tokens[rng.below(tokens.len())]);
                s
            }
        },
        |s| {
            let _ = huprior3r_model::Config::from_json(s, "config.json");
        },
    );
}

#[test]
fn tum_round_trips_sorts_refuses_duplicates_and_survives_mutation() {
    fuzz(
        "tum round trip",
        8,
        |rng| {
            let n = 1 + rng.below(12);
            let mut lines = Vec::new();
            let mut stamps: Vec<f64> = (0..n).map(|k| k as f64 * 0.5 + rng.uniform_f64() * 0.1).collect();
            // shuffle: the parser must sort
            for k in (1..n).rev() {
                stamps.swap(k, rng.below(k + 1));
            }
            for t in &stamps {
                let q: Vec<f64> = (0..4).map(|_| rng.uniform_f64() * 2.0 - 1.0 + 1e-3).collect();
                lines.push(format!(
                    "{t} {} {} {} {} {} {} {}",
                    rng.uniform_f64(),
                    rng.uniform_f64(),
                    rng.uniform_f64(),
                    q[0],
                    q[1],
                    q[2],
                    q[3]
                ));
            }
            lines.join("\n")
        },
        |text| {
            let a = parse_tum(text, "t.txt").unwrap();
            assert!(a.stamps.windows(2).all(|w| w[0] < w[1]), "sorted");
            let b = parse_tum(&format_tum(&a), "t2.txt").unwrap();
            assert_eq!(a.stamps, b.stamps);
            for (p, q) in a.poses.iter().zip(&b.poses) {
                assert!((p - q).abs().max() < 1e-9, "{p} vs {q}");
            }
            // a duplicated line is refused naming the timestamp
            let first = text.lines().next().unwrap();
            let dup = format!("{text}\n{first}");
            let e = parse_tum(&dup, "d.txt").unwrap_err().to_string();
            assert!(e.contains("d.txt") && e.contains("twice"), "{e}");
        },
    );
    let base = "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n1.5 1 2 3 0 0 0.7071 0.7071\n3 1e3 -2 0.5 0.1 0.2 0.3 0.9\n";
    fuzz(
        "tum mutations",
        9,
        |rng| String::from_utf8_lossy(&mutate(rng, base.as_bytes())).to_string(),
        |s| {
            if let Ok(t) = parse_tum(s, "m.txt") {
                assert_eq!(t.stamps.len(), t.poses.len());
                assert!(t.stamps.windows(2).all(|w| w[0] < w[1]));
            }
        },
    );
}

#[test]
fn focals_json_parses_or_names_the_frame() {
    let values = [
        "60", "60.5", "-1", "0", "1e400", "\"60\"", "null", "true", "[60]", "{}", "1e-300",
    ];
    fuzz(
        "focals",
        10,
        |rng| {
            let n = rng.below(5);
            let body: Vec<String> = (0..n)
                .map(|k| format!("\"frame{k}\": {}", values[rng.below(values.len())]))
                .collect();
            let s = format!("{{{}}}", body.join(", "));
            if rng.below(3) == 0 {
                String::from_utf8_lossy(&mutate(rng, s.as_bytes())).to_string()
            } else {
                s
            }
        },
        |s| {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(s) else {
                return;
            };
            match parse_focals(&v, "f.json") {
                Ok(m) => {
                    for (k, f) in &m {
                        assert!(f.is_finite() && *f > 0.0, "{k}: {f}");
                        assert_eq!(v[k].as_f64(), Some(*f));
                    }
                    assert_eq!(m.len(), v.as_object().unwrap().len());
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.contains("f.json"), "{e}");
                    if v.is_object() {
                        assert!(e.contains("frame"), "an entry's error names its frame: {e}");
                    }
                }
            }
        },
    );
}

/// Reads back a binary PLY as [`huprior3r::reconstruct::write_ply`] writes it.
fn read_ply(b: &[u8]) -> Vec<([f32; 3], [u8; 3])> {
    let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&b[..end]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(b.len() - end, n * 15);
    b[end..]
        .chunks_exact(15)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap());
            ([f(0), f(4), f(8)], [c[12], c[13], c[14]])
        })
        .collect()
}

#[test]
fn ply_and_depth_writers_round_trip() {
    let dir = scratch("fuzz", "writers");
    fuzz(
        "ply round trip",
        11,
        |rng| {
            (0..rng.below(200))
                .map(|_| {
                    (
                        [rng.range(-1e3, 1e3), rng.range(-1e3, 1e3), rng.range(0.0, 1e3)],
                        [rng.below(256) as u8, rng.below(256) as u8, rng.below(256) as u8],
                    )
                })
                .collect::<Vec<_>>()
        },
        |pts| {
            let p = dir.join("c.ply");
            huprior3r::reconstruct::write_ply(&p, pts).unwrap();
            let got = read_ply(&std::fs::read(&p).unwrap());
            assert_eq!(got.len(), pts.len());
            for (a, b) in got.iter().zip(pts) {
                assert_eq!(a.1, b.1);
                assert!(a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()));
            }
        },
    );
    fuzz(
        "depth NPY and 16-bit PNG round trip",
        12,
        |rng| {
            let (h, w) = (1 + rng.below(20), 1 + rng.below(20));
            let data = (0..h * w)
                .map(|_| match rng.below(8) {
                    0 => f32::NAN,
                    1 => -1.0,
                    2 => 0.0,
                    3 => 100.0, // beyond the PNG's 65.535 range: clamped
                    _ => rng.range(0.0, 65.0),
                })
                .collect();
            HostTensor::new(&[h, w], data).unwrap()
        },
        |d| {
            let npy = dir.join("d.npy");
            write_npy(&npy, d).unwrap();
            let back = huprior3r::depth_io::load_depth(&npy, None).unwrap();
            assert_eq!(back.shape, d.shape);
            assert!(back.data.iter().zip(&d.data).all(|(x, y)| x.to_bits() == y.to_bits()));
            let png = dir.join("d.png");
            huprior3r::reconstruct::write_depth_png(&png, d).unwrap();
            let back = huprior3r::depth_io::load_depth(&png, Some(huprior3r::reconstruct::DEPTH_PNG_SCALE)).unwrap();
            assert_eq!(back.shape, d.shape);
            for (x, y) in back.data.iter().zip(&d.data) {
                let want = if y.is_finite() && *y > 0.0 { y.min(65.535) } else { 0.0 };
                // half a PNG step, plus the f32 spacing of both sides near 65
                assert!((x - want).abs() <= 0.0005 + 2e-5, "{x} vs {y}");
            }
        },
    );
}

#[test]
fn image_bytes_decode_or_are_refused_never_panic() {
    let frames = fixture("dust3r_tiny_linear");
    let png = std::fs::read(frames.join("imgA.png")).unwrap();
    let jpg_dir = fixture("decode");
    let jpg = std::fs::read(jpg_dir.join("cjpeg_411.jpg")).unwrap();
    for (what, base, seed) in [("png mutations", png, 13), ("jpeg mutations", jpg, 14)] {
        fuzz(
            what,
            seed,
            |rng| mutate(rng, &base),
            |b| {
                if let Ok(img) = huprior3r::decode::decode_image_bytes(b, "m") {
                    assert!(img.width() > 0 && img.height() > 0);
                }
                let _ = huprior3r::decode::probe_image_bytes(b, "m");
                let _ = huprior3r::limits::decode_limited(b, "m");
            },
        );
    }
}
