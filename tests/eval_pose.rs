//! Pose metrics as evo: Umeyama Sim(3)/SE(3), ATE/RTE/RRE by hand, a known Sim(3), association,
//! TUM files, and every bad input of issue 7 as an error.

use huprior3r::eval::pose::*;
use nalgebra::{Matrix3, Rotation3, Vector3};

fn traj(stamps: &[f64], poses: Vec<nalgebra::Matrix4<f64>>) -> Trajectory {
    Trajectory {
        stamps: stamps.to_vec(),
        poses,
    }
}

fn line_traj(n: usize) -> Trajectory {
    let stamps: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
    traj(
        &stamps,
        (0..n)
            .map(|i| pose(&Matrix3::identity(), &Vector3::new(i as f64, 0.0, 0.0)))
            .collect(),
    )
}

fn rng(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

#[test]
fn umeyama_by_hand() {
    let x = [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
    ];
    let y: Vec<_> = x.iter().map(|p| 2.0 * p + Vector3::new(1.0, 2.0, 3.0)).collect();
    let a = umeyama(&x, &y, true).unwrap();
    assert!((a.c - 2.0).abs() < 1e-12);
    assert!((a.r - Matrix3::identity()).norm() < 1e-12);
    assert!((a.t - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    let b = umeyama(&x, &y, false).unwrap();
    assert_eq!(b.c, 1.0);
}

#[test]
fn known_sim3_is_recovered() {
    let mut seed = 7u64;
    let n = 25;
    let mut gt = Trajectory {
        stamps: vec![],
        poses: vec![],
    };
    for i in 0..n {
        let r = Rotation3::from_euler_angles(rng(&mut seed), rng(&mut seed), rng(&mut seed)).into_inner();
        let t = Vector3::new(3.0 * rng(&mut seed), 3.0 * rng(&mut seed), 3.0 * rng(&mut seed));
        gt.stamps.push(i as f64 / 30.0);
        gt.poses.push(pose(&r, &t));
    }
    // est = S⁻¹ ∘ gt with S = (c, R, t): p_est = Rᵀ(p_gt − t)/c, R_est = Rᵀ R_gt
    let (c, rs, ts) = (
        0.37,
        Rotation3::from_euler_angles(0.3, -1.1, 2.0).into_inner(),
        Vector3::new(4.0, -2.0, 0.5),
    );
    let est = Trajectory {
        stamps: gt.stamps.clone(),
        poses: gt
            .poses
            .iter()
            .map(|p| pose(&(rs.transpose() * rot(p)), &(rs.transpose() * (trans(p) - ts) / c)))
            .collect(),
    };
    let m = evaluate_poses(&gt, &est, &PoseOptions::default()).unwrap();
    assert!((m.scale - c).abs() < 1e-9, "scale {} vs {c}", m.scale);
    assert!(
        m.ate.rmse < 1e-9 && m.rte.rmse < 1e-9 && m.rre.rmse < 1e-6,
        "{:?}",
        (m.ate.rmse, m.rte.rmse, m.rre.rmse)
    );
    assert_eq!(m.poses, n);
    // SE(3): scale is not corrected, so the errors are large but the scale reported is 1
    let m = evaluate_poses(
        &gt,
        &est,
        &PoseOptions {
            align: PoseAlign::Se3,
            ..PoseOptions::default()
        },
    )
    .unwrap();
    assert_eq!(m.scale, 1.0);
    assert!(m.ate.rmse > 0.1);
}

#[test]
fn ate_rte_rre_by_hand() {
    // gt at x = 0,1,2,3 (identity rotations); est at x = 0,1,2,4 with the last rotated 90° about z
    let gt = line_traj(4);
    let mut est = line_traj(4);
    est.poses[3] = pose(
        &Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).into_inner(),
        &Vector3::new(4.0, 0.0, 0.0),
    );
    let o = PoseOptions {
        align: PoseAlign::None,
        max_diff: None,
    };
    let m = evaluate_poses(&gt, &est, &o).unwrap();
    // ATE errors [0,0,0,1]
    assert!((m.ate.rmse - 0.5).abs() < 1e-12);
    assert!((m.ate.mean - 0.25).abs() < 1e-12);
    assert_eq!(m.ate.median, 0.0);
    assert_eq!(m.ate.max, 1.0);
    // E_2 = (Q2⁻¹Q3)⁻¹(P2⁻¹P3) = [Rz90 | (1,0,0)]: RTE errors [0,0,1], RRE [0,0,90°]
    assert!((m.rte.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!((m.rre.rmse - 90.0 / 3f64.sqrt()).abs() < 1e-9);
    assert!((m.rre.max - 90.0).abs() < 1e-9);
    assert!((m.rre.median - 0.0).abs() < 1e-12);
    // median of an even count is the mean of the two middle values (numpy)
    assert_eq!(stats(&[1.0, 2.0, 3.0, 10.0]).median, 2.5);
}

#[test]
fn rpe_ignores_the_se3_part_but_sees_the_scale() {
    let mut seed = 3u64;
    let gt = Trajectory {
        stamps: (0..10).map(|i| i as f64).collect(),
        poses: (0..10)
            .map(|i| {
                pose(
                    &Rotation3::from_euler_angles(0.1 * i as f64, rng(&mut seed), 0.0).into_inner(),
                    &Vector3::new(i as f64, (i * i) as f64 * 0.1, rng(&mut seed)),
                )
            })
            .collect(),
    };
    let mut est = gt.clone();
    est.poses[5][(0, 3)] += 0.2; // one perturbed position
    let a = evaluate_poses(&gt, &est, &PoseOptions::default()).unwrap();
    // the same estimate moved by an arbitrary rigid motion and scaled by 3: identical metrics
    let mut est2 = est.clone();
    est2.scale(3.0);
    est2.transform(&pose(
        &Rotation3::from_euler_angles(1.0, 0.2, -0.4).into_inner(),
        &Vector3::new(5.0, 6.0, 7.0),
    ));
    let b = evaluate_poses(&gt, &est2, &PoseOptions::default()).unwrap();
    assert!((a.ate.rmse - b.ate.rmse).abs() < 1e-9);
    assert!((a.rte.rmse - b.rte.rmse).abs() < 1e-9);
    assert!((a.rre.rmse - b.rre.rmse).abs() < 1e-7);
    assert!((b.scale * 3.0 - a.scale).abs() < 1e-9);
}

#[test]
fn rotation_angle_small_and_large() {
    for ang in [1e-9, 1e-4, 0.5, 3.0, std::f64::consts::PI - 1e-6] {
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), ang).into_inner();
        let got = rotation_angle(&r);
        assert!((got - ang).abs() < 1e-9 * (1.0 + ang) + 1e-15, "{ang}: {got}");
    }
}

#[test]
fn evo_association() {
    // est every 0.1 s shifted by 5 ms; gt at 100 Hz → each est stamp finds its gt
    let gt = Trajectory {
        stamps: (0..300).map(|i| i as f64 * 0.01).collect(),
        poses: (0..300)
            .map(|i| pose(&Matrix3::identity(), &Vector3::new(i as f64, 0.0, (i % 7) as f64)))
            .collect(),
    };
    let est = Trajectory {
        stamps: (0..20).map(|i| i as f64 * 0.1 + 0.004).collect(),
        poses: (0..20)
            .map(|i| pose(&Matrix3::identity(), &Vector3::new(10.0 * i as f64, 0.0, 0.0)))
            .collect(),
    };
    let (g, e) = associate_trajectories(&gt, &est, 0.02).unwrap();
    assert_eq!((g.len(), e.len()), (20, 20));
    assert!((g.stamps[3] - 0.3).abs() < 1e-12 && (e.stamps[3] - 0.304).abs() < 1e-12);
    // nearest may be reused (evo does not enforce uniqueness)
    let a = traj(&[0.0, 1.0], vec![pose(&Matrix3::identity(), &Vector3::zeros()); 2]);
    let b = traj(&[0.0, 0.001], vec![pose(&Matrix3::identity(), &Vector3::zeros()); 2]);
    let (x, y) = associate_trajectories(&a, &b, 0.02).unwrap();
    assert_eq!(x.stamps, vec![0.0, 0.0]);
    assert_eq!(y.stamps, vec![0.0, 0.001]);
    // TUM associate.py: greedy unique matching
    let m = associate_unique(&[0.0, 1.0, 2.0], &[0.01, 0.015, 2.5, 1.0199], 0.0, 0.02);
    assert_eq!(m, vec![(0, 0), (1, 3)]);
}

#[test]
fn bad_inputs_are_errors() {
    let o_idx = PoseOptions {
        max_diff: None,
        ..PoseOptions::default()
    };
    // different lengths without timestamps
    let e = evaluate_poses(&line_traj(5), &line_traj(6), &o_idx)
        .unwrap_err()
        .to_string();
    assert!(e.contains("same length") && e.contains('5') && e.contains('6'), "{e}");
    // timestamps that do not associate
    let mut far = line_traj(5);
    far.stamps.iter_mut().for_each(|s| *s += 100.0);
    let e = evaluate_poses(&line_traj(5), &far, &PoseOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no matching timestamps"), "{e}");
    // fewer than 3 poses
    let e = evaluate_poses(&line_traj(2), &line_traj(2), &o_idx)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 3"), "{e}");
    // a static camera / collinear positions: Umeyama degenerate, reported (MonST3R skips silently)
    let mut st = line_traj(5);
    st.poses
        .iter_mut()
        .for_each(|p| *p = pose(&Matrix3::identity(), &Vector3::new(1.0, 2.0, 3.0)));
    let e = evaluate_poses(&st, &st.clone(), &o_idx).unwrap_err().to_string();
    assert!(e.contains("Degenerate covariance rank"), "{e}");
    assert!(PoseAlign::parse("sim2").is_err());
}

#[test]
fn tum_files_roundtrip() {
    let text = "# comment\n1.5 1 2 3 0 0 0 2\n\n1.6 4 5 6 0 0 0.7071067811865476 0.7071067811865476\n";
    let t = parse_tum(text, "x").unwrap();
    assert_eq!(t.len(), 2);
    assert!(
        (rot(&t.poses[0]) - Matrix3::identity()).norm() < 1e-12,
        "quaternion normalised"
    );
    assert!((rotation_angle(&rot(&t.poses[1])) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let back = parse_tum(&format_tum(&t), "y").unwrap();
    assert_eq!(back.stamps, t.stamps);
    for (a, b) in back.poses.iter().zip(&t.poses) {
        assert!((a - b).norm() < 1e-12);
    }
    assert!(parse_tum("1 2 3 4 5 6 7\n", "bad")
        .unwrap_err()
        .to_string()
        .contains("8 values"));
    assert!(parse_tum("1 2 3 4 0 0 0 0\n", "bad")
        .unwrap_err()
        .to_string()
        .contains("zero quaternion"));
    assert!(parse_tum("1 2 3 x 0 0 0 1\n", "bad").is_err());
}
