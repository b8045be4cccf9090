//! The one error type of the engine: every failure names the thing at fault.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    /// No usable GPU adapter: the message says how to get lavapipe.
    #[error("no GPU adapter found{detail}. On Debian/Ubuntu install the software Vulkan driver with `apt-get install mesa-vulkan-drivers libvulkan1` (lavapipe), or set HUPRIOR3R_ADAPTER to one of the adapters `huprior3r info` lists")]
    NoAdapter { detail: String },

    #[error("device request failed: {0}")]
    DeviceRequest(String),

    /// A shape check in an op constructor failed.
    #[error("op `{op}` (node `{node}`): {msg}")]
    Shape {
        op: &'static str,
        node: String,
        msg: String,
    },

    /// Something exceeds what the device can do.
    #[error("device limit exceeded: {0}")]
    DeviceLimit(String),

    /// A wgpu validation error, out-of-memory or a lost device, caught as a value.
    #[error("GPU error during {during}: {msg}")]
    Gpu { during: String, msg: String },

    #[error("shader `{shader}`: {msg}")]
    Shader { shader: String, msg: String },

    #[error("graph: {0}")]
    Graph(String),

    #[error("input `{name}`: {msg}")]
    Input { name: String, msg: String },

    #[error("I/O error on {path}: {source}")]
    Io { path: String, source: std::io::Error },

    #[error("{0}")]
    Other(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl From<String> for Error {
    fn from(s: String) -> Error {
        Error::Other(s)
    }
}

impl Error {
    pub fn shape(op: &'static str, node: &str, msg: impl Into<String>) -> Self {
        Error::Shape {
            op,
            node: node.to_string(),
            msg: msg.into(),
        }
    }
}
