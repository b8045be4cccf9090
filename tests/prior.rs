//! Hybrid depth prior (docs/model.md §11) and depth file loading. CPU only.

#![allow(clippy::too_many_arguments, clippy::needless_range_loop)]

mod common;

use std::path::{Path, PathBuf};

use huprior3r::depth_io::load_depth;
use huprior3r::outputs::write_npy;
use huprior3r::preprocess::target_size;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_geometry::prior::{
    fit_scale_shift, fit_scale_shift_isa, fit_scale_shift_reference, hybrid_prior, report_line, resize_bilinear_map,
    resize_points_to_network, Fallback, Fit, PriorReport, RansacParams,
};

/// A `w × h` frame: mono depth in [1.5, 4.5) everywhere, SMPL = S·mono + B (+ noise) inside a centred
/// ellipse covering about `frac` of the image, with `outliers` of the mask pixels replaced by
/// uniform junk in [0.5, 6).
fn synth(w: usize, h: usize, frac: f64, s: f64, b: f64, noise: f64, outliers: f64, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let mut mono = vec![0f32; w * h];
    let mut smpl = vec![0f32; w * h];
    // Ellipse area = π·a·b = frac·w·h with a/b = w/h.
    let k = (frac / std::f64::consts::PI).sqrt();
    let (ra, rb) = (k * w as f64, k * h as f64);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            mono[i] = rng.range(1.5, 4.5);
            let (dx, dy) = (
                (u as f64 + 0.5 - w as f64 / 2.0) / ra,
                (v as f64 + 0.5 - h as f64 / 2.0) / rb,
            );
            if dx * dx + dy * dy <= 1.0 {
                let n = (f64::from(rng.uniform()) * 2.0 - 1.0) * noise;
                smpl[i] = if f64::from(rng.uniform()) < outliers {
                    rng.range(0.5, 6.0)
                } else {
                    (s * f64::from(mono[i]) + b + n) as f32
                };
            }
        }
    }
    (mono, smpl)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The fast fit, the plain reference and every kernel this CPU has agree bit for bit.
fn fit_all(mono: &[f32], smpl: &[f32], p: &RansacParams) -> Fit {
    let fit = fit_scale_shift(mono, smpl, p);
    let reference = fit_scale_shift_reference(mono, smpl, p);
    assert_eq!(fit, reference, "fast fit differs from the reference");
    for isa in ["generic", "avx2", "avx512"] {
        if let Some(f) = fit_scale_shift_isa(mono, smpl, p, isa) {
            assert_eq!(f, fit, "kernel {isa} differs");
        }
    }
    fit
}

#[test]
fn recovers_scale_shift_with_outliers_and_noise() {
    let (mono, smpl) = synth(160, 120, 0.3, 1.7, 0.3, 2e-4, 0.3, 1);
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.fallback, Fallback::None);
    assert!(rel(fit.s, 1.7) < 2e-4, "{}", report_line(&fit));
    assert!((fit.b - 0.3).abs() < 5e-4, "{}", report_line(&fit));
    assert!(
        fit.inlier_ratio > 0.6 && fit.inlier_ratio < 0.8,
        "{}",
        report_line(&fit)
    );
    assert_eq!(fit.n_invalid, 0);
    assert!(fit.best_iter.is_some());
}

#[test]
fn exact_data_recovers_to_1e9() {
    let (mono, smpl) = synth(80, 60, 0.3, 0.8, -0.2, 0.0, 0.0, 2);
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.fallback, Fallback::None);
    // The SMPL values are f32 roundings of S·x + B: relative error ~6e-8 per pixel, averaging out.
    assert!(
        rel(fit.s, 0.8) < 1e-7 && (fit.b + 0.2).abs() < 1e-7,
        "{}",
        report_line(&fit)
    );
    // Data exactly representable: x, y on a line with exact f32 values.
    let mono: Vec<f32> = (0..500).map(|i| 1.0 + i as f32 / 64.0).collect();
    let smpl: Vec<f32> = mono.iter().map(|&x| 2.0 * x + 0.25).collect();
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert!(
        rel(fit.s, 2.0) < 1e-9 && rel(fit.b, 0.25) < 1e-9,
        "{}",
        report_line(&fit)
    );
    assert_eq!(fit.inlier_ratio, 1.0);
}

