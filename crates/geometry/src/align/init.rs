//! MST initialisation (docs/pipeline.md §2.3, DUSt3R `init_im_poses.minimum_spanning_tree`).
//!
//! Kruskal on every directed edge by descending score mean(conf_i)·mean(conf_j) (scipy's MST on
//! the negated dok matrix: of the two directions the stronger wins; ties by edge order). The seed
//! is the strongest tree edge; the rest are walked strongest first, re-queued at the back while
//! not attachable. Each attach is a weighted scaled Umeyama of the shared frame's prediction onto
//! its world points (weights = raw conf), which also poses the edge's camera i. Frames left
//! without a pose get PnP-RANSAC on `im_conf > min_conf_thr` (21 focals in geomspace(S/2, 3S) if
//! the frame has none), identity if that fails. One deliberate deviation: the focal of frame i is
//! estimated from the current edge's prediction (upstream reads a stale `i_j`, naver/dust3r#164).

use super::geometry::{pnp_ransac, umeyama, weiszfeld_focal, Pinhole, Sim3};
use super::{AlignOptions, Store};
use crate::error::{Error, Result};

pub(crate) struct Init {
    /// World points per frame (world = camera i of the seed edge, MST scale).
    pub pts3d: Vec<Vec<[f32; 3]>>,
    pub c2w: Vec<[[f64; 4]; 4]>,
    pub focals: Vec<f64>,
    pub mst_edges: Vec<(usize, usize)>,
    pub pnp_frames: Vec<usize>,
    pub pnp_failed: Vec<usize>,
}

