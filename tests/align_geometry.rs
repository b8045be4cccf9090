//! Umeyama against the closed form, Weiszfeld focal, PnP-RANSAC with outliers.

use huprior3r_core::Rng;
use huprior3r_geometry::align::{
    mat_vec, pnp_ransac, quat_to_rot, rotation_angle, umeyama, weiszfeld_focal, Pinhole, Vec3,
};

fn uni(r: &mut Rng) -> f64 {
    r.uniform_f64()
}

#[test]
fn umeyama_recovers_a_known_similarity() {
    let mut r = Rng::new(1);
    let rot = quat_to_rot([0.3, -0.2, 0.5, 0.8]);
    let (s, t) = (2.5, [0.4, -1.0, 3.0]);
    let xs: Vec<Vec3> = (0..200)
        .map(|_| [uni(&mut r) - 0.5, uni(&mut r) - 0.5, uni(&mut r) + 1.0])
        .collect();
    let ys: Vec<Vec3> = xs
        .iter()
        .map(|x| {
            let y = mat_vec(&rot, *x);
            [s * y[0] + t[0], s * y[1] + t[1], s * y[2] + t[2]]
        })
        .collect();
    let sim = umeyama(xs.len(), |k| (xs[k], ys[k], 0.5 + uni(&mut Rng::new(k as u64)))).unwrap();
    assert!((sim.s - s).abs() < 1e-12, "scale {}", sim.s);
    assert!(rotation_angle(&sim.r, &rot) < 1e-12);
    for d in 0..3 {
        assert!((sim.t[d] - t[d]).abs() < 1e-12);
    }
    // zero-weight outliers do not move it
    let mut ys2 = ys.clone();
    for y in ys2.iter_mut().step_by(3) {
        y[0] += 10.0;
    }
    let sim2 = umeyama(xs.len(), |k| (xs[k], ys2[k], if k % 3 == 0 { 0.0 } else { 1.0 })).unwrap();
    assert!((sim2.s - s).abs() < 1e-12 && rotation_angle(&sim2.r, &rot) < 1e-12);
    // degenerate input
    assert!(umeyama(0, |_| ([0.0; 3], [0.0; 3], 1.0)).is_none());
    assert!(umeyama(5, |_| ([1.0; 3], [0.0; 3], 1.0)).is_none());
}

#[test]
fn umeyama_matches_the_closed_form_on_a_planar_example() {
    // 2-D case in the z = 0 plane: x = (±1, 0), (0, ±1); y = 3·Rz(90°)·x + (1, 2, 0).
    // Closed form: s = Σ y_c·(R x_c) / Σ ‖x_c‖² = 3, R = Rz(90°), t = (1, 2, 0).
    let xs = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]];
    let ys = [[1.0, 5.0, 0.0], [1.0, -1.0, 0.0], [-2.0, 2.0, 0.0], [4.0, 2.0, 0.0]];
    let sim = umeyama(4, |k| (xs[k], ys[k], 1.0)).unwrap();
    let rz = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    assert!((sim.s - 3.0).abs() < 1e-12);
    assert!(rotation_angle(&sim.r, &rz) < 1e-9);
    assert!((sim.t[0] - 1.0).abs() < 1e-12 && (sim.t[1] - 2.0).abs() < 1e-12 && sim.t[2].abs() < 1e-12);
}

fn grid_points(h: usize, w: usize, f: f64, noise_px: f64, outliers: f64, seed: u64) -> Vec<[f32; 3]> {
    let mut r = Rng::new(seed);
    (0..h * w)
        .map(|k| {
            let z = 1.0 + uni(&mut r);
            let mut u = (k % w) as f64 - w as f64 / 2.0;
            let mut v = (k / w) as f64 - h as f64 / 2.0;
            if uni(&mut r) < outliers {
                u += 40.0 * (uni(&mut r) - 0.5) * w as f64 / 10.0;
                v += 40.0 * (uni(&mut r) - 0.5) * h as f64 / 10.0;
            } else {
                u += noise_px * (uni(&mut r) - 0.5);
                v += noise_px * (uni(&mut r) - 0.5);
            }
            [(z * u / f) as f32, (z * v / f) as f32, z as f32]
        })
        .collect()
}

