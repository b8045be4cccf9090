//! The static graph: tensors and op nodes, built once per (model, input shape), and the phases
//! that turn it into something the GPU runs.
//!
//! - build (this file): each op constructor (in its `ops::*` module) checks shapes and appends a
//!   node; no GPU work;
//! - plan (`plan.rs`): order, liveness, buffer assignment, splitting at the binding limit;
//! - compile (`compile.rs`): buffers, params, pipelines and bind groups into a flat list of
//!   dispatches, the [`Executable`] (`exec.rs`);
//! - run (`run.rs`): inputs in, dispatches, outputs back;
//! - profile (`profile.rs`): one run timed per node.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::kernel::{Op, TensorMeta};
use huprior3r_core::{DType, HostTensor};

mod compile;
mod exec;
mod plan;
pub mod profile;
mod run;
pub mod tuner;

pub use exec::{CompileTimes, ExecOptions, Executable, NodeInfo, Outputs, GUARD_WORD};
pub use plan::{BufferRole, BufferSpec, Location, Plan, PlanLimits, StepPlan, Window};

/// Handle of a tensor in one [`Graph`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TensorId(pub(crate) usize);

/// A constant tensor (a weight). Shared by `Arc`, so every graph of one model (one per input
/// shape) uses the same weights, and uploaded once per device: the first [`Constant::upload`]
/// creates the GPU buffer, later graphs bind the same buffer. A model may then
/// [`release_host`](Constant::release_host) the host bytes so no second copy of the weights
/// stays in host memory.
#[derive(Debug)]
pub struct Constant {
    /// The weight's name (errors and buffer labels).
    pub name: String,
    /// Shape and storage type.
    pub meta: TensorMeta,
    /// The storage bytes (f32, or f16 packed two per u32) until released.
    host: Mutex<Option<Arc<Vec<u8>>>>,
    /// The buffer on the device (by [`Device::id`](crate::device::Device::id)) that uploaded it
    /// first.
    gpu: Mutex<Option<(u64, wgpu::Buffer)>>,
    /// Its texture ([`Bind::Texture`](crate::kernel::Bind::Texture)) on the device that
    /// uploaded it first: a weight only ever read through a texture has no buffer.
    texture: Mutex<Option<(u64, Texture)>>,
}

/// A constant's texture and its view.
#[derive(Debug, Clone)]
struct Texture {
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    height: u32,
}

impl Constant {
    /// A constant from host values, stored as `dtype`.
    pub fn new(name: &str, t: &HostTensor, dtype: DType) -> Arc<Constant> {
        Arc::new(Constant {
            name: name.to_string(),
            meta: TensorMeta {
                shape: t.shape.clone(),
                dtype,
            },
            host: Mutex::new(Some(Arc::new(t.to_bytes(dtype)))),
            gpu: Mutex::new(None),
            texture: Mutex::new(None),
        })
    }

    /// The values the GPU sees (after f16 rounding), for CPU references. Fails once the host
    /// bytes were released.
    pub fn values(&self) -> Result<HostTensor> {
        let bytes = self.host_bytes()?;
        let n = self.meta.numel();
        let data = match self.meta.dtype {
            DType::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(&bytes[..4 * n]),
            DType::F16 => bytemuck::pod_collect_to_vec::<u8, u16>(&bytes[..2 * n])
                .into_iter()
                .map(|b| half::f16::from_bits(b).to_f32())
                .collect(),
        };
        Ok(HostTensor::new(&self.meta.shape, data)?)
    }

    fn host_bytes(&self) -> Result<Arc<Vec<u8>>> {
        lock(&self.host).clone().ok_or_else(|| {
            Error::Graph(format!(
                "constant `{}`: its host copy was released after upload (load the model with host weights kept to run CPU references)",
                self.name
            ))
        })
    }

    /// The device buffer of this constant (16-byte padded), uploading it on first use. A constant
    /// used on a second device gets an uncached buffer there.
    pub fn upload(&self, device: &crate::device::Device) -> Result<wgpu::Buffer> {
        let mut gpu = lock(&self.gpu);
        if let Some((d, b)) = gpu.as_ref() {
            if *d == device.id() {
                return Ok(b.clone());
            }
            let buf = self.create_buffer(device)?;
            return Ok(buf);
        }
        let buf = self.create_buffer(device)?;
        *gpu = Some((device.id(), buf.clone()));
        Ok(buf)
    }

