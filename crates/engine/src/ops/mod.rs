//! Ops: one module per kernel family. Each op is a struct that knows its shapes (checked by its
//! constructor on [`Graph`](crate::graph::Graph)), its FLOP and byte counts, how its output may be
//! split into row chunks, the kernel launches that compute one chunk, and its CPU reference.
//!
//! Layout conventions: row-major everywhere; token tensors are `[N, C]`; feature maps are
//! channels-last `[H, W, C]` (so a token grid *is* a feature map, with no rearrange); a row of a
//! tensor is its first dimension. Linear weights are `[K, N]` (PyTorch's `[N, K]` transposed once at
//! load), so a matmul reads B contiguously along the output columns.

use std::fmt::Debug;
use std::ops::Range;

use crate::device::Tuning;
use crate::shaders::Kernel;
use huprior3r_core::{DType, HostTensor};

pub mod attention;
pub mod cases;
pub mod conv2d;
pub mod elementwise;
pub mod layer_norm;
pub mod layout;
pub mod matmul;
pub mod patch_embed;
pub mod resize;
pub mod rope;
pub mod softmax;

/// Shape and storage type of a graph tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorMeta {
    pub shape: Vec<usize>,
    pub dtype: DType,
}

impl TensorMeta {
    pub fn f32(shape: &[usize]) -> TensorMeta {
        TensorMeta {
            shape: shape.to_vec(),
            dtype: DType::F32,
        }
    }
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn bytes(&self) -> u64 {
        self.dtype.buffer_bytes(self.numel())
    }
    /// Elements in one row (everything but the first dimension).
    pub fn row_elems(&self) -> usize {
        self.shape.iter().skip(1).product()
    }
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
    pub out_row0: usize,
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
    Input(usize),
    Output,
}

/// One compute dispatch.
#[derive(Clone, Debug)]
pub struct Launch {
    pub kernel: Kernel,
    pub params: Vec<u8>,
    pub bindings: Vec<Bind>,
    pub workgroups: [u32; 3],
}

/// Context an op needs to choose and size its kernels.
#[derive(Clone, Debug)]
pub struct LaunchCtx {
    pub tuning: Tuning,
    /// The device has `Features::SUBGROUP` (the lavapipe matmul needs it; without it the op
    /// falls back to its GPU tuning).
    pub subgroups: bool,
    pub inputs: Vec<TensorMeta>,
    pub output: TensorMeta,
    pub chunk: Chunk,
}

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
    /// The CPU reference: plain Rust, f64 accumulation where it matters. Inputs are the values the
    /// GPU sees (f16 weights already rounded).
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor;
}

/// Uniform parameter block builder: 4-byte scalar fields in declaration order, padded to 16 bytes,
/// matching a WGSL `struct Params` of u32/i32/f32 fields.
#[derive(Default)]
pub struct Params(Vec<u8>);

impl Params {
    pub fn new() -> Params {
        Params(Vec::new())
    }
    pub fn u32(mut self, v: u32) -> Params {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn usize(self, v: usize) -> Params {
        self.u32(u32::try_from(v).expect("param exceeds u32"))
    }
    pub fn i32(mut self, v: i32) -> Params {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32(mut self, v: f32) -> Params {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn bytes(mut self) -> Vec<u8> {
        while !self.0.len().is_multiple_of(16) || self.0.is_empty() {
            self.0.push(0);
        }
        self.0
    }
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

/// Every kernel variant of every op family.
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    v.extend(matmul::all_kernels());
    v.extend(elementwise::all_kernels());
    v.extend(layer_norm::all_kernels());
    v.extend(softmax::all_kernels());
    v.extend(attention::all_kernels());
    v.extend(rope::all_kernels());
    v.extend(conv2d::all_kernels());
    v.extend(patch_embed::all_kernels());
    v.extend(resize::all_kernels());
    v.extend(layout::all_kernels());
    v.sort();
    v.dedup();
    v
}
