//! The op contract: what an op tells the graph (shapes, row splits, launches, CPU reference) and
//! what a launch tells the device (a kernel of a WGSL family, its params block, its bindings).
//!
//! This module sits below both the graph and the ops: the graph plans and runs [`Op`]s and
//! [`Launch`]es, the ops implement them, and neither imports the other's internals through here.
//! The Rust side of every WGSL entry point is *declared* ([`EntryPoint`]: params struct, bindings,
//! workgroup size; [`KernelFamily::constants`]: the workgroup constants the Rust side sizes its
//! dispatches by), and `shaders::check_contract` reflects the WGSL with naga to prove that the two
//! sides agree, so nothing here is a hand-kept copy of a shader.
//!
//! Layout conventions: row-major everywhere; token tensors are `[N, C]`; feature maps are
//! channels-last `[H, W, C]` (so a token grid *is* a feature map, with no rearrange); a row of a
//! tensor is its first dimension. Linear weights are `[K, N]` (PyTorch's `[N, K]` transposed once
//! at load), so a matmul reads B contiguously along the output columns.

use std::cmp::Ordering;
use std::fmt::Debug;
use std::hash::{Hash, Hasher};
use std::ops::Range;

use crate::error::{Error, Result};
use huprior3r_core::{DType, HostTensor};

/// Which kernel tuning the hot ops (matmul, attention, conv) use.
///
/// Both tunings are GPU kernels; they differ in what the device is good at. The CPU references of
/// the ops are the `*_ref` functions, not a tuning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Tuning {
    /// Workgroup tiles in shared memory: for real GPUs.
    Gpu,
    /// The no-shared-memory "broadcast" kernels for lavapipe (llvmpipe), where workgroup barriers
    /// are coroutine switches and subgroup operations are SIMD lanes.
    Lavapipe,
}

impl Tuning {
    /// `gpu`, or `lavapipe` (also spelled `cpu`, its old name), case-insensitive.
    pub fn parse(s: &str) -> Result<Tuning> {
        match s.to_ascii_lowercase().as_str() {
            "gpu" => Ok(Tuning::Gpu),
            "lavapipe" | "cpu" => Ok(Tuning::Lavapipe),
            other => Err(Error::input(
                "tuning",
                format!("unknown tuning `{other}` (expected gpu or lavapipe)"),
            )),
        }
    }
    /// The name [`Tuning::parse`] reads back.
    pub fn name(self) -> &'static str {
        match self {
            Tuning::Gpu => "gpu",
            Tuning::Lavapipe => "lavapipe",
        }
    }
}

/// Shape and storage type of a graph tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorMeta {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Storage type (weights may be f16; activations are f32).
    pub dtype: DType,
}

impl TensorMeta {
    /// An f32 tensor of `shape`.
    pub fn f32(shape: &[usize]) -> TensorMeta {
        TensorMeta {
            shape: shape.to_vec(),
            dtype: DType::F32,
        }
    }
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Bytes of its GPU buffer.
    pub fn bytes(&self) -> u64 {
        self.dtype.buffer_bytes(self.numel())
    }
    /// Elements in one row (everything but the first dimension).
    pub fn row_elems(&self) -> usize {
        self.shape.iter().skip(1).product()
    }
    /// Rows: the first dimension (1 for a scalar).
    pub fn rows(&self) -> usize {
        self.shape.first().copied().unwrap_or(1)
    }
}

/// Which rows of an input one chunk of output rows needs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum InputRows {
    /// The whole tensor (weights, attention keys): it must fit one binding.
    Whole,
    /// Rows `range` of the input's first dimension.
    Rows(Range<usize>),
}

/// Where one chunk sits: the global first output row, its row count, and for each binding the
/// element offset (inside the bound window) of the chunk's first row, plus that row's global index.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Chunk {
    /// Global index of the chunk's first output row.
    pub out_row0: usize,
    /// Output rows in the chunk.
    pub out_rows: usize,
    /// Element offset of global row `out_row0` inside the output binding.
    pub out_off: u32,
    /// Per input: (global first row of its window, element offset of that row inside its binding).
    pub inputs: Vec<(usize, u32)>,
}