#[test]
fn empty_mask_is_no_prior() {
    let mono = vec![2.0f32; 100];
    let smpl = vec![0.0f32; 100];
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(
        (fit.s, fit.b, fit.fallback, fit.n_valid),
        (1.0, 0.0, Fallback::NoPrior, 0)
    );
    assert_eq!(fit.inlier_ratio, 0.0);
    let hp = hybrid_prior(
        &HostTensor::new(&[10, 10], mono.clone()).unwrap(),
        &HostTensor::new(&[10, 10], smpl).unwrap(),
        100.0,
        &RansacParams::default(),
    )
    .unwrap();
    assert_eq!(hp.aligned.data, mono);
    assert!(hp.pts_smpl.data.iter().all(|&v| v == 0.0));
    // All mask pixels invalid: also no prior, SMPL points zero.
    let mono = vec![f32::NAN; 100];
    let smpl = vec![1.0f32; 100];
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!((fit.fallback, fit.n_valid, fit.n_invalid), (Fallback::NoPrior, 0, 100));
}

#[test]
fn one_pixel_is_median() {
    let mut mono = vec![2.0f32; 100];
    let mut smpl = vec![0.0f32; 100];
    mono[37] = 1.6;
    smpl[37] = 2.4;
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.fallback, Fallback::Median);
    assert_eq!(fit.s, f64::from(2.4f32) / f64::from(1.6f32));
    assert_eq!((fit.b, fit.n_valid, fit.inlier_ratio), (0.0, 1, 1.0));
}

#[test]
fn constant_mono_is_median() {
    let (_, smpl) = synth(40, 30, 0.3, 1.0, 0.0, 0.0, 0.0, 3);
    let mono = vec![2.5f32; smpl.len()];
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.fallback, Fallback::Median);
    let mut ys: Vec<f64> = smpl.iter().filter(|&&v| v > 0.0).map(|&v| f64::from(v)).collect();
    ys.sort_by(f64::total_cmp);
    let n = ys.len();
    let med = if n % 2 == 1 {
        ys[n / 2]
    } else {
        (ys[n / 2 - 1] + ys[n / 2]) / 2.0
    };
    assert_eq!(fit.s, med / 2.5);
    assert_eq!(fit.b, 0.0);
}

#[test]
fn negative_slope_is_median() {
    let (mono, smpl) = synth(40, 30, 0.4, -0.5, 5.0, 0.0, 0.0, 4);
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.fallback, Fallback::Median);
    assert!(fit.s > 0.0 && fit.b == 0.0);
}

#[test]
fn seeds_are_deterministic() {
    let (mono, smpl) = synth(120, 90, 0.3, 1.2, 0.1, 3e-4, 0.3, 5);
    let p0 = RansacParams::default();
    let a = fit_scale_shift(&mono, &smpl, &p0);
    let b = fit_scale_shift(&mono, &smpl, &p0);
    assert_eq!(a.s.to_bits(), b.s.to_bits());
    assert_eq!(a.b.to_bits(), b.b.to_bits());
    assert_eq!(a, b);
    let p1 = RansacParams { seed: 12345, ..p0 };
    let c = fit_all(&mono, &smpl, &p1);
    assert_eq!(c.fallback, Fallback::None);
    assert!(rel(c.s, 1.2) < 3e-4 && (c.b - 0.1).abs() < 1e-3, "{}", report_line(&c));
    // Few iterations and a tight tau still agree with the reference.
    for (iters, tau) in [(1, 1e-3), (7, 1e-3), (300, 1e-4), (50, 0.5), (0, 1e-3)] {
        fit_all(&mono, &smpl, &RansacParams { iters, tau, seed: 9 });
    }
}