    fn create_buffer(&self, device: &crate::device::Device) -> Result<wgpu::Buffer> {
        let size = (self.meta.bytes().max(4)).div_ceil(16) * 16;
        if !self.has_host() {
            if let Some((_, tex)) = lock(&self.texture).as_ref().filter(|(d, _)| *d == device.id()) {
                return self.buffer_from_texture(device, tex, size);
            }
        }
        let bytes = self.host_bytes()?;
        let buf = device.scoped(&format!("upload of constant `{}`", self.name), || {
            device.wgpu().create_buffer(&wgpu::BufferDescriptor {
                label: Some(&self.name),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        })?;
        // Storage bytes are whole u32 words (f32, or f16 packed in pairs), as write_buffer needs:
        // no padded copy of the weights.
        debug_assert!(bytes.len() % 4 == 0);
        device.queue().write_buffer(&buf, 0, &bytes);
        Ok(buf)
    }

    /// The constant as a texture of vec4 texels, `width` × `height` (a `[height, 4·width]`
    /// matrix), uploaded on first use: rgba32float, or rgba16float for f16 storage, so the
    /// shader reads f32 either way.
    pub fn upload_texture(&self, device: &crate::device::Device, width: u32, height: u32) -> Result<wgpu::TextureView> {
        if 4 * width as usize * height as usize != self.meta.numel() {
            return Err(Error::Graph(format!(
                "constant `{}` {:?} viewed as a {width}×{height} texture of vec4 texels",
                self.name, self.meta.shape
            )));
        }
        // Locks are taken one at a time (texture, then buffer, then texture), never nested, so
        // this and `upload` cannot deadlock each other.
        if let Some((d, t)) = lock(&self.texture).as_ref() {
            if *d == device.id() {
                return Ok(t.view.clone());
            }
        }
        let (format, texel) = match self.meta.dtype {
            DType::F32 => (wgpu::TextureFormat::Rgba32Float, 16),
            DType::F16 => (wgpu::TextureFormat::Rgba16Float, 8),
        };
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        // Without host bytes (released after an earlier upload) the texture is filled from the
        // constant's buffer on the device.
        let from_buffer = match self.has_host() {
            true => None,
            false => {
                let gpu = lock(&self.gpu);
                let Some((_, buf)) = gpu.as_ref().filter(|(d, _)| *d == device.id()) else {
                    return Err(Error::Graph(format!(
                        "constant `{}`: its host copy was released and it has no buffer on this device to fill a texture from",
                        self.name
                    )));
                };
                let pitch = self.copy_pitch(height).ok_or_else(|| {
                    Error::Graph(format!(
                        "constant `{}` {:?}: needed as a texture, but its buffer rows ({} bytes) are not a multiple of 256 for a GPU copy (keep the host weights to use it both ways)",
                        self.name,
                        self.meta.shape,
                        texel * width as usize
                    ))
                })?;
                Some((buf.clone(), pitch))
            }
        };
        let bytes = match from_buffer {
            None => Some(self.host_bytes()?),
            Some(_) => None,
        };
        let tex = device.scoped(&format!("upload of constant `{}` as a texture", self.name), || {
            let texture = device.wgpu().create_texture(&wgpu::TextureDescriptor {
                label: Some(&self.name),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::COPY_DST
                    | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            });
            match (&bytes, &from_buffer) {
                (Some(bytes), _) => device.queue().write_texture(
                    texture.as_image_copy(),
                    &bytes[..texel * width as usize * height as usize],
                    wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(texel as u32 * width),
                        rows_per_image: None,
                    },
                    size,
                ),
                (None, Some((buf, pitch))) => {
                    let mut enc = device
                        .wgpu()
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                    enc.copy_buffer_to_texture(
                        wgpu::TexelCopyBufferInfo {
                            buffer: buf,
                            layout: wgpu::TexelCopyBufferLayout {
                                offset: 0,
                                bytes_per_row: Some(*pitch),
                                rows_per_image: None,
                            },
                        },
                        texture.as_image_copy(),
                        size,
                    );
                    device.queue().submit([enc.finish()]);
                }
                (None, None) => unreachable!("bytes or a buffer, checked above"),
            }
            let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            Texture { texture, view, height }
        })?;
        let view = tex.view.clone();
        let mut slot = lock(&self.texture);
        if slot.is_none() {
            *slot = Some((device.id(), tex));
        }
        Ok(view)
    }

    /// Row pitch of the constant viewed as `height` rows of texels, if a GPU copy between its
    /// buffer and its texture can use it (a multiple of 256 bytes).
    fn copy_pitch(&self, height: u32) -> Option<u32> {
        let pitch = self.meta.bytes() / height.max(1) as u64;
        (pitch.is_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64) && pitch * height as u64 == self.meta.bytes())
            .then_some(pitch as u32)
    }