impl Chunk {
    /// The unsplit case: every tensor bound whole from element 0.
    pub fn whole(out_rows: usize, n_inputs: usize) -> Chunk {
        Chunk {
            out_row0: 0,
            out_rows,
            out_off: 0,
            inputs: vec![(0, 0); n_inputs],
        }
    }
}

/// What a launch binds at binding `i + 1` (binding 0 is always the uniform params).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bind {
    /// The op's input `i`, read only.
    Input(usize),
    /// The op's output, read-write.
    Output,
    /// The op's input `input` read through a 2-D texture of vec4 texels (`textureLoad`):
    /// `height` rows of `width` texels, 4·`width` elements per row, starting `offset` elements
    /// into the input's window. A constant (a weight) must be viewed whole from offset 0; it is
    /// uploaded to its texture once per device (rgba32float, or rgba16float for f16 storage). An
    /// activation is copied into a scratch texture right before the launch (a buffer-to-texture
    /// copy, so `4·width·4` bytes must be a multiple of 256 and the offset a whole texel). Why:
    /// on lavapipe a texel fetch costs about a tenth of a storage-buffer load (docs/engine.md §10).
    Texture {
        /// Which input.
        input: usize,
        /// Element offset of the first texel inside the input's window.
        offset: u32,
        /// Texels per row.
        width: u32,
        /// Rows.
        height: u32,
    },
}

/// What [`Op::tuning_proxy`] returns: the smaller op, its input shapes (in input order) and its
/// output shape.
pub struct TuningProxy {
    /// The op to time.
    pub op: std::sync::Arc<dyn Op>,
    /// Its input shapes.
    pub inputs: Vec<Vec<usize>>,
    /// Its output shape.
    pub output: Vec<usize>,
}

/// One compute dispatch.
#[derive(Clone, Debug)]
pub struct Launch {
    /// The pipeline variant.
    pub kernel: Kernel,
    /// The uniform params block (binding 0): the bytes of the entry point's [`KernelParams`].
    pub params: Vec<u8>,
    /// Bindings 1.. in order.
    pub bindings: Vec<Bind>,
    /// Workgroup counts.
    pub workgroups: [u32; 3],
}

impl Launch {
    /// A launch of `kernel` with `params` as its uniform block. Debug builds check the launch
    /// against the entry point's declaration: the params type, and that every declared storage
    /// binding is bound with the declared access (read-write = the output).
    pub fn new<P: KernelParams>(kernel: Kernel, params: &P, bindings: Vec<Bind>, workgroups: [u32; 3]) -> Launch {
        if cfg!(debug_assertions) {
            let ep = kernel.entry_point();
            assert!(
                ep.params.name == P::LAYOUT.name,
                "{}: launched with {} but declared with {}",
                kernel.label(),
                P::LAYOUT.name,
                ep.params.name
            );
            for b in ep.bindings.iter().filter(|b| b.index > 0) {
                let got = bindings.get(b.index as usize - 1);
                let ok = match (b.access, got) {
                    (Access::ReadWrite, Some(Bind::Output)) => true,
                    (Access::Read, Some(Bind::Input(_))) => true,
                    (Access::Texture, Some(Bind::Texture { .. })) => true,
                    _ => false,
                };
                assert!(
                    ok,
                    "{}: binding {} is declared {:?}, launched as {got:?}",
                    kernel.label(),
                    b.index,
                    b.access
                );
            }
        }
        Launch {
            kernel,
            params: bytemuck::bytes_of(params).to_vec(),
            bindings,
            workgroups,
        }
    }
}

