//! The op-case table: one list of (op, shapes, dtype, tolerance) cases that drives both the
//! kernel correctness tests (`tests/ops.rs`) and the kernel benchmark (`huprior3r bench-ops`),
//! in the manner of ggml's test-backend-ops. Each op family contributes its cases from its own
//! module (the `cases` fn of its [`OpFamily`] row); `run_case` checks one case against the op's
//! CPU reference: NMSE, max-abs error relative to the reference's max magnitude, NaN/Inf in the
//! output, and the guard bands around every output.
//!
//! This harness names no op: the family tables (`ops::FAMILIES` in the engine, the model crate's
//! own) do. The device runner (`run_case`, `run_family`, `test_device`) is behind the
//! `op-cases` feature.

#[cfg(feature = "op-cases")]
use std::sync::{Mutex, MutexGuard, OnceLock};

use crate::device::Tuning;
#[cfg(feature = "op-cases")]
use crate::device::{Device, DeviceOptions};
use crate::error::Result;
#[cfg(feature = "op-cases")]
use crate::graph::{ExecOptions, Executable};
use crate::graph::{Graph, TensorId};
use crate::kernel::{Kernel, KernelFamily};
use huprior3r_core::{HostTensor, Rng};

/// Which table to build: small, odd shapes for tests, or the network's shapes for benchmarks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Small, odd shapes (tests).
    Test,
    /// The network's shapes (benchmarks).
    Perf,
}

/// Tolerances: normalised MSE `Σ(g−r)²/Σr²`, and max |g−r| divided by max |r|.
#[derive(Clone, Copy, Debug)]
pub struct Tol {
    /// Bound on `Σ(g−r)²/Σr²`.
    pub nmse: f64,
    /// Bound on max |g−r| / max |r|.
    pub max_rel: f64,
}

impl Tol {
    /// f32 weights: the parity bar of docs/engine.md §8 (1e-4 × max magnitude).
    pub const F32: Tol = Tol {
        nmse: 1e-9,
        max_rel: 1e-4,
    };
    /// f16 weights against a reference that uses the same f16-rounded weights.
    pub const F16: Tol = Tol {
        nmse: 1e-9,
        max_rel: 1e-4,
    };
}

/// Builds one case: declares inputs and constants on the graph and returns the input values and
/// the tensor to check.
pub type Build = Box<dyn Fn(&mut Graph, &mut Rng) -> Result<(Vec<(String, HostTensor)>, TensorId)> + Send + Sync>;

/// Which kernel an op case runs: the device's choice, a forced tuning, or a forced texture
/// variant (the lavapipe `*_texture` kernels).
#[derive(Clone, Copy, Debug)]
pub enum CaseKernel {
    /// The device's tuning (and, on lavapipe, its measured or default texture variant).
    Device,
    /// A forced tuning.
    Tuning(Tuning),
    /// A forced texture variant.
    Texture(&'static str),
}

impl CaseKernel {
    /// The case-name segment: `device`, the tuning's name, or `texture-VARIANT`.
    pub fn label(self) -> String {
        match self {
            CaseKernel::Device => "device".to_string(),
            CaseKernel::Tuning(t) => t.name().to_string(),
            CaseKernel::Texture(v) => format!("texture-{v}"),
        }
    }
}

/// One case of the table.
pub struct OpCase {
    /// Op family (`matmul`, `attention`, …): tests and benchmarks select by it.
    pub family: &'static str,
    /// Unique, descriptive: family, variant and shapes.
    pub name: String,
    /// Its tolerance.
    pub tol: Tol,
    /// Its graph builder.
    pub build: Build,
}

impl OpCase {
    /// A case of `family` named `name`.
    pub fn new(
        family: &'static str,
        name: impl Into<String>,
        tol: Tol,
        build: impl Fn(&mut Graph, &mut Rng) -> Result<(Vec<(String, HostTensor)>, TensorId)> + Send + Sync + 'static,
    ) -> OpCase {
        OpCase {
            family,
            name: name.into(),
            tol,
            build: Box::new(build),
        }
    }

