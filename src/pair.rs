//! The `huprior3r pair` job: two image files → one DUSt3R forward → `OUT/pair.safetensors`, the
//! same tensors as `.npy` files, and depth / confidence previews, written all-or-nothing.
//! Also the pair benchmark (`huprior3r bench-pair`): seconds per pair with random weights,
//! the profiler's slowest nodes, device and host memory.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::outputs::{
    conf_preview_png, depth_preview_png, write_all_atomically, write_npy, write_safetensors, FileWriter,
};
use crate::preprocess::{crop_resize_normalised, decode_image, load_image};
use crate::prior_job::{prepare_view, report_json, PriorOptions, ViewPriorFiles};
use huprior3r_core::{HostTensor, Rng};
use huprior3r_engine::device::Device;
use huprior3r_geometry::prior::crop_priors;
use huprior3r_geometry::refine_geom::{crop_box, mask_box, network_mask, paste_back, triggers, RefineParams};
use huprior3r_model::RefineInputs;
use huprior3r_model::{Config, Network, LoadOptions, PairOutput, PairPriors};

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

/// Writes `pair.safetensors`, one `.npy` per tensor, `view{1,2}_depth.png` and
/// `view{1,2}_conf.png` into `out_dir`; nothing is written unless everything is.
pub fn write_pair(
    out_dir: &Path,
    out: &PairOutput,
    metadata: std::collections::HashMap<String, String>,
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
            Box::new(move |p: &Path| {
                std::fs::write(p, text.as_bytes()).map_err(|e| Error::Io {
                    path: p.display().to_string(),
                    source: e,
                })
            }),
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
    write_all_atomically(out_dir, files)
}

/// What `run_pair` did, for the console.
pub struct PairReport {
    pub text: String,
}

/// The depth priors of a pair (models with a prior branch).
pub struct PairPriorFiles {
    pub views: [ViewPriorFiles; 2],
    pub opts: PriorOptions,
    pub refine: RefineMode,
    pub refine_params: RefineParams,
}

/// `--refine`: the trigger of huprior3r.md §4, forced, or off.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefineMode {
    /// Refine when both views trigger (mask box area fraction and pixel count).
    Auto,
    /// Always refine (a view without a body is an error).
    On,
    Off,
}

impl RefineMode {
    pub fn parse(s: &str) -> Result<RefineMode> {
        match s {
            "auto" => Ok(RefineMode::Auto),
            "on" => Ok(RefineMode::On),
            "off" => Ok(RefineMode::Off),
            o => Err(Error::Other(format!("--refine `{o}`: expected auto, on or off"))),
        }
    }
}

