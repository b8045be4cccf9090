//! Kernel benchmarks driven by the op-case table (`Mode::Perf`): compile time, steady-state wall
//! time, process CPU time (lavapipe runs its shader threads inside this process, so CPU-seconds
//! measure what the software device burns), GPU time from timestamp queries, and the rates
//! derived from them. Used by `huprior3r bench-ops` and `benches/ops.rs`. With the device's
//! measured roofline ([`measure_roofline`]) the tables here, and the profiler's tables of
//! `bench-pair --roofline` and `selftest --roofline`, also give every kernel's GFLOP/s as a share
//! of the FMA peak and its GB/s as a share of the storage read bandwidth.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::error::{Error, Result};
use huprior3r_core::HostTensor;
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::profile::{NodeTime, Profile};
use huprior3r_engine::graph::{ExecOptions, Executable};
use huprior3r_engine::ops::cases::{self, Mode, OpCase};
use huprior3r_engine::roofline::{self, Roofline, RooflineOptions};

/// User + system CPU seconds of this process so far; NaN where the platform gives no process
/// CPU time (the tables then print NaN for every CPU column rather than a made-up zero).
pub fn process_cpu_seconds() -> f64 {
    cpu_seconds().unwrap_or(f64::NAN)
}

#[cfg(unix)]
fn cpu_seconds() -> Option<f64> {
    // SAFETY: getrusage only writes the struct we pass.
    unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut u) != 0 {
            return None;
        }
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        Some(tv(u.ru_utime) + tv(u.ru_stime))
    }
}

#[cfg(windows)]
fn cpu_seconds() -> Option<f64> {
    use windows_sys::Win32::Foundation::FILETIME;
    use windows_sys::Win32::System::Threading::{GetCurrentProcess, GetProcessTimes};
    let zero = FILETIME {
        dwLowDateTime: 0,
        dwHighDateTime: 0,
    };
    let (mut created, mut exited, mut kernel, mut user) = (zero, zero, zero, zero);
    // SAFETY: GetProcessTimes writes the four FILETIMEs we pass; the pseudo-handle of the
    // current process needs no closing.
    let ok = unsafe { GetProcessTimes(GetCurrentProcess(), &mut created, &mut exited, &mut kernel, &mut user) };
    if ok == 0 {
        return None;
    }
    // FILETIME counts 100 ns ticks
    let secs = |t: FILETIME| ((t.dwHighDateTime as u64) << 32 | t.dwLowDateTime as u64) as f64 * 1e-7;
    Some(secs(kernel) + secs(user))
}

#[cfg(not(any(unix, windows)))]
fn cpu_seconds() -> Option<f64> {
    None
}

/// The CPU this runs on, for every benchmark report (speed differs several-fold between the
/// CPUs these machines are given, so a number without its CPU means little): the one probe,
/// [`huprior3r_core::cpu::description`].
pub use huprior3r_core::cpu::description as cpu_description;

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchResult {
    pub name: String,
    pub flops: u64,
    pub bytes: u64,
    pub launches: usize,
    pub iters: usize,
    pub compile_ms: f64,
    /// Steady state, per iteration (submit + wait included).
    pub wall_ms: f64,
    pub cpu_ms: f64,
    /// Summed GPU time of the launches, from timestamps (or wall clock where there are none).
    pub gpu_ms: f64,
}

impl BenchResult {
    pub fn gflops_wall(&self) -> f64 {
        self.flops as f64 / (self.wall_ms * 1e6)
    }
    pub fn gflops_gpu(&self) -> f64 {
        self.flops as f64 / (self.gpu_ms * 1e6)
    }
    pub fn gflop_per_cpu_s(&self) -> f64 {
        self.flops as f64 / (self.cpu_ms * 1e6)
    }
    pub fn gbytes_wall(&self) -> f64 {
        self.bytes as f64 / (self.wall_ms * 1e6)
    }
    pub fn header() -> String {
        format!(
            "{:<52} {:>9} {:>9} {:>9} {:>9} {:>10} {:>8} {:>9}",
            "case", "wall ms", "gpu ms", "cpu ms", "GFLOP/s", "GFLOP/cpu-s", "GB/s", "compile ms"
        )
    }
    pub fn row(&self) -> String {
        format!(
            "{:<52} {:>9.3} {:>9.3} {:>9.3} {:>9.2} {:>10.2} {:>8.2} {:>9.1}",
            self.name,
            self.wall_ms,
            self.gpu_ms,
            self.cpu_ms,
            self.gflops_wall(),
            self.gflop_per_cpu_s(),
            self.gbytes_wall(),
            self.compile_ms
        )
    }
}