#[test]
fn filtered_kernel_matches_reference_on_hard_data() {
    // Large magnitudes (f64-only path), tiny depths, clusters of equal values, ties.
    for (scale, seed) in [(1.0f32, 10u64), (1e-4, 11), (1e4, 12), (3e7, 13)] {
        let (mono, smpl) = synth(64, 48, 0.5, 1.1, 0.05, 4e-4, 0.3, seed);
        let mono: Vec<f32> = mono.iter().map(|v| v * scale).collect();
        let smpl: Vec<f32> = smpl.iter().map(|v| v * scale).collect();
        fit_all(&mono, &smpl, &RansacParams::default());
    }
    // Quantised depths: many equal x values and exact ties in the counts.
    let (mono, smpl) = synth(64, 48, 0.5, 1.0, 0.0, 0.0, 0.2, 14);
    let q = |v: &f32| (v * 16.0).round() / 16.0;
    let mono: Vec<f32> = mono.iter().map(q).collect();
    let smpl: Vec<f32> = smpl.iter().map(q).collect();
    fit_all(&mono, &smpl, &RansacParams::default());
    // Residuals right at tau: y = x + tau exactly representable.
    let mono: Vec<f32> = (0..3000).map(|i| 1.0 + (i % 97) as f32 / 128.0).collect();
    let smpl: Vec<f32> = (0..3000)
        .map(|i| mono[i] + if i % 3 == 0 { 0.0 } else { 1.0 / 1024.0 })
        .collect();
    fit_all(
        &mono,
        &smpl,
        &RansacParams {
            tau: 1.0 / 1024.0,
            ..RansacParams::default()
        },
    );
}

#[test]
fn invalid_depths_are_ignored_and_counted() {
    let (mut mono, mut smpl) = synth(60, 40, 0.4, 1.3, 0.2, 0.0, 0.0, 6);
    let mask: Vec<usize> = (0..smpl.len()).filter(|&i| smpl[i] > 0.0).collect();
    let clean = fit_all(&mono, &smpl, &RansacParams::default());
    mono[mask[0]] = f32::NAN;
    mono[mask[1]] = f32::INFINITY;
    mono[mask[2]] = -1.0;
    mono[mask[3]] = 0.0;
    smpl[mask[4]] = f32::INFINITY;
    // Outside the mask: NaN or negative SMPL is not body; bad mono there is not counted.
    smpl[0] = f32::NAN;
    smpl[1] = -2.0;
    mono[2] = f32::NAN;
    let fit = fit_all(&mono, &smpl, &RansacParams::default());
    assert_eq!(fit.n_invalid, 5);
    assert_eq!(fit.n_valid, clean.n_valid - 5);
    assert!(rel(fit.s, 1.3) < 1e-6 && (fit.b - 0.2).abs() < 1e-6);
    let (h, w) = (40, 60);
    let hp = hybrid_prior(
        &HostTensor::new(&[h, w], mono.clone()).unwrap(),
        &HostTensor::new(&[h, w], smpl.clone()).unwrap(),
        70.0,
        &RansacParams::default(),
    )
    .unwrap();
    assert!(hp.aligned.data[mask[0]].is_nan());
    assert_eq!(hp.aligned.data[mask[1]], f32::INFINITY);
    for &i in &[mask[0], mask[1], 2] {
        assert_eq!(&hp.pts_mono.data[3 * i..3 * i + 3], &[0.0, 0.0, 0.0]);
    }
    assert_eq!(&hp.pts_smpl.data[3 * mask[4]..3 * mask[4] + 3], &[0.0, 0.0, 0.0]);
    assert!(hp.pts_mono.data.iter().chain(&hp.pts_smpl.data).all(|v| v.is_finite()));
}

