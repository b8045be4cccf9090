//! One image pair through the network: two [`View`]s (a decoded [`Frame`] and, for models with
//! a prior branch, its [`ViewPrior`]) → one forward (or the global pass plus the human-centric
//! refinement, docs/model.md §13) → a [`PairResult`], which [`PairResult::write`] stores as
//! `OUT/pair.safetensors`, the same tensors as `.npy` files and depth / confidence previews,
//! all-or-nothing. Data flows one way: each file is read once, each prior computed once.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use crate::error::{to_json, Error, Result};
use crate::frame::Frame;
use crate::outputs::{
    conf_preview_png, depth_preview_png, write_all_atomically, write_npy, write_safetensors, FileWriter,
};
use crate::prior_job::{prepare_view, report_json, ViewPrior, ViewPriorFiles};
use crate::refine::{refine_pair, RefinedView};
use huprior3r_core::{DType, HostTensor};
use huprior3r_geometry::align::PairPrediction;
use huprior3r_geometry::prior::PriorReport;
use huprior3r_model::{Network, PairOutput, PairPriors};

#[doc(hidden)]
pub use crate::bench_pair::{bench_pair, is_prior_node, peak_rss_bytes, rss_bytes};

pub use crate::pair_options::{PairOptions, RefineMode};

/// One side of a pair: the decoded frame and, for models with a prior branch, its prior.
pub struct View {
    /// The image.
    pub frame: Frame,
    /// Its depth prior (docs/model.md §11), at the frame's original and network resolutions.
    pub prior: Option<ViewPrior>,
}

/// What one view of a [`PairResult`] was made from.
#[derive(Clone, Debug)]
pub struct ViewSummary {
    /// The frame's name (its path as given).
    pub name: String,
    /// `(W, H)` of the original image.
    pub original: (usize, usize),
    /// `(H, W)` at network resolution.
    pub true_shape: (usize, usize),
    /// The prior's fit and whether its focal was the default (models with a prior branch).
    pub prior: Option<(PriorReport, bool)>,
}

/// Wall-clock times of a pair, milliseconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairTimings {
    /// Reading and preprocessing the images and building the priors ([`pair_files`]; 0 when the
    /// views were given).
    pub images_ms: f64,
    /// Planning and compiling the pair's graph (cached after the first pair of a shape).
    pub compile_ms: f64,
    /// The forward pass(es), refinement included.
    pub forward_ms: f64,
    /// Kernel launches of the plain pair graph.
    pub launches: usize,
}

/// A pair's predictions and how they were made.
pub struct PairResult {
    /// The network's tensors: view 1's points and confidence, view 2's points in view 1's frame
    /// and confidence, then the intermediates (dumped layers, refinement crops and boxes).
    pub output: PairOutput,
    /// The two views.
    pub views: [ViewSummary; 2],
    /// The refinement boxes, when the pair was refined.
    pub refined: Option<[RefinedView; 2]>,
    /// The device weights' dtype.
    pub weights_dtype: DType,
    /// Where the time went.
    pub timings: PairTimings,
}

/// The z channel of a `[H, W, 3]` point map as a `[H, W]` depth map.
pub fn depth_of(pts: &HostTensor) -> HostTensor {
    let (h, w) = (pts.shape[0], pts.shape[1]);
    HostTensor {
        shape: vec![h, w],
        data: pts.data.chunks_exact(3).map(|p| p[2]).collect(),
    }
}

/// The named result tensors of a pair, in the order they are written.
pub fn result_tensors(out: &PairOutput) -> Vec<(String, HostTensor)> {
    let mut v = vec![
        ("view1.pts3d".to_string(), out.pts3d.clone()),
        ("view1.conf".to_string(), out.conf.clone()),
        ("view2.pts3d_in_other_view".to_string(), out.pts3d_in_other_view.clone()),
        ("view2.conf".to_string(), out.conf2.clone()),
    ];
    v.extend(out.intermediates.iter().cloned());
    v
}

/// A pair's prediction as the global aligner takes it, for the directed pair `(i, j)`.
pub fn prediction(
    i: usize,
    j: usize,
    pts_i: &HostTensor,
    conf_i: Vec<f32>,
    pts_j: &HostTensor,
    conf_j: Vec<f32>,
) -> PairPrediction {
    let pts = |t: &HostTensor| t.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    PairPrediction {
        i,
        j,
        h: pts_i.shape[0],
        w: pts_i.shape[1],
        pts_i: pts(pts_i),
        conf_i,
        pts_j: pts(pts_j),
        conf_j,
    }
}

impl PairResult {
    /// The prediction as the global aligner takes it, for the directed pair `(i, j)` (frame `i`
    /// was view 1); the intermediates are dropped.
    pub fn into_prediction(self, i: usize, j: usize) -> PairPrediction {
        let o = self.output;
        prediction(i, j, &o.pts3d, o.conf.data, &o.pts3d_in_other_view, o.conf2.data)
    }

