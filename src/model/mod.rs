//! Networks built on the engine: configuration, weight sources and the DUSt3R-family forward.

pub mod config;
pub mod dust3r;
pub mod weights;

pub use config::{Config, Fusion, HeadType, PriorConfig};
pub use dust3r::{batch_prefix, Dust3r, GlobalPass, LoadOptions, PairOutput, PairPriors, RefineInputs};