/// Loads the images at the model's resolution (or `size`), builds the priors when given, runs the
/// pair, writes the results.
pub fn run_pair(
    model: &Network,
    img1: &Path,
    img2: &Path,
    priors: Option<&PairPriorFiles>,
    out_dir: &Path,
    dump: bool,
    size: Option<usize>,
) -> Result<PairReport> {
    let size = size.unwrap_or(model.cfg.img_size.0);
    let t = Instant::now();
    let a = load_image(img1, size)?;
    let b = load_image(img2, size)?;
    let mut prior_lines = Vec::new();
    let mut prior_json = Vec::new();
    let mut view_priors = Vec::new();
    let pair_priors = match priors {
        None => None,
        Some(pf) => {
            let mut maps = Vec::new();
            for (v, img) in [&a, &b].into_iter().enumerate() {
                let mut vp = prepare_view(&pf.views[v], img.original, size, &pf.opts)?;
                prior_lines.push(format!(
                    "view{} prior: {}{}",
                    v + 1,
                    vp.report.line(),
                    if vp.focal_defaulted {
                        " (no --focal: default 200)"
                    } else {
                        ""
                    }
                ));
                prior_json.push(report_json(&vp.report, vp.focal_defaulted));
                let m = std::mem::replace(&mut vp.pts_mono_net, HostTensor::zeros(&[1]));
                let sm = std::mem::replace(&mut vp.pts_smpl_net, HostTensor::zeros(&[1]));
                maps.push((m, sm));
                view_priors.push(vp);
            }
            let (m2, s2) = maps.pop().unwrap();
            let (m1, s1) = maps.pop().unwrap();
            Some(PairPriors {
                pts_mono: [m1, m2],
                pts_smpl: [s1, s2],
            })
        }
    };
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let exe = model.executable(a.true_shape, b.true_shape, dump)?;
    let compile_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let refine = match priors {
        Some(pf) if pf.refine != RefineMode::Off => {
            let masks: Vec<Vec<bool>> = view_priors
                .iter()
                .map(|vp| vp.d_smpl.data.iter().map(|&d| d > 0.0).collect())
                .collect();
            let mut trig = Vec::new();
            for (v, img) in [&a, &b].into_iter().enumerate() {
                trig.push(triggers(&masks[v], img.original.0, img.original.1, &pf.refine_params)?);
            }
            let go = match pf.refine {
                RefineMode::On => {
                    for (v, m) in masks.iter().enumerate() {
                        if !m.iter().any(|&x| x) {
                            return Err(Error::Input {
                                name: format!("view{} SMPL depth", v + 1),
                                msg: "--refine on, but this view has no body (empty mask)".into(),
                            });
                        }
                    }
                    true
                }
                _ => trig[0] && trig[1],
            };
            if pf.refine == RefineMode::On && !model.has_refine() {
                return Err(Error::Input {
                    name: "--refine on".into(),
                    msg: "this checkpoint has no refinement network (no ref.* tensors)".into(),
                });
            }
            (go && model.has_refine()).then_some((pf, masks, trig))
        }
        _ => None,
    };
    let mut extra_json = None;
    let out = match (&refine, &pair_priors) {
        (Some((pf, masks, trig)), Some(pp)) => {
            let global = model.global_pass(&a.tensor, &b.tensor, Some(pp), dump)?;
            let rgb = [decode_image(img1)?, decode_image(img2)?];
            let mut boxes = Vec::new();
            let mut imgs = Vec::new();
            let mut monos = Vec::new();
            let mut smpls = Vec::new();
            let mut guides = Vec::new();
            for (v, img) in [&a, &b].into_iter().enumerate() {
                let (w0, h0) = img.original;
                let (nh, nw) = img.true_shape;
                let mb = mask_box(&masks[v], w0, h0)?.ok_or_else(|| Error::Input {
                    name: format!("view{} SMPL depth", v + 1),
                    msg: "no body pixel to refine around".into(),
                })?;
                let cb = crop_box(mb, (w0, h0), size, (nw, nh), &pf.refine_params)?;
                imgs.push(crop_resize_normalised(&rgb[v], cb.orig, (nw, nh))?);
                let vp = &view_priors[v];
                let (m, s) = crop_priors(&vp.aligned, &vp.d_smpl, vp.report.focal, cb.orig, (nw, nh))?;
                monos.push(m);
                smpls.push(s);
                let pts = if v == 0 {
                    &global.out.pts3d
                } else {
                    &global.out.pts3d_in_other_view
                };
                guides.push(model.point_guide(pts, cb.net, (nh, nw))?);
                boxes.push(cb);
            }
            let (g2, g1) = (guides.pop().unwrap(), guides.pop().unwrap());
            let (i2, i1) = (imgs.pop().unwrap(), imgs.pop().unwrap());
            let (m2, m1) = (monos.pop().unwrap(), monos.pop().unwrap());
            let (s2, s1) = (smpls.pop().unwrap(), smpls.pop().unwrap());
            let inputs = RefineInputs {
                img: [i1, i2],
                priors: PairPriors {
                    pts_mono: [m1, m2],
                    pts_smpl: [s1, s2],
                },
                pts_point: [g1, g2],
            };
            let refined = model.refine_pair(&global, &inputs, false)?;
            let mut out = global.out;
            let crops = [
                (&refined.pts3d, &refined.conf, "view1.pts3d", "view1.conf"),
                (
                    &refined.pts3d_in_other_view,
                    &refined.conf2,
                    "view2.pts3d_in_other_view",
                    "view2.conf",
                ),
            ];
            let mut box_json = Vec::new();
            for (v, img) in [&a, &b].into_iter().enumerate() {
                let (nh, nw) = img.true_shape;
                let (mut pts, mut conf) = if v == 0 {
                    (out.pts3d.clone(), out.conf.clone())
                } else {
                    (out.pts3d_in_other_view.clone(), out.conf2.clone())
                };
                let mnet = network_mask(&masks[v], img.original, size, (nw, nh), pf.refine_params.dilate)?;
                let (cp, cc, pn, cn) = crops[v];
                paste_back(
                    &mut pts.data,
                    &mut conf.data,
                    (nw, nh),
                    boxes[v].net,
                    &cp.data,
                    &cc.data,
                    (nw, nh),
                    &mnet,
                )?;
                let vn = v + 1;
                out.intermediates.push((format!("{pn}_pasted"), pts));
                out.intermediates.push((format!("{cn}_pasted"), conf));
                out.intermediates.push((format!("refine.{pn}_crop"), cp.clone()));
                out.intermediates.push((format!("refine.{cn}_crop"), cc.clone()));
                let as_t = |b: [usize; 4]| HostTensor::new(&[4], b.iter().map(|&x| x as f32).collect());
                out.intermediates
                    .push((format!("refine.view{vn}.box_net"), as_t(boxes[v].net)?));
                out.intermediates
                    .push((format!("refine.view{vn}.box_orig"), as_t(boxes[v].orig)?));
                box_json.push(serde_json::json!({
                    "view": vn,
                    "triggered": trig[v],
                    "box_net": boxes[v].net,
                    "box_orig": boxes[v].orig,
                }));
            }
            extra_json = Some((
                "refine_boxes.json",
                serde_json::to_string_pretty(&serde_json::json!({ "refined": true, "views": box_json }))
                    .map_err(|e| Error::Other(e.to_string()))?,
            ));
            prior_lines.push(format!(
                "refined: view1 box {:?} (net {:?}), view2 box {:?} (net {:?})",
                boxes[0].orig, boxes[0].net, boxes[1].orig, boxes[1].net
            ));
            out
        }
        _ => model.pair_with_priors(&a.tensor, &b.tensor, pair_priors.as_ref(), dump)?,
    };
    let run_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut meta = std::collections::HashMap::from([
        ("view1.image".to_string(), img1.display().to_string()),
        ("view2.image".to_string(), img2.display().to_string()),
        ("view1.true_shape".to_string(), format!("{:?}", a.true_shape)),
        ("view2.true_shape".to_string(), format!("{:?}", b.true_shape)),
        ("weights_dtype".to_string(), model.dtype().name().to_string()),
    ]);
    for (v, j) in prior_json.iter().enumerate() {
        meta.insert(format!("view{}.prior", v + 1), j.to_string());
    }
    write_pair(out_dir, &out, meta, extra_json)?;
    let mut text = String::new();
    for l in &prior_lines {
        let _ = writeln!(text, "{l}");
    }
    let _ = writeln!(
        text,
        "view1 {} {}×{} → {}×{}; view2 {} {}×{} → {}×{} (W×H)",
        img1.display(),
        a.original.0,
        a.original.1,
        a.true_shape.1,
        a.true_shape.0,
        img2.display(),
        b.original.0,
        b.original.1,
        b.true_shape.1,
        b.true_shape.0
    );
    let _ = writeln!(
        text,
        "images {load_ms:.0} ms, compile {compile_ms:.0} ms ({} launches), forward {run_ms:.0} ms",
        exe.launch_count()
    );
    let _ = writeln!(text, "wrote {}", out_dir.display());
    Ok(PairReport { text })
}

