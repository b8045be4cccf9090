//! The device's roofline, measured: its peak FMA rate and its streaming read bandwidth through a
//! storage buffer and through a texture, from the micro-kernels of `shaders/roofline.wgsl`.
//! `huprior3r bench-ops` and the profiler's reports set every kernel's GFLOP/s and GB/s against
//! these, so a profile says how far each op is from what the device can do.
//!
//! The kernels are dispatched with plain wgpu (their own pipelines and bind groups, a texture
//! binding the op contract has no notion of), not through the graph executor. Rates are wall
//! clock: submit, then [`Device::wait`], best of [`RooflineOptions::runs`] runs, each sized by a
//! calibration run to about [`RooflineOptions::target_s`]. Every run's output is checked
//! (the FMA chains against the same recurrence on the CPU, the streams' sums against the sum of
//! what was uploaded), so a rate is never quoted for a kernel that computed something else.
//!
//! On lavapipe the storage stream is bound by load instructions, not by DRAM: every storage-buffer
//! load in a loop is a per-lane scalar loop there, while `textureLoad` is several times cheaper
//! per vec4. Both are properties of the device the kernels run on, so both are reported.

mod micro;

use crate::device::Device;
use crate::error::{Error, Result};
use crate::kernel::{Binding, EntryPoint, Kernel, KernelFamily, KernelParams, WgslConst};
use micro::Micro;

crate::kernel_params! {
    /// The uniform block of every roofline kernel (`RooflineParams` in `shaders/roofline.wgsl`).
    pub struct RooflineParams {
        /// Invocations; ids at or beyond it return.
        pub count: u32,
        /// FMA: loop iterations ([`FMA_PER_ITER`] per chain each). Streams: vec4s read per invocation (a
        /// multiple of 4).
        pub iters: u32,
        /// Texture stream: the texture's width.
        pub width: u32,
        /// Texture stream: rows between one invocation's reads (`count / width`).
        pub rows: u32,
        /// FMA: the multiplier (|a| < 1 keeps the recurrence bounded).
        pub a: f32,
        /// FMA: the addend.
        pub b: f32,
        /// Padding to 16 bytes.
        pub pad0: u32,
        /// Padding to 16 bytes.
        pub pad1: u32,
    }
}

const FMA_BINDINGS: &[Binding] = &[Binding::PARAMS, Binding::read_write(2)];
const STORAGE_BINDINGS: &[Binding] = &[Binding::PARAMS, Binding::read(1), Binding::read_write(2)];
const TEXTURE_BINDINGS: &[Binding] = &[Binding::PARAMS, Binding::read_write(2), Binding::texture(3)];

/// Invocations per workgroup (`WG` in the WGSL).
pub const WG: u32 = 64;

/// The roofline shader module.
pub static ROOFLINE: KernelFamily = KernelFamily {
    name: "roofline",
    source: crate::wgsl_source!("roofline"),
    entries: &[
        EntryPoint::new("fma_c8", RooflineParams::LAYOUT, FMA_BINDINGS, [WG, 1, 1]),
        EntryPoint::new("fma_c12", RooflineParams::LAYOUT, FMA_BINDINGS, [WG, 1, 1]),
        EntryPoint::new("fma_c16", RooflineParams::LAYOUT, FMA_BINDINGS, [WG, 1, 1]),
        EntryPoint::new("stream_storage", RooflineParams::LAYOUT, STORAGE_BINDINGS, [WG, 1, 1]),
        EntryPoint::new("stream_texture", RooflineParams::LAYOUT, TEXTURE_BINDINGS, [WG, 1, 1]),
    ],
    constants: &[WgslConst { name: "WG", value: WG }],
};

/// The chain counts of the FMA entry points (`fma_c8`, …); the best one is the peak.
pub const FMA_CHAINS: [u32; 3] = [8, 12, 16];
/// FMAs per chain per loop iteration.
pub const FMA_PER_ITER: u32 = 8;