    /// The console report: the priors' fits, the refinement boxes, the sizes and the timings.
    pub fn summary(&self) -> String {
        let mut text = String::new();
        for (v, s) in self.views.iter().enumerate() {
            if let Some((report, defaulted)) = &s.prior {
                let note = if *defaulted { " (no --focal: default 200)" } else { "" };
                let _ = writeln!(text, "view{} prior: {}{note}", v + 1, report.line());
            }
        }
        if let Some([a, b]) = &self.refined {
            let _ = writeln!(
                text,
                "refined: view1 box {:?} (net {:?}), view2 box {:?} (net {:?})",
                a.crop.orig, a.crop.net, b.crop.orig, b.crop.net
            );
        }
        let [a, b] = &self.views;
        let _ = writeln!(
            text,
            "view1 {} {}×{} → {}×{}; view2 {} {}×{} → {}×{} (W×H)",
            a.name,
            a.original.0,
            a.original.1,
            a.true_shape.1,
            a.true_shape.0,
            b.name,
            b.original.0,
            b.original.1,
            b.true_shape.1,
            b.true_shape.0
        );
        let t = &self.timings;
        let _ = writeln!(
            text,
            "images {:.0} ms, compile {:.0} ms ({} launches), forward {:.0} ms",
            t.images_ms, t.compile_ms, t.launches, t.forward_ms
        );
        text
    }

    /// Writes `pair.safetensors` (with the views and priors as metadata), one `.npy` per tensor,
    /// `view{1,2}_depth.png`, `view{1,2}_conf.png` and, for a refined pair, `refine_boxes.json`
    /// into `out_dir`; nothing is written unless everything is.
    pub fn write(&self, out_dir: &Path) -> Result<()> {
        let mut meta = HashMap::from([("weights_dtype".to_string(), self.weights_dtype.name().to_string())]);
        for (v, s) in self.views.iter().enumerate() {
            let vn = v + 1;
            meta.insert(format!("view{vn}.image"), s.name.clone());
            meta.insert(format!("view{vn}.true_shape"), format!("{:?}", s.true_shape));
            if let Some((report, defaulted)) = &s.prior {
                meta.insert(format!("view{vn}.prior"), report_json(report, *defaulted).to_string());
            }
        }
        let boxes = match &self.refined {
            Some(views) => {
                let v: Vec<serde_json::Value> = views
                    .iter()
                    .enumerate()
                    .map(|(v, r)| {
                        serde_json::json!({
                            "view": v + 1,
                            "triggered": r.triggered,
                            "box_net": r.crop.net,
                            "box_orig": r.crop.orig,
                        })
                    })
                    .collect();
                let doc = serde_json::json!({ "refined": true, "views": v });
                Some(("refine_boxes.json", to_json("refine_boxes.json", &doc)?))
            }
            None => None,
        };
        write_pair(out_dir, &self.output, meta, boxes)
    }
}

/// Writes `pair.safetensors`, one `.npy` per tensor, `view{1,2}_depth.png` and
/// `view{1,2}_conf.png` into `out_dir`; nothing is written unless everything is.
pub fn write_pair(
    out_dir: &Path,
    out: &PairOutput,
    metadata: HashMap<String, String>,
    extra_json: Option<(&str, String)>,
) -> Result<()> {
    let tensors = result_tensors(out);
    let refs: Vec<(&str, &HostTensor)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let depth1 = depth_of(&out.pts3d);
    let depth2 = depth_of(&out.pts3d_in_other_view);
    let mut files: Vec<(String, FileWriter)> = Vec::new();
    if let Some((name, text)) = extra_json {
        files.push((
            name.to_string(),
            Box::new(move |p: &Path| std::fs::write(p, text.as_bytes()).map_err(|e| Error::io(p, e))),
        ));
    }
    files.push((
        "pair.safetensors".into(),
        Box::new(move |p: &Path| write_safetensors(p, &refs, Some(metadata))),
    ));
    for (name, t) in &tensors {
        files.push((format!("{name}.npy"), Box::new(move |p: &Path| write_npy(p, t))));
    }
    files.push((
        "view1_depth.png".into(),
        Box::new(|p: &Path| depth_preview_png(p, &depth1)),
    ));
    files.push((
        "view2_depth.png".into(),
        Box::new(|p: &Path| depth_preview_png(p, &depth2)),
    ));
    files.push((
        "view1_conf.png".into(),
        Box::new(|p: &Path| conf_preview_png(p, &out.conf)),
    ));
    files.push((
        "view2_conf.png".into(),
        Box::new(|p: &Path| conf_preview_png(p, &out.conf2)),
    ));
    // one run at a time in the folder (docs/pipeline.md §7.1); the lock goes when this returns
    let _lock = crate::out_dir::OutputLock::acquire(out_dir)?;
    write_all_atomically(out_dir, files)
}

