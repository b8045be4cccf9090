//! Placeholder: being implemented (see the engine-core issue).

use super::cases::{Mode, OpCase};
use crate::shaders::Kernel;

pub fn all_kernels() -> Vec<Kernel> {
    Vec::new()
}

pub fn cases(_mode: Mode) -> Vec<OpCase> {
    Vec::new()
}
