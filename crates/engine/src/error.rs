//! The engine's error type: every failure names the thing at fault (the op and node, the shader,
//! the input, the device limit).

use std::fmt;

use huprior3r_core::TensorError;

/// Everything the engine can fail with.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// No usable GPU adapter; `detail` says what was looked for.
    NoAdapter {
        /// What was found instead (e.g. the adapters that did not match a requested name).
        detail: String,
    },
    /// The adapter refused the device request.
    DeviceRequest(String),
    /// A shape check in an op constructor failed.
    Shape {
        /// The op family.
        op: &'static str,
        /// The graph node.
        node: String,
        /// What is wrong.
        msg: String,
    },
    /// Something exceeds what the device can do.
    DeviceLimit(String),
    /// A wgpu validation error, out-of-memory or a lost device, caught as a value.
    Gpu {
        /// The phase (upload, dispatch, readback, …).
        during: String,
        /// wgpu's message.
        msg: String,
    },
    /// A WGSL module failed to parse, validate or compile.
    Shader {
        /// `file:entry` of the variant.
        shader: String,
        /// naga's or the driver's message.
        msg: String,
    },
    /// The graph is malformed (duplicate names, foreign tensor ids, no outputs, …).
    Graph(String),
    /// A graph input or option value is invalid.
    Input {
        /// The input's name.
        name: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A kernel wrote outside its tensor: a guard band lost its sentinel (see
    /// [`ExecOptions::guard_bytes`](crate::graph::ExecOptions::guard_bytes)).
    GuardBand(String),
    /// A host tensor was built from inconsistent parts.
    Tensor(TensorError),
}

/// The engine's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// A failed shape check of op `op` at node `node`.
    pub fn shape(op: &'static str, node: &str, msg: impl Into<String>) -> Self {
        Error::Shape {
            op,
            node: node.to_string(),
            msg: msg.into(),
        }
    }

    /// An invalid value for the input or option `name`.
    pub fn input(name: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Input {
            name: name.into(),
            msg: msg.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NoAdapter { detail } => write!(
                f,
                "no GPU adapter found{detail}. On Debian/Ubuntu install the software Vulkan driver with \
                 `apt-get install mesa-vulkan-drivers libvulkan1` (lavapipe), or pick one of the adapters \
                 `huprior3r info` lists with --adapter (HUPRIOR3R_ADAPTER)"
            ),
            Error::DeviceRequest(m) => write!(f, "device request failed: {m}"),
            Error::Shape { op, node, msg } => write!(f, "op `{op}` (node `{node}`): {msg}"),
            Error::DeviceLimit(m) => write!(f, "device limit exceeded: {m}"),
            Error::Gpu { during, msg } => write!(f, "GPU error during {during}: {msg}"),
            Error::Shader { shader, msg } => write!(f, "shader `{shader}`: {msg}"),
            Error::Graph(m) => write!(f, "graph: {m}"),
            Error::Input { name, msg } => write!(f, "input `{name}`: {msg}"),
            Error::GuardBand(m) => write!(f, "kernel wrote out of bounds: {m}"),
            Error::Tensor(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Tensor(e) => Some(e),
            _ => None,
        }
    }
}

impl From<TensorError> for Error {
    fn from(e: TensorError) -> Error {
        Error::Tensor(e)
    }
}
