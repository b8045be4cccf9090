//! The geometry layer's error type: every failure names the input at fault.

use huprior3r_core::TensorError;
use thiserror::Error;

/// Everything the CPU geometry can fail with.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// An input (a depth map, a point map, a pair list, an option) is unusable.
    #[error("input `{name}`: {msg}")]
    Input {
        /// The input's name.
        name: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A host tensor was built from inconsistent parts.
    #[error(transparent)]
    Tensor(#[from] TensorError),
}

/// The geometry layer's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An unusable value for the input `name`.
    pub fn input(name: impl Into<String>, msg: impl Into<String>) -> Error {
        Error::Input {
            name: name.into(),
            msg: msg.into(),
        }
    }
}
