//! The errors a host tensor can raise on construction.

use std::fmt;

/// A host tensor was built from inconsistent parts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TensorError {
    /// `data` does not hold `shape.iter().product()` elements.
    ElementCount {
        /// The shape asked for.
        shape: Vec<usize>,
        /// Elements that shape needs.
        expected: usize,
        /// Elements given.
        got: usize,
    },
    /// A dtype name other than `f32` or `f16`.
    UnknownDType(String),
}

impl fmt::Display for TensorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TensorError::ElementCount { shape, expected, got } => {
                write!(f, "tensor of shape {shape:?} needs {expected} elements, got {got}")
            }
            TensorError::UnknownDType(s) => write!(f, "unknown dtype `{s}` (expected f32 or f16)"),
        }
    }
}

impl std::error::Error for TensorError {}
