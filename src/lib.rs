//! huprior3r: a static-graph GPU inference engine on raw `wgpu` with hand-written WGSL kernels,
//! built to run the HuPrior3R / Align3R / DUSt3R networks.
//!
//! Layers, bottom up: [`device`] (adapter, limits, capability report) → [`graph`] (tensors, op
//! nodes, planner, executor, profiler) → [`ops`] (one module per kernel family: shape checks,
//! params, dispatch sizes, FLOP/byte counts, and the CPU reference of each kernel).
//! Shaders live in `shaders/`, one file per op family; [`shaders`] registers every variant.

pub mod align;
pub mod bench;
pub mod cv_resize;
pub mod decode;
pub mod demo;
pub mod depth_io;
pub mod device;
pub mod error;
pub mod eval;
pub mod graph;
pub mod model;
pub mod npy;
pub mod ops;
pub mod outputs;
pub mod pair;
pub mod pil_resize;
pub mod preprocess;
pub mod prior;
pub mod prior_job;
pub mod reconstruct;
pub mod refine_geom;
pub mod selftest;
pub mod shaders;
pub mod tensor;

pub use device::{Device, DeviceOptions, Tuning};
pub use error::{Error, Result};
pub use graph::{ExecOptions, Executable, Graph, TensorId};
pub use tensor::{DType, HostTensor};
