//! huprior3r: monocular video with people in it → per-frame depth maps, camera poses and point
//! clouds, with the HuPrior3R network (Align3R + a SMPL human prior) on a `wgpu` GPU engine.
//!
//! This crate is the top layer: image I/O, the jobs (pair, prior, reconstruct, demo, eval, bench,
//! selftest) and the CLI. The layers below are crates of their own, re-exported here:
//! [`engine`] (device, graphs, WGSL kernels), [`geometry`] (RANSAC prior, refinement geometry,
//! global alignment; no GPU) and [`model`] (configs, weights, the network graph builders), all on
//! [`core`] (host tensors, the RNG, the CPU-feature probe).
//!
//! An embedder opens a [`Device`], loads a [`Network`], and runs either one pair
//! ([`pair_files`], or [`run_pair`] on [`Frame`]s it decoded itself) or a whole reconstruction
//! ([`reconstruct()`], which returns a [`Reconstruction`]):
//!
//! ```
//! # fn main() -> huprior3r::Result<()> {
//! use huprior3r::{Device, DeviceOptions, LoadOptions, Network, PairOptions};
//! let dir = std::path::Path::new("tests/fixtures/dust3r_tiny_linear");
//! let device = Device::new(&DeviceOptions::default())?;
//! let model = Network::load(&device, dir, LoadOptions::default())?;
//! let opts = PairOptions::default().image_size(64);
//! let r = huprior3r::pair_files(&model, &dir.join("imgA.png"), &dir.join("imgB.png"), None, &opts)?;
//! println!("{}", r.summary());
//! # Ok(())
//! # }
//! ```
//!
//! The modules marked hidden are the CLI's and the tests' internals; their items may change.

#![warn(missing_docs)]

pub use huprior3r_core as core;
pub use huprior3r_engine as engine;
pub use huprior3r_geometry as geometry;
pub use huprior3r_model as model;

#[doc(hidden)]
pub mod bench;
mod bench_pair;
#[doc(hidden)]
pub mod decode;
#[doc(hidden)]
pub mod demo;
#[doc(hidden)]
pub mod depth_io;
mod error;
pub mod eval;
pub mod export;
mod frame;
#[doc(hidden)]
pub mod limits;
#[doc(hidden)]
pub mod npy;
#[doc(hidden)]
pub mod out_dir;
#[doc(hidden)]
pub mod outputs;
#[doc(hidden)]
pub mod pair;
#[doc(hidden)]
pub mod pair_cache;
mod pair_options;
mod pair_walk;
mod parallel;
#[doc(hidden)]
pub mod pil_resize;
#[doc(hidden)]
pub mod preprocess;
#[doc(hidden)]
pub mod prior_job;
#[doc(hidden)]
pub mod reconstruct;
mod refine;
#[doc(hidden)]
pub mod selftest;
pub mod synth;
#[doc(hidden)]
pub mod validate;
pub mod window_cache;

pub use error::{Error, Result};
pub use export::{ExportFormat, OutputOptions};
pub use frame::{Frame, PixelMapping};
pub use huprior3r_core::{DType, HostTensor};
pub use huprior3r_engine::{Device, DeviceOptions, Tuning};
pub use huprior3r_model::{LoadOptions, Network, PairOutput};
pub use pair::{pair_files, run_pair, PairOptions, PairResult, PairTimings, RefineMode, View, ViewSummary};
pub use prior_job::{prepare_view, PriorOptions, ViewPrior, ViewPriorFiles, DEFAULT_FOCAL};
pub use reconstruct::{
    reconstruct, reconstruct_with, CloudPoint, FramePriors, ReconstructOptions, ReconstructTimings, Reconstruction,
};
pub use refine::RefinedView;
