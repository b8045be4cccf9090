//! Global alignment on synthetic point maps from known poses, depths and focal.

use huprior3r_geometry::align::synth::SynthScene;
use huprior3r_geometry::align::{global_align, AlignOptions, Aligner, PairGraph, PointStore, Schedule};

const H: usize = 12;
const W: usize = 16;
const F: f64 = 19.6; // = S/2·√6 with S = 16: one of the 21 PnP trial focals

fn scene(n: usize) -> SynthScene {
    SynthScene::new(n, H, W, F, 5)
}

#[test]
fn noiseless_mst_init_is_exact() {
    let sc = scene(6);
    let pairs = PairGraph::parse("swinstride-2").unwrap().pairs(6).unwrap();
    let preds = sc.predictions(&pairs, 0.0, 1);
    let opts = AlignOptions {
        fast_init_only: true,
        store: PointStore::F32,
        ..AlignOptions::dust3r()
    };
    let a = global_align(&preds, 6, &opts).unwrap();
    let e = sc.errors(&a);
    eprintln!("noiseless init (f32 store): {e:?}");
    assert!(e.pose_max() < 1e-4 && e.depth_rel_max < 1e-4, "{e:?}");
    assert!(a.loss_history.is_empty() && a.init_loss < 1e-4);
    // the f16 store rounds every coordinate to 2⁻¹² relative (≤ 2.4e-4): the per-pixel depths
    // carry that rounding, the poses average it out over the pixels
    let h = AlignOptions {
        store: PointStore::F16,
        ..opts
    };
    let e = sc.errors(&global_align(&preds, 6, &h).unwrap());
    eprintln!("noiseless init (f16 store): {e:?}");
    assert!(
        e.pose_max() < 5e-4 && e.depth_rel_max < 1e-3 && e.depth_rel_mean < 3e-4,
        "{e:?}"
    );
}

#[test]
fn noiseless_ga_from_the_exact_init() {
    let sc = scene(6);
    let pairs = PairGraph::parse("swin-2").unwrap().pairs(6).unwrap();
    let preds = sc.predictions(&pairs, 0.0, 2);
    // Adam's first steps move every parameter by ≈ lr whatever the gradient's size, and the
    // unsquared L1 loss has no small gradient near its zero-residual optimum: from the exact
    // init, lr 0.01 (the published value) wanders off and only partly comes back in 300 steps.
    for store in [PointStore::F32, PointStore::F16] {
        let small = AlignOptions {
            lr: 1e-4,
            store,
            ..AlignOptions::dust3r()
        };
        let a = global_align(&preds, 6, &small).unwrap();
        let e = sc.errors(&a);
        eprintln!("noiseless GA (cosine, lr 1e-4, {store:?} store): {e:?}");
        assert!(e.pose_max() < 1e-4, "{e:?}");
    }
    let a = global_align(&preds, 6, &AlignOptions::dust3r()).unwrap();
    let e = sc.errors(&a);
    eprintln!(
        "noiseless GA (DUSt3R cosine lr 0.01): {e:?}, loss {:.3e} → {:.3e}",
        a.init_loss,
        a.loss_history.last().unwrap()
    );
    assert!(e.pose_max() < 1e-2, "{e:?}");
    let nosmooth = AlignOptions {
        temporal_smoothing: 0.0,
        ..Default::default()
    };
    let d = global_align(&preds, 6, &nosmooth).unwrap();
    let ed = sc.errors(&d);
    eprintln!("noiseless GA (MonST3R linear to 1e-3, shared focal, no smoothing): {ed:?}");
    assert!(ed.pose_max() < 1e-2, "{ed:?}");
    // with the temporal prior on (default), reported only: it pulls a non-smooth ground truth
    let d = global_align(&preds, 6, &AlignOptions::default()).unwrap();
    eprintln!("noiseless GA (MonST3R defaults): {:?}", sc.errors(&d));
}

#[test]
fn noisy_ga_bounded_error_and_improves_on_init() {
    let n = 8;
    let sc = scene(n);
    let pairs = PairGraph::parse("swinstride-3-noncyclic").unwrap().pairs(n).unwrap();
    let preds = sc.predictions(&pairs, 0.01, 3);
    let init = global_align(
        &preds,
        n,
        &AlignOptions {
            fast_init_only: true,
            ..AlignOptions::dust3r()
        },
    )
    .unwrap();
    let a = global_align(&preds, n, &AlignOptions::dust3r()).unwrap();
    let (ei, ea) = (sc.errors(&init), sc.errors(&a));
    eprintln!("noisy 1%: init {ei:?}\n          GA   {ea:?}");
    assert!(
        ea.rot_rad < 1e-2 && ea.trans_rel < 2e-2 && ea.focal_rel < 2e-2 && ea.depth_rel_mean < 1e-2,
        "{ea:?}"
    );
    assert!(ea.rot_rad < ei.rot_rad && ea.depth_rel_mean < ei.depth_rel_mean);
    let (l0, l1) = (a.loss_history[0], *a.loss_history.last().unwrap());
    assert!(l1 < l0, "loss {l0} → {l1}");
}