/// Context an op needs to choose and size its kernels.
#[derive(Clone, Debug)]
pub struct LaunchCtx {
    /// The kernel tuning of the device (an op may force another).
    pub tuning: Tuning,
    /// The device has `Features::SUBGROUP` (the lavapipe matmul needs it; without it the op
    /// falls back to its GPU tuning).
    pub subgroups: bool,
    /// The op's inputs.
    pub inputs: Vec<TensorMeta>,
    /// The op's output.
    pub output: TensorMeta,
    /// The rows this launch computes.
    pub chunk: Chunk,
    /// The device's `max_texture_dimension_2d` ([`Bind::Texture`] views must fit it).
    pub max_texture_dim: u32,
    /// Which input of the op is a constant (a weight): only those may be bound as whole-tensor
    /// textures without a per-launch copy.
    pub constant_inputs: Vec<bool>,
    /// The kernel variants chosen by measurement for this device ([`crate::tune`]), by
    /// the op's tuning key; an op with no entry uses its default variant.
    pub variants: std::sync::Arc<crate::choices::Choices>,
}

/// A graph node's operation: shapes are checked by its constructor; this is what planning,
/// compiling, profiling and the reference run ask of it.
pub trait Op: Debug + Send + Sync {
    /// The op family name (`matmul`, `layer_norm`, …), used in errors and profiles.
    fn kind(&self) -> &'static str;
    /// Floating-point operations of one full run (a multiply-add counts 2).
    fn flops(&self, inputs: &[TensorMeta], output: &TensorMeta) -> u64;
    /// Bytes read and written by one full run (each input read once, output written once).
    fn bytes(&self, inputs: &[TensorMeta], output: &TensorMeta) -> u64 {
        inputs.iter().map(|t| t.bytes()).sum::<u64>() + output.bytes()
    }
    /// A view (reshape): the output is the input's storage under another shape; no launches.
    fn is_view(&self) -> bool {
        false
    }
    /// Whether the output may be computed in chunks of rows (see [`Op::input_rows`]).
    fn splittable(&self) -> bool {
        false
    }
    /// The rows of input `i` that output rows `out` read. Only asked when [`Op::splittable`].
    fn input_rows(&self, _input: usize, _out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        InputRows::Whole
    }
    /// The dispatches that compute `ctx.chunk`.
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch>;
    /// Whether this op has kernel variants worth measuring on this device, under which key
    /// ([`crate::tune`]). `ctx` is the whole node's. An op forced to one variant returns `None`.
    fn tunable(&self, _ctx: &LaunchCtx) -> Option<crate::choices::Tunable> {
        None
    }
    /// A copy of this op that always launches variant `name` (one of its
    /// [`Tunable::candidates`](crate::choices::Tunable::candidates)).
    fn with_variant(&self, _name: &str) -> Option<std::sync::Arc<dyn Op>> {
        None
    }
    /// A smaller instance the tuner times the variants on instead of this op: fewer output rows,
    /// the same work per row (so the same ranking, in a fraction of the time). `None`: time the
    /// op itself.
    fn tuning_proxy(&self, _inputs: &[TensorMeta], _output: &TensorMeta) -> Option<TuningProxy> {
        None
    }
    /// The CPU reference: plain Rust, f64 accumulation where it matters. Inputs are the values the
    /// GPU sees (f16 weights already rounded).
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor;
}

/// A `usize` shape or offset as a params field; a value beyond u32 is a planning bug.
pub fn u32_of(v: usize) -> u32 {
    u32::try_from(v).expect("param exceeds u32")
}

/// Spreads `n` workgroups over x (≤ 65535) and y so any count dispatches; kernels rebuild the flat
/// id as `wid.x + wid.y * nwg.x` and skip ids ≥ n.
pub fn grid_1d(n: usize) -> [u32; 3] {
    const MAX: usize = 65535;
    if n <= MAX {
        [n.max(1) as u32, 1, 1]
    } else {
        let y = n.div_ceil(MAX);
        [n.div_ceil(y) as u32, y as u32, 1]
    }
}

/// The scalar type of one params field (WGSL `u32` / `i32` / `f32`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    /// `u32`.
    U32,
    /// `i32`.
    I32,
    /// `f32`.
    F32,
}

