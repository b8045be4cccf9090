//! Kernel benchmarks driven by the op-case table (`Mode::Perf`): compile time, steady-state wall
//! time, process CPU time (lavapipe runs its shader threads inside this process, so CPU-seconds
//! measure what the software device burns), GPU time from timestamp queries, and the rates
//! derived from them. Used by `huprior3r bench-ops` and `benches/ops.rs`.

use std::time::Instant;

use crate::error::{Error, Result};
use huprior3r_core::HostTensor;
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::{ExecOptions, Executable};
use huprior3r_engine::ops::cases::{self, Mode, OpCase};

/// User + system CPU seconds of this process so far.
pub fn process_cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct we pass.
    unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut u) != 0 {
            return 0.0;
        }
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        tv(u.ru_utime) + tv(u.ru_stime)
    }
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
