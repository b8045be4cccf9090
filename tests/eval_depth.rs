//! Depth metrics: hand-computed cases for every metric and alignment mode, masks, averages, resize.

use huprior3r::eval::depth::*;
use huprior3r::eval::evaluate_depth_stacks;
use huprior3r::eval::readers::DepthStack;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn opts(align: Align) -> DepthOptions {
    DepthOptions {
        align,
        ..DepthOptions::default()
    }
}

#[test]
fn metrics_by_hand_no_alignment() {
    // pred [2,2,6] vs gt [1,2,4]
    let m = evaluate_sequence(&[2.0, 2.0, 6.0], &[1.0, 2.0, 4.0], &opts(Align::None)).unwrap();
    assert!(close(m.abs_rel, 0.5, 1e-12));
    assert!(close(m.sq_rel, 2.0 / 3.0, 1e-12));
    assert!(close(m.rmse, (5.0f64 / 3.0).sqrt(), 1e-12));
    let l = ((2f64.ln().powi(2) + 1.5f64.ln().powi(2)) / 3.0).sqrt();
    assert!(close(m.log_rmse, l, 1e-12));
    assert!(close(m.delta1, 1.0 / 3.0, 1e-12)); // ratios 2, 1, 1.5
    assert!(close(m.delta2, 2.0 / 3.0, 1e-12)); // 1.5 < 1.5625
    assert!(close(m.delta3, 2.0 / 3.0, 1e-12)); // 2 > 1.953125
    assert_eq!(m.valid_pixels, 3);
    assert_eq!((m.scale, m.shift), (Some(1.0), Some(0.0)));
}

#[test]
fn median_scale_uses_lower_median() {
    // lower medians: pred 2, gt 4 → s = 2 (mean-of-middles would give 6/2.5 = 2.4)
    let m = evaluate_sequence(&[1.0, 2.0, 3.0, 10.0], &[3.0, 4.0, 8.0, 9.0], &opts(Align::Median)).unwrap();
    assert_eq!(m.scale, Some(2.0));
    assert_eq!(m.shift, Some(0.0));
    // aligned pred [2,4,6,20] vs gt [3,4,8,9]
    let ar = (1.0 / 3.0 + 0.0 + 2.0 / 8.0 + 11.0 / 9.0) / 4.0;
    assert!(close(m.abs_rel, ar, 1e-12));
    assert_eq!(lower_median(&[5.0, 1.0, 3.0]), Some(3.0));
    assert_eq!(lower_median(&[4.0, 1.0, 3.0, 2.0]), Some(2.0));
}

#[test]
fn lstsq_by_hand() {
    // x = [0,1,2], y = [0,1,3] → s = 1.5, t = −1/6
    let (s, t) = align_lstsq(&[0.0, 1.0, 2.0], &[0.0, 1.0, 3.0]).unwrap();
    assert!(close(s, 1.5, 1e-12) && close(t, -1.0 / 6.0, 1e-12));
    // exact affine relation → zero error
    let pred = [1.0f32, 2.0, 3.5, 7.0];
    let gt: Vec<f32> = pred.iter().map(|p| 2.0 * p + 1.0).collect();
    let m = evaluate_sequence(&pred, &gt, &opts(Align::Lstsq)).unwrap();
    assert!(m.abs_rel < 1e-12 && close(m.scale.unwrap(), 2.0, 1e-12) && close(m.shift.unwrap(), 1.0, 1e-12));
    assert_eq!(m.delta1, 1.0);
}

fn l1(x: &[f64], y: &[f64], s: f64, t: f64) -> f64 {
    x.iter().zip(y).map(|(a, b)| (s * a + t - b).abs()).sum()
}