/// A Rust scalar that may be a params field.
pub trait ParamScalar {
    /// Its WGSL type.
    const SCALAR: Scalar;
}
impl ParamScalar for u32 {
    const SCALAR: Scalar = Scalar::U32;
}
impl ParamScalar for i32 {
    const SCALAR: Scalar = Scalar::I32;
}
impl ParamScalar for f32 {
    const SCALAR: Scalar = Scalar::F32;
}

/// One field of a params struct as the Rust compiler laid it out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamField {
    /// Field name; the WGSL member must have the same name.
    pub name: &'static str,
    /// Byte offset.
    pub offset: usize,
    /// Scalar type.
    pub ty: Scalar,
}

/// The layout of a params struct: what the contract test compares with the WGSL `Params`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamsLayout {
    /// The Rust type's name (for messages).
    pub name: &'static str,
    /// `size_of` the struct: the uniform block's byte size (a multiple of 16).
    pub size: usize,
    /// Fields in declaration order.
    pub fields: &'static [ParamField],
}

/// A `#[repr(C)]` uniform params block of a kernel; defined with [`kernel_params!`](crate::kernel_params).
pub trait KernelParams: bytemuck::Pod {
    /// The Rust-side layout.
    const LAYOUT: ParamsLayout;
}

/// Defines a kernel's uniform params struct: `#[repr(C)]`, `Pod`, every field `u32`/`i32`/`f32`
/// and public, and its [`KernelParams::LAYOUT`] from `offset_of!`, so the contract test can
/// compare it with the WGSL struct field by field.
#[macro_export]
macro_rules! kernel_params {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident : $t:ty),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, ::bytemuck::Pod, ::bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$fm])* pub $f: $t,)*
        }
        impl $crate::kernel::KernelParams for $name {
            const LAYOUT: $crate::kernel::ParamsLayout = $crate::kernel::ParamsLayout {
                name: stringify!($name),
                size: ::std::mem::size_of::<$name>(),
                fields: &[$($crate::kernel::ParamField {
                    name: stringify!($f),
                    offset: ::std::mem::offset_of!($name, $f),
                    ty: <$t as $crate::kernel::ParamScalar>::SCALAR,
                }),*],
            };
        }
    };
}

/// How a WGSL global is bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// `var<uniform>` (binding 0, the params).
    Uniform,
    /// `var<storage, read>`: an input.
    Read,
    /// `var<storage, read_write>`: the output.
    ReadWrite,
    /// `texture_2d<f32>`: an input read with `textureLoad` ([`Bind::Texture`]).
    Texture,
}

/// One binding an entry point uses (group 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    /// `@binding(index)`.
    pub index: u32,
    /// Its address space and access.
    pub access: Access,
}

impl Binding {
    /// The params block at `@binding(0)`.
    pub const PARAMS: Binding = Binding {
        index: 0,
        access: Access::Uniform,
    };
    /// A read-only storage binding.
    pub const fn read(index: u32) -> Binding {
        Binding {
            index,
            access: Access::Read,
        }
    }
    /// The read-write output binding.
    pub const fn read_write(index: u32) -> Binding {
        Binding {
            index,
            access: Access::ReadWrite,
        }
    }
    /// A `texture_2d<f32>` input.
    pub const fn texture(index: u32) -> Binding {
        Binding {
            index,
            access: Access::Texture,
        }
    }
}

/// The Rust side of one WGSL compute entry point.
#[derive(Clone, Copy, Debug)]
pub struct EntryPoint {
    /// Function name.
    pub name: &'static str,
    /// Its uniform params struct.
    pub params: ParamsLayout,
    /// Every binding it uses (statically, in naga's sense), params included.
    pub bindings: &'static [Binding],
    /// `@workgroup_size`.
    pub workgroup_size: [u32; 3],
}

