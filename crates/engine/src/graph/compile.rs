//! The compile phase: a [`Plan`] becomes an [`Executable`].
//!
//! In order: allocate the planned buffers (guard bands filled, constants uploaded) → ask every
//! op for its launches per chunk → pack all launch params into one uniform buffer → get each
//! distinct pipeline (kernel variant × binding signature) from the device's cache → create every
//! bind group once. What comes out is a flat list of [`CompiledLaunch`]es: the run phase looks
//! nothing up.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::Instant;

use super::exec::{
    payload_offset, CompileTimes, CompiledLaunch, ExecOptions, Executable, InputSlot, NodeInfo, OutputSlot,
    TextureCopy, GUARD_WORD,
};
use super::plan::{BufferRole, Plan, PlanLimits, Window};
use super::{Constant, Graph, Source};
use crate::device::{BindKind, Device, Pipeline, PipelineKey};
use crate::error::{Error, Result};
use crate::kernel::{Bind, Kernel, TensorMeta};

/// What one binding ≥ 1 of a pending launch sees.
enum PendingBind {
    /// A storage window, read-only or not.
    Storage(Window, bool),
    /// A constant's texture (uploaded once per device).
    ConstTexture(Arc<Constant>, u32, u32),
    /// Scratch texture `slot`, filled from `window` (starting `offset` bytes in) right before
    /// the launch.
    Scratch {
        slot: usize,
        window: Window,
        offset: u64,
        width: u32,
        height: u32,
    },
}

impl PendingBind {
    fn kind(&self) -> BindKind {
        match self {
            PendingBind::Storage(_, read_only) => BindKind::Storage { read_only: *read_only },
            _ => BindKind::Texture,
        }
    }
}

/// A launch before it has a pipeline and bind group.
struct Pending {
    kernel: Kernel,
    params: Vec<u8>,
    binds: Vec<PendingBind>,
    workgroups: [u32; 3],
    node: usize,
}

