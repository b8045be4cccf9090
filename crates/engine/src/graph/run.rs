//! The run phase: write the inputs, record the compiled launches into compute passes, submit
//! them in chunks, and read the outputs back; plus the guard-band check.

use futures::channel::oneshot;
use futures::FutureExt;

use super::exec::{CompiledLaunch, Executable, Outputs, GUARD_WORD};
use super::plan::BufferRole;
use crate::device::Device;
use crate::error::{Error, Result};
use huprior3r_core::HostTensor;

impl Executable {
    /// Runs the graph on `inputs` (every graph input by name, exact shape) and reads the outputs.
    pub fn run(&self, inputs: &[(&str, &HostTensor)]) -> Result<Outputs> {
        self.write_inputs(inputs)?;
        self.dispatch_all()?;
        self.read_outputs()
    }

    /// Records and submits every launch without reading anything back (steady-state timing).
    pub fn dispatch_all(&self) -> Result<()> {
        let dev = self.device.wgpu();
        let per = self.opts.launches_per_submit.max(1);
        let mut start = 0;
        self.device.scoped("dispatch", || {
            while start < self.launches.len() {
                let end = (start + per).min(self.launches.len());
                let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                self.record(start..end, &mut enc, None);
                self.device.queue().submit([enc.finish()]);
                start = end;
            }
        })?;
        self.device.wait()
    }