/// Every roofline pipeline variant (for the naga validation of the contract test).
pub fn all_kernels() -> Vec<Kernel> {
    ROOFLINE
        .entries
        .iter()
        .map(|e| Kernel::new(&ROOFLINE, e.name))
        .collect()
}

pub(crate) fn fma_entry(chains: u32) -> Result<&'static str> {
    match chains {
        8 => Ok("fma_c8"),
        12 => Ok("fma_c12"),
        16 => Ok("fma_c16"),
        c => Err(Error::input(
            "chains",
            format!("{c}: the FMA kernels have {FMA_CHAINS:?} chains"),
        )),
    }
}

/// How long and how big to measure.
#[derive(Clone, Debug)]
pub struct RooflineOptions {
    /// Seconds one timed run should take (a calibration run sizes it).
    pub target_s: f64,
    /// Timed runs per kernel; the best counts.
    pub runs: usize,
    /// Bytes of the streamed buffer and texture (capped by the device's binding and texture
    /// limits); much larger than the caches so the stream comes from memory.
    pub stream_bytes: u64,
    /// Invocations of the FMA kernels: enough to fill any GPU.
    pub fma_invocations: u32,
    /// A process CPU clock in seconds (the engine has none of its own); with it every sample also
    /// reports its rate per CPU-second, which on lavapipe is the rate per core.
    pub cpu_seconds: Option<fn() -> f64>,
}

impl Default for RooflineOptions {
    fn default() -> Self {
        RooflineOptions {
            target_s: 0.15,
            runs: 3,
            stream_bytes: 128 << 20,
            fma_invocations: 1 << 20,
            cpu_seconds: None,
        }
    }
}

/// The best run of one micro-kernel.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The entry point, e.g. `fma_c12`.
    pub kernel: &'static str,
    /// FLOPs (FMA kernels, an FMA counting 2) or bytes moved (streams) of the run.
    pub work: f64,
    /// Wall seconds of the run (submit to wait).
    pub wall_s: f64,
    /// Process CPU seconds of the run, where a clock was given.
    pub cpu_s: Option<f64>,
}

impl Sample {
    /// GFLOP/s or GB/s, wall clock.
    pub fn rate(&self) -> f64 {
        self.work / self.wall_s.max(1e-12) / 1e9
    }
    /// GFLOP or GB per CPU-second.
    pub fn rate_per_cpu_s(&self) -> Option<f64> {
        self.cpu_s.map(|c| self.work / c.max(1e-12) / 1e9)
    }
    /// Whether [`Sample::work`] counts FLOPs (else bytes).
    pub fn is_flops(&self) -> bool {
        self.kernel.starts_with("fma")
    }
}

/// A device's measured limits.
#[derive(Clone, Debug)]
pub struct Roofline {
    /// The adapter they were measured on.
    pub adapter: String,
    /// Peak FMA rate, GFLOP/s (the best chain count).
    pub fma_gflops: f64,
    /// The chain count that reached it.
    pub fma_chains: u32,
    /// Streaming read bandwidth through a storage buffer, GB/s.
    pub storage_gbps: f64,
    /// Streaming read bandwidth through an rgba32float texture, GB/s.
    pub texture_gbps: f64,
    /// Bytes streamed per pass (after the device's limits).
    pub stream_bytes: u64,
    /// Every kernel's best run.
    pub samples: Vec<Sample>,
}