/// Peak resident set of this process (VmHWM), bytes; 0 where /proc is unavailable.
pub fn peak_rss_bytes() -> u64 {
    proc_status_bytes("VmHWM:")
}

/// Current resident set (VmRSS), bytes.
pub fn rss_bytes() -> u64 {
    proc_status_bytes("VmRSS:")
}

/// A `kB` field of /proc/self/status, in bytes.
fn proc_status_bytes(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|k| k.parse::<u64>().ok()))
        })
        .map_or(0, |kb| kb * 1024)
}

/// Whether a graph node belongs to the depth / human prior branch (by its checkpoint-mirroring
/// name).
pub fn is_prior_node(name: &str) -> bool {
    [".pm_mono", ".pm_smpl", ".ffm", ".dec_blocks_pc", ".zero_convs"]
        .iter()
        .any(|k| name.contains(k))
}

/// Benchmarks one pair of `(H, W)` images through `cfg` with random weights: load, compile, first
/// and steady-state forward, the profile's `top` slowest nodes, and memory. With `batch` > 1 it
/// also times `batch` pairs per run through the batched graph ([`Network::pairs_batched`]) and
/// reports seconds per pair next to the single-pair number.
#[allow(clippy::too_many_arguments)]
pub fn bench_pair(
    device: &Device,
    cfg: Config,
    hw: (usize, usize),
    opts: LoadOptions,
    iters: usize,
    top: usize,
    batch: usize,
) -> Result<String> {
    if batch == 0 {
        return Err(Error::Input {
            name: "--batch".into(),
            msg: "must be at least 1".into(),
        });
    }
    let mut s = String::new();
    let cpu0 = crate::bench::process_cpu_seconds();
    let t = Instant::now();
    let model = Network::random(device, cfg, 1, opts)?;
    let load_s = t.elapsed().as_secs_f64();
    let rss_after_load = rss_bytes();
    let t = Instant::now();
    let exe = model.executable(hw, hw, false)?;
    let compile_s = t.elapsed().as_secs_f64();
    let mut rng = Rng::new(2);
    let a = rng.tensor(&[hw.0, hw.1, 3], -1.0, 1.0);
    let b = rng.tensor(&[hw.0, hw.1, 3], -1.0, 1.0);
    let map = |rng: &mut Rng| rng.tensor(&[hw.0, hw.1, 3], 0.0, 1.0);
    let priors = model.prior_config().map(|_| PairPriors {
        pts_mono: [map(&mut rng), map(&mut rng)],
        pts_smpl: [map(&mut rng), map(&mut rng)],
    });
    let (_, _, inputs) = model.pair_inputs(&a, &b, priors.as_ref())?;
    let t = Instant::now();
    let first = model.pair_with_priors(&a, &b, priors.as_ref(), false)?;
    let first_s = t.elapsed().as_secs_f64();
    if first.pts3d.data.iter().chain(&first.conf.data).any(|x| !x.is_finite()) {
        return Err(Error::Other(
            "bench-pair: the forward produced non-finite values".into(),
        ));
    }
    let flops: u64 = exe.nodes().iter().map(|n| n.flops).sum();
    let cpu1 = crate::bench::process_cpu_seconds();
    let t = Instant::now();
    for _ in 0..iters {
        model.pair_with_priors(&a, &b, priors.as_ref(), false)?;
    }
    let steady_s = t.elapsed().as_secs_f64() / iters.max(1) as f64;
    let cpu_per_pair = (crate::bench::process_cpu_seconds() - cpu1) / iters.max(1) as f64;
    let batched = if batch > 1 {
        // Slot 0 is the pair timed above (its outputs must match bit for bit), the others random.
        let mut pairs = vec![(a.clone(), b.clone(), priors.clone())];
        for _ in 1..batch {
            let x = rng.tensor(&[hw.0, hw.1, 3], -1.0, 1.0);
            let y = rng.tensor(&[hw.0, hw.1, 3], -1.0, 1.0);
            let p = model.prior_config().map(|_| PairPriors {
                pts_mono: [map(&mut rng), map(&mut rng)],
                pts_smpl: [map(&mut rng), map(&mut rng)],
            });
            pairs.push((x, y, p));
        }
        let refs: Vec<(&HostTensor, &HostTensor, Option<&PairPriors>)> =
            pairs.iter().map(|(x, y, p)| (x, y, p.as_ref())).collect();
        let t = Instant::now();
        let bexe = model.batched_executable(hw, hw, batch)?;
        let compile_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let outs = model.pairs_batched(&refs)?;
        let first_s = t.elapsed().as_secs_f64();
        if outs[0].pts3d.data != first.pts3d.data || outs[0].conf2.data != first.conf2.data {
            return Err(Error::Other(
                "bench-pair: the batched graph's slot 0 differs from the same pair run alone".into(),
            ));
        }
        let cpu1 = crate::bench::process_cpu_seconds();
        let t = Instant::now();
        for _ in 0..iters {
            model.pairs_batched(&refs)?;
        }
        let run_s = t.elapsed().as_secs_f64() / iters.max(1) as f64;
        let cpu_s = (crate::bench::process_cpu_seconds() - cpu1) / iters.max(1) as f64;
        Some(format!(
            "batched: {batch} pairs per run, {} launches, compile {compile_s:.2} s, first run {first_s:.2} s; steady state {run_s:.3} s per run = {:.3} s per pair ({:.2} CPU-s per pair) vs {steady_s:.3} s per pair alone: {:.3}× the single-pair throughput; activations/inputs/outputs {:.1} MB (pool {:.1} MB)",
            bexe.launch_count(),
            run_s / batch as f64,
            cpu_s / batch as f64,
            steady_s * batch as f64 / run_s.max(1e-12),
            bexe.plan().activation_bytes() as f64 / 1e6,
            bexe.plan().pool_bytes as f64 / 1e6,
        ))
    } else {
        None
    };
    let profile = exe.profile(&inputs)?;
    let _ = writeln!(
        s,
        "model {} {}×{} (W×H), weights {} ({:.1} MB on device), {} launches",
        model.cfg.head_type.name(),
        hw.1,
        hw.0,
        opts.dtype.name(),
        model.weight_bytes as f64 / 1e6,
        exe.launch_count()
    );
    let _ = writeln!(
        s,
        "load {load_s:.2} s, compile {compile_s:.2} s ({} pipelines, {} new), first pair {first_s:.2} s",
        exe.compile_times.pipelines, exe.compile_times.new_pipelines
    );
    let _ = writeln!(
        s,
        "steady state: {steady_s:.3} s per pair ({iters} runs), {:.1} GFLOP per pair, {:.2} GFLOP/s, {:.2} GFLOP per CPU-second ({cpu_per_pair:.2} CPU-s per pair)",
        flops as f64 / 1e9,
        flops as f64 / 1e9 / steady_s,
        flops as f64 / 1e9 / cpu_per_pair.max(1e-9)
    );
    if let Some(line) = &batched {
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "device memory: weights {:.1} MB + activations/inputs/outputs {:.1} MB (pool {:.1} MB) = {:.1} MB",
        model.weight_bytes as f64 / 1e6,
        exe.plan().activation_bytes() as f64 / 1e6,
        exe.plan().pool_bytes as f64 / 1e6,
        (model.weight_bytes + exe.plan().activation_bytes()) as f64 / 1e6
    );
    let _ = writeln!(
        s,
        "host: RSS after load {:.1} MB, peak RSS {:.1} MB; process CPU {:.1} s",
        rss_after_load as f64 / 1e6,
        peak_rss_bytes() as f64 / 1e6,
        crate::bench::process_cpu_seconds() - cpu0
    );
    if model.prior_config().is_some() {
        let prior_ns: f64 = profile
            .nodes
            .iter()
            .filter(|n| is_prior_node(&n.name))
            .map(|n| n.ns)
            .sum();
        let total = profile.total_ns();
        let _ = writeln!(
            s,
            "prior branch (pm_mono, pm_smpl, ffm, dec_blocks_pc*, zero_convs*): {:.2} s of {:.2} s profiled = {:.1}%; whole / trunk-only = {:.3}",
            prior_ns / 1e9,
            total / 1e9,
            100.0 * prior_ns / total.max(1.0),
            total / (total - prior_ns).max(1.0)
        );
    }
    if model.has_refine() {
        // A refined pair = the global pass keeping its scene tokens + the refinement pass.
        let ge = model.global_scene_executable(hw, hw)?;
        let gp = ge.profile(&inputs)?;
        let global = model.global_pass(&a, &b, priors.as_ref(), false)?;
        let rinputs = huprior3r_model::RefineInputs {
            img: [a.clone(), b.clone()],
            priors: priors
                .clone()
                .ok_or_else(|| Error::Other("refinement needs priors".into()))?,
            pts_point: [global.out.pts3d.clone(), global.out.pts3d_in_other_view.clone()],
        };
        let re = model.refine_executable(hw, hw)?;
        let (_, _, named) = model.refine_inputs(&global, &rinputs)?;
        let refs: Vec<(&str, &HostTensor)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
        let t = Instant::now();
        model.refine_pair(&global, &rinputs, false)?;
        let refine_wall = t.elapsed().as_secs_f64();
        let rp = re.profile(&refs)?;
        let (gt, rt, plain) = (gp.total_ns(), rp.total_ns(), profile.total_ns());
        let _ = writeln!(
            s,
            "refinement: global pass with scene tokens {:.2} s + refinement pass {:.2} s (wall {refine_wall:.2} s) = {:.2} s profiled; refined / unrefined pair = {:.3}",
            gt / 1e9,
            rt / 1e9,
            (gt + rt) / 1e9,
            (gt + rt) / plain.max(1.0)
        );
        let _ = writeln!(s, "refinement pass, slowest {top} nodes:\n{}", rp.table_top_nodes(top));
    }
    let _ = writeln!(
        s,
        "\nslowest {top} nodes ({}):\n{}",
        profile.source,
        profile.table_top_nodes(top)
    );
    let _ = writeln!(s, "by op:\n{}", profile.table_by_op());
    Ok(s)
}