#[test]
fn unprojection_and_normalisation() {
    let (h, w) = (30, 40);
    let (mono, smpl) = synth(w, h, 0.3, 1.5, 0.2, 0.0, 0.0, 7);
    let f = 55.0;
    let hp = hybrid_prior(
        &HostTensor::new(&[h, w], mono.clone()).unwrap(),
        &HostTensor::new(&[h, w], smpl.clone()).unwrap(),
        f,
        &RansacParams::default(),
    )
    .unwrap();
    let (s, b) = (hp.fit.s, hp.fit.b);
    assert_eq!(hp.pts_mono.shape, vec![h, w, 3]);
    for (i, &d) in mono.iter().enumerate() {
        assert_eq!(hp.aligned.data[i], (s * f64::from(d) + b) as f32);
    }
    // Raw points in the closed form, then the per-channel min/max.
    let raw = |z: f32, u: usize, v: usize| {
        let z64 = f64::from(z);
        [
            ((u as f64 - w as f64 / 2.0) * z64 / f) as f32,
            ((v as f64 - h as f64 / 2.0) * z64 / f) as f32,
            z,
        ]
    };
    let mut mn = [f32::INFINITY; 3];
    let mut mx = [f32::NEG_INFINITY; 3];
    for v in 0..h {
        for u in 0..w {
            let p = raw(hp.aligned.data[v * w + u], u, v);
            for c in 0..3 {
                mn[c] = mn[c].min(p[c]);
                mx[c] = mx[c].max(p[c]);
            }
        }
    }
    for &(u, v) in &[(0usize, 0usize), (20, 15), (39, 29), (7, 22), (25, 10)] {
        let i = v * w + u;
        let pm = raw(hp.aligned.data[i], u, v);
        let ps = raw(smpl[i], u, v);
        for c in 0..3 {
            let want = (pm[c] - mn[c]) / (mx[c] - mn[c]);
            assert_eq!(hp.pts_mono.data[3 * i + c], want, "mono ({u},{v}) c{c}");
            let want_s = if smpl[i] > 0.0 {
                (ps[c] - mn[c]) / (mx[c] - mn[c])
            } else {
                0.0
            };
            assert_eq!(hp.pts_smpl.data[3 * i + c], want_s, "smpl ({u},{v}) c{c}");
        }
    }
    // X at the centre column is exactly 0 before normalisation: u = W0/2.
    assert_eq!(raw(2.0, 20, 15), [0.0, 0.0, 2.0]);
    for c in 0..3 {
        let ch: Vec<f32> = hp.pts_mono.data.iter().skip(c).step_by(3).copied().collect();
        assert_eq!(ch.iter().copied().fold(f32::INFINITY, f32::min), 0.0);
        assert_eq!(ch.iter().copied().fold(f32::NEG_INFINITY, f32::max), 1.0);
    }
    for i in 0..h * w {
        if smpl[i] <= 0.0 {
            assert_eq!(&hp.pts_smpl.data[3 * i..3 * i + 3], &[0.0, 0.0, 0.0]);
        }
    }
    // A constant aligned map: Z channel has max − min = 0 < 1e-12, denominator 1.
    let hp = hybrid_prior(
        &HostTensor::new(&[h, w], vec![2.0; h * w]).unwrap(),
        &HostTensor::zeros(&[h, w]),
        f,
        &RansacParams::default(),
    )
    .unwrap();
    assert!(hp.pts_mono.data.iter().skip(2).step_by(3).all(|&z| z == 0.0));
}

#[test]
fn hybrid_prior_errors() {
    let a = HostTensor::zeros(&[4, 5]);
    let b = HostTensor::zeros(&[5, 4]);
    let p = RansacParams::default();
    let e = hybrid_prior(&a, &b, 10.0, &p).unwrap_err().to_string();
    assert!(
        e.contains("d_mono") && e.contains("d_smpl") && e.contains("5×4") && e.contains("4×5"),
        "{e}"
    );
    for f in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = hybrid_prior(&a, &a, f, &p).unwrap_err().to_string();
        assert!(e.contains("focal"), "{e}");
    }
    let e = hybrid_prior(&HostTensor::zeros(&[4, 5, 1]), &a, 10.0, &p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("d_mono") && e.contains("2-D"), "{e}");
}

#[test]
fn report_lines() {
    let (mono, smpl) = synth(40, 30, 0.3, 1.0, 0.0, 0.0, 0.0, 8);
    let fit = fit_scale_shift(&mono, &smpl, &RansacParams::default());
    let line = report_line(&fit);
    assert!(
        line.contains("S=1.0") && line.contains("fallback=none") && line.contains("n_invalid=0"),
        "{line}"
    );
    let r = PriorReport {
        fit,
        focal: 200.0,
        mono_resized_from: Some((15, 20)),
    };
    assert!(r.line().contains("resized from 20×15"), "{}", r.line());
}

