//! The error type of the `huprior3r` crate: the lower layers' errors, plus the I/O and input
//! errors of files, jobs and the CLI. Every failure names the thing at fault.

use thiserror::Error;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// The GPU engine failed (no adapter, a device limit, a kernel, a graph).
    #[error(transparent)]
    Engine(#[from] huprior3r_engine::Error),
    /// The CPU geometry rejected an input (a prior map, a pair list, an alignment option).
    #[error(transparent)]
    Geometry(#[from] huprior3r_geometry::Error),
    /// Loading or running a network failed (config, weights, graph ports).
    #[error(transparent)]
    Model(#[from] huprior3r_model::Error),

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

impl From<huprior3r_core::TensorError> for Error {
    fn from(e: huprior3r_core::TensorError) -> Error {
        Error::Engine(e.into())
    }
}
