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

use std::sync::mpsc;
use std::time::Instant;

use crate::device::Device;
use crate::error::{Error, Result};
use crate::kernel::{Binding, EntryPoint, Kernel, KernelFamily, KernelParams, WgslConst};

crate::kernel_params! {
    /// The uniform block of every roofline kernel (`RooflineParams` in `shaders/roofline.wgsl`).
    pub struct RooflineParams {
        /// Invocations; ids at or beyond it return.
        pub count: u32,
        /// FMA: loop iterations (4 FMAs per chain each). Streams: vec4s read per invocation (a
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
pub const FMA_PER_ITER: u32 = 4;

/// Every roofline pipeline variant (for the naga validation of the contract test).
pub fn all_kernels() -> Vec<Kernel> {
    ROOFLINE
        .entries
        .iter()
        .map(|e| Kernel::new(&ROOFLINE, e.name))
        .collect()
}

fn fma_entry(chains: u32) -> Result<&'static str> {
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

fn fma_entry_chains(entry: &str) -> u32 {
    entry.trim_start_matches("fma_c").parse().unwrap_or(0)
}

/// The values streamed by [`measure`]: small integers, so every partial sum is exact in f32 and
/// the GPU's sum must equal the CPU's whatever order it adds in.
fn pattern(i: u64) -> f32 {
    ((i.wrapping_mul(2_654_435_761) >> 11) & 15) as f32
}

/// The multiplier and addend of the FMA recurrence: contractive towards 1.
const FMA_A: f32 = 0.999;
const FMA_B: f32 = 0.001;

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
    if width == 0 || texels % width as usize != 0 {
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
            .min(lim.max_storage_buffer_binding_size as u64)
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

/// One micro-kernel ready to dispatch, and what its output must add up to.
struct Micro {
    entry: &'static str,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    params_buf: wgpu::Buffer,
    out: wgpu::Buffer,
    params: RooflineParams,
    /// Work (FLOPs or bytes) per unit of `iters` (FMA) or per dispatch (streams).
    work: f64,
    /// Streams: the sum `out` must add up to.
    sum: Option<f64>,
    /// Streams: the kernel; its texture or buffer lives as long as the bind group needs it.
    _input: Option<Input>,
}

#[allow(dead_code)] // held for the bind group's lifetime
enum Input {
    Buffer(wgpu::Buffer),
    Texture(wgpu::Texture),
}

impl Micro {
    fn fma(device: &Device, chains: u32, count: u32) -> Result<Micro> {
        let entry = fma_entry(chains)?;
        let params = RooflineParams {
            count,
            iters: 8,
            a: FMA_A,
            b: FMA_B,
            ..RooflineParams::default()
        };
        let work = count as f64 * (chains * FMA_PER_ITER * 2) as f64;
        Micro::new(device, entry, params, None, work, None)
    }

    fn storage(device: &Device, n_floats: usize, count: u32, data: &dyn Fn(usize) -> f32) -> Result<Micro> {
        let per = count as usize * 16;
        if count == 0 || count % WG != 0 || n_floats == 0 || n_floats % per != 0 {
            return Err(Error::input(
                "stream",
                format!("{n_floats} floats: need count·iters·4 with count a multiple of {WG} and iters of 4 (count {count})"),
            ));
        }
        let dev = device.wgpu();
        let buf = device.scoped("roofline: stream buffer", || {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("roofline.src"),
                size: n_floats as u64 * 4,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        let mut sum = 0.0f64;
        const CHUNK: usize = 1 << 20;
        let mut chunk = Vec::with_capacity(CHUNK);
        for c0 in (0..n_floats).step_by(CHUNK) {
            chunk.clear();
            chunk.extend((c0..(c0 + CHUNK).min(n_floats)).map(data));
            sum += chunk.iter().map(|&x| x as f64).sum::<f64>();
            device
                .queue()
                .write_buffer(&buf, c0 as u64 * 4, bytemuck::cast_slice(&chunk));
        }
        let params = RooflineParams {
            count,
            iters: (n_floats / 4 / count as usize) as u32,
            ..RooflineParams::default()
        };
        let work = n_floats as f64 * 4.0 + count as f64 * 4.0;
        Micro::new(
            device,
            "stream_storage",
            params,
            Some(Input::Buffer(buf)),
            work,
            Some(sum),
        )
    }

    fn texture(device: &Device, width: u32, height: u32, rows: u32, data: &dyn Fn(usize) -> f32) -> Result<Micro> {
        let count = width as u64 * rows as u64;
        if width == 0 || rows == 0 || height % (4 * rows) != 0 || count % WG as u64 != 0 || count > u32::MAX as u64 {
            return Err(Error::input(
                "stream",
                format!("texture {width}×{height}, {rows} rows per step: need height = 4k·rows and width·rows a multiple of {WG}"),
            ));
        }
        let dev = device.wgpu();
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let tex = device.scoped("roofline: stream texture", || {
            dev.create_texture(&wgpu::TextureDescriptor {
                label: Some("roofline.tex"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            })
        })?;
        let row_floats = width as usize * 4;
        let band = (1usize << 20).div_ceil(row_floats).max(1);
        let mut sum = 0.0f64;
        let mut chunk = Vec::with_capacity(band * row_floats);
        for y0 in (0..height as usize).step_by(band) {
            let h = band.min(height as usize - y0);
            chunk.clear();
            chunk.extend((y0 * row_floats..(y0 + h) * row_floats).map(data));
            sum += chunk.iter().map(|&x| x as f64).sum::<f64>();
            device.queue().write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &tex,
                    mip_level: 0,
                    origin: wgpu::Origin3d {
                        x: 0,
                        y: y0 as u32,
                        z: 0,
                    },
                    aspect: wgpu::TextureAspect::All,
                },
                bytemuck::cast_slice(&chunk),
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(width * 16),
                    rows_per_image: Some(h as u32),
                },
                wgpu::Extent3d {
                    width,
                    height: h as u32,
                    depth_or_array_layers: 1,
                },
            );
        }
        let params = RooflineParams {
            count: count as u32,
            iters: height / rows,
            width,
            rows,
            ..RooflineParams::default()
        };
        let work = width as f64 * height as f64 * 16.0 + count as f64 * 4.0;
        Micro::new(
            device,
            "stream_texture",
            params,
            Some(Input::Texture(tex)),
            work,
            Some(sum),
        )
    }

    fn new(
        device: &Device,
        entry: &'static str,
        params: RooflineParams,
        input: Option<Input>,
        work: f64,
        sum: Option<f64>,
    ) -> Result<Micro> {
        let dev = device.wgpu();
        let during = format!("roofline: pipeline {entry}");
        let view = match &input {
            Some(Input::Texture(t)) => Some(t.create_view(&wgpu::TextureViewDescriptor::default())),
            _ => None,
        };
        let (pipeline, bind_group, params_buf, out) = device.scoped(&during, || {
            let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("roofline"),
                source: wgpu::ShaderSource::Wgsl(ROOFLINE.source.into()),
            });
            // The layout is derived from what the entry point uses (the texture included).
            let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            });
            let params_buf = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("roofline.params"),
                size: std::mem::size_of::<RooflineParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let out = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("roofline.out"),
                size: params.count as u64 * 4,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let mut entries = vec![
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: params_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: out.as_entire_binding(),
                },
            ];
            if let Some(Input::Buffer(b)) = &input {
                entries.push(wgpu::BindGroupEntry {
                    binding: 1,
                    resource: b.as_entire_binding(),
                });
            }
            if let Some(v) = &view {
                entries.push(wgpu::BindGroupEntry {
                    binding: 3,
                    resource: wgpu::BindingResource::TextureView(v),
                });
            }
            let bind_group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(entry),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
            (pipeline, bind_group, params_buf, out)
        })?;
        Ok(Micro {
            entry,
            pipeline,
            bind_group,
            params_buf,
            out,
            params,
            work,
            sum,
            _input: input,
        })
    }

    fn is_fma(&self) -> bool {
        self.sum.is_none()
    }

    /// Work of one run of `reps` dispatches.
    fn run_work(&self, reps: u32) -> f64 {
        if self.is_fma() {
            self.work * self.params.iters as f64 * reps as f64
        } else {
            self.work * reps as f64
        }
    }

    /// One timed run: `reps` dispatches in one pass, submit, wait. Wall and CPU seconds.
    fn time(&self, device: &Device, reps: u32, cpu: Option<fn() -> f64>) -> Result<(f64, Option<f64>)> {
        let dev = device.wgpu();
        device
            .queue()
            .write_buffer(&self.params_buf, 0, bytemuck::bytes_of(&self.params));
        device.wait()?;
        let groups = self.params.count.div_ceil(WG);
        let (gx, gy) = if groups <= 65535 {
            (groups, 1)
        } else {
            let gy = groups.div_ceil(65535);
            (groups.div_ceil(gy), gy)
        };
        let c0 = cpu.map(|f| f());
        let t0 = Instant::now();
        device.scoped(&format!("roofline: dispatch {}", self.entry), || {
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(self.entry),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &self.bind_group, &[]);
                for _ in 0..reps {
                    pass.dispatch_workgroups(gx, gy, 1);
                }
            }
            device.queue().submit([enc.finish()]);
        })?;
        device.wait()?;
        let wall = t0.elapsed().as_secs_f64();
        Ok((wall, cpu.zip(c0).map(|(f, c0)| f() - c0)))
    }

    fn read_out(&self, device: &Device) -> Result<Vec<f32>> {
        let dev = device.wgpu();
        let size = self.out.size();
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("roofline.readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(&self.out, 0, &staging, 0, size);
        device.queue().submit([enc.finish()]);
        let (tx, rx) = mpsc::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device.wait()?;
        let gpu_err = |msg: String| Error::Gpu {
            during: format!("roofline: readback of {}", self.entry),
            msg,
        };
        match rx.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(gpu_err(e.to_string())),
            Err(_) => return Err(gpu_err("the map callback did not run during the wait".into())),
        }
        let v = bytemuck::cast_slice::<u8, f32>(
            &staging
                .slice(..)
                .get_mapped_range()
                .map_err(|e| gpu_err(e.to_string()))?,
        )
        .to_vec();
        staging.unmap();
        Ok(v)
    }

    /// Checks the last run's output: streams against the uploaded sum, FMA at a few invocations
    /// against the recurrence on the CPU.
    fn check(&self, device: &Device) -> Result<()> {
        let out = self.read_out(device)?;
        let fail = |msg: String| Error::Gpu {
            during: format!("roofline: check of {}", self.entry),
            msg,
        };
        match self.sum {
            Some(want) => {
                let got: f64 = out.iter().map(|&x| x as f64).sum();
                if got != want {
                    return Err(fail(format!("the stream sums to {got}, the uploaded data to {want}")));
                }
            }
            None => {
                let chains = fma_entry_chains(self.entry);
                let n = self.params.count;
                for i in [0, 1, WG - 1, n / 2 + 3, n - 1] {
                    let want = fma_chains_cpu(i, chains, self.params.iters, self.params.a, self.params.b);
                    let got = out[i as usize];
                    if (got - want).abs() > 1e-4 * want.abs().max(1.0) {
                        return Err(fail(format!("invocation {i}: {got}, the CPU recurrence {want}")));
                    }
                }
            }
        }
        Ok(())
    }

    /// Calibrates the run size to `opts.target_s`, then the best of `opts.runs` runs (checked).
    fn best(mut self, device: &Device, opts: &RooflineOptions) -> Result<Sample> {
        // A first run compiles the pipeline (lavapipe JITs at first use) and touches the memory.
        self.time(device, 1, None)?;
        // FMA kernels grow their loop; streams grow dispatches per run.
        let mut reps = 1u32;
        const MAX: u32 = 1 << 30;
        loop {
            let (t, _) = self.time(device, reps, None)?;
            let size = if self.is_fma() { self.params.iters } else { reps };
            if t >= opts.target_s / 3.0 || size >= MAX {
                let scaled = (size as f64 * opts.target_s / t.max(1e-9)).clamp(1.0, MAX as f64) as u32;
                if self.is_fma() {
                    self.params.iters = scaled;
                } else {
                    reps = scaled;
                }
                break;
            }
            let grow = (opts.target_s / t.max(1e-9)).clamp(2.0, 64.0);
            let next = (size as f64 * grow).min(MAX as f64) as u32;
            if self.is_fma() {
                self.params.iters = next;
            } else {
                reps = next;
            }
        }
        let mut best: Option<Sample> = None;
        for _ in 0..opts.runs {
            let (wall_s, cpu_s) = self.time(device, reps, opts.cpu_seconds)?;
            if best.as_ref().is_none_or(|b| wall_s < b.wall_s) {
                best = Some(Sample {
                    kernel: self.entry,
                    work: self.run_work(reps),
                    wall_s,
                    cpu_s,
                });
            }
        }
        self.check(device)?;
        Ok(best.expect("runs ≥ 1"))
    }
}

/// The FMA kernels' output for invocation `i`, on the CPU (see `shaders/roofline.wgsl`).
fn fma_chains_cpu(i: u32, chains: u32, iters: u32, a: f32, b: f32) -> f32 {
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
