//! The compile phase: a [`Plan`] becomes an [`Executable`].
//!
//! In order: allocate the planned buffers (guard bands filled, constants uploaded) → ask every
//! op for its launches per chunk → pack all launch params into one uniform buffer → get each
//! distinct pipeline (kernel variant × binding signature) from the device's cache → create every
//! bind group once. What comes out is a flat list of [`CompiledLaunch`]es: the run phase looks
//! nothing up.

use std::collections::HashMap;
use std::time::Instant;

use super::exec::{
    payload_offset, CompileTimes, CompiledLaunch, ExecOptions, Executable, InputSlot, NodeInfo, OutputSlot, GUARD_WORD,
};
use super::plan::{BufferRole, Plan, PlanLimits, Window};
use super::{Graph, Source};
use crate::device::{Device, Pipeline, PipelineKey};
use crate::error::{Error, Result};
use crate::kernel::{Bind, Kernel, LaunchCtx, TensorMeta};

/// A launch before it has a pipeline and bind group.
struct Pending {
    kernel: Kernel,
    params: Vec<u8>,
    /// Per storage binding: the window it sees and whether it is read-only.
    windows: Vec<(Window, bool)>,
    workgroups: [u32; 3],
    node: usize,
}

impl Pending {
    /// The pipeline cache key: kernel variant and per-binding read-only flags.
    fn key(&self) -> PipelineKey {
        (self.kernel.clone(), self.windows.iter().map(|w| w.1).collect())
    }
}

type Pipelines = HashMap<PipelineKey, Pipeline>;

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Executable {
    /// Plans and compiles `g` for `device`.
    pub fn compile(device: &Device, g: &Graph, opts: &ExecOptions) -> Result<Executable> {
        let t0 = Instant::now();
        let plan = plan(device, g, opts)?;
        let plan_ms = ms(t0);

        let t1 = Instant::now();
        let guard = opts.guard_bytes;
        let buffers = allocate(device, g, &plan, guard)?;
        device.wait()?;
        let upload_ms = ms(t1);

        let (pending, nodes) = collect_launches(device, g, &plan)?;
        let (uniform, uoffsets) = pack_params(device, &pending);

        let t2 = Instant::now();
        let (pipelines, new_pipelines) = get_pipelines(device, &pending)?;
        let pipeline_ms = ms(t2);

        let t3 = Instant::now();
        let launches = bind(
            device, &plan, guard, &buffers, &uniform, &pending, &uoffsets, &pipelines,
        )?;
        let bind_ms = ms(t3);

        let (inputs, outputs) = io_slots(device, g, &plan);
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
}

/// The plan phase under this device's limits.
fn plan(device: &Device, g: &Graph, opts: &ExecOptions) -> Result<Plan> {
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
    Plan::new(g, &lim)
}

/// One device buffer per planned buffer: constants uploaded (or shared with earlier graphs),
/// the rest allocated with `guard` bytes of [`GUARD_WORD`] on either side.
fn allocate(device: &Device, g: &Graph, plan: &Plan, guard: u64) -> Result<Vec<wgpu::Buffer>> {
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
            device.wgpu().create_buffer(&wgpu::BufferDescriptor {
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
    Ok(buffers)
}

/// Every launch of every planned step, in order, checked against the device's dispatch and
/// binding-count limits; and the per-node facts for profiles.
fn collect_launches(device: &Device, g: &Graph, plan: &Plan) -> Result<(Vec<Pending>, Vec<NodeInfo>)> {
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
    Ok((pending, nodes))
}

/// One uniform buffer holding every launch's params, each at a uniform-aligned offset.
fn pack_params(device: &Device, pending: &[Pending]) -> (wgpu::Buffer, Vec<u64>) {
    let ualign = device.uniform_alignment();
    let mut ubytes: Vec<u8> = Vec::new();
    let mut uoffsets = Vec::with_capacity(pending.len());
    for p in pending {
        let off = (ubytes.len() as u64).div_ceil(ualign) * ualign;
        ubytes.resize(off as usize, 0);
        ubytes.extend_from_slice(&p.params);
        uoffsets.push(off);
    }
    ubytes.resize(ubytes.len().max(16).div_ceil(16) * 16, 0);
    let uniform = device.wgpu().create_buffer(&wgpu::BufferDescriptor {
        label: Some("params"),
        size: ubytes.len() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    device.queue().write_buffer(&uniform, 0, &ubytes);
    (uniform, uoffsets)
}

/// The distinct pipelines of the launches, from the device's cache (built there once per
/// device and shared by every graph compiled on it), and how many had to be built now.
fn get_pipelines(device: &Device, pending: &[Pending]) -> Result<(Pipelines, usize)> {
    let mut pipelines = Pipelines::new();
    let mut new_pipelines = 0;
    for p in pending {
        let key = p.key();
        if pipelines.contains_key(&key) {
            continue;
        }
        let (made, fresh) = device.pipeline(&key.0, &key.1)?;
        new_pipelines += fresh as usize;
        pipelines.insert(key, made);
    }
    Ok((pipelines, new_pipelines))
}

/// Creates every launch's bind group: params at binding 0, its storage windows at 1...
#[allow(clippy::too_many_arguments)]
fn bind(
    device: &Device,
    plan: &Plan,
    guard: u64,
    buffers: &[wgpu::Buffer],
    uniform: &wgpu::Buffer,
    pending: &[Pending],
    uoffsets: &[u64],
    pipelines: &Pipelines,
) -> Result<Vec<CompiledLaunch>> {
    device.scoped("creating bind groups", || {
        pending
            .iter()
            .zip(uoffsets)
            .map(|(p, &uoff)| {
                let (pipe, bgl) = &pipelines[&p.key()];
                let mut entries = vec![wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: uniform,
                        offset: uoff,
                        size: wgpu::BufferSize::new(p.params.len() as u64),
                    }),
                }];
                for (i, (w, _)) in p.windows.iter().enumerate() {
                    entries.push(wgpu::BindGroupEntry {
                        binding: i as u32 + 1,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &buffers[w.buffer],
                            offset: payload_offset(plan, guard, w.buffer) + w.offset,
                            size: wgpu::BufferSize::new(w.size.max(4)),
                        }),
                    });
                }
                let bind_group = device.wgpu().create_bind_group(&wgpu::BindGroupDescriptor {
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
    })
}

/// Where each input is written and each output read (with its staging buffer).
fn io_slots(device: &Device, g: &Graph, plan: &Plan) -> (Vec<InputSlot>, Vec<OutputSlot>) {
    let mut inputs = Vec::new();
    for (b, spec) in plan.buffers.iter().enumerate() {
        if let BufferRole::Input(name) = &spec.role {
            let t = g
                .tensors
                .iter()
                .find(|t| matches!(&t.source, Source::Input(n) if n == name))
                .unwrap();
            inputs.push(InputSlot {
                name: name.clone(),
                buffer: b,
                meta: t.meta.clone(),
            });
        }
    }
    let mut outputs = Vec::new();
    for (name, t) in &g.outputs {
        let meta = g.meta(*t).clone();
        let staging = device.wgpu().create_buffer(&wgpu::BufferDescriptor {
            label: Some(&format!("readback {name}")),
            size: meta.bytes().div_ceil(4) * 4,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        outputs.push(OutputSlot {
            name: name.clone(),
            buffer: plan.locations[t.0].unwrap().buffer,
            meta,
            staging,
        });
    }
    (inputs, outputs)
}
