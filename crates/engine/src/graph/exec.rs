//! Compilation and replay of a planned graph.
//!
//! Phases, in order: plan (order → liveness → buffer assignment → chunking, `plan.rs`) → allocate
//! buffers and upload constants → build every launch's params and pack them into one uniform
//! buffer → compile pipelines (cached per kernel variant and binding signature) → create every
//! bind group once. The result is a flat list of compiled steps; `run` only writes the inputs,
//! records those steps into a few compute passes, submits them in chunks, and reads back.

use std::collections::HashMap;
use std::time::Instant;

use super::plan::{BufferRole, Plan, PlanLimits, Window};
use super::profile::{NodeTime, Profile};
use super::{Graph, Source};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::ops::{Bind, LaunchCtx, TensorMeta};
use crate::shaders::Kernel;
use huprior3r_core::HostTensor;

/// Knobs of compilation and execution.
#[derive(Clone, Debug)]
pub struct ExecOptions {
    /// Share buffers between intermediates whose lifetimes do not overlap. Off = every node its
    /// own buffer, to bisect aliasing bugs.
    pub reuse: bool,
    /// Bytes of sentinel-filled guard band before and after every non-constant buffer (a multiple
    /// of the storage offset alignment; 0 = none). See [`Executable::check_guards`].
    pub guard_bytes: u64,
    /// Dispatches recorded per submission, so no single submission runs for long.
    pub launches_per_submit: usize,
    /// Reject NaN/Inf in inputs.
    pub check_inputs: bool,
}

impl Default for ExecOptions {
    /// Reuse on, no guard bands, 256 launches per submission, inputs checked.
    fn default() -> Self {
        ExecOptions {
            reuse: true,
            guard_bytes: 0,
            launches_per_submit: 256,
            check_inputs: true,
        }
    }
}

/// The bit pattern guard bands are filled with (a quiet NaN no kernel produces by accident).
pub const GUARD_WORD: u32 = 0x7FC0_BEEF;

struct CompiledLaunch {
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    workgroups: [u32; 3],
    node: usize,
}

/// Per-node facts for profiles.
#[derive(Clone, Debug)]
pub struct NodeInfo {
    pub name: String,
    pub kind: &'static str,
    pub flops: u64,
    pub bytes: u64,
    pub launches: usize,
}

/// Times of the compile phases, in milliseconds.
#[derive(Clone, Debug, Default)]
pub struct CompileTimes {
    pub plan_ms: f64,
    pub upload_ms: f64,
    pub pipeline_ms: f64,
    pub bind_ms: f64,
    /// Distinct pipelines the graph uses, and how many of them this compile had to build.
    pub pipelines: usize,
    pub new_pipelines: usize,
}

/// Outputs of one run, by name.
#[derive(Clone, Debug)]
pub struct Outputs(pub Vec<(String, HostTensor)>);

impl Outputs {
    pub fn get(&self, name: &str) -> Result<&HostTensor> {
        self.0
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| Error::Graph(format!("no output named `{name}`")))
    }
}

pub struct Executable {
    device: Device,
    plan: Plan,
    buffers: Vec<wgpu::Buffer>,
    guard: u64,
    launches: Vec<CompiledLaunch>,
    nodes: Vec<NodeInfo>,
    inputs: Vec<(String, usize, TensorMeta)>,
    outputs: Vec<(String, usize, TensorMeta, wgpu::Buffer)>,
    opts: ExecOptions,
    pub compile_times: CompileTimes,
}

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC
}

