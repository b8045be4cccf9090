//! The model layer's error type: a config key, a checkpoint tensor (by its full dotted name), a
//! graph input or an engine failure.

use huprior3r_core::TensorError;
use thiserror::Error;

/// Everything loading and running a network can fail with.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// The engine failed (device, graph, kernel).
    #[error(transparent)]
    Engine(#[from] huprior3r_engine::Error),
    /// A model configuration (`what`: the preset, a config file, a checkpoint's args) is unusable.
    #[error("{what}: {msg}")]
    Config {
        /// Which configuration.
        what: String,
        /// What is wrong with it.
        msg: String,
    },
    /// An input (a weight tensor by its dotted key, an image tensor, a prior map) is unusable.
    #[error("input `{name}`: {msg}")]
    Input {
        /// The input's name (for weights: the full dotted checkpoint key).
        name: String,
        /// What is wrong with it.
        msg: String,
    },
    /// Pair `pair` of a batch failed.
    #[error("batch pair {pair}: {source}")]
    Batch {
        /// The pair's index in the batch.
        pair: usize,
        /// Its error.
        source: Box<Error>,
    },
    /// The network's graph is inconsistent (a missing port, an empty batch).
    #[error("graph: {0}")]
    Graph(String),
    /// A file could not be read.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A host tensor was built from inconsistent parts.
    #[error(transparent)]
    Tensor(#[from] TensorError),
}

/// The model layer's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An unusable configuration `what`.
    pub fn config(what: impl Into<String>, msg: impl Into<String>) -> Error {
        Error::Config {
            what: what.into(),
            msg: msg.into(),
        }
    }

    /// An unusable input `name`.
    pub fn input(name: impl Into<String>, msg: impl Into<String>) -> Error {
        Error::Input {
            name: name.into(),
            msg: msg.into(),
        }
    }
}