fn ramp(h: usize, w: usize, c: usize) -> HostTensor {
    let mut d = Vec::with_capacity(h * w * c);
    for v in 0..h {
        for u in 0..w {
            for ch in 0..c {
                d.push(0.25 + 0.01 * u as f32 - 0.02 * v as f32 + ch as f32);
            }
        }
    }
    HostTensor::new(&[h, w, c], d).unwrap()
}

#[test]
fn resize_points_sizes_constant_and_ramp() {
    for &(w, h, size) in &[
        (1920usize, 1080usize, 512usize),
        (96, 72, 64),
        (48, 36, 64),
        (1080, 1920, 512),
        (64, 48, 64),
    ] {
        let ((rw, rh), (l, t, r, b)) = target_size(w, h, size);
        let pts = HostTensor::new(&[h, w, 3], vec![0.375; h * w * 3]).unwrap();
        let out = resize_points_to_network(&pts, size).unwrap();
        assert_eq!(out.shape, vec![b - t, r - l, 3], "{w}×{h} → {rw}×{rh}");
        let err = out.data.iter().map(|v| (v - 0.375).abs()).fold(0.0, f32::max);
        assert!(err < 1e-6, "constant map moved by {err} ({w}×{h})");
    }
    // Bicubic enlargement of a linear ramp. OpenCV's Keys kernel has a = −0.75, which reproduces
    // constants but not linear functions (its first moment is off by up to 0.047 px), so the ramp is
    // compared with an independent 2-D evaluation of the Keys kernel, and its deviation from the
    // straight ramp with that bound.
    let keys = |d: f64| {
        let (a, d) = (-0.75, d.abs());
        if d <= 1.0 {
            (a + 2.0) * d * d * d - (a + 3.0) * d * d + 1.0
        } else if d < 2.0 {
            a * d * d * d - 5.0 * a * d * d + 8.0 * a * d - 4.0 * a
        } else {
            0.0
        }
    };
    let (w, h, size) = (48, 36, 64);
    let pts = ramp(h, w, 3);
    let out = resize_points_to_network(&pts, size).unwrap();
    let ((rw, rh), (l, t, _, _)) = target_size(w, h, size);
    let (ow, oh) = (out.shape[1], out.shape[0]);
    let (sx, sy) = (w as f64 / rw as f64, h as f64 / rh as f64);
    let (mut worst, mut dev) = (0f64, 0f64);
    for y in 3..oh - 3 {
        for x in 3..ow - 3 {
            let su = ((x + l) as f64 + 0.5) * sx - 0.5;
            let sv = ((y + t) as f64 + 0.5) * sy - 0.5;
            for c in 0..3 {
                let mut want = 0.0;
                for j in (sv.floor() as i64 - 1)..=(sv.floor() as i64 + 2) {
                    for i in (su.floor() as i64 - 1)..=(su.floor() as i64 + 2) {
                        let v = f64::from(pts.data[((j as usize) * w + i as usize) * 3 + c]);
                        want += keys(su - i as f64) * keys(sv - j as f64) * v;
                    }
                }
                let got = f64::from(out.data[(y * ow + x) * 3 + c]);
                worst = worst.max((got - want).abs());
                dev = dev.max((got - (0.25 + 0.01 * su - 0.02 * sv + c as f64)).abs());
            }
        }
    }
    assert!(worst < 2e-6, "bicubic ramp differs from the Keys kernel by {worst}");
    assert!(dev <= 0.047 * 0.03 + 1e-6, "bicubic ramp deviates from linear by {dev}");
    // Errors.
    assert!(resize_points_to_network(&HostTensor::zeros(&[4, 4]), 64).is_err());
    assert!(resize_points_to_network(&HostTensor::zeros(&[0, 4, 3]), 64).is_err());
}