fn sim_to_pose(s: &Sim3) -> [[f64; 4]; 4] {
    let r = &s.r;
    [
        [r[0][0], r[0][1], r[0][2], s.t[0]],
        [r[1][0], r[1][1], r[1][2], s.t[1]],
        [r[2][0], r[2][1], r[2][2], s.t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Weighted Umeyama of view `v` (camera-i frame) onto world points `dst`.
pub(crate) fn register(store: &Store, view: usize, dst: &[[f32; 3]]) -> Option<Sim3> {
    let v = &store.views[view];
    umeyama(dst.len(), |k| {
        let d = dst[k];
        (v.pt(k), [d[0] as f64, d[1] as f64, d[2] as f64], v.conf(k))
    })
}

fn find(parent: &mut [usize], mut a: usize) -> usize {
    while parent[a] != a {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    a
}

pub(crate) fn mst_init(store: &Store, opts: &AlignOptions) -> Result<Init> {
    let n = store.n_frames;
    let (h, w) = (store.h, store.w);
    let pp = (w as f64 / 2.0, h as f64 / 2.0);
    // A prediction whose rays give no positive focal (points behind the camera, e.g. an untrained
    // model) falls back to a 53° field of view instead of poisoning the log-focal with NaN.
    let focal_of = |view: usize| {
        let f = weiszfeld_focal(&store.views[view].pts_f32(), h, w, pp);
        if f.is_finite() && f > 0.0 {
            f
        } else {
            h.max(w) as f64
        }
    };

    // Kruskal, strongest first.
    let mut order: Vec<usize> = (0..store.edges.len()).collect();
    order.sort_by(|&a, &b| store.score[b].total_cmp(&store.score[a]).then(a.cmp(&b)));
    let mut parent: Vec<usize> = (0..n).collect();
    let mut tree: Vec<(f64, usize, usize, usize)> = Vec::new(); // (score, i, j, edge)
    for &e in &order {
        let (i, j) = store.edges[e];
        let (a, b) = (find(&mut parent, i), find(&mut parent, j));
        if a != b {
            parent[a] = b;
            tree.push((store.score[e], i, j, e));
        }
    }
    if tree.len() + 1 != n {
        return Err(Error::input(
            "pairs",
            format!(
                "the pair graph is not connected ({} of {} frames reachable)",
                tree.len() + 1,
                n
            ),
        ));
    }
    // `todo = sorted(zip(score, row, col))`, pop() takes the last (strongest).
    tree.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    let mut todo: std::collections::VecDeque<_> = tree.into_iter().collect();

    let mut pts3d: Vec<Option<Vec<[f32; 3]>>> = vec![None; n];
    let mut poses: Vec<Option<[[f64; 4]; 4]>> = vec![None; n];
    let mut focals: Vec<Option<f64>> = vec![None; n];
    let mut done = vec![false; n];

    let (_, i, j, e) = todo.pop_back().expect("a tree with ≥ 1 edge");
    pts3d[i] = Some(store.views[2 * e].pts_f32());
    pts3d[j] = Some(store.views[2 * e + 1].pts_f32());
    done[i] = true;
    done[j] = true;
    poses[i] = Some(sim_to_pose(&Sim3::identity()));
    focals[i] = Some(focal_of(2 * e));
    let mut mst_edges = vec![(i, j)];

    let mut stalls = 0usize;
    while let Some((score, i, j, e)) = todo.pop_back() {
        if done[i] == done[j] {
            // neither attached yet: try later
            todo.push_front((score, i, j, e));
            stalls += 1;
            if stalls > todo.len() + 1 {
                return Err(Error::input("pairs", "MST walk stalled (disconnected tree)"));
            }
            continue;
        }
        stalls = 0;
        if focals[i].is_none() {
            focals[i] = Some(focal_of(2 * e));
        }
        let (known_view, other_view, known, other) = if done[i] {
            (2 * e, 2 * e + 1, i, j)
        } else {
            (2 * e + 1, 2 * e, j, i)
        };
        let dst = pts3d[known].as_ref().expect("known frame has points");
        let sim = register(store, known_view, dst)
            .ok_or_else(|| Error::input("pairs", format!("degenerate prediction for pair ({i}, {j})")))?;
        let ov = &store.views[other_view];
        pts3d[other] = Some(
            (0..h * w)
                .map(|k| {
                    let y = sim.apply(ov.pt(k));
                    [y[0] as f32, y[1] as f32, y[2] as f32]
                })
                .collect(),
        );
        done[other] = true;
        mst_edges.push((i, j));
        if poses[i].is_none() {
            poses[i] = Some(sim_to_pose(&Sim3 { s: 1.0, ..sim }));
        }
    }

    // focals for frames still without one, edges best to worst
    for &e in &order {
        let (i, _) = store.edges[e];
        if focals[i].is_none() {
            focals[i] = Some(focal_of(2 * e));
        }
    }

    let mut pnp_frames = Vec::new();
    let mut pnp_failed = Vec::new();
    let pts3d: Vec<Vec<[f32; 3]>> = pts3d.into_iter().map(|p| p.expect("every frame reached")).collect();
    for f in 0..n {
        if poses[f].is_some() {
            continue;
        }
        pnp_frames.push(f);
        let mut world = Vec::new();
        let mut uv = Vec::new();
        for k in 0..h * w {
            if store.im_conf[f][k] as f64 > opts.min_conf_thr {
                let p = pts3d[f][k];
                world.push([p[0] as f64, p[1] as f64, p[2] as f64]);
                uv.push([(k % w) as f64, (k / w) as f64]);
            }
        }
        let s = h.max(w) as f64;
        let cands: Vec<f64> = match focals[f] {
            Some(fc) => vec![fc],
            None => (0..21).map(|k| (s / 2.0) * (6.0f64).powf(k as f64 / 20.0)).collect(),
        };
        let mut best: Option<(usize, [[f64; 4]; 4], f64)> = None;
        if world.len() >= 4 {
            for &fc in &cands {
                let k = Pinhole {
                    f: fc,
                    cx: pp.0,
                    cy: pp.1,
                };
                let seed = opts.seed ^ (f as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                if let Some((pose, inl)) = pnp_ransac(&world, &uv, &k, opts.niter_pnp, opts.pnp_reproj_px, seed) {
                    if best.as_ref().is_none_or(|b| inl > b.0) {
                        best = Some((inl, pose.c2w(), fc));
                    }
                }
            }
        }
        match best {
            Some((_, c2w, fc)) => {
                poses[f] = Some(c2w);
                focals[f] = Some(fc);
            }
            None => {
                pnp_failed.push(f);
                poses[f] = Some(sim_to_pose(&Sim3::identity()));
            }
        }
    }
    let s = h.max(w) as f64;
    Ok(Init {
        pts3d,
        c2w: poses.into_iter().map(|p| p.expect("posed")).collect(),
        // a frame that is never view i of any edge and failed PnP: the 60° FoV focal
        focals: focals
            .into_iter()
            .map(|f| f.unwrap_or(s / (2.0 * (30f64).to_radians().tan())))
            .collect(),
        mst_edges,
        pnp_frames,
        pnp_failed,
    })
}