/// Benchmarks every perf case whose name contains `filter`, calling `on_result` after each.
pub fn bench_table(
    device: &Device,
    filter: Option<&str>,
    iters: usize,
    mut on_result: impl FnMut(&BenchResult),
) -> Result<Vec<BenchResult>> {
    let mut results = Vec::new();
    // Engine and model families: bench-ops covers every registered kernel.
    for case in cases::all_in(huprior3r_model::kernels::all_families(), Mode::Perf) {
        if filter.is_some_and(|f| !case.name.contains(f)) {
            continue;
        }
        let r = bench_case(device, &case, iters).map_err(|e| Error::Check {
            job: case.name.to_string(),
            msg: e.to_string(),
        })?;
        on_result(&r);
        results.push(r);
    }
    Ok(results)
}

/// Benchmarks one case: compile, one warm-up run, `iters` timed dispatches, one profiled run.
pub fn bench_case(device: &Device, case: &OpCase, iters: usize) -> Result<BenchResult> {
    let (g, inputs) = case.instantiate(1)?;
    let t = Instant::now();
    let exe = Executable::compile(device, &g, &ExecOptions::default())?;
    let compile_ms = t.elapsed().as_secs_f64() * 1e3;
    let ins: Vec<(&str, &HostTensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&ins)?;
    let iters = iters.max(1);
    let c0 = process_cpu_seconds();
    let t0 = Instant::now();
    for _ in 0..iters {
        exe.dispatch_all()?;
    }
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3 / iters as f64;
    let cpu_ms = (process_cpu_seconds() - c0) * 1e3 / iters as f64;
    let prof = exe.profile(&ins)?;
    let flops = exe.nodes().iter().map(|n| n.flops).sum();
    let bytes = exe.nodes().iter().map(|n| n.bytes).sum();
    Ok(BenchResult {
        name: case.name.clone(),
        flops,
        bytes,
        launches: exe.launch_count(),
        iters,
        compile_ms,
        wall_ms,
        cpu_ms,
        gpu_ms: prof.total_ns() / 1e6,
    })
}

/// The device's roofline for the reports ([`huprior3r_engine::roofline`]), CPU-seconds included.
pub fn measure_roofline(device: &Device) -> Result<Roofline> {
    let opts = RooflineOptions {
        cpu_seconds: Some(process_cpu_seconds),
        ..RooflineOptions::default()
    };
    Ok(roofline::measure(device, &opts)?)
}

/// A percentage for a table cell, `-` where nothing was measured.
fn pct(frac: Option<f64>) -> String {
    frac.map_or_else(|| "-".to_string(), |f| format!("{:.1}%", 100.0 * f))
}

impl BenchResult {
    /// [`BenchResult::header`] with the roofline columns: GFLOP/s as a share of the FMA peak,
    /// GB/s of the storage read bandwidth.
    pub fn header_vs_roofline() -> String {
        format!("{} {:>7} {:>7}", Self::header(), "%FMA", "%BW")
    }
    /// [`BenchResult::row`] with the roofline columns.
    pub fn row_vs_roofline(&self, roof: &Roofline) -> String {
        let f = (self.flops > 0).then(|| roof.flops_fraction(self.gflops_wall()));
        let b = (self.bytes > 0).then(|| roof.bandwidth_fraction(self.gbytes_wall()));
        format!("{} {:>7} {:>7}", self.row(), pct(f), pct(b))
    }
}

/// `bench-ops --json`: the machine, the roofline, and every case with its rates and their
/// fractions of the roofline.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub cpu: String,
    pub adapter: String,
    pub tuning: String,
    pub roofline: Option<RooflineJson>,
    pub results: Vec<BenchRow>,
}

/// One case of [`BenchReport`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRow {
    #[serde(flatten)]
    pub result: BenchResult,
    pub gflops_wall: f64,
    pub gflop_per_cpu_s: f64,
    pub gbytes_wall: f64,
    /// GFLOP/s (wall) / the FMA peak.
    pub fma_fraction: Option<f64>,
    /// GB/s (wall) / the storage read bandwidth. Above 1 where a kernel reads through textures
    /// or its inputs stay in cache (bytes count each input once).
    pub bandwidth_fraction: Option<f64>,
    /// GB/s (wall) / the texture read bandwidth.
    pub texture_fraction: Option<f64>,
}

/// The roofline as JSON.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RooflineJson {
    pub adapter: String,
    pub fma_gflops: f64,
    pub fma_chains: u32,
    pub storage_gbps: f64,
    pub texture_gbps: f64,
    pub stream_bytes: u64,
    /// Every micro-kernel's best run: kernel, GFLOP/s or GB/s, per CPU-second, wall ms.
    pub samples: Vec<serde_json::Value>,
}

impl RooflineJson {
    pub fn new(r: &Roofline) -> RooflineJson {
        let samples = r
            .samples
            .iter()
            .map(|s| {
                serde_json::json!({
                    "kernel": s.kernel,
                    "unit": if s.is_flops() { "GFLOP/s" } else { "GB/s" },
                    "rate": s.rate(),
                    "rate_per_cpu_s": s.rate_per_cpu_s(),
                    "wall_ms": s.wall_s * 1e3,
                    "cpu_ms": s.cpu_s.map(|c| c * 1e3),
                })
            })
            .collect();
        RooflineJson {
            adapter: r.adapter.clone(),
            fma_gflops: r.fma_gflops,
            fma_chains: r.fma_chains,
            storage_gbps: r.storage_gbps,
            texture_gbps: r.texture_gbps,
            stream_bytes: r.stream_bytes,
            samples,
        }
    }
}

