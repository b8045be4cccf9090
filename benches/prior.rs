//! `cargo bench --bench prior`: the hybrid depth prior on synthetic 1920×1080 frames, one thread.
//! A person-sized ellipse covers about 10 % or 30 % of the frame; 70 % of its pixels follow
//! `d_smpl = 1.3·d_mono + 0.2` with ±0.8 mm noise (inside tau = 1 mm), 30 % are outliers. Reports
//! wall ms per frame and process CPU ms per frame for the RANSAC fit alone (fast kernel and the
//! plain f64 reference) and for the whole `hybrid_prior` (steps 1–4), plus the step-5 resize to 512.

use std::time::Instant;

use huprior3r::bench::process_cpu_seconds;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_geometry::prior::{
    fit_scale_shift, fit_scale_shift_isa, fit_scale_shift_reference, hybrid_prior, report_line,
    resize_points_to_network, RansacParams,
};

fn frame(w: usize, h: usize, frac: f64, seed: u64) -> (HostTensor, HostTensor) {
    let mut rng = Rng::new(seed);
    let mut mono = vec![0f32; w * h];
    let mut smpl = vec![0f32; w * h];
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
                smpl[i] = if rng.uniform() < 0.3 {
                    rng.range(0.5, 6.0)
                } else {
                    (1.3 * f64::from(mono[i]) + 0.2 + f64::from(rng.range(-8e-4, 8e-4))) as f32
                };
            }
        }
    }
    (
        HostTensor::new(&[h, w], mono).unwrap(),
        HostTensor::new(&[h, w], smpl).unwrap(),
    )
}

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut out = f(); // warm-up
    let (t0, c0) = (Instant::now(), process_cpu_seconds());
    for _ in 0..reps {
        out = f();
    }
    let wall = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let cpu = (process_cpu_seconds() - c0) * 1e3 / reps as f64;
    (wall, cpu, out)
}

fn main() {
    let p = RansacParams::default();
    let (w, h) = (1920, 1080);
    println!(
        "hybrid prior, {w}×{h}, iters {} tau {}, one thread (wall ms / CPU ms per frame)",
        p.iters, p.tau
    );
    for frac in [0.1, 0.3] {
        let (mono, smpl) = frame(w, h, frac, 1);
        let (wall, cpu, fit) = time(5, || fit_scale_shift(&mono.data, &smpl.data, &p));
        println!("mask {:>3.0}%: {}", frac * 100.0, report_line(&fit));
        println!("  ransac (fast, best kernel)      {wall:8.1} ms  cpu {cpu:8.1} ms");
        for isa in ["avx2", "generic"] {
            let (wall, cpu, f2) = time(2, || fit_scale_shift_isa(&mono.data, &smpl.data, &p, isa));
            if let Some(f2) = f2 {
                assert_eq!(f2, fit);
                println!("  ransac (fast, {isa:<8} kernel)   {wall:8.1} ms  cpu {cpu:8.1} ms");
            }
        }
        let (wall, cpu, rf) = time(1, || fit_scale_shift_reference(&mono.data, &smpl.data, &p));
        assert_eq!(rf, fit);
        println!("  ransac (plain f64 reference)    {wall:8.1} ms  cpu {cpu:8.1} ms");
        let (wall, cpu, hp) = time(5, || hybrid_prior(&mono, &smpl, 1500.0, &p).unwrap());
        println!("  hybrid_prior (steps 1-4)        {wall:8.1} ms  cpu {cpu:8.1} ms");
        let (wall, cpu, _) = time(3, || {
            (
                resize_points_to_network(&hp.pts_mono, 512).unwrap(),
                resize_points_to_network(&hp.pts_smpl, 512).unwrap(),
            )
        });
        println!("  step 5: both maps to 512 (Lanczos4) {wall:8.1} ms  cpu {cpu:8.1} ms");
    }
}