#[test]
fn pnp_poses_frames_the_tree_leaves_unposed() {
    // oneref: every edge is (0, j), so only frame 0 is posed by the tree walk; the others go
    // through PnP-RANSAC with the 21 trial focals.
    // 48×64 with f = S/2·√6 (one of the trial focals) and a 0.5 px threshold, so that the right
    // trial focal has strictly the most inliers.
    let n = 4;
    let sc = SynthScene::new(n, 48, 64, 32.0 * 6f64.sqrt(), 5);
    let pairs = PairGraph::parse("oneref").unwrap().pairs(n).unwrap();
    let preds = sc.predictions(&pairs, 0.0, 4);
    let opts = AlignOptions {
        fast_init_only: true,
        niter_pnp: 10,
        pnp_reproj_px: 0.5,
        ..AlignOptions::dust3r()
    };
    let a = global_align(&preds, n, &opts).unwrap();
    assert_eq!(a.pnp_frames, vec![1, 2, 3]);
    assert!(a.pnp_failed.is_empty());
    let e = sc.errors(&a);
    eprintln!("oneref + PnP: {e:?}");
    assert!(e.rot_rad < 1e-4 && e.trans_rel < 1e-4, "{e:?}");
}

#[test]
fn deterministic_across_threads_and_streaming() {
    let n = 5;
    let sc = scene(n);
    let pairs = PairGraph::parse("complete").unwrap().pairs(n).unwrap();
    let preds = sc.predictions(&pairs, 0.02, 6);
    let opts = |t| AlignOptions {
        iters: 30,
        threads: t,
        ..Default::default()
    };
    let a = global_align(&preds, n, &opts(1)).unwrap();
    let b = global_align(&preds, n, &opts(3)).unwrap();
    // streaming: predictions made one at a time and dropped after add_pair
    let mut s = Aligner::new(n, H, W, opts(2)).unwrap();
    for (e, &(i, j)) in pairs.iter().enumerate() {
        let p = sc.prediction(i, j, 0.02, 6u64.wrapping_add(e as u64 * 7919));
        s.add_pair(&p).unwrap();
    }
    assert_eq!(
        s.store_bytes(),
        pairs.len() * 2 * H * W * 8,
        "f16 store: 8 bytes per pixel per view"
    );
    let c = s.run().unwrap();
    for x in [&b, &c] {
        assert_eq!(a.poses_c2w, x.poses_c2w);
        assert_eq!(a.depths, x.depths);
        assert_eq!(a.loss_history, x.loss_history);
        assert_eq!(a.focals, x.focals);
    }
    assert!(a.focals.windows(2).all(|f| f[0] == f[1]), "shared focal");
    let _ = Schedule::Linear;
}

#[test]
fn bad_input_is_an_error() {
    let sc = scene(3);
    let p = sc.prediction(0, 1, 0.0, 0);
    assert!(Aligner::new(1, H, W, AlignOptions::default()).is_err());
    let mut a = Aligner::new(3, H, W, AlignOptions::default()).unwrap();
    a.add_pair(&p).unwrap();
    assert!(a.add_pair(&p).is_err(), "duplicate pair");
    let mut q = p.clone();
    q.j = 7;
    assert!(a.add_pair(&q).is_err(), "index out of range");
    let mut q = sc.prediction(1, 2, 0.0, 0);
    q.conf_j.pop();
    assert!(a.add_pair(&q).is_err(), "length");
    let mut q = sc.prediction(1, 2, 0.0, 0);
    q.pts_i[3][1] = f32::NAN;
    assert!(a.add_pair(&q).is_err(), "NaN");
    // frame 2 in no pair
    assert!(a.run().is_err());
    // disconnected: (0,1) and (2,3)
    let sc4 = scene(4);
    let preds = vec![sc4.prediction(0, 1, 0.0, 0), sc4.prediction(2, 3, 0.0, 0)];
    let err = global_align(&preds, 4, &AlignOptions::default()).unwrap_err();
    assert!(err.to_string().contains("not connected"), "{err}");
}