impl Pending {
    /// The pipeline cache key: kernel variant and how each binding is bound.
    fn key(&self) -> PipelineKey {
        (self.kernel.clone(), self.binds.iter().map(PendingBind::kind).collect())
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
        let tt = Instant::now();
        if device.autotune() {
            super::tuner::ensure(device, g)?;
        }
        let tune_ms = ms(tt);

        let t0 = Instant::now();
        let plan = plan(device, g, opts)?;
        let plan_ms = ms(t0);

        let (mut pending, nodes) = collect_launches(device, g, &plan)?;

        let t1 = Instant::now();
        let guard = opts.guard_bytes;
        let buffers = allocate(device, g, &plan, guard, &storage_buffers(g, &plan, &pending))?;
        let (scratch, scratch_views) = scratch_textures(device, &mut pending)?;
        device.wait()?;
        let upload_ms = ms(t1);

        let (uniform, uoffsets) = pack_params(device, &pending);

        let t2 = Instant::now();
        let (pipelines, new_pipelines) = get_pipelines(device, &pending)?;
        let pipeline_ms = ms(t2);

        let t3 = Instant::now();
        let launches = bind(
            device,
            &plan,
            guard,
            &buffers,
            &scratch_views,
            &uniform,
            &pending,
            &uoffsets,
            &pipelines,
        )?;
        let bind_ms = ms(t3);

        let (inputs, outputs) = io_slots(device, g, &plan);
        Ok(Executable {
            device: device.clone(),
            plan,
            buffers,
            scratch,
            guard,
            launches,
            nodes,
            inputs,
            outputs,
            opts: opts.clone(),
            compile_times: CompileTimes {
                tune_ms,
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

/// The planned buffers some launch binds as storage or that hold a graph output: a constant
/// outside this set is only read through its texture and gets no buffer of its own.
fn storage_buffers(g: &Graph, plan: &Plan, pending: &[Pending]) -> HashSet<usize> {
    let mut used: HashSet<usize> = pending
        .iter()
        .flat_map(|p| p.binds.iter())
        .filter_map(|b| match b {
            PendingBind::Storage(w, _) => Some(w.buffer),
            _ => None,
        })
        .collect();
    used.extend(
        g.outputs
            .iter()
            .filter_map(|(_, t)| plan.locations[t.0].map(|l| l.buffer)),
    );
    used
}

/// One device buffer per planned buffer: constants uploaded (or shared with earlier graphs),
/// the rest allocated with `guard` bytes of [`GUARD_WORD`] on either side. A constant no launch
/// binds as storage (`storage` lacks it) gets a 16-byte placeholder, so its weights are not
/// held twice.
fn allocate(
    device: &Device,
    g: &Graph,
    plan: &Plan,
    guard: u64,
    storage: &HashSet<usize>,
) -> Result<Vec<wgpu::Buffer>> {
    let mut buffers: Vec<wgpu::Buffer> = Vec::with_capacity(plan.buffers.len());
    for (i, b) in plan.buffers.iter().enumerate() {
        if let BufferRole::Constant(t) = b.role {
            let Source::Constant(c) = &g.tensors[t].source else {
                return Err(Error::Graph(format!(
                    "buffer {i} is planned as a constant but is not one"
                )));
            };
            if storage.contains(&i) {
                buffers.push(c.upload(device)?);
            } else {
                buffers.push(device.wgpu().create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("{} (texture only)", c.name)),
                    size: 16,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                }));
            }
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
    let variants = device.choices();
    for step in &plan.steps {
        let node = &g.nodes[step.node];
        let in_meta: Vec<TensorMeta> = node.inputs.iter().map(|&i| g.meta(i).clone()).collect();
        let out_meta = g.meta(node.output).clone();
        let node_idx = nodes.len();
        let mut count = 0;
        let mut entries: Vec<&'static str> = Vec::new();
        for (chunk, windows) in &step.chunks {
            let ctx = super::launch_ctx(device, g, node, chunk.clone(), variants.clone());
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
                let mut scratch_slot = 0;
                let mut binds = Vec::with_capacity(l.bindings.len());
                for b in &l.bindings {
                    binds.push(match *b {
                        Bind::Input(k) => PendingBind::Storage(windows[k], true),
                        Bind::Output => PendingBind::Storage(windows[in_meta.len()], false),
                        Bind::Texture {
                            input,
                            offset,
                            width,
                            height,
                        } => {
                            let bind =
                                texture_bind(g, node, input, windows[input], offset, width, height, &mut scratch_slot)?;
                            share_scratch(&binds, bind, &mut scratch_slot)
                        }
                    });
                }
                if !entries.contains(&l.kernel.entry) {
                    entries.push(l.kernel.entry);
                }
                pending.push(Pending {
                    kernel: l.kernel,
                    params: l.params,
                    binds,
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
            entry_points: entries,
        });
    }
    Ok((pending, nodes))
}

/// Resolves a [`Bind::Texture`]: a constant's own texture (viewed whole), or the next scratch
/// slot of the launch, filled from the input's window.
#[allow(clippy::too_many_arguments)]
fn texture_bind(
    g: &Graph,
    node: &super::Node,
    input: usize,
    window: Window,
    offset: u32,
    width: u32,
    height: u32,
    scratch_slot: &mut usize,
) -> Result<PendingBind> {
    let bad = |m: String| {
        Error::Graph(format!(
            "node `{}` ({}): texture view of input {input}: {m}",
            node.name,
            node.op.kind()
        ))
    };
    if let Source::Constant(c) = &g.tensors[node.inputs[input].0].source {
        if offset != 0 {
            return Err(bad("a constant is viewed whole, from element 0".into()));
        }
        return Ok(PendingBind::ConstTexture(c.clone(), width, height));
    }
    let row_bytes = 16 * width as u64;
    let bytes = 4 * offset as u64;
    if !row_bytes.is_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64) || !bytes.is_multiple_of(16) {
        return Err(bad(format!(
            "rows of {row_bytes} bytes from byte {bytes}: a buffer-to-texture copy needs rows a multiple of {} bytes and a whole-texel offset",
            wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
        )));
    }
    if bytes + row_bytes * height as u64 > window.size {
        return Err(bad(format!(
            "{width}×{height} texels from byte {bytes} overrun its {}-byte window",
            window.size
        )));
    }
    let slot = *scratch_slot;
    *scratch_slot += 1;
    Ok(PendingBind::Scratch {
        slot,
        window,
        offset: bytes,
        width,
        height,
    })
}

/// A scratch view identical to an earlier one of the same launch (the fused qkv bound as q, k
/// and v) takes that view's slot, so the launch copies it once: its copy is the earlier one's
/// (`bind` records one copy per scratch texture of a launch), and the slot just taken is given back.
fn share_scratch(earlier: &[PendingBind], bind: PendingBind, scratch_slot: &mut usize) -> PendingBind {
    let PendingBind::Scratch {
        window,
        offset,
        width,
        height,
        ..
    } = bind
    else {
        return bind;
    };
    let same = earlier.iter().find_map(|e| match *e {
        PendingBind::Scratch {
            slot,
            window: w,
            offset: o,
            width: wd,
            height: h,
        } if (w, o, wd, h) == (window, offset, width, height) => Some(slot),
        _ => None,
    });
    match same {
        Some(slot) => {
            *scratch_slot -= 1;
            PendingBind::Scratch {
                slot,
                window,
                offset,
                width,
                height,
            }
        }
        None => bind,
    }
}

/// The scratch textures activations are copied into before the launches that read them as
/// textures: one per (texture binding's ordinal within its launch, width), as tall as the
/// tallest such view. Keying by width keeps a wide view and a tall view from making one huge
/// texture; keying by ordinal keeps two inputs of one launch apart. Rewrites each
/// [`PendingBind::Scratch`]'s slot to its texture's index.
fn scratch_textures(device: &Device, pending: &mut [Pending]) -> Result<(Vec<wgpu::Texture>, Vec<wgpu::TextureView>)> {
    let mut keys: Vec<(usize, u32)> = Vec::new();
    let mut sizes: Vec<(u32, u32)> = Vec::new();
    for b in pending.iter_mut().flat_map(|p| p.binds.iter_mut()) {
        if let PendingBind::Scratch {
            slot, width, height, ..
        } = b
        {
            let key = (*slot, *width);
            let i = match keys.iter().position(|k| *k == key) {
                Some(i) => i,
                None => {
                    keys.push(key);
                    sizes.push((*width, 1));
                    keys.len() - 1
                }
            };
            sizes[i].1 = sizes[i].1.max(*height);
            *slot = i;
        }
    }
    device.scoped("scratch texture allocation", || {
        let textures: Vec<wgpu::Texture> = sizes
            .iter()
            .enumerate()
            .map(|(i, &(width, height))| {
                device.wgpu().create_texture(&wgpu::TextureDescriptor {
                    label: Some(&format!("scratch texture {i}")),
                    size: wgpu::Extent3d {
                        width,
                        height,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: wgpu::TextureFormat::Rgba32Float,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    view_formats: &[],
                })
            })
            .collect();
        let views = textures
            .iter()
            .map(|t| t.create_view(&wgpu::TextureViewDescriptor::default()))
            .collect();
        (textures, views)
    })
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

/// Creates every launch's bind group: params at binding 0, its storage windows and textures at
/// 1..; a launch that reads an activation through a scratch texture carries the copy that fills it.
#[allow(clippy::too_many_arguments)]
fn bind(
    device: &Device,
    plan: &Plan,
    guard: u64,
    buffers: &[wgpu::Buffer],
    scratch: &[wgpu::TextureView],
    uniform: &wgpu::Buffer,
    pending: &[Pending],
    uoffsets: &[u64],
    pipelines: &Pipelines,
) -> Result<Vec<CompiledLaunch>> {
    // Constant textures first (uploaded once per device), so the bind groups can borrow them.
    let const_views: Vec<Vec<Option<wgpu::TextureView>>> = pending
        .iter()
        .map(|p| {
            p.binds
                .iter()
                .map(|b| match b {
                    PendingBind::ConstTexture(c, w, h) => c.upload_texture(device, *w, *h).map(Some),
                    _ => Ok(None),
                })
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    device.scoped("creating bind groups", || {
        pending
            .iter()
            .zip(uoffsets)
            .zip(&const_views)
            .map(|((p, &uoff), cviews)| {
                let (pipe, bgl) = &pipelines[&p.key()];
                let mut entries = vec![wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: uniform,
                        offset: uoff,
                        size: wgpu::BufferSize::new(p.params.len() as u64),
                    }),
                }];
                let mut copies = Vec::new();
                for (i, (b, cview)) in p.binds.iter().zip(cviews).enumerate() {
                    let resource = match b {
                        PendingBind::Storage(w, _) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &buffers[w.buffer],
                            offset: payload_offset(plan, guard, w.buffer) + w.offset,
                            size: wgpu::BufferSize::new(w.size.max(4)),
                        }),
                        PendingBind::ConstTexture(..) => {
                            wgpu::BindingResource::TextureView(cview.as_ref().expect("uploaded above"))
                        }
                        PendingBind::Scratch {
                            slot,
                            window,
                            offset,
                            width,
                            height,
                        } => {
                            // A view shared by two bindings (share_scratch) is copied once.
                            if !copies.iter().any(|c: &TextureCopy| c.texture == *slot) {
                                copies.push(TextureCopy {
                                    buffer: window.buffer,
                                    offset: payload_offset(plan, guard, window.buffer) + window.offset + offset,
                                    texture: *slot,
                                    width: *width,
                                    height: *height,
                                });
                            }
                            wgpu::BindingResource::TextureView(&scratch[*slot])
                        }
                    };
                    entries.push(wgpu::BindGroupEntry {
                        binding: i as u32 + 1,
                        resource,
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
                    copies,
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
