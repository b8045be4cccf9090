//! The roofline's dispatch machinery: one micro-kernel's pipeline, bind group and buffers, a
//! timed run (submit, wait), the readback, the check of its output and the calibrated best run.

use std::sync::mpsc;
use std::time::Instant;

use super::{fma_chains_cpu, fma_entry, fma_entry_chains, RooflineOptions, RooflineParams, Sample};
use super::{FMA_A, FMA_B, FMA_PER_ITER, ROOFLINE, WG};
use crate::device::Device;
use crate::error::{Error, Result};

/// One micro-kernel ready to dispatch, and what its output must add up to.
pub(super) struct Micro {
    entry: &'static str,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    params_buf: wgpu::Buffer,
    out: wgpu::Buffer,
    pub(super) params: RooflineParams,
    /// Work (FLOPs or bytes) per unit of `iters` (FMA) or per dispatch (streams).
    work: f64,
    /// Streams: the sum `out` must add up to.
    sum: Option<f64>,
    /// Streams: the kernel; its texture or buffer lives as long as the bind group needs it.
    _input: Option<Input>,
}

#[allow(dead_code)] // held for the bind group's lifetime
pub(super) enum Input {
    Buffer(wgpu::Buffer),
    Texture(wgpu::Texture),
}

impl Micro {
    pub(super) fn fma(device: &Device, chains: u32, count: u32) -> Result<Micro> {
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

    pub(super) fn storage(device: &Device, n_floats: usize, count: u32, data: &dyn Fn(usize) -> f32) -> Result<Micro> {
        let per = count as usize * 16;
        if count == 0 || !count.is_multiple_of(WG) || n_floats == 0 || !n_floats.is_multiple_of(per) {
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

    pub(super) fn texture(
        device: &Device,
        width: u32,
        height: u32,
        rows: u32,
        data: &dyn Fn(usize) -> f32,
    ) -> Result<Micro> {
        let count = width as u64 * rows as u64;
        if width == 0
            || rows == 0
            || !height.is_multiple_of(4 * rows)
            || !count.is_multiple_of(WG as u64)
            || count > u32::MAX as u64
        {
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
    pub(super) fn time(&self, device: &Device, reps: u32, cpu: Option<fn() -> f64>) -> Result<(f64, Option<f64>)> {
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

    pub(super) fn read_out(&self, device: &Device) -> Result<Vec<f32>> {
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
    pub(super) fn best(mut self, device: &Device, opts: &RooflineOptions) -> Result<Sample> {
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
