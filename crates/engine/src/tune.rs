//! Kernel variants chosen by measurement: the choices and their cache (`choices.rs`) and the
//! measuring (`graph/tuner.rs`), under one name for users of the library.

pub use crate::choices::{device_key, Choice, Choices, Tunable};
pub use crate::graph::tuner::{ensure, tune_graph};