#[test]
fn bilinear_resize_of_depth_maps() {
    let d = HostTensor::new(&[3, 4], (0..12).map(|i| i as f32).collect()).unwrap();
    assert_eq!(resize_bilinear_map(&d, (3, 4)).unwrap(), d);
    let c = HostTensor::new(&[5, 7], vec![2.5; 35]).unwrap();
    let r = resize_bilinear_map(&c, (11, 13)).unwrap();
    assert_eq!(r.shape, vec![11, 13]);
    assert!(r.data.iter().all(|&v| v == 2.5));
    // 2× upsampling of [0, 1] rows: align_corners=False gives 0, 0.25, 0.75, 1.
    let d = HostTensor::new(&[1, 2], vec![0.0, 1.0]).unwrap();
    let r = resize_bilinear_map(&d, (1, 4)).unwrap();
    assert_eq!(r.data, vec![0.0, 0.25, 0.75, 1.0]);
    // 2× downsampling averages pairs.
    let d = HostTensor::new(&[1, 4], vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    assert_eq!(resize_bilinear_map(&d, (1, 2)).unwrap().data, vec![0.5, 2.5]);
    assert!(resize_bilinear_map(&d, (0, 2)).is_err());
}

// ---------------------------------------------------------------------------------------------
// load_depth
// ---------------------------------------------------------------------------------------------

fn tmp_dir(name: &str) -> PathBuf {
    common::scratch("prior", name)
}

fn npy_bytes(descr: &str, fortran: bool, shape: &str, body: &[u8]) -> Vec<u8> {
    let mut dict = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend_from_slice(body);
    out
}

fn load_err(path: &Path, scale: Option<f64>) -> String {
    match load_depth(path, scale) {
        Ok(t) => panic!("{} loaded as {:?}", path.display(), t.shape),
        Err(e) => {
            let s = e.to_string();
            assert!(
                s.contains(&path.display().to_string()),
                "error does not name the file: {s}"
            );
            s
        }
    }
}

#[test]
fn load_depth_npy() {
    let dir = tmp_dir("npy");
    let t = HostTensor::new(&[3, 5], (0..15).map(|i| 0.5 + i as f32).collect()).unwrap();
    let p = dir.join("d.npy");
    write_npy(&p, &t).unwrap();
    assert_eq!(load_depth(&p, None).unwrap(), t);
    let scaled = load_depth(&p, Some(2.0)).unwrap();
    assert_eq!(scaled.data[3], 2.0 * t.data[3]);
    // [H, W, 1] is accepted.
    let p1 = dir.join("d1.npy");
    write_npy(&p1, &HostTensor::new(&[3, 5, 1], t.data.clone()).unwrap()).unwrap();
    assert_eq!(load_depth(&p1, None).unwrap(), t);
    // f8 and u2.
    let body: Vec<u8> = t.data.iter().flat_map(|&v| f64::from(v).to_le_bytes()).collect();
    let p8 = dir.join("d8.npy");
    std::fs::write(&p8, npy_bytes("<f8", false, "(3, 5)", &body)).unwrap();
    assert_eq!(load_depth(&p8, None).unwrap(), t);
    let body: Vec<u8> = (0..15u16).flat_map(|v| (v * 1000).to_le_bytes()).collect();
    let pu = dir.join("du2.npy");
    std::fs::write(&pu, npy_bytes("<u2", false, "(3, 5)", &body)).unwrap();
    let u = load_depth(&pu, Some(0.001)).unwrap();
    assert_eq!(u.shape, vec![3, 5]);
    assert!((u.data[7] - 7.0).abs() < 1e-6);
    // Errors.
    let f4: Vec<u8> = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("fortran", npy_bytes("<f4", true, "(3, 5)", &f4), "Fortran"),
        ("three_d", npy_bytes("<f4", false, "(3, 5, 1, 1)", &f4), "2-D"),
        ("one_d", npy_bytes("<f4", false, "(15,)", &f4), "2-D"),
        ("rgb", npy_bytes("<f4", false, "(1, 5, 3)", &f4), "2-D"),
        ("truncated", npy_bytes("<f4", false, "(3, 5)", &f4[..40]), "truncated"),
        ("complex", npy_bytes("<c8", false, "(3, 5)", &f4), "dtype"),
        ("bigendian", npy_bytes(">f4", false, "(3, 5)", &f4), "big-endian"),
        (
            "header_cut",
            npy_bytes("<f4", false, "(3, 5)", &f4)[..30].to_vec(),
            "truncated",
        ),
        ("junk", b"hello world".to_vec(), "not a depth map"),
        ("empty", Vec::new(), "empty"),
    ];
    for (name, bytes, want) in cases {
        let p = dir.join(format!("{name}.npy"));
        std::fs::write(&p, bytes).unwrap();
        let e = load_err(&p, None);
        assert!(e.contains(want), "{name}: {e}");
    }
    let e = load_err(&dir.join("missing.npy"), None);
    assert!(e.contains("I/O"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn load_depth_png() {
    let dir = tmp_dir("png");
    let (w, h) = (7u32, 4u32);
    let raw: Vec<u16> = (0..w * h).map(|i| (i * 2000) as u16).collect();
    let p = dir.join("d16.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, raw.clone())
        .unwrap()
        .save(&p)
        .unwrap();
    let d = load_depth(&p, Some(0.001)).unwrap();
    assert_eq!(d.shape, vec![4, 7]);
    for (a, &b) in d.data.iter().zip(&raw) {
        assert_eq!(*a, (f64::from(b) * 0.001) as f32);
    }
    let e = load_err(&p, None);
    assert!(e.contains("depth scale"), "{e}");
    let p8 = dir.join("d8.png");
    image::GrayImage::from_raw(w, h, (0..w * h).map(|i| i as u8).collect())
        .unwrap()
        .save(&p8)
        .unwrap();
    assert_eq!(load_depth(&p8, Some(1.0)).unwrap().data[5], 5.0);
    let prgb = dir.join("rgb.png");
    image::RgbImage::new(w, h).save(&prgb).unwrap();
    let e = load_err(&prgb, Some(1.0));
    assert!(e.contains("grayscale"), "{e}");
    let bytes = std::fs::read(&p).unwrap();
    let pt = dir.join("trunc.png");
    std::fs::write(&pt, &bytes[..bytes.len() / 2]).unwrap();
    load_err(&pt, Some(1.0));
    std::fs::remove_dir_all(&dir).ok();
}

// ---------------------------------------------------------------------------------------------
// Golden cases (tools/reference/prior_ref.py, numpy f64 + cv2)
// ---------------------------------------------------------------------------------------------

fn fixture_dir() -> PathBuf {
    common::fixture("prior_cases")
}

fn read_tensors(path: &Path) -> std::collections::HashMap<String, HostTensor> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, v)| {
            assert_eq!(v.dtype(), safetensors::Dtype::F32, "{name}");
            let data: Vec<f32> = v
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            (name, HostTensor::new(v.shape(), data).unwrap())
        })
        .collect()
}

/// Max-abs difference over the pixels where the reference is finite, relative to max |ref|, and
/// a check that our map is (0,0,0) wherever the reference is not finite (our documented choice).
fn map_err(name: &str, ours: &HostTensor, golden: &HostTensor) -> f64 {
    assert_eq!(ours.shape, golden.shape, "{name}");
    let mut worst = 0f64;
    let mut gmax = 0f64;
    for (&a, &g) in ours.data.iter().zip(&golden.data) {
        if g.is_finite() {
            worst = worst.max((f64::from(a) - f64::from(g)).abs());
            gmax = gmax.max(f64::from(g).abs());
        } else if name != "aligned" {
            assert_eq!(a, 0.0, "{name}: non-finite reference pixel should be 0 here");
        } else {
            assert!(a.is_nan() && g.is_nan() || a == g, "{name}: {a} vs {g}");
        }
    }
    worst / gmax.max(1e-30)
}

#[test]
fn golden_prior_cases() {
    let dir = fixture_dir();
    let cases: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cases.json")).unwrap()).unwrap();
    let cases = cases.as_object().unwrap();
    assert!(cases.len() >= 9);
    // The sampler: R(0..7) for a few seeds.
    let sm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("splitmix64.json")).unwrap()).unwrap();
    for (seed, vals) in sm.as_object().unwrap() {
        let mut rng = Rng::new(seed.parse().unwrap());
        for v in vals.as_array().unwrap() {
            assert_eq!(rng.next_u64(), v.as_u64().unwrap(), "seed {seed}");
        }
    }
    for (name, c) in cases {
        let t = read_tensors(&dir.join(format!("{name}.safetensors")));
        let params = RansacParams {
            iters: c["iters"].as_u64().unwrap() as usize,
            tau: c["tau"].as_f64().unwrap(),
            seed: c["seed"].as_u64().unwrap(),
        };
        let focal = c["focal"].as_f64().unwrap();
        let hp = hybrid_prior(&t["d_mono"], &t["d_smpl"], focal, &params).unwrap();
        let fit = &hp.fit;
        assert_eq!(
            fit,
            &fit_scale_shift_reference(&t["d_mono"].data, &t["d_smpl"].data, &params),
            "{name}"
        );
        assert_eq!(fit.fallback.name(), c["fallback"].as_str().unwrap(), "{name}");
        assert_eq!(fit.n_valid as u64, c["n_valid"].as_u64().unwrap(), "{name}");
        let best = c["best_iter"].as_i64().unwrap();
        if fit.fallback == Fallback::None {
            assert_eq!(fit.best_iter.map(|v| v as i64), Some(best), "{name}");
        }
        let (gs, gb) = (c["S"].as_f64().unwrap(), c["B"].as_f64().unwrap());
        let es = rel(fit.s, gs);
        let eb = if gb == 0.0 { fit.b.abs() } else { rel(fit.b, gb) };
        assert!(
            es <= 1e-9 && eb <= 1e-9,
            "{name}: S {} vs {gs} ({es:e}), B {} vs {gb} ({eb:e})",
            fit.s,
            fit.b
        );
        assert_eq!(fit.inlier_ratio, c["inlier_ratio"].as_f64().unwrap(), "{name}");
        let mut line = format!("{name}: S rel {es:.1e}, B rel {eb:.1e}");
        for key in ["aligned", "pts_mono", "pts_smpl"] {
            let e = map_err(
                key,
                if key == "aligned" {
                    &hp.aligned
                } else if key == "pts_mono" {
                    &hp.pts_mono
                } else {
                    &hp.pts_smpl
                },
                &t[key],
            );
            assert!(e <= 1e-5, "{name} {key}: {e:e}");
            line.push_str(&format!(", {key} {e:.1e}"));
        }
        if let Some(size) = c.get("net_size").and_then(|v| v.as_u64()) {
            for (src, key) in [(&hp.pts_mono, "pts_mono_net"), (&hp.pts_smpl, "pts_smpl_net")] {
                let ours = resize_points_to_network(src, size as usize).unwrap();
                let e = map_err(key, &ours, &t[key]);
                line.push_str(&format!(
                    ", {key} ({}) {e:.1e}",
                    c["net_interp"].as_str().unwrap_or("?")
                ));
                assert!(e <= 1e-5, "{name} {key}: {e:e}");
                // The resize alone, on the fixture's own f32 input: cv2 INTER_LANCZOS4 is
                // reproduced bit for bit; INTER_CUBIC here goes to IPP in the wheel, which
                // crate::cv_resize does not reproduce (a few ULP).
                let src_key = key.trim_end_matches("_net");
                let alone = resize_points_to_network(&t[src_key], size as usize).unwrap();
                let differ = alone
                    .data
                    .iter()
                    .zip(&t[key].data)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                line.push_str(&format!(", {key} alone {differ} values differ"));
                if c["net_interp"].as_str() == Some("lanczos4") {
                    assert_eq!(
                        differ, 0,
                        "{name} {key}: resize of the fixture input is not bit-identical to cv2"
                    );
                }
            }
        }
        eprintln!("{line}");
    }
}

#[test]
fn wrong_input_kind_is_input_error() {
    let e = hybrid_prior(
        &HostTensor::zeros(&[0, 3]),
        &HostTensor::zeros(&[0, 3]),
        1.0,
        &RansacParams::default(),
    )
    .unwrap_err();
    assert!(matches!(e, huprior3r_geometry::Error::Input { .. }), "{e}");
}