    /// Checks every given input against the graph's (name, once, shape, finite) and queues its
    /// upload.
    pub(super) fn write_inputs(&self, given: &[(&str, &HostTensor)]) -> Result<()> {
        for (name, _) in given {
            if !self.inputs.iter().any(|s| s.name == *name) {
                return Err(Error::input(*name, "the graph has no such input"));
            }
        }
        for slot in &self.inputs {
            let name = &slot.name;
            let matches: Vec<&&HostTensor> = given.iter().filter(|(n, _)| n == name).map(|(_, t)| t).collect();
            let t = match matches.as_slice() {
                [t] => *t,
                [] => return Err(Error::input(name, "not given")),
                _ => return Err(Error::input(name, "given more than once")),
            };
            if t.shape != slot.meta.shape {
                return Err(Error::input(
                    name,
                    format!("shape {:?}, the graph was built for {:?}", t.shape, slot.meta.shape),
                ));
            }
            if self.opts.check_inputs {
                if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
                    return Err(Error::input(name, format!("element {i} is {}", t.data[i])));
                }
            }
            self.device.queue().write_buffer(
                &self.buffers[slot.buffer],
                self.payload_offset(slot.buffer),
                bytemuck::cast_slice(&t.data),
            );
        }
        Ok(())
    }

    /// Records launches `range`: all in one compute pass, or with `timestamps` one pass per launch
    /// writing queries 2j and 2j + 1 (j counted from the range's start) around it.
    pub(super) fn record(
        &self,
        range: std::ops::Range<usize>,
        enc: &mut wgpu::CommandEncoder,
        timestamps: Option<&wgpu::QuerySet>,
    ) {
        let encode = |pass: &mut wgpu::ComputePass, l: &CompiledLaunch| {
            pass.set_pipeline(&l.pipeline);
            pass.set_bind_group(0, &l.bind_group, &[]);
            pass.dispatch_workgroups(l.workgroups[0], l.workgroups[1], l.workgroups[2]);
        };
        let launches = &self.launches[range];
        match timestamps {
            None => {
                // One pass per run of launches; a launch that needs texture copies ends the pass
                // (copies are encoder commands) and starts the next one.
                let mut i = 0;
                while i < launches.len() {
                    self.record_copies(&launches[i], enc);
                    let end = (i + 1..launches.len())
                        .find(|&j| !launches[j].copies.is_empty())
                        .unwrap_or(launches.len());
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: None,
                        timestamp_writes: None,
                    });
                    for l in &launches[i..end] {
                        encode(&mut pass, l);
                    }
                    i = end;
                }
            }
            Some(qs) => {
                for (j, l) in launches.iter().enumerate() {
                    self.record_copies(l, enc);
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: None,
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: qs,
                            beginning_of_pass_write_index: Some(2 * j as u32),
                            end_of_pass_write_index: Some(2 * j as u32 + 1),
                        }),
                    });
                    encode(&mut pass, l);
                }
            }
        }
    }

    /// The buffer-to-texture copies that fill the scratch textures `l` reads.
    fn record_copies(&self, l: &CompiledLaunch, enc: &mut wgpu::CommandEncoder) {
        for c in &l.copies {
            enc.copy_buffer_to_texture(
                wgpu::TexelCopyBufferInfo {
                    buffer: &self.buffers[c.buffer],
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: c.offset,
                        bytes_per_row: Some(16 * c.width),
                        rows_per_image: None,
                    },
                },
                self.scratch[c.texture].as_image_copy(),
                wgpu::Extent3d {
                    width: c.width,
                    height: c.height,
                    depth_or_array_layers: 1,
                },
            );
        }
    }

    fn read_outputs(&self) -> Result<Outputs> {
        let dev = self.device.wgpu();
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
        for o in &self.outputs {
            enc.copy_buffer_to_buffer(
                &self.buffers[o.buffer],
                self.payload_offset(o.buffer),
                &o.staging,
                0,
                o.meta.bytes().div_ceil(4) * 4,
            );
        }
        self.device.queue().submit([enc.finish()]);
        let out = read_mapped(&self.device, self.outputs.iter().map(|o| &o.staging).collect())?;
        Ok(Outputs(
            self.outputs
                .iter()
                .zip(out)
                .map(|(o, words)| {
                    let data: Vec<f32> = bytemuck::cast_slice(&words)[..o.meta.numel()].to_vec();
                    (
                        o.name.clone(),
                        HostTensor {
                            shape: o.meta.shape.clone(),
                            data,
                        },
                    )
                })
                .collect(),
        ))
    }

    /// Checks that every guard band still holds [`GUARD_WORD`]; names the buffer and what it held.
    pub fn check_guards(&self) -> Result<()> {
        if self.guard == 0 {
            return Ok(());
        }
        let dev = self.device.wgpu();
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("guards") });
        let mut stagings = Vec::new();
        let mut which = Vec::new();
        for (i, spec) in self.plan.buffers.iter().enumerate() {
            if matches!(spec.role, BufferRole::Constant(_)) {
                continue;
            }
            let size = self.buffers[i].size();
            let st = dev.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            enc.copy_buffer_to_buffer(&self.buffers[i], 0, &st, 0, size);
            stagings.push(st);
            which.push(i);
        }
        self.device.queue().submit([enc.finish()]);
        let data = read_mapped(&self.device, stagings.iter().collect())?;
        for (words, &i) in data.iter().zip(&which) {
            let words: &[u32] = bytemuck::cast_slice(words);
            let g = (self.guard / 4) as usize;
            let payload = (self.plan.buffers[i].size.max(4) / 4) as usize;
            let after = g + payload;
            for (k, &w) in words[..g].iter().chain(&words[after..]).enumerate() {
                if w != GUARD_WORD {
                    let pos = if k < g {
                        format!("{} words before", g - k)
                    } else {
                        format!("word {} after", k - g)
                    };
                    return Err(Error::GuardBand(format!(
                        "guard band of buffer {i} ({:?}) overwritten {pos} the payload: {w:#010x}",
                        self.plan.buffers[i].role
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Maps each buffer for reading, waits once, and copies the bytes out. Each `map_async`
/// callback completes a oneshot; the blocking wait runs every callback, so the joined receivers
/// are ready when polled once (one that is not is reported, rather than waited on forever).
pub(super) fn read_mapped(device: &Device, bufs: Vec<&wgpu::Buffer>) -> Result<Vec<Vec<u8>>> {
    let gpu_err = |msg: String| Error::Gpu {
        during: "readback".into(),
        msg,
    };
    let mapped: Vec<oneshot::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>> = bufs
        .iter()
        .map(|b| {
            let (tx, rx) = oneshot::channel();
            b.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            rx
        })
        .collect();
    device.wait()?;
    let statuses = futures::future::join_all(mapped)
        .now_or_never()
        .ok_or_else(|| gpu_err("a map callback did not run during the wait".into()))?;
    for status in statuses {
        match status {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(gpu_err(e.to_string())),
            Err(oneshot::Canceled) => return Err(gpu_err("the map callback was dropped unrun".into())),
        }
    }
    let mut out = Vec::with_capacity(bufs.len());
    for b in bufs {
        let v = b
            .slice(..)
            .get_mapped_range()
            .map_err(|e| gpu_err(e.to_string()))?
            .to_vec();
        b.unmap();
        out.push(v);
    }
    Ok(out)
}