impl Executable {
    /// Plans and compiles `g` for `device`.
    pub fn compile(device: &Device, g: &Graph, opts: &ExecOptions) -> Result<Executable> {
        let t0 = Instant::now();
        let align = device.storage_alignment();
        if !opts.guard_bytes.is_multiple_of(align) {
            return Err(Error::input(
                "guard_bytes",
                format!(
                    "{} is not a multiple of the storage offset alignment {align}",
                    opts.guard_bytes
                ),
            ));
        }
        let lim = PlanLimits {
            binding_limit: device.binding_limit(),
            storage_alignment: align,
            max_buffer_size: device.max_buffer_size().saturating_sub(2 * opts.guard_bytes),
            reuse: opts.reuse,
        };
        let plan = Plan::new(g, &lim)?;
        let plan_ms = ms(t0);

        // Allocate buffers; fill guard bands; upload constants.
        let t1 = Instant::now();
        let wdev = device.wgpu();
        let guard = opts.guard_bytes;
        let mut buffers: Vec<wgpu::Buffer> = Vec::with_capacity(plan.buffers.len());
        for (i, b) in plan.buffers.iter().enumerate() {
            if let BufferRole::Constant(t) = b.role {
                let Source::Constant(c) = &g.tensors[t].source else {
                    return Err(Error::Graph(format!(
                        "buffer {i} is planned as a constant but is not one"
                    )));
                };
                buffers.push(c.upload(device)?);
                continue;
            }
            let with_guard = guard > 0;
            let total = b.size.max(4) + if with_guard { 2 * guard } else { 0 };
            let buf = device.scoped("buffer allocation", || {
                wdev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("buf{i}")),
                    size: total.div_ceil(4) * 4,
                    usage: storage_usage(),
                    mapped_at_creation: with_guard,
                })
            })?;
            if with_guard {
                let pattern: Vec<u32> = vec![GUARD_WORD; (buf.size() / 4) as usize];
                if let Ok(mut view) = buf.slice(..).get_mapped_range_mut() {
                    view.copy_from_slice(bytemuck::cast_slice(&pattern));
                }
                buf.unmap();
            }
            buffers.push(buf);
        }
        device.wait()?;
        let upload_ms = ms(t1);

        // Launches: params, bindings, kernels.
        struct Pending {
            kernel: Kernel,
            params: Vec<u8>,
            windows: Vec<(Window, bool)>,
            workgroups: [u32; 3],
            node: usize,
        }
        let mut pending = Vec::new();
        let mut nodes = Vec::new();
        let max_wg = device.limits().max_compute_workgroups_per_dimension;
        let max_storage = device.limits().max_storage_buffers_per_shader_stage as usize;
        for step in &plan.steps {
            let node = &g.nodes[step.node];
            let in_meta: Vec<TensorMeta> = node.inputs.iter().map(|&i| g.meta(i).clone()).collect();
            let out_meta = g.meta(node.output).clone();
            let node_idx = nodes.len();
            let mut count = 0;
            for (chunk, windows) in &step.chunks {
                let ctx = LaunchCtx {
                    tuning: device.tuning(),
                    subgroups: device.features().contains(wgpu::Features::SUBGROUP),
                    inputs: in_meta.clone(),
                    output: out_meta.clone(),
                    chunk: chunk.clone(),
                };
                for l in node.op.launches(&ctx) {
                    if l.workgroups.iter().any(|&w| w > max_wg) {
                        return Err(Error::DeviceLimit(format!(
                            "node `{}` ({}): dispatch {:?} exceeds {max_wg} workgroups per dimension",
                            node.name,
                            node.op.kind(),
                            l.workgroups
                        )));
                    }
                    if l.bindings.len() > max_storage {
                        return Err(Error::DeviceLimit(format!(
                            "node `{}` ({}): {} storage bindings, the device allows {max_storage}",
                            node.name,
                            node.op.kind(),
                            l.bindings.len()
                        )));
                    }
                    let ws = l
                        .bindings
                        .iter()
                        .map(|b| match b {
                            Bind::Input(k) => (windows[*k], true),
                            Bind::Output => (windows[in_meta.len()], false),
                        })
                        .collect();
                    pending.push(Pending {
                        kernel: l.kernel,
                        params: l.params,
                        windows: ws,
                        workgroups: l.workgroups,
                        node: node_idx,
                    });
                    count += 1;
                }
            }
            nodes.push(NodeInfo {
                name: node.name.clone(),
                kind: node.op.kind(),
                flops: node.op.flops(&in_meta, &out_meta),
                bytes: node.op.bytes(&in_meta, &out_meta),
                launches: count,
            });
        }

        // One uniform buffer for every launch's params.
        let ualign = device.uniform_alignment();
        let mut ubytes: Vec<u8> = Vec::new();
        let mut uoffsets = Vec::with_capacity(pending.len());
        for p in &pending {
            let off = (ubytes.len() as u64).div_ceil(ualign) * ualign;
            ubytes.resize(off as usize, 0);
            ubytes.extend_from_slice(&p.params);
            uoffsets.push(off);
        }
        ubytes.resize(ubytes.len().max(16).div_ceil(16) * 16, 0);
        let uniform = wdev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: ubytes.len() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        device.queue().write_buffer(&uniform, 0, &ubytes);

        // Pipelines: compiled once per device (kernel variant × binding signature), shared by
        // every graph compiled on it.
        let t2 = Instant::now();
        let mut pipelines: HashMap<(Kernel, Vec<bool>), (wgpu::ComputePipeline, wgpu::BindGroupLayout)> =
            HashMap::new();
        let mut new_pipelines = 0;
        for p in &pending {
            let sig: Vec<bool> = p.windows.iter().map(|w| w.1).collect();
            let key = (p.kernel.clone(), sig);
            if pipelines.contains_key(&key) {
                continue;
            }
            let (made, fresh) = device.pipeline(&key.0, &key.1)?;
            new_pipelines += fresh as usize;
            pipelines.insert(key, made);
        }
        let pipeline_ms = ms(t2);

        // Bind groups, once.
        let t3 = Instant::now();
        let launches: Vec<CompiledLaunch> = device.scoped("creating bind groups", || {
            pending
                .iter()
                .zip(&uoffsets)
                .map(|(p, &uoff)| {
                    let sig: Vec<bool> = p.windows.iter().map(|w| w.1).collect();
                    let (pipe, bgl) = &pipelines[&(p.kernel.clone(), sig)];
                    let mut entries = vec![wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &uniform,
                            offset: uoff,
                            size: wgpu::BufferSize::new(p.params.len() as u64),
                        }),
                    }];
                    for (i, (w, _)) in p.windows.iter().enumerate() {
                        entries.push(wgpu::BindGroupEntry {
                            binding: i as u32 + 1,
                            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: &buffers[w.buffer],
                                offset: payload_offset(&plan, guard, w.buffer) + w.offset,
                                size: wgpu::BufferSize::new(w.size.max(4)),
                            }),
                        });
                    }
                    let bind_group = wdev.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: None,
                        layout: bgl,
                        entries: &entries,
                    });
                    CompiledLaunch {
                        pipeline: pipe.clone(),
                        bind_group,
                        workgroups: p.workgroups,
                        node: p.node,
                    }
                })
                .collect()
        })?;
        let bind_ms = ms(t3);

        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        for (b, spec) in plan.buffers.iter().enumerate() {
            match &spec.role {
                BufferRole::Input(name) => {
                    let t = g
                        .tensors
                        .iter()
                        .find(|t| matches!(&t.source, Source::Input(n) if n == name))
                        .unwrap();
                    inputs.push((name.clone(), b, t.meta.clone()));
                }
                BufferRole::Output(_) | BufferRole::Pool | BufferRole::Constant(_) => {}
            }
        }
        for (name, t) in &g.outputs {
            let b = plan.locations[t.0].unwrap().buffer;
            let meta = g.meta(*t).clone();
            let staging = wdev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("readback {name}")),
                size: meta.bytes().div_ceil(4) * 4,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            outputs.push((name.clone(), b, meta, staging));
        }
        let _ = uniform; // kept alive by the bind groups
        Ok(Executable {
            device: device.clone(),
            plan,
            buffers,
            guard,
            launches,
            nodes,
            inputs,
            outputs,
            opts: opts.clone(),
            compile_times: CompileTimes {
                plan_ms,
                upload_ms,
                pipeline_ms,
                bind_ms,
                pipelines: pipelines.len(),
                new_pipelines,
            },
        })
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }
    pub fn nodes(&self) -> &[NodeInfo] {
        &self.nodes
    }
    pub fn launch_count(&self) -> usize {
        self.launches.len()
    }
    pub fn device(&self) -> &Device {
        &self.device
    }

    fn payload_offset(&self, b: usize) -> u64 {
        payload_offset(&self.plan, self.guard, b)
    }

    fn write_inputs(&self, given: &[(&str, &HostTensor)]) -> Result<()> {
        for (name, _) in given {
            if !self.inputs.iter().any(|(n, _, _)| n == name) {
                return Err(Error::Input {
                    name: name.to_string(),
                    msg: "the graph has no such input".into(),
                });
            }
        }
        for (name, b, meta) in &self.inputs {
            let matches: Vec<&&HostTensor> = given.iter().filter(|(n, _)| n == name).map(|(_, t)| t).collect();
            let t = match matches.as_slice() {
                [t] => *t,
                [] => {
                    return Err(Error::Input {
                        name: name.clone(),
                        msg: "not given".into(),
                    })
                }
                _ => {
                    return Err(Error::Input {
                        name: name.clone(),
                        msg: "given more than once".into(),
                    })
                }
            };
            if t.shape != meta.shape {
                return Err(Error::Input {
                    name: name.clone(),
                    msg: format!("shape {:?}, the graph was built for {:?}", t.shape, meta.shape),
                });
            }
            if self.opts.check_inputs {
                if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
                    return Err(Error::Input {
                        name: name.clone(),
                        msg: format!("element {i} is {}", t.data[i]),
                    });
                }
            }
            self.device.queue().write_buffer(
                &self.buffers[*b],
                self.payload_offset(*b),
                bytemuck::cast_slice(&t.data),
            );
        }
        Ok(())
    }

    /// Records launches `range`: all in one compute pass, or with `timestamps` one pass per launch
    /// writing queries 2j and 2j + 1 (j counted from the range's start) around it.
    fn record(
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
        match timestamps {
            None => {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: None,
                });
                for l in &self.launches[range] {
                    encode(&mut pass, l);
                }
            }
            Some(qs) => {
                for (j, l) in self.launches[range].iter().enumerate() {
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

    fn read_outputs(&self) -> Result<Outputs> {
        let dev = self.device.wgpu();
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
        for (_, b, meta, staging) in &self.outputs {
            enc.copy_buffer_to_buffer(
                &self.buffers[*b],
                self.payload_offset(*b),
                staging,
                0,
                meta.bytes().div_ceil(4) * 4,
            );
        }
        self.device.queue().submit([enc.finish()]);
        let out = read_mapped(&self.device, self.outputs.iter().map(|o| &o.3).collect())?;
        Ok(Outputs(
            self.outputs
                .iter()
                .zip(out)
                .map(|((name, _, meta, _), words)| {
                    let data: Vec<f32> = bytemuck::cast_slice(&words)[..meta.numel()].to_vec();
                    (
                        name.clone(),
                        HostTensor {
                            shape: meta.shape.clone(),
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

    /// Runs once with per-node timing: GPU timestamps (one pass per launch) when the adapter has
    /// them, else the wall time of a submit-and-wait per node.
    pub fn profile(&self, inputs: &[(&str, &HostTensor)]) -> Result<Profile> {
        self.write_inputs(inputs)?;
        self.device.wait()?;
        let dev = self.device.wgpu();
        let mut launch_ns = vec![0f64; self.launches.len()];
        let mut launch_start = vec![0f64; self.launches.len()];
        let source;
        if self.device.has_timestamps() {
            source = "gpu timestamps";
            let period = self.device.queue().get_timestamp_period() as f64;
            const BATCH: usize = 2048; // two queries per launch; wgpu caps a query set at 4096
            let mut base_ts: Option<u64> = None;
            let mut t_offset = 0.0f64;
            for start in (0..self.launches.len()).step_by(BATCH) {
                let end = (start + BATCH).min(self.launches.len());
                let n = (end - start) as u32;
                let qs = dev.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("profile"),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2 * n,
                });
                let resolve = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: None,
                    size: 16 * n as u64,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                let staging = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: None,
                    size: 16 * n as u64,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                self.device.scoped("profiling dispatch", || {
                    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                    self.record(start..end, &mut enc, Some(&qs));
                    enc.resolve_query_set(&qs, 0..2 * n, &resolve, 0);
                    enc.copy_buffer_to_buffer(&resolve, 0, &staging, 0, 16 * n as u64);
                    self.device.queue().submit([enc.finish()]);
                })?;
                let words = read_mapped(&self.device, vec![&staging])?.remove(0);
                let ts: &[u64] = bytemuck::cast_slice(&words);
                let b = *base_ts.get_or_insert(ts[0]);
                for j in 0..n as usize {
                    let (t0, t1) = (ts[2 * j], ts[2 * j + 1]);
                    launch_ns[start + j] = t1.saturating_sub(t0) as f64 * period;
                    launch_start[start + j] = t0.saturating_sub(b) as f64 * period + t_offset;
                }
                // Batches are separate submissions: keep their trace lanes from overlapping.
                if end < self.launches.len() {
                    t_offset = launch_start[end - 1] + launch_ns[end - 1];
                    base_ts = None;
                }
            }
        } else {
            source = "wall clock (no timestamp queries)";
            let t_all = Instant::now();
            for i in 0..self.launches.len() {
                let t = Instant::now();
                self.device.scoped("profiling dispatch", || {
                    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                    self.record(i..i + 1, &mut enc, None);
                    self.device.queue().submit([enc.finish()]);
                })?;
                self.device.wait()?;
                launch_start[i] = (t.duration_since(t_all)).as_secs_f64() * 1e9;
                launch_ns[i] = t.elapsed().as_secs_f64() * 1e9;
            }
        }
        let mut nodes: Vec<NodeTime> = self
            .nodes
            .iter()
            .map(|n| NodeTime {
                name: n.name.clone(),
                kind: n.kind,
                ns: 0.0,
                start_ns: f64::INFINITY,
                flops: n.flops,
                bytes: n.bytes,
                launches: n.launches,
            })
            .collect();
        for (i, l) in self.launches.iter().enumerate() {
            let n = &mut nodes[l.node];
            n.ns += launch_ns[i];
            n.start_ns = n.start_ns.min(launch_start[i]);
        }
        Ok(Profile { source, nodes })
    }
}

/// Where a buffer's payload starts: after the leading guard band (constants have none).
fn payload_offset(plan: &Plan, guard: u64, b: usize) -> u64 {
    if matches!(plan.buffers[b].role, BufferRole::Constant(_)) {
        0
    } else {
        guard
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Maps each buffer for reading, waits once, and copies the bytes out.
fn read_mapped(device: &Device, bufs: Vec<&wgpu::Buffer>) -> Result<Vec<Vec<u8>>> {
    let status = std::sync::Arc::new(std::sync::Mutex::new(Vec::<Option<String>>::new()));
    for b in &bufs {
        let s = status.clone();
        b.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            s.lock().unwrap().push(r.err().map(|e| e.to_string()));
        });
    }
    device.wait()?;
    if let Some(Some(e)) = status.lock().unwrap().iter().find(|e| e.is_some()) {
        return Err(Error::Gpu {
            during: "readback".into(),
            msg: e.clone(),
        });
    }
    let mut out = Vec::with_capacity(bufs.len());
    for b in bufs {
        let v = b
            .slice(..)
            .get_mapped_range()
            .map_err(|e| Error::Gpu {
                during: "readback".into(),
                msg: e.to_string(),
            })?
            .to_vec();
        b.unmap();
        out.push(v);
    }
    Ok(out)
}