impl Roofline {
    /// `gflops` as a fraction of the FMA peak.
    pub fn flops_fraction(&self, gflops: f64) -> f64 {
        gflops / self.fma_gflops.max(1e-12)
    }
    /// `gbps` as a fraction of the storage bandwidth (what the op kernels read through).
    pub fn bandwidth_fraction(&self, gbps: f64) -> f64 {
        gbps / self.storage_gbps.max(1e-12)
    }
    /// The roofline's bound at `flop_per_byte`: min(FMA peak, intensity × storage bandwidth).
    pub fn attainable_gflops(&self, flop_per_byte: f64) -> f64 {
        self.fma_gflops.min(flop_per_byte * self.storage_gbps)
    }
    /// A few lines for reports: the peaks, then every kernel's best run.
    pub fn report(&self) -> String {
        let mut s = format!(
            "roofline on {}: FMA peak {:.2} GFLOP/s ({} chains), storage read {:.2} GB/s, texture read {:.2} GB/s ({} MiB streamed)\n",
            self.adapter,
            self.fma_gflops,
            self.fma_chains,
            self.storage_gbps,
            self.texture_gbps,
            self.stream_bytes >> 20
        );
        for x in &self.samples {
            let unit = if x.is_flops() { "GFLOP" } else { "GB" };
            let per_cpu = x.rate_per_cpu_s().map_or(String::new(), |r| {
                format!(", {r:.2} {unit} per CPU-s ({:.1} CPU-ms)", x.cpu_s.unwrap_or(0.0) * 1e3)
            });
            s.push_str(&format!(
                "  {:<15} {:>9.2} {unit}/s ({:.1} ms{per_cpu})\n",
                x.kernel,
                x.rate(),
                x.wall_s * 1e3
            ));
        }
        s
    }
}

/// Measures `device`'s roofline (seconds on lavapipe; see the module docs).
pub fn measure(device: &Device, opts: &RooflineOptions) -> Result<Roofline> {
    if !(opts.target_s > 0.0 && opts.target_s.is_finite()) {
        return Err(Error::input("target_s", format!("{}: must be positive", opts.target_s)));
    }
    if opts.runs == 0 {
        return Err(Error::input("runs", "must be at least 1"));
    }
    if opts.fma_invocations < WG {
        return Err(Error::input(
            "fma_invocations",
            format!("{}: at least {WG}", opts.fma_invocations),
        ));
    }
    let mut samples = Vec::new();
    for chains in FMA_CHAINS {
        let k = Micro::fma(device, chains, opts.fma_invocations)?;
        samples.push(k.best(device, opts)?);
    }
    let stream = StreamShape::for_device(device, opts.stream_bytes)?;
    let data = |i: usize| pattern(i as u64);
    let k = Micro::storage(device, stream.n_floats(), stream.storage_count, &data)?;
    samples.push(k.best(device, opts)?);
    let k = Micro::texture(device, stream.width, stream.tex_height(), stream.tex_rows, &data)?;
    samples.push(k.best(device, opts)?);
    let best_fma = samples
        .iter()
        .filter(|x| x.is_flops())
        .max_by(|a, b| a.rate().total_cmp(&b.rate()))
        .expect("three FMA samples");
    let rate_of = |k: &str| samples.iter().find(|x| x.kernel == k).map_or(0.0, Sample::rate);
    Ok(Roofline {
        adapter: device.info().name.clone(),
        fma_gflops: best_fma.rate(),
        fma_chains: fma_entry_chains(best_fma.kernel),
        storage_gbps: rate_of("stream_storage"),
        texture_gbps: rate_of("stream_texture"),
        stream_bytes: stream.n_floats() as u64 * 4,
        samples,
    })
}

pub(crate) fn fma_entry_chains(entry: &str) -> u32 {
    entry.trim_start_matches("fma_c").parse().unwrap_or(0)
}

/// The values streamed by [`measure`]: small integers, so every partial sum is exact in f32 and
/// the GPU's sum must equal the CPU's whatever order it adds in.
fn pattern(i: u64) -> f32 {
    ((i.wrapping_mul(2_654_435_761) >> 11) & 15) as f32
}

/// The multiplier and addend of the FMA recurrence: contractive towards 1.
pub(crate) const FMA_A: f32 = 0.999;
pub(crate) const FMA_B: f32 = 0.001;

