//! huprior3r-engine: a static-graph GPU inference engine on raw `wgpu` with hand-written WGSL
//! kernels.
//!
//! Layers, bottom up: [`device`] (adapter, limits, capability report) → [`graph`] (tensors, op
//! nodes; then the phases build → plan → compile → run → profile) → [`ops`] (one module per kernel
//! family: shape checks, params, dispatch sizes, FLOP/byte counts and the CPU reference of each
//! kernel). Shaders live in the repository's `shaders/`, one file per op family; [`shaders`]
//! holds the registry of kernel families and validates every variant with naga, without a device.

pub mod device;
pub mod error;
pub mod graph;
pub mod ops;
pub mod shaders;

pub use device::{Device, DeviceOptions, Tuning};
pub use error::{Error, Result};
pub use graph::{ExecOptions, Executable, Graph, TensorId};
pub use huprior3r_core::{cpu, numel, DType, HostTensor, Rng, TensorError};