#[test]
fn l1_exact_by_hand_and_against_brute_force() {
    // an outlier: the L1 line goes through the four inliers (s = 1, t = 0)
    let x = [1.0, 2.0, 3.0, 4.0, 5.0];
    let y = [1.0, 2.0, 3.0, 4.0, 100.0];
    let (s, t) = align_l1(&x, &y).unwrap();
    assert!(close(s, 1.0, 1e-12) && t.abs() < 1e-12, "{s} {t}");
    // random sets: the optimum is a line through two data points; brute force over all pairs
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for n in [2usize, 3, 7, 30, 61] {
        let x: Vec<f64> = (0..n).map(|_| 0.5 + 5.0 * rnd()).collect();
        let y: Vec<f64> = x.iter().map(|v| 1.7 * v + 0.3 + (rnd() - 0.5) * 2.0).collect();
        let (s, t) = align_l1(&x, &y).unwrap();
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in 0..n {
                if x[i] != x[j] {
                    let bs = (y[j] - y[i]) / (x[j] - x[i]);
                    best = best.min(l1(&x, &y, bs, y[i] - bs * x[i]));
                }
            }
        }
        let got = l1(&x, &y, s, t);
        assert!(got <= best + 1e-9 * (1.0 + best), "n={n}: {got} vs brute {best}");
    }
    assert!(align_l1(&[2.0, 2.0], &[1.0, 3.0]).is_err(), "constant prediction");
}

#[test]
fn monst3r_lad2_behaviour() {
    // exact at init: zero gradient, equal consecutive losses → stops after the second step
    let x = [1.0f32, 2.0, 4.0];
    let y = [3.0f64, 6.0, 12.0];
    for f32_loss in [false, true] {
        let (s, t, steps) = align_lad2(&x, &y, 3.0, f32_loss);
        assert_eq!((s, t, steps), (3.0, 0.0, 2));
    }
    // a shift of 5 m: lr 1e-4 × ≤ 1000 steps moves t by at most ~0.1 (docs/pipeline.md §5.1)
    let x: Vec<f32> = (1..=50).map(|i| i as f32 * 0.1).collect();
    let y: Vec<f64> = x.iter().map(|&v| 2.0 * v as f64 + 5.0).collect();
    let p: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let s0 = align_median(&p, &y).unwrap() as f32;
    let (s, t, steps) = align_lad2(&x, &y, s0, false);
    assert!(steps <= 1000 && t > 0.0 && t <= 0.1 + 1e-4, "t = {t}, steps = {steps}");
    let before = l1(&p, &y, s0 as f64, 0.0);
    assert!(l1(&p, &y, s as f64, t as f64) < before);
    // identity data: the median init is already exact, the result stays there
    let y2: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let m = evaluate_sequence(
        &x,
        &y2.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        &opts(Align::Monst3r),
    )
    .unwrap();
    assert!(
        close(m.scale.unwrap(), 1.0, 1e-6),
        "median init is exact: {:?}",
        m.scale
    );
}

#[test]
fn invalid_and_zero_gt_ignored_caps_and_clips() {
    // zeros, negatives (Bonn's −1), NaN and ≥ cap are invalid; pred there is garbage
    let gt = [1.0f32, 0.0, -1.0, 2.0, 80.0, f32::NAN, 4.0];
    let pred = [1.0f32, f32::NAN, 1e9, 2.0, 5.0, 3.0, 4.0];
    let o = DepthOptions {
        align: Align::None,
        max_depth: Some(70.0),
        ..DepthOptions::default()
    };
    let m = evaluate_sequence(&pred, &gt, &o).unwrap();
    assert_eq!(m.valid_pixels, 3);
    assert_eq!(m.abs_rel, 0.0);
    // min_depth (Align3R 1e-3) excludes tiny gt
    let o2 = DepthOptions { min_depth: 1e-3, ..o };
    let m2 = evaluate_sequence(&[1.0, 1.0], &[5e-4, 1.0], &o2).unwrap();
    assert_eq!(m2.valid_pixels, 1);
    // post clip [1e-5, 70]: pred 100 → 70 against gt 50
    let o3 = DepthOptions {
        post_clip_min: Some(1e-5),
        post_clip_max: Some(70.0),
        ..o
    };
    let m3 = evaluate_sequence(&[100.0], &[50.0], &o3).unwrap();
    assert!(close(m3.abs_rel, 20.0 / 50.0, 1e-12));
    // clamp ≥ 1e-5 before log/δ only: pred −1 vs gt 1 → abs_rel 2, log uses 1e-5
    let m4 = evaluate_sequence(&[-1.0], &[1.0], &opts(Align::None)).unwrap();
    assert!(close(m4.abs_rel, 2.0, 1e-12));
    assert!(close(m4.log_rmse, (1e-5f64).ln().abs(), 1e-9));
}