    /// The buffer of a constant whose host bytes are gone, copied on the device from its texture.
    fn buffer_from_texture(&self, device: &crate::device::Device, tex: &Texture, size: u64) -> Result<wgpu::Buffer> {
        let Some(pitch) = self.copy_pitch(tex.height) else {
            return Err(Error::Graph(format!(
                "constant `{}` {:?}: needed as a buffer, but it lives only in a texture whose rows ({} bytes) a GPU copy cannot take (keep the host weights to use it both ways)",
                self.name,
                self.meta.shape,
                self.meta.bytes() / tex.height.max(1) as u64
            )));
        };
        device.scoped(&format!("copy of constant `{}` from its texture", self.name), || {
            let buf = device.wgpu().create_buffer(&wgpu::BufferDescriptor {
                label: Some(&self.name),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let mut enc = device
                .wgpu()
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            enc.copy_texture_to_buffer(
                tex.texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &buf,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(pitch),
                        rows_per_image: None,
                    },
                },
                tex.texture.size(),
            );
            device.queue().submit([enc.finish()]);
            buf
        })
    }

    /// Drops the host bytes once the constant is on a device (no-op before upload).
    pub fn release_host(&self) {
        if lock(&self.gpu).is_some() || lock(&self.texture).is_some() {
            *lock(&self.host) = None;
        }
    }

    /// Whether the host bytes are still held.
    pub fn has_host(&self) -> bool {
        lock(&self.host).is_some()
    }
}

/// Locks a mutex, ignoring poisoning (the guarded data stays consistent: every write is a single
/// assignment).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Debug, Clone)]
pub(crate) enum Source {
    Input(String),
    Constant(Arc<Constant>),
    Node(usize),
}

#[derive(Debug, Clone)]
pub(crate) struct TensorInfo {
    pub meta: TensorMeta,
    pub source: Source,
}

/// One op application: `output = op(inputs)`.
#[derive(Debug, Clone)]
pub struct Node {
    /// The node's name (errors and profiles).
    pub name: String,
    /// What it computes.
    pub op: Arc<dyn Op>,
    /// Its input tensors, in the op's order.
    pub inputs: Vec<TensorId>,
    /// The tensor it produces.
    pub output: TensorId,
}

