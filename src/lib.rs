//! huprior3r: monocular video with people in it → per-frame depth maps, camera poses and point
//! clouds, with the HuPrior3R network (Align3R + a SMPL human prior) on a `wgpu` GPU engine.
//!
//! This crate is the top layer: image I/O, the jobs (pair, prior, reconstruct, demo, eval, bench,
//! selftest) and the CLI. The layers below are crates of their own, re-exported here:
//! [`engine`] (device, graphs, WGSL kernels), [`geometry`] (RANSAC prior, refinement geometry,
//! global alignment; no GPU) and [`model`] (configs, weights, the network graph builders), all on
//! [`core`] (host tensors, the RNG, the CPU-feature probe).

pub use huprior3r_core as core;
pub use huprior3r_engine as engine;
pub use huprior3r_geometry as geometry;
pub use huprior3r_model as model;

pub mod bench;
pub mod decode;
pub mod demo;
pub mod depth_io;
pub mod error;
pub mod eval;
pub mod npy;
pub mod outputs;
pub mod pair;
pub mod pil_resize;
pub mod preprocess;
pub mod prior_job;
pub mod reconstruct;
pub mod selftest;

pub use error::{Error, Result};
pub use huprior3r_core::{DType, HostTensor};
pub use huprior3r_engine::{Device, DeviceOptions, Tuning};
