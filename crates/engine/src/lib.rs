//! huprior3r-engine: a static-graph GPU inference engine on raw `wgpu` with hand-written WGSL
//! kernels.
//!
//! # Layers
//!
//! Bottom up: [`device`] (adapter choice, limits, the pipeline cache, wgpu errors as values) →
//! [`kernel`] (the op contract: tensor metas, launches, kernel variants) → [`graph`] (tensors and
//! op nodes, and the phases below) → [`ops`] (one module per kernel family: shape checks, params,
//! dispatch sizes, FLOP/byte counts and the CPU reference of each kernel). Shaders live in the
//! repository's `shaders/`, one file per op family; [`shaders`] holds the registry of kernel
//! families and validates every variant with naga, without a device.
//!
//! # Phases
//!
//! A graph is built once per (model, input shape) and replayed for every input of that shape:
//!
//! 1. **build** ([`Graph`]): inputs, constants and op nodes; each op constructor checks shapes.
//!    No GPU work. [`Graph::run_reference`] runs the same graph with the ops' CPU references.
//! 2. **plan** ([`graph::Plan`]): execution order, liveness, buffer assignment (intermediates
//!    share pool buffers when their lifetimes do not overlap), and the splitting of ops whose
//!    tensors exceed the storage binding limit into row chunks. Device-free but for its limits.
//! 3. **compile** ([`Executable::compile`]): buffers allocated and constants uploaded, every
//!    launch's params packed into one uniform buffer, pipelines from the device's cache, every
//!    bind group created once: a flat list of compiled dispatches.
//! 4. **run** ([`Executable::run`]): write the inputs, record the dispatches into a few compute
//!    passes, submit them in chunks, read the outputs back. Nothing is looked up here.
//! 5. **profile** ([`Executable::profile`]): one run timed per node (GPU timestamps where the
//!    adapter has them), printed as tables or a Chrome trace.
//!
//! # Example
//!
//! A linear layer, GELU and layer norm on the GPU, checked against the CPU reference:
//!
//! ```
//! use huprior3r_engine::{DType, Device, DeviceOptions, ExecOptions, Executable, Graph, Rng};
//!
//! let mut rng = Rng::new(1);
//! let mut g = Graph::new();
//! let x = g.input("x", &[8, 16])?;
//! let w = g.weight("fc.w", &rng.tensor(&[16, 32], -0.25, 0.25), DType::F32)?;
//! let b = g.weight("fc.b", &rng.tensor(&[32], -0.1, 0.1), DType::F32)?;
//! let (gamma, beta) = (rng.tensor(&[32], 0.5, 1.5), rng.tensor(&[32], -0.1, 0.1));
//! let h = g.linear("fc", x, w, Some(b))?;
//! let h = g.gelu("act", h)?;
//! let (gamma, beta) = (g.weight("ln.w", &gamma, DType::F32)?, g.weight("ln.b", &beta, DType::F32)?);
//! let y = g.layer_norm("ln", h, gamma, beta, 1e-5)?;
//! g.output("y", y)?;
//!
//! let device = Device::new(&DeviceOptions::default())?;
//! let exe = Executable::compile(&device, &g, &ExecOptions::default())?;
//! let input = rng.tensor(&[8, 16], -1.0, 1.0);
//! let got = exe.run(&[("x", &input)])?;
//! let want = g.run_reference(&[("x", &input)])?;
//! let err = got.get("y")?.data.iter().zip(&want[0].1.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
//! assert!(err < 1e-3, "max error {err}");
//! # Ok::<(), huprior3r_engine::Error>(())
//! ```

#![warn(missing_docs)]

pub mod choices;
pub mod device;
pub mod error;
pub mod graph;
pub mod kernel;
pub mod ops;
pub mod roofline;
pub mod shaders;
pub mod tune;

pub use device::{Device, DeviceOptions, Tuning};
pub use error::{Error, Result};
pub use graph::{ExecOptions, Executable, Graph, TensorId};
pub use huprior3r_core::{cpu, numel, DType, HostTensor, Rng, TensorError};
