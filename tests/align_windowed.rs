//! Windowed alignment (docs/pipeline.md §10) on synthetic point maps from known poses, depths and
//! focal: the plan's windows and its errors, chaining across windows, and the windowed result
//! against the global alignment of the same predictions.

use huprior3r_geometry::align::synth::SynthScene;
use huprior3r_geometry::align::{global_align, AlignOptions, Aligner, PairGraph, WindowChain, WindowPlan};

const H: usize = 12;
const W: usize = 16;
const F: f64 = 19.6;

#[test]
fn the_plan_tiles_the_video_with_overlapping_windows() {
    let p = WindowPlan::new(10, 4, 2).unwrap();
    assert_eq!(p.windows, vec![0..4, 2..6, 4..8, 6..10]);
    // the last window is shifted back to end at the last frame (it then shares 3 frames)
    let p = WindowPlan::new(11, 4, 2).unwrap();
    assert_eq!(p.windows, vec![0..4, 2..6, 4..8, 6..10, 7..11]);
    // a video no longer than a window is one window
    assert_eq!(WindowPlan::new(4, 4, 2).unwrap().windows, vec![0..4]);
    assert_eq!(WindowPlan::new(3, 8, 2).unwrap().windows, vec![0..3]);
    // each frame's result comes from the window where it is farthest from an edge
    let p = WindowPlan::new(10, 4, 2).unwrap();
    let owners: Vec<usize> = (0..10).map(|f| p.owner(f)).collect();
    assert_eq!(owners, vec![0, 0, 0, 1, 1, 2, 2, 3, 3, 3]);
    // the pairs of a window are the graph applied to it, in video frame indices
    let g = PairGraph::parse("swin-1-noncyclic").unwrap();
    assert_eq!(p.pairs(1, &g).unwrap(), vec![(2, 3), (3, 4), (4, 5)]);
}

#[test]
fn bad_plans_are_refused_before_any_work() {
    let e = WindowPlan::new(10, 4, 4).unwrap_err().to_string();
    assert!(e.contains("--overlap") && e.contains("smaller than the window"), "{e}");
    let e = WindowPlan::new(10, 4, 6).unwrap_err().to_string();
    assert!(e.contains("smaller than the window"), "{e}");
    let e = WindowPlan::new(10, 4, 0).unwrap_err().to_string();
    assert!(e.contains("could not be chained"), "{e}");
    let e = WindowPlan::new(10, 1, 0).unwrap_err().to_string();
    assert!(e.contains("--window") && e.contains("at least 2"), "{e}");
    // a graph whose reference frame lies outside a window leaves that window's frames unpaired
    let p = WindowPlan::new(10, 4, 2).unwrap();
    let e = p
        .pairs(1, &PairGraph::parse("oneref-6").unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("window 1 (frames 2..5)"), "{e}");
}

fn align_windows(sc: &SynthScene, plan: &WindowPlan, graph: &str, opts: &AlignOptions, noise: f64) -> WindowChain {
    let g = PairGraph::parse(graph).unwrap();
    let mut chain = WindowChain::new(plan.clone(), H, W, opts.min_conf_thr, 1);
    for w in 0..plan.windows.len() {
        let r = plan.windows[w].clone();
        let mut a = Aligner::new(r.len(), H, W, opts.clone()).unwrap();
        for (i, j) in plan.pairs(w, &g).unwrap() {
            // the same prediction for a pair whichever window reads it (as from the pair cache)
            let mut p = sc.prediction(i, j, noise, 1000 + (i * 1000 + j) as u64);
            p.i -= r.start;
            p.j -= r.start;
            a.add_pair(&p).unwrap();
        }
        chain.add(&a.run().unwrap()).unwrap();
    }
    chain
}

#[test]
fn noiseless_windows_chain_into_the_true_scene() {
    let sc = SynthScene::new(20, H, W, F, 7);
    let plan = WindowPlan::new(20, 8, 3).unwrap();
    assert_eq!(plan.windows.len(), 4);
    let opts = AlignOptions {
        fast_init_only: true,
        store: huprior3r_geometry::align::PointStore::F32,
        ..AlignOptions::dust3r()
    };
    let (al, report) = align_windows(&sc, &plan, "swinstride-2-noncyclic", &opts, 0.0)
        .finish(20)
        .unwrap();
    let e = sc.errors(&al);
    eprintln!("noiseless windowed init: {e:?}\n{report:?}");
    assert!(e.pose_max() < 1e-4 && e.depth_rel_max < 1e-4, "{e:?}");
    // every window had its own arbitrary scale: the chaining undid it
    assert!(report.chain_scale.iter().any(|s| (s - 1.0).abs() > 1e-3), "{report:?}");
    assert!(report.rms_chain < 1e-5 && report.rms_refined < 1e-5, "{report:?}");
    assert_eq!(al.poses_c2w.len(), 20);
    assert_eq!(al.edges.len(), al.pair_poses.len());
}

