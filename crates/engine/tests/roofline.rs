//! The roofline micro-kernels on the test adapter (lavapipe in CI), each against an independent
//! CPU computation: the FMA chains against the recurrence, the streams against sums of what was
//! uploaded, read in the documented order. Then one small `measure`, and its errors for bad
//! options. Rates are printed, never asserted beyond "positive": speed lives in benchmarks.

use huprior3r_engine::ops::cases::test_device;
use huprior3r_engine::roofline::{self, RooflineOptions};
use huprior3r_engine::Error;

/// The FMA kernels' output for invocation `i`: chain c starts at (i mod 1024)/1024 + c/8 and
/// takes 8·iters steps of x ← x·a + b; the chains are summed in order.
fn fma_want(i: u32, chains: u32, iters: u32, a: f32, b: f32) -> f32 {
    let mut sum = 0.0f32;
    for c in 0..chains {
        let mut x = (i % 1024) as f32 / 1024.0 + c as f32 / 8.0;
        for _ in 0..8 * iters {
            x = x.mul_add(a, b);
        }
        sum += x;
    }
    sum
}

#[test]
fn fma_kernels_match_the_cpu_recurrence() {
    let (_lock, dev) = test_device();
    // 1100 invocations: a partial last workgroup, and start values that wrap at 1024.
    let (count, iters, a, b) = (1100u32, 19u32, 0.99f32, 0.01f32);
    for chains in roofline::FMA_CHAINS {
        let got = roofline::run_fma(&dev, chains, count, iters, a, b).unwrap();
        assert_eq!(got.len(), count as usize);
        let mut worst = 0.0f32;
        for (i, &g) in got.iter().enumerate() {
            let want = fma_want(i as u32, chains, iters, a, b);
            worst = worst.max((g - want).abs() / want.abs());
        }
        println!("fma_c{chains}: max relative error {worst:e}");
        // 152 steps towards the fixed point 1 keep 0.99^152 ≈ 22 % of each start's distance from
        // it: a fused or unfused FMA differs by a few ulps, a missing or extra step by ~1e-3.
        assert!(worst < 1e-5, "fma_c{chains}: max relative error {worst}");
    }
    let e = roofline::run_fma(&dev, 10, 64, 1, a, b).unwrap_err();
    assert!(matches!(&e, Error::Input { name, .. } if name == "chains"), "{e}");
}

/// Values that differ element by element so a misplaced read changes the sum.
fn data(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 7919) % 101) as f32 - 50.0).collect()
}

#[test]
fn storage_stream_sums_what_each_invocation_reads() {
    let (_lock, dev) = test_device();
    let (count, iters) = (192usize, 12usize);
    let d = data(count * iters * 4);
    let got = roofline::run_stream_storage(&dev, &d, count as u32).unwrap();
    for (i, &g) in got.iter().enumerate() {
        let want: f32 = (0..iters).flat_map(|k| &d[(i + k * count) * 4..][..4]).sum();
        assert_eq!(g, want, "invocation {i}");
    }
    let e = roofline::run_stream_storage(&dev, &d[..d.len() - 4], count as u32).unwrap_err();
    assert!(matches!(&e, Error::Input { name, .. } if name == "stream"), "{e}");
}

#[test]
fn texture_stream_sums_what_each_invocation_reads() {
    let (_lock, dev) = test_device();
    let (width, rows, iters) = (32usize, 4usize, 8usize);
    let d = data(width * rows * iters * 4);
    let got = roofline::run_stream_texture(&dev, &d, width as u32, rows as u32).unwrap();
    assert_eq!(got.len(), width * rows);
    for (i, &g) in got.iter().enumerate() {
        let (x, y0) = (i % width, i / width);
        let want: f32 = (0..iters)
            .flat_map(|k| &d[((y0 + k * rows) * width + x) * 4..][..4])
            .sum();
        assert_eq!(g, want, "invocation {i} (column {x}, first row {y0})");
    }
    let e = roofline::run_stream_texture(&dev, &d, width as u32, 3).unwrap_err();
    assert!(matches!(&e, Error::Input { name, .. } if name == "stream"), "{e}");
}

#[test]
fn a_small_measurement_reports_every_kernel() {
    let (_lock, dev) = test_device();
    let opts = RooflineOptions {
        target_s: 0.01,
        runs: 1,
        stream_bytes: 4 << 20,
        fma_invocations: 1 << 14,
        cpu_seconds: None,
    };
    let r = roofline::measure(&dev, &opts).unwrap();
    print!("{}", r.report());
    let kernels: Vec<&str> = r.samples.iter().map(|s| s.kernel).collect();
    assert_eq!(
        kernels,
        ["fma_c8", "fma_c12", "fma_c16", "stream_storage", "stream_texture"]
    );
    assert_eq!(r.stream_bytes, 4 << 20);
    assert!(
        r.fma_gflops > 0.0 && r.storage_gbps > 0.0 && r.texture_gbps > 0.0,
        "{r:?}"
    );
    let best = r
        .samples
        .iter()
        .filter(|s| s.is_flops())
        .map(|s| s.rate())
        .fold(0.0, f64::max);
    assert_eq!(r.fma_gflops, best);
    assert!(roofline::FMA_CHAINS.contains(&r.fma_chains));
    for bad in [
        RooflineOptions {
            runs: 0,
            ..opts.clone()
        },
        RooflineOptions {
            target_s: 0.0,
            ..opts.clone()
        },
        RooflineOptions {
            stream_bytes: 16,
            ..opts.clone()
        },
    ] {
        let e = roofline::measure(&dev, &bad).unwrap_err();
        assert!(matches!(e, Error::Input { .. }), "{e}");
    }
}
