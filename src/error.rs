//! The error type of the `huprior3r` crate: the lower layers' errors, plus the I/O, input, file
//! format, output and evaluation errors of files, jobs and the CLI. Every failure names the thing
//! at fault.

use thiserror::Error;

/// Everything that can fail in this crate; each variant names the thing at fault.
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

    /// An input the caller gave is unusable: a file, a flag, an option (`name` says which).
    #[error("input `{name}`: {msg}")]
    Input {
        /// The file, flag or option at fault.
        name: String,
        /// What is wrong with it.
        msg: String,
    },

    /// Reading or writing a file or folder failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file or folder.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },

    /// A file's contents are not in the expected format (a dataset file, a prediction, JSON).
    #[error("{path}: {msg}")]
    Format {
        /// The file (or the member of an archive).
        path: String,
        /// What does not parse.
        msg: String,
    },

    /// An output could not be produced: an encoder failed, a tensor does not fit the file format,
    /// an output name is invalid.
    #[error("{path}: {msg}")]
    Output {
        /// The output file (or folder).
        path: String,
        /// Why it could not be written.
        msg: String,
    },

    /// Command-line flags (or the options they map to) that do not fit together or do not parse.
    #[error("{0}")]
    Usage(String),

    /// An evaluation is undefined for its data (no valid pixel, a degenerate alignment, a dataset
    /// or prediction that is not there).
    #[error("{0}")]
    Eval(String),

    /// A job's own consistency check failed (a benchmark or self-test found wrong results).
    #[error("{job}: {msg}")]
    Check {
        /// The job (`bench-pair`, `selftest`, …).
        job: String,
        /// What did not hold.
        msg: String,
    },
}

/// This crate's `Result`.
pub type Result<T> = std::result::Result<T, Error>;

impl From<huprior3r_core::TensorError> for Error {
    fn from(e: huprior3r_core::TensorError) -> Error {
        Error::Engine(e.into())
    }
}

impl Error {
    /// An [`Error::Input`].
    pub(crate) fn input(name: impl Into<String>, msg: impl Into<String>) -> Error {
        Error::Input {
            name: name.into(),
            msg: msg.into(),
        }
    }

    /// An [`Error::Output`] about the file at `path`.
    pub(crate) fn output(path: &std::path::Path, msg: impl std::fmt::Display) -> Error {
        Error::Output {
            path: path.display().to_string(),
            msg: msg.to_string(),
        }
    }

    /// An [`Error::Io`] about the file at `path`.
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Serialising our own JSON values cannot fail on their contents; if it ever does, the file
/// being produced is named.
pub(crate) fn to_json(path: &str, v: &impl serde::Serialize) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| Error::Output {
        path: path.to_string(),
        msg: e.to_string(),
    })
}