/// Reads both images (and their prior files, when given) once, then runs the pair: the CLI's
/// `huprior3r pair`. Priors are required exactly when the model has a prior branch.
///
/// ```
/// # fn main() -> huprior3r::Result<()> {
/// use huprior3r::{pair_files, Device, DeviceOptions, LoadOptions, Network, PairOptions};
/// let dir = std::path::Path::new("tests/fixtures/dust3r_tiny_linear");
/// let device = Device::new(&DeviceOptions::default())?;
/// let model = Network::load(&device, dir, LoadOptions::default())?;
/// let r = pair_files(&model, &dir.join("imgA.png"), &dir.join("imgB.png"), None, &PairOptions::default())?;
/// assert_eq!(r.output.conf.shape.len(), 2);
/// let aligner_input = r.into_prediction(0, 1);
/// assert_eq!(aligner_input.pts_i.len(), aligner_input.h * aligner_input.w);
/// # Ok(())
/// # }
/// ```
pub fn pair_files(
    model: &Network,
    img1: &Path,
    img2: &Path,
    priors: Option<&[ViewPriorFiles; 2]>,
    opts: &PairOptions,
) -> Result<PairResult> {
    let size = opts.size_for(model);
    let t = Instant::now();
    let frames = [Frame::open(img1, size)?, Frame::open(img2, size)?];
    let views = match priors {
        None => frames.map(|frame| View { frame, prior: None }),
        Some(files) => {
            let [a, b] = frames;
            let pa = prepare_view(&files[0], a.original(), size, &opts.prior)?;
            let pb = prepare_view(&files[1], b.original(), size, &opts.prior)?;
            [
                View {
                    frame: a,
                    prior: Some(pa),
                },
                View {
                    frame: b,
                    prior: Some(pb),
                },
            ]
        }
    };
    let images_ms = t.elapsed().as_secs_f64() * 1e3;
    let [a, b] = &views;
    let mut r = run_pair(model, [a, b], opts)?;
    r.timings.images_ms = images_ms;
    Ok(r)
}

/// What `huprior3r pair` checks before it opens the device: the model path, both images'
/// headers, the prior files, every option's range and the output path.
pub fn preflight(
    model: &Path,
    imgs: [&Path; 2],
    out: &Path,
    priors: Option<&[ViewPriorFiles; 2]>,
    opts: &PairOptions,
) -> Result<()> {
    crate::validate::model_path(model)?;
    if let Some(s) = opts.image_size {
        crate::validate::image_size(s)?;
    }
    crate::validate::refine_params(&opts.refine_params)?;
    crate::validate::prior_options(opts.prior.depth_scale, &opts.prior.ransac)?;
    for img in imgs {
        crate::decode::probe_image(img)?;
    }
    if let Some(views) = priors {
        for v in views {
            crate::validate::input_file(&v.mono, "mono depth")?;
            if let Some(p) = &v.smpl {
                crate::validate::input_file(p, "SMPL depth")?;
            }
            if let Some(f) = v.focal {
                crate::validate::focal("--focal", f)?;
            }
        }
    }
    crate::validate::out_dir(out)?;
    crate::out_dir::check_not_locked(out)
}

/// Runs one pair on views already decoded (and their priors built): the plain forward, or with
/// priors and [`RefineMode`] allowing it, the global pass and the refinement. The views are only
/// read, so one view can take part in many pairs.
pub fn run_pair(model: &Network, [a, b]: [&View; 2], opts: &PairOptions) -> Result<PairResult> {
    let dump = opts.dump_intermediates;
    let (sa, sb) = (a.frame.true_shape(), b.frame.true_shape());
    let t = Instant::now();
    let exe = model.executable(sa, sb, dump)?;
    let compile_ms = t.elapsed().as_secs_f64() * 1e3;
    let launches = exe.launch_count();
    let t = Instant::now();
    let (output, refined) = match (&a.prior, &b.prior) {
        (Some(pa), Some(pb)) => {
            // The network takes the prior maps at its resolution; the rest of each prior is for
            // the refinement and the report.
            let pp = PairPriors {
                pts_mono: [pa.pts_mono_net.clone(), pb.pts_mono_net.clone()],
                pts_smpl: [pa.pts_smpl_net.clone(), pb.pts_smpl_net.clone()],
            };
            match refine_pair(model, [(&a.frame, pa), (&b.frame, pb)], &pp, opts)? {
                Some((out, boxes)) => (out, Some(boxes)),
                None => (
                    model.pair_with_priors(a.frame.tensor(), b.frame.tensor(), Some(&pp), dump)?,
                    None,
                ),
            }
        }
        _ => (
            model.pair_with_priors(a.frame.tensor(), b.frame.tensor(), None, dump)?,
            None,
        ),
    };
    let forward_ms = t.elapsed().as_secs_f64() * 1e3;
    let summary = |v: &View| ViewSummary {
        name: v.frame.name.clone(),
        original: v.frame.original(),
        true_shape: v.frame.true_shape(),
        prior: v.prior.as_ref().map(|p| (p.report.clone(), p.focal_defaulted)),
    };
    Ok(PairResult {
        output,
        views: [summary(a), summary(b)],
        refined,
        weights_dtype: model.dtype(),
        timings: PairTimings {
            images_ms: 0.0,
            compile_ms,
            forward_ms,
            launches,
        },
    })
}