    /// The case's graph (its checked tensor marked as output `out`) and input values, from `seed`.
    pub fn instantiate(&self, seed: u64) -> Result<(Graph, Vec<(String, HostTensor)>)> {
        let mut g = Graph::new();
        let mut rng = Rng::new(seed);
        let (inputs, out) = (self.build)(&mut g, &mut rng)?;
        g.output("out", out)?;
        Ok((g, inputs))
    }
}

/// One row of a family table: an op family, the shader modules its kernels come from, every
/// pipeline variant it can select (all validated by naga) and its op cases. Adding an op is one
/// op file plus one row.
pub struct OpFamily {
    /// Family name: `OpCase::family` of its cases, the selector of tests and benchmarks.
    pub name: &'static str,
    /// The shader modules its kernels use (each checked against its WGSL by the contract test).
    pub shaders: &'static [&'static KernelFamily],
    /// Every pipeline variant the family's ops can select.
    pub variants: fn() -> Vec<Kernel>,
    /// Its cases.
    pub cases: fn(Mode) -> Vec<OpCase>,
}

/// Every case of every family of `families` (the engine's `ops::FAMILIES`, or
/// `huprior3r_model::kernels::all_families()` for engine and model together).
pub fn all_in<'a>(families: impl IntoIterator<Item = &'a OpFamily>, mode: Mode) -> Vec<OpCase> {
    families.into_iter().flat_map(|f| (f.cases)(mode)).collect()
}

/// The cases of one family.
pub fn family(mode: Mode, family: &OpFamily) -> Vec<OpCase> {
    (family.cases)(mode)
        .into_iter()
        .filter(|c| c.family == family.name)
        .collect()
}

/// The measured errors of one case.
#[derive(Clone, Debug)]
pub struct CaseResult {
    /// The case's name.
    pub name: String,
    /// `Σ(g−r)²/Σr²`.
    pub nmse: f64,
    /// max |g−r|.
    pub max_abs: f64,
    /// max |r|.
    pub max_ref: f64,
    /// NaN/Inf outputs (a shape mismatch counts as at least one).
    pub nonfinite: usize,
    /// The guard-band check.
    pub guard: std::result::Result<(), String>,
    /// Dispatches of the compiled case.
    pub launches: usize,
}

impl CaseResult {
    /// max |g−r| / max |r|.
    pub fn max_rel(&self) -> f64 {
        self.max_abs / self.max_ref.max(1e-30)
    }
    /// `Ok` when within `tol`, finite and with intact guards; else a one-line reason.
    pub fn check(&self, tol: Tol) -> std::result::Result<(), String> {
        if self.nonfinite > 0 {
            return Err(format!("{}: {} NaN/Inf outputs", self.name, self.nonfinite));
        }
        if let Err(e) = &self.guard {
            return Err(format!("{}: {e}", self.name));
        }
        if !(self.nmse <= tol.nmse) || !(self.max_rel() <= tol.max_rel) {
            return Err(format!(
                "{}: nmse {:.3e} (tol {:.1e}), max abs {:.3e} = {:.3e} × max|ref| {:.3e} (tol {:.1e})",
                self.name,
                self.nmse,
                tol.nmse,
                self.max_abs,
                self.max_rel(),
                self.max_ref,
                tol.max_rel
            ));
        }
        Ok(())
    }
}

/// Compares GPU output with the CPU reference value by value.
pub fn compare(name: &str, gpu: &HostTensor, reference: &HostTensor) -> CaseResult {
    let (mut se, mut sr, mut max_abs, mut max_ref, mut nonfinite) = (0f64, 0f64, 0f64, 0f64, 0usize);
    for (&g, &r) in gpu.data.iter().zip(&reference.data) {
        if !g.is_finite() {
            nonfinite += 1;
            continue;
        }
        let d = (g as f64 - r as f64).abs();
        se += d * d;
        sr += (r as f64) * (r as f64);
        max_abs = max_abs.max(d);
        max_ref = max_ref.max((r as f64).abs());
    }
    if gpu.shape != reference.shape {
        nonfinite = nonfinite.max(1);
    }
    CaseResult {
        name: name.to_string(),
        nmse: if sr > 0.0 { se / sr } else { se },
        max_abs,
        max_ref,
        nonfinite,
        guard: Ok(()),
        launches: 0,
    }
}

/// Guard band used by the case runner (bytes on each side of every buffer).
pub const CASE_GUARD_BYTES: u64 = 1024;