impl BenchRow {
    pub fn new(r: &BenchResult, roof: Option<&Roofline>) -> BenchRow {
        BenchRow {
            result: r.clone(),
            gflops_wall: r.gflops_wall(),
            gflop_per_cpu_s: r.gflop_per_cpu_s(),
            gbytes_wall: r.gbytes_wall(),
            fma_fraction: roof.filter(|_| r.flops > 0).map(|x| x.flops_fraction(r.gflops_wall())),
            bandwidth_fraction: roof
                .filter(|_| r.bytes > 0)
                .map(|x| x.bandwidth_fraction(r.gbytes_wall())),
            texture_fraction: roof
                .filter(|_| r.bytes > 0)
                .map(|x| r.gbytes_wall() / x.texture_gbps.max(1e-12)),
        }
    }
}

/// The profiler's table by op ([`Profile::table_by_op`]) with the roofline columns.
pub fn profile_by_op(p: &Profile, roof: &Roofline) -> String {
    let mut g: BTreeMap<&str, (usize, f64, u64, u64)> = BTreeMap::new();
    for n in &p.nodes {
        let e = g.entry(n.kind).or_default();
        e.0 += 1;
        e.1 += n.ns;
        e.2 += n.flops;
        e.3 += n.bytes;
    }
    let total = p.total_ns();
    let mut rows: Vec<_> = g.into_iter().collect();
    rows.sort_by(|a, b| b.1 .1.total_cmp(&a.1 .1));
    let mut s = format!(
        "{:<18} {:>6} {:>12} {:>10} {:>7} {:>9} {:>8} {:>7} {:>7}\n",
        "op", "count", "total µs", "avg µs", "%", "GFLOP/s", "GB/s", "%FMA", "%BW"
    );
    for (k, (c, ns, f, b)) in rows {
        let (gf, gb) = (rate(f, ns), rate(b, ns));
        s.push_str(&format!(
            "{:<18} {:>6} {:>12.1} {:>10.1} {:>6.1}% {:>9.2} {:>8.2} {:>7} {:>7}\n",
            k,
            c,
            ns / 1e3,
            ns / 1e3 / c as f64,
            100.0 * ns / total.max(1e-9),
            gf,
            gb,
            pct((f > 0).then(|| roof.flops_fraction(gf))),
            pct((b > 0).then(|| roof.bandwidth_fraction(gb)))
        ));
    }
    s.push_str(&format!(
        "total {:.1} µs ({}); peaks: FMA {:.2} GFLOP/s, storage read {:.2} GB/s\n",
        total / 1e3,
        p.source,
        roof.fma_gflops,
        roof.storage_gbps
    ));
    s
}

/// The profiler's `n` slowest nodes ([`Profile::table_top_nodes`]) with the roofline columns.
pub fn profile_top_nodes(p: &Profile, n: usize, roof: &Roofline) -> String {
    let mut v: Vec<&NodeTime> = p.nodes.iter().collect();
    v.sort_by(|a, b| b.ns.total_cmp(&a.ns));
    node_table(p, v.into_iter().take(n), roof)
}

/// Every node in execution order ([`Profile::table_by_node`]) with the roofline columns.
pub fn profile_by_node(p: &Profile, roof: &Roofline) -> String {
    node_table(p, p.nodes.iter(), roof)
}

fn node_table<'a>(p: &Profile, nodes: impl Iterator<Item = &'a NodeTime>, roof: &Roofline) -> String {
    let total = p.total_ns();
    let mut s = format!(
        "{:<40} {:<16} {:>8} {:>12} {:>7} {:>9} {:>8} {:>7} {:>7}\n",
        "node", "op", "launches", "µs", "%", "GFLOP/s", "GB/s", "%FMA", "%BW"
    );
    for n in nodes {
        let (gf, gb) = (rate(n.flops, n.ns), rate(n.bytes, n.ns));
        s.push_str(&format!(
            "{:<40} {:<16} {:>8} {:>12.1} {:>6.1}% {:>9.2} {:>8.2} {:>7} {:>7}\n",
            n.name,
            n.kind,
            n.launches,
            n.ns / 1e3,
            100.0 * n.ns / total.max(1e-9),
            gf,
            gb,
            pct((n.flops > 0).then(|| roof.flops_fraction(gf))),
            pct((n.bytes > 0).then(|| roof.bandwidth_fraction(gb)))
        ));
    }
    s
}

/// GFLOP/s or GB/s from a count and nanoseconds (0 for no time).
fn rate(x: u64, ns: f64) -> f64 {
    if ns > 0.0 {
        x as f64 / ns
    } else {
        0.0
    }
}