/// Runs `fma_c{chains}` once with `count` invocations of `iters` iterations and returns `out`
/// (one value per invocation): the kernel as [`measure`] times it, for tests.
pub fn run_fma(device: &Device, chains: u32, count: u32, iters: u32, a: f32, b: f32) -> Result<Vec<f32>> {
    let mut k = Micro::fma(device, chains, count)?;
    k.params.iters = iters;
    k.params.a = a;
    k.params.b = b;
    k.time(device, 1, None)?;
    k.read_out(device)
}

/// Runs `stream_storage` once over `data` (`count · iters · 4` floats, `iters` a multiple of 4)
/// and returns `out`: invocation i's sum of vec4s i, i + count, ….
pub fn run_stream_storage(device: &Device, data: &[f32], count: u32) -> Result<Vec<f32>> {
    let k = Micro::storage(device, data.len(), count, &|i| data[i])?;
    k.time(device, 1, None)?;
    k.read_out(device)
}

/// Runs `stream_texture` once over `data`, an rgba32float texture of `width` texels per row
/// (`width · rows · iters · 4` floats, `iters` a multiple of 4), and returns `out`: invocation i's
/// sum of column i % width at rows i / width + k · rows.
pub fn run_stream_texture(device: &Device, data: &[f32], width: u32, rows: u32) -> Result<Vec<f32>> {
    let texels = data.len() / 4;
    if width == 0 || !texels.is_multiple_of(width as usize) {
        return Err(Error::input(
            "data",
            format!("{} floats are not rows of {width} rgba texels", data.len()),
        ));
    }
    let k = Micro::texture(device, width, (texels / width as usize) as u32, rows, &|i| data[i])?;
    k.time(device, 1, None)?;
    k.read_out(device)
}

/// How [`measure`] lays out the stream on this device.
struct StreamShape {
    storage_count: u32,
    storage_iters: u32,
    width: u32,
    tex_rows: u32,
    tex_iters: u32,
}

impl StreamShape {
    fn for_device(device: &Device, want_bytes: u64) -> Result<StreamShape> {
        let lim = device.limits();
        let cap = want_bytes
            .min(lim.max_storage_buffer_binding_size)
            .min(device.max_buffer_size());
        let vec4s = cap / 16;
        // 2^18 invocations keep any GPU's memory system busy; fewer for a small stream.
        let count = (vec4s / 16).clamp(WG as u64, 1 << 18) as u32 / WG * WG;
        let storage_iters = (vec4s / count as u64) as u32 / 4 * 4;
        if storage_iters == 0 {
            return Err(Error::input(
                "stream_bytes",
                format!("{want_bytes}: too small to stream"),
            ));
        }
        let max_dim = lim.max_texture_dimension_2d;
        let width = 4096.min(max_dim);
        let tex_rows = (count / width).max(1);
        let tex_iters = (storage_iters.min(max_dim / tex_rows)) / 4 * 4;
        if tex_iters == 0 {
            return Err(Error::DeviceLimit(format!(
                "roofline: a {width}-wide texture of {} rows exceeds max_texture_dimension_2d {max_dim}",
                tex_rows * 4
            )));
        }
        Ok(StreamShape {
            storage_count: count,
            storage_iters,
            width,
            tex_rows,
            tex_iters,
        })
    }
    fn n_floats(&self) -> usize {
        self.storage_count as usize * self.storage_iters as usize * 4
    }
    fn tex_height(&self) -> u32 {
        self.tex_rows * self.tex_iters
    }
}

/// The FMA kernels' output for invocation `i`, on the CPU (see `shaders/roofline.wgsl`).
pub(crate) fn fma_chains_cpu(i: u32, chains: u32, iters: u32, a: f32, b: f32) -> f32 {
    let s = (i % 1024) as f32 * (1.0 / 1024.0);
    let mut total = 0.0f32;
    for c in 0..chains {
        let mut x = s + c as f32 * 0.125;
        for _ in 0..iters * FMA_PER_ITER {
            x = x.mul_add(a, b);
        }
        total += x;
    }
    total
}