impl EntryPoint {
    /// Entry point `name` with its params layout, bindings and `@workgroup_size`.
    pub const fn new(
        name: &'static str,
        params: ParamsLayout,
        bindings: &'static [Binding],
        workgroup_size: [u32; 3],
    ) -> EntryPoint {
        EntryPoint {
            name,
            params,
            bindings,
            workgroup_size,
        }
    }
}

/// A WGSL `const` whose value the Rust side relies on (dispatch sizes, tile shapes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WgslConst {
    /// The WGSL name.
    pub name: &'static str,
    /// The value the Rust side uses.
    pub value: u32,
}

/// One WGSL shader module (a file of `shaders/` with its preludes) and its declared entry points:
/// the unit the device compiles. Ops (engine or model) refer to it from their [`Kernel`]s.
#[derive(Debug)]
pub struct KernelFamily {
    /// Module name, e.g. `matmul_lavapipe` (labels, errors, module cache key).
    pub name: &'static str,
    /// The complete WGSL source (preludes prepended, since WGSL has no includes).
    pub source: &'static str,
    /// Entry points the ops launch.
    pub entries: &'static [EntryPoint],
    /// Module constants the Rust side relies on.
    pub constants: &'static [WgslConst],
}

impl KernelFamily {
    /// The declaration of entry point `name`.
    pub fn entry(&self, name: &str) -> Option<&'static EntryPoint> {
        self.entries.iter().find(|e| e.name == name)
    }
    /// The declared value of constant `name`; panics if undeclared (a programming error the
    /// contract test would have caught for a declared one).
    pub const fn constant(&self, name: &str) -> u32 {
        let mut i = 0;
        while i < self.constants.len() {
            if str_eq(self.constants[i].name, name) {
                return self.constants[i].value;
            }
            i += 1;
        }
        panic!("undeclared WGSL constant")
    }
}

const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// A compute pipeline variant: one entry point of one family with its override constants.
#[derive(Clone)]
pub struct Kernel {
    /// The shader module.
    pub family: &'static KernelFamily,
    /// The entry point.
    pub entry: &'static str,
    /// Override constants (bools as 0/1).
    pub constants: Vec<(&'static str, u32)>,
}

impl Kernel {
    /// Entry point `entry` of `family`, no overrides.
    pub fn new(family: &'static KernelFamily, entry: &'static str) -> Kernel {
        Kernel {
            family,
            entry,
            constants: Vec::new(),
        }
    }
    /// With override constant `name` = `value`.
    pub fn with(mut self, name: &'static str, value: u32) -> Kernel {
        self.constants.push((name, value));
        self
    }
    /// The module's WGSL source.
    pub fn source(&self) -> &'static str {
        self.family.source
    }
    /// The entry point's declaration; panics when the family does not declare it.
    pub fn entry_point(&self) -> &'static EntryPoint {
        self.family
            .entry(self.entry)
            .unwrap_or_else(|| panic!("{}: entry point not declared by its family", self.label()))
    }
    /// A short label, e.g. `matmul_lavapipe.matmul_lavapipe[W_F16=1]`.
    pub fn label(&self) -> String {
        let mut s = format!("{}.{}", self.family.name, self.entry);
        if !self.constants.is_empty() {
            let c: Vec<String> = self.constants.iter().map(|(k, v)| format!("{k}={v}")).collect();
            s.push_str(&format!("[{}]", c.join(",")));
        }
        s
    }
    fn key(&self) -> (&'static str, &'static str, &[(&'static str, u32)]) {
        (self.family.name, self.entry, &self.constants)
    }
}

impl Debug for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}
impl PartialEq for Kernel {
    fn eq(&self, o: &Kernel) -> bool {
        self.key() == o.key()
    }
}
impl Eq for Kernel {}
impl Hash for Kernel {
    fn hash<H: Hasher>(&self, h: &mut H) {
        self.key().hash(h)
    }
}
impl PartialOrd for Kernel {
    fn partial_cmp(&self, o: &Kernel) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Kernel {
    fn cmp(&self, o: &Kernel) -> Ordering {
        self.key().cmp(&o.key())
    }
}