#[test]
fn noisy_windowed_alignment_is_close_to_the_global_one() {
    let n = 48;
    let sc = SynthScene::new(n, H, W, F, 3);
    let opts = AlignOptions {
        iters: 150,
        ..Default::default()
    };
    let noise = 0.01;
    let graph = "swinstride-3-noncyclic";
    let pairs = PairGraph::parse(graph).unwrap().pairs(n).unwrap();
    let preds: Vec<_> = pairs
        .iter()
        .map(|&(i, j)| sc.prediction(i, j, noise, 1000 + (i * 1000 + j) as u64))
        .collect();
    let global = sc.errors(&global_align(&preds, n, &opts).unwrap());
    let plan = WindowPlan::new(n, 16, 6).unwrap();
    let (al, report) = align_windows(&sc, &plan, graph, &opts, noise).finish(20).unwrap();
    let windowed = sc.errors(&al);
    eprintln!("global {global:?}\nwindowed {windowed:?}\n{report:?}");
    assert!(
        windowed.depth_rel_mean < 1.10 * global.depth_rel_mean + 2e-3,
        "{windowed:?} vs {global:?}"
    );
    assert!(
        windowed.rot_rad < 2.0 * global.rot_rad + 5e-3,
        "{windowed:?} vs {global:?}"
    );
    assert!(
        windowed.trans_rel < 2.0 * global.trans_rel + 5e-3,
        "{windowed:?} vs {global:?}"
    );
    // block descent on the pose graph's cost never raises it (here the shifted last window also
    // shares frames with the one two before it, so there is a little to gain)
    assert!(report.rms_refined <= report.rms_chain * (1.0 + 1e-6), "{report:?}");
}

#[test]
fn redundant_overlap_lets_the_pose_graph_lower_the_disagreement() {
    // overlap above half the window: windows two apart share frames, the graph has cycles
    let n = 30;
    let sc = SynthScene::new(n, H, W, F, 11);
    let opts = AlignOptions {
        iters: 100,
        ..Default::default()
    };
    let plan = WindowPlan::new(n, 10, 7).unwrap();
    let (_, report) = align_windows(&sc, &plan, "swin-2-noncyclic", &opts, 0.02)
        .finish(50)
        .unwrap();
    eprintln!("{report:?}");
    assert!(report.edges.iter().any(|((v, w), _, _)| w - v == 2), "{report:?}");
    assert!(report.rms_refined < report.rms_chain, "{report:?}");
}

#[test]
fn windows_without_confident_shared_pixels_cannot_be_chained() {
    let sc = SynthScene::new(10, H, W, F, 2);
    let plan = WindowPlan::new(10, 6, 2).unwrap();
    let g = PairGraph::parse("swin-1-noncyclic").unwrap();
    let opts = AlignOptions {
        fast_init_only: true,
        ..Default::default()
    };
    let mut chain = WindowChain::new(plan.clone(), H, W, opts.min_conf_thr, 1);
    let mut err = None;
    for w in 0..plan.windows.len() {
        let r = plan.windows[w].clone();
        let mut a = Aligner::new(r.len(), H, W, opts.clone()).unwrap();
        for (i, j) in plan.pairs(w, &g).unwrap() {
            let mut p = sc.prediction(i, j, 0.0, 5);
            // the shared frames 4 and 5: every confidence below the threshold
            for (f, c) in [(i, &mut p.conf_i), (j, &mut p.conf_j)] {
                if f == 4 || f == 5 {
                    c.iter_mut().for_each(|v| *v = 1.2);
                }
            }
            p.i -= r.start;
            p.j -= r.start;
            a.add_pair(&p).unwrap();
        }
        if let Err(e) = chain.add(&a.run().unwrap()) {
            err = Some(e.to_string());
            break;
        }
    }
    let e = err.expect("chaining must fail");
    assert!(e.contains("window 1 (frames 4..9) cannot be chained"), "{e}");
    assert!(e.contains("--overlap"), "{e}");
}