/// A static graph under construction: named inputs, constants, op nodes and named outputs. Op
/// constructors are methods on it, one `impl Graph` per `ops::*` module (`g.linear(…)`,
/// `g.gelu(…)`, …).
#[derive(Debug, Default, Clone)]
pub struct Graph {
    pub(crate) tensors: Vec<TensorInfo>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) outputs: Vec<(String, TensorId)>,
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Graph {
        Graph::default()
    }

    /// A named f32 input, written by each run.
    pub fn input(&mut self, name: &str, shape: &[usize]) -> Result<TensorId> {
        if self
            .tensors
            .iter()
            .any(|t| matches!(&t.source, Source::Input(n) if n == name))
        {
            return Err(Error::Graph(format!("input `{name}` declared twice")));
        }
        check_shape(name, shape)?;
        Ok(self.push(TensorMeta::f32(shape), Source::Input(name.to_string())))
    }

    /// A constant (weight) tensor.
    pub fn constant(&mut self, c: Arc<Constant>) -> Result<TensorId> {
        check_shape(&c.name, &c.meta.shape)?;
        let meta = c.meta.clone();
        Ok(self.push(meta, Source::Constant(c)))
    }

    /// Convenience: a constant from host values in storage type `dtype`.
    pub fn weight(&mut self, name: &str, t: &HostTensor, dtype: DType) -> Result<TensorId> {
        self.constant(Constant::new(name, t, dtype))
    }

    /// Marks `t` as an output readable after each run.
    pub fn output(&mut self, name: &str, t: TensorId) -> Result<()> {
        self.check_id(t)?;
        if self.outputs.iter().any(|(n, _)| n == name) {
            return Err(Error::Graph(format!("output `{name}` declared twice")));
        }
        self.outputs.push((name.to_string(), t));
        Ok(())
    }

    /// Shape and storage type of `t`.
    pub fn meta(&self, t: TensorId) -> &TensorMeta {
        &self.tensors[t.0].meta
    }
    /// Shape of `t`.
    pub fn shape(&self, t: TensorId) -> &[usize] {
        &self.tensors[t.0].meta.shape
    }
    /// Every node, in construction order.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    fn check_id(&self, t: TensorId) -> Result<()> {
        if t.0 < self.tensors.len() {
            Ok(())
        } else {
            Err(Error::Graph(format!("tensor id {} does not belong to this graph", t.0)))
        }
    }

    fn push(&mut self, meta: TensorMeta, source: Source) -> TensorId {
        self.tensors.push(TensorInfo { meta, source });
        TensorId(self.tensors.len() - 1)
    }

    /// Appends a node. Op constructors call this after checking shapes; `output` must be f32.
    pub fn add_node(&mut self, name: &str, op: Arc<dyn Op>, inputs: &[TensorId], output: &[usize]) -> Result<TensorId> {
        for &i in inputs {
            self.check_id(i)?;
        }
        check_shape(name, output)?;
        let id = TensorId(self.tensors.len());
        self.tensors.push(TensorInfo {
            meta: TensorMeta::f32(output),
            source: Source::Node(self.nodes.len()),
        });
        self.nodes.push(Node {
            name: name.to_string(),
            op,
            inputs: inputs.to_vec(),
            output: id,
        });
        Ok(id)
    }

    /// Input metas of a would-be node, for op constructors.
    pub fn metas(&self, ids: &[TensorId]) -> Result<Vec<TensorMeta>> {
        ids.iter()
            .map(|&i| self.check_id(i).map(|_| self.meta(i).clone()))
            .collect()
    }

    /// Runs the whole graph with the ops' CPU references (the oracle of the engine tests).
    pub fn run_reference(&self, inputs: &[(&str, &HostTensor)]) -> Result<Vec<(String, HostTensor)>> {
        let mut vals: Vec<Option<HostTensor>> = vec![None; self.tensors.len()];
        for (i, t) in self.tensors.iter().enumerate() {
            match &t.source {
                Source::Input(n) => {
                    let v = inputs
                        .iter()
                        .find(|(k, _)| k == n)
                        .ok_or_else(|| Error::Input {
                            name: n.clone(),
                            msg: "not given".into(),
                        })?
                        .1;
                    if v.shape != t.meta.shape {
                        return Err(Error::Input {
                            name: n.clone(),
                            msg: format!("shape {:?}, graph expects {:?}", v.shape, t.meta.shape),
                        });
                    }
                    vals[i] = Some(v.clone());
                }
                Source::Constant(c) => vals[i] = Some(c.values()?),
                Source::Node(_) => {}
            }
        }
        for n in &self.nodes {
            let ins: Vec<&HostTensor> = n.inputs.iter().map(|i| vals[i.0].as_ref().unwrap()).collect();
            let out = n.op.reference(&ins, self.meta(n.output));
            vals[n.output.0] = Some(out);
        }
        Ok(self
            .outputs
            .iter()
            .map(|(name, t)| (name.clone(), vals[t.0].clone().unwrap()))
            .collect())
    }
}

fn check_shape(name: &str, shape: &[usize]) -> Result<()> {
    if shape.is_empty() || shape.contains(&0) {
        return Err(Error::Graph(format!("tensor `{name}` has an empty shape {shape:?}")));
    }
    if shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .is_none_or(|n| n > u32::MAX as usize)
    {
        return Err(Error::DeviceLimit(format!(
            "tensor `{name}` of shape {shape:?} has more than 2^32 elements"
        )));
    }
    Ok(())
}

/// The launch context of `node` for `chunk` on `device`: what compile asks each chunk's launches
/// with, and what the tuner asks `Op::tunable` with (the whole node's chunk).
pub(crate) fn launch_ctx(
    device: &crate::device::Device,
    g: &Graph,
    node: &Node,
    chunk: crate::kernel::Chunk,
    variants: Arc<crate::choices::Choices>,
) -> crate::kernel::LaunchCtx {
    crate::kernel::LaunchCtx {
        tuning: device.tuning(),
        subgroups: device.features().contains(wgpu::Features::SUBGROUP),
        inputs: node.inputs.iter().map(|&t| g.meta(t).clone()).collect(),
        output: g.meta(node.output).clone(),
        chunk,
        max_texture_dim: device.max_texture_dim(),
        constant_inputs: node
            .inputs
            .iter()
            .map(|&t| matches!(g.tensors[t.0].source, Source::Constant(_)))
            .collect(),
        variants,
    }
}