#[test]
fn weiszfeld_focal_exact_and_robust() {
    let (h, w, f) = (24, 32, 37.5);
    let exact = weiszfeld_focal(
        &grid_points(h, w, f, 0.0, 0.0, 3),
        h,
        w,
        (w as f64 / 2.0, h as f64 / 2.0),
    );
    assert!((exact / f - 1.0).abs() < 1e-5, "{exact}");
    // 10% gross outliers: the L1 (Weiszfeld) estimate stays close
    let rob = weiszfeld_focal(
        &grid_points(h, w, f, 0.0, 0.1, 4),
        h,
        w,
        (w as f64 / 2.0, h as f64 / 2.0),
    );
    assert!((rob / f - 1.0).abs() < 2e-2, "{rob}");
    eprintln!(
        "weiszfeld: exact rel err {:.2e}, 10% outliers rel err {:.2e}",
        exact / f - 1.0,
        rob / f - 1.0
    );
}

#[test]
fn pnp_ransac_with_outliers() {
    let k = Pinhole {
        f: 300.0,
        cx: 160.0,
        cy: 120.0,
    };
    let rot = quat_to_rot([0.1, 0.2, -0.05, 0.97]);
    let t = [0.2, -0.1, 0.5];
    let mut r = Rng::new(9);
    let mut world = Vec::new();
    let mut uv = Vec::new();
    for i in 0..600 {
        let p = [
            4.0 * (uni(&mut r) - 0.5),
            3.0 * (uni(&mut r) - 0.5),
            3.0 + 2.0 * uni(&mut r),
        ];
        let c = mat_vec(&rot, p);
        let c = [c[0] + t[0], c[1] + t[1], c[2] + t[2]];
        let mut px = [k.f * c[0] / c[2] + k.cx, k.f * c[1] / c[2] + k.cy];
        if i % 10 < 3 {
            // 30% outliers, at least 20 px off their true projection
            let a = std::f64::consts::TAU * uni(&mut r);
            let d = 20.0 + 100.0 * uni(&mut r);
            px = [px[0] + d * a.cos(), px[1] + d * a.sin()];
        }
        world.push(p);
        uv.push(px);
    }
    let (pose, inl) = pnp_ransac(&world, &uv, &k, 100, 5.0, 42).expect("a pose");
    assert_eq!(inl, 420, "inliers");
    let rerr = rotation_angle(&pose.r, &rot);
    let terr = (0..3).map(|d| (pose.t[d] - t[d]).abs()).fold(0.0, f64::max);
    eprintln!("pnp 30% outliers: {inl} inliers, rot err {rerr:.2e} rad, t err {terr:.2e}");
    assert!(rerr < 1e-9 && terr < 1e-9);
    // deterministic: same seed, same answer
    let (p2, i2) = pnp_ransac(&world, &uv, &k, 100, 5.0, 42).unwrap();
    assert_eq!(i2, inl);
    assert_eq!(p2.r, pose.r);
    // too few points
    assert!(pnp_ransac(&world[..5], &uv[..5], &k, 10, 5.0, 0).is_none());

    // pixel noise (±1 px uniform) on the inliers: bounded error
    let mut uvn = uv.clone();
    for (i, p) in uvn.iter_mut().enumerate() {
        if i % 10 >= 3 {
            p[0] += 2.0 * (uni(&mut r) - 0.5);
            p[1] += 2.0 * (uni(&mut r) - 0.5);
        }
    }
    let (pn, _) = pnp_ransac(&world, &uvn, &k, 100, 5.0, 42).unwrap();
    let rn = rotation_angle(&pn.r, &rot);
    eprintln!("pnp noisy: rot err {rn:.2e} rad");
    assert!(rn < 5e-3);
}
