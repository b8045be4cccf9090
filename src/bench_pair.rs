//! `huprior3r bench-pair`: one pair with random weights — load, compile, first and steady-state
//! forward, the batched graph, the prior branch's and the refinement's share, the profiler's
//! slowest nodes, device and host memory — and the process memory probes the jobs report.

use std::fmt::Write as _;
use std::time::Instant;

use crate::error::{Error, Result};
use huprior3r_core::{HostTensor, Rng};
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::profile::Profile;
use huprior3r_engine::roofline::Roofline;
use huprior3r_model::{Config, LoadOptions, Network, PairPriors};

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
/// reports seconds per pair next to the single-pair number. With a `roofline` the profile tables
/// also give each node's and op's share of the FMA peak and of the read bandwidth.
#[allow(clippy::too_many_arguments)]
pub fn bench_pair(
    device: &Device,
    cfg: Config,
    hw: (usize, usize),
    opts: LoadOptions,
    iters: usize,
    top: usize,
    batch: usize,
    roofline: Option<&Roofline>,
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
        return Err(Error::Check {
            job: "bench-pair".into(),
            msg: "the forward produced non-finite values".into(),
        });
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
            return Err(Error::Check {
                job: "bench-pair".into(),
                msg: "the batched graph's slot 0 differs from the same pair run alone".into(),
            });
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
            priors: priors.clone().ok_or_else(|| Error::Check {
                job: "bench-pair".into(),
                msg: "a refinement network without a prior branch".into(),
            })?,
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
        let _ = writeln!(
            s,
            "refinement pass, slowest {top} nodes:\n{}",
            top_nodes(&rp, top, roofline)
        );
    }
    let _ = writeln!(
        s,
        "\nslowest {top} nodes ({}):\n{}",
        profile.source,
        top_nodes(&profile, top, roofline)
    );
    let by_op = match roofline {
        Some(r) => crate::bench::profile_by_op(&profile, r),
        None => profile.table_by_op(),
    };
    let _ = writeln!(s, "by op:\n{by_op}");
    Ok(s)
}

/// The `n` slowest nodes, with the roofline columns where there is a roofline.
fn top_nodes(p: &Profile, n: usize, roofline: Option<&Roofline>) -> String {
    match roofline {
        Some(r) => crate::bench::profile_top_nodes(p, n, r),
        None => p.table_top_nodes(n),
    }
}