#[cfg(feature = "op-cases")]
/// Runs one case on `device` and against its CPU reference.
pub fn run_case(device: &Device, case: &OpCase, seed: u64) -> Result<CaseResult> {
    let (g, inputs) = case.instantiate(seed)?;
    let guard = CASE_GUARD_BYTES.div_ceil(device.storage_alignment()) * device.storage_alignment();
    let opts = ExecOptions {
        guard_bytes: guard,
        ..ExecOptions::default()
    };
    let exe = Executable::compile(device, &g, &opts)?;
    let ins: Vec<(&str, &HostTensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let got = exe.run(&ins)?;
    let want = g.run_reference(&ins)?;
    let mut r = compare(&case.name, got.get("out")?, &want[0].1);
    r.guard = exe.check_guards().map_err(|e| e.to_string());
    r.launches = exe.launch_count();
    Ok(r)
}

/// Runs every case of `family` and returns one message per failure (empty = all passed). Prints a
/// line per case so a test log shows the measured errors.
#[cfg(feature = "op-cases")]
pub fn run_family(device: &Device, family_row: &OpFamily) -> Vec<String> {
    let mut failures = Vec::new();
    let cases = family(Mode::Test, family_row);
    if cases.is_empty() {
        failures.push(format!("no cases for family `{}`", family_row.name));
    }
    for (i, c) in cases.iter().enumerate() {
        let t = std::time::Instant::now();
        match run_case(device, c, 1000 + i as u64) {
            Ok(r) => {
                print!("{:>7.2}s  ", t.elapsed().as_secs_f64());
                println!(
                    "{:<60} nmse {:.2e}  max_rel {:.2e}  launches {}",
                    r.name,
                    r.nmse,
                    r.max_rel(),
                    r.launches
                );
                if let Err(e) = r.check(c.tol) {
                    failures.push(e);
                }
            }
            Err(e) => failures.push(format!("{}: {e}", c.name)),
        }
    }
    failures
}

/// The device options of test and benchmark runs: `HUPRIOR3R_ADAPTER` (an index or a name
/// substring) and `HUPRIOR3R_TUNING` (`gpu` / `lavapipe`), the variables the CLI reads too. This
/// harness is the only place outside the CLI that reads the environment; the library's defaults
/// never do.
#[cfg(feature = "op-cases")]
pub fn test_device_options() -> Result<DeviceOptions> {
    let adapter = std::env::var("HUPRIOR3R_ADAPTER").ok().filter(|s| !s.is_empty());
    let tuning = match std::env::var("HUPRIOR3R_TUNING") {
        Ok(s) if !s.is_empty() => Some(Tuning::parse(&s)?),
        _ => None,
    };
    Ok(DeviceOptions {
        adapter,
        tuning,
        ..DeviceOptions::default()
    })
}

/// A process-wide device for tests, opened once with [`test_device_options`]; the guard
/// serialises GPU work between test threads (one waiter per device). A missing adapter panics
/// with the install hint: tests fail, never skip.
#[cfg(feature = "op-cases")]
pub fn test_device() -> (MutexGuard<'static, ()>, Device) {
    static DEV: OnceLock<std::result::Result<Device, String>> = OnceLock::new();
    static LOCK: Mutex<()> = Mutex::new(());
    let guard = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let dev = DEV.get_or_init(|| {
        test_device_options()
            .and_then(|o| Device::new(&o))
            .map_err(|e| e.to_string())
    });
    match dev {
        Ok(d) => (guard, d.clone()),
        Err(e) => panic!("{e}"),
    }
}

/// Helper for case builders: a random f32 graph input.
pub fn rand_input(
    g: &mut Graph,
    rng: &mut Rng,
    inputs: &mut Vec<(String, HostTensor)>,
    name: &str,
    shape: &[usize],
    lo: f32,
    hi: f32,
) -> Result<TensorId> {
    let t = rng.tensor(shape, lo, hi);
    let id = g.input(name, shape)?;
    inputs.push((name.to_string(), t));
    Ok(id)
}

/// Helper for case builders: both tunings, for the families that have two.
pub const TUNINGS: [Tuning; 2] = [Tuning::Lavapipe, Tuning::Gpu];