#[test]
fn bad_inputs_are_errors() {
    let e = evaluate_sequence(&[1.0, 2.0], &[0.0, -1.0], &opts(Align::Median)).unwrap_err();
    assert!(e.to_string().contains("no valid pixel"), "{e}");
    let e = evaluate_sequence(&[1.0, 2.0], &[1.0], &opts(Align::Median)).unwrap_err();
    assert!(e.to_string().contains("resize"), "{e}");
    let e = evaluate_sequence(&[0.0, 0.0, 0.0], &[1.0, 2.0, 3.0], &opts(Align::Median)).unwrap_err();
    assert!(e.to_string().contains("median"), "{e}");
    let e = evaluate_sequence(&[f32::NAN, 1.0], &[1.0, 2.0], &opts(Align::Median)).unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
    let st = |t: usize| DepthStack {
        t,
        h: 1,
        w: 2,
        data: vec![1.0; 2 * t],
        names: vec![String::new(); t],
    };
    let e = evaluate_depth_stacks(&st(2), &st(3), &opts(Align::Median)).unwrap_err();
    assert!(e.to_string().contains("2 frames but the ground truth 3"), "{e}");
    assert!(Align::parse("foo").is_err());
}

#[test]
fn pixel_weighted_average() {
    let a = evaluate_sequence(&[2.0], &[1.0], &opts(Align::None)).unwrap(); // abs_rel 1, 1 px
    let b = evaluate_sequence(&[1.0, 1.0, 1.0], &[1.0, 1.0, 1.0], &opts(Align::None)).unwrap(); // 0, 3 px
    let m = weighted_average(&[a, b]).unwrap();
    assert!(close(m.abs_rel, 0.25, 1e-12));
    assert!(close(m.delta1, 0.75, 1e-12));
    assert_eq!(m.valid_pixels, 4);
    assert_eq!(m.scale, None);
}

#[test]
fn one_alignment_per_sequence_over_all_frames() {
    // two frames whose best per-frame scales differ; the sequence gets one scale
    let pred = [1.0f32, 1.0, 1.0, 1.0];
    let gt = [2.0f32, 2.0, 4.0, 4.0];
    let m = evaluate_sequence(&pred, &gt, &opts(Align::Median)).unwrap();
    assert_eq!(m.scale, Some(2.0));
    assert!(m.abs_rel > 0.0);
}

#[test]
fn cubic_resize_matches_opencv_rules() {
    // same size: identity
    let src: Vec<f32> = (0..12).map(|v| v as f32).collect();
    assert_eq!(resize_cubic(&src, 3, 4, 3, 4), src);
    // constant stays constant (weights sum to 1, borders replicated)
    let c = resize_cubic(&[3.5; 12], 3, 4, 7, 9);
    assert!(c.iter().all(|v| (v - 3.5).abs() < 1e-6));
    // interior samples = Σ_j k(f − j)·src[j] with the Keys kernel (a = −0.75) at the half-pixel
    // source coordinate f = (d + 0.5)·sw/dw − 0.5
    let keys = |t: f64| {
        let (a, t) = (-0.75, t.abs());
        if t <= 1.0 {
            (a + 2.0) * t.powi(3) - (a + 3.0) * t * t + 1.0
        } else if t < 2.0 {
            a * t.powi(3) - 5.0 * a * t * t + 8.0 * a * t - 4.0 * a
        } else {
            0.0
        }
    };
    let ramp: Vec<f32> = (0..16).map(|v| (v * v) as f32 * 0.1).collect();
    let up = resize_cubic(&ramp, 1, 16, 1, 37);
    for (d, v) in up.iter().enumerate().take(32).skip(4) {
        let f = (d as f64 + 0.5) * 16.0 / 37.0 - 0.5;
        let want: f64 = (0..16).map(|j| keys(f - j as f64) * ramp[j] as f64).sum();
        assert!((*v as f64 - want).abs() < 1e-5, "d={d}: {v} vs {want}");
    }
    let ramp: Vec<f32> = (0..16).map(|v| v as f32).collect();
    // 2× downscale of a ramp: source coordinate (d+0.5)·2 − 0.5
    let down = resize_cubic(&ramp, 1, 16, 1, 8);
    for (d, v) in down.iter().enumerate().take(7).skip(1) {
        let f = (d as f64 + 0.5) * 2.0 - 0.5;
        assert!((*v as f64 - f).abs() < 1e-5);
    }
}
