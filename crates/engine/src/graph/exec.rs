//! The compiled form of a graph, [`Executable`], and the knobs of compiling and running it.
//!
//! An executable is built by the compile phase (`compile.rs`), replayed by the run phase
//! (`run.rs`) and timed by the profile phase (`profile.rs`); this file holds only the types the
//! phases share.

use super::plan::{BufferRole, Plan};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::kernel::TensorMeta;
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

/// A buffer-to-texture copy recorded right before a launch: `height` rows of `width` rgba32f
/// texels from byte `offset` of buffer `buffer` into scratch texture `texture`.
pub(super) struct TextureCopy {
    pub buffer: usize,
    pub offset: u64,
    pub texture: usize,
    pub width: u32,
    pub height: u32,
}

/// One dispatch, ready to record: everything resolved at compile time.
pub(super) struct CompiledLaunch {
    pub pipeline: wgpu::ComputePipeline,
    pub bind_group: wgpu::BindGroup,
    /// Copies that fill the scratch textures this launch reads (outside any compute pass).
    pub copies: Vec<TextureCopy>,
    pub workgroups: [u32; 3],
    /// Index into [`Executable::nodes`].
    pub node: usize,
}

/// A graph input as the run phase writes it: name, buffer, shape.
pub(super) struct InputSlot {
    pub name: String,
    pub buffer: usize,
    pub meta: TensorMeta,
}

/// A graph output as the run phase reads it: name, buffer, shape and its staging buffer.
pub(super) struct OutputSlot {
    pub name: String,
    pub buffer: usize,
    pub meta: TensorMeta,
    pub staging: wgpu::Buffer,
}

/// Per-node facts for profiles.
#[derive(Clone, Debug)]
pub struct NodeInfo {
    /// The node's name in the graph.
    pub name: String,
    /// The op family ([`Op::kind`](crate::kernel::Op::kind)).
    pub kind: &'static str,
    /// Floating-point operations of one run of the node.
    pub flops: u64,
    /// Bytes the node reads and writes in one run.
    pub bytes: u64,
    /// Dispatches the node compiled to (several when it was split or has several passes).
    pub launches: usize,
    /// The WGSL entry points its dispatches run, in first-use order (which kernel a shape took).
    pub entry_points: Vec<&'static str>,
}

/// Times of the compile phases, in milliseconds.
#[derive(Clone, Debug, Default)]
pub struct CompileTimes {
    /// Measuring kernel variants the device's choices lacked ([`crate::tune`]; 0 when none).
    pub tune_ms: f64,
    /// Planning (order, liveness, buffer assignment, splitting).
    pub plan_ms: f64,
    /// Buffer allocation, guard fills and constant uploads, waited for.
    pub upload_ms: f64,
    /// Getting (or building) the pipelines.
    pub pipeline_ms: f64,
    /// Creating the bind groups.
    pub bind_ms: f64,
    /// Distinct pipelines the graph uses.
    pub pipelines: usize,
    /// How many of them this compile had to build (the rest came from the device's cache).
    pub new_pipelines: usize,
}

/// Outputs of one run, by name.
#[derive(Clone, Debug)]
pub struct Outputs(pub Vec<(String, HostTensor)>);

impl Outputs {
    /// The output called `name`.
    pub fn get(&self, name: &str) -> Result<&HostTensor> {
        self.0
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| Error::Graph(format!("no output named `{name}`")))
    }
}

/// A graph compiled for one device: its buffers, and a flat list of dispatches with their
/// pipelines and bind groups. Built by [`Executable::compile`], replayed by [`Executable::run`]
/// for every input of the shapes it was built for. The [crate example](crate#example) builds,
/// compiles and runs one.
pub struct Executable {
    pub(super) device: Device,
    pub(super) plan: Plan,
    pub(super) buffers: Vec<wgpu::Buffer>,
    /// Scratch textures of [`TextureCopy`]s (activations read through textures).
    pub(super) scratch: Vec<wgpu::Texture>,
    pub(super) guard: u64,
    pub(super) launches: Vec<CompiledLaunch>,
    pub(super) nodes: Vec<NodeInfo>,
    pub(super) inputs: Vec<InputSlot>,
    pub(super) outputs: Vec<OutputSlot>,
    pub(super) opts: ExecOptions,
    /// How long each compile phase took.
    pub compile_times: CompileTimes,
}

impl Executable {
    /// The buffer plan this executable was compiled from.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }
    /// The graph's live nodes in execution order (view nodes excluded).
    pub fn nodes(&self) -> &[NodeInfo] {
        &self.nodes
    }
    /// Dispatches of one run.
    pub fn launch_count(&self) -> usize {
        self.launches.len()
    }
    /// The device this executable runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    pub(super) fn payload_offset(&self, b: usize) -> u64 {
        payload_offset(&self.plan, self.guard, b)
    }
}

/// Where a buffer's payload starts: after the leading guard band (constants have none).
pub(super) fn payload_offset(plan: &Plan, guard: u64, b: usize) -> u64 {
    if matches!(plan.buffers[b].role, BufferRole::Constant(_)) {
        0
    } else {
        guard
    }
}
