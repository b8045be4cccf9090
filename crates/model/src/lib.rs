//! huprior3r-model: the DUSt3R-family networks built on the engine — configuration, weight
//! sources (a candle-style builder whose layers know their own checkpoint key path) and the
//! graph builders of the DUSt3R / MonST3R / Align3R / HuPrior3R forward passes.

pub mod config;
pub mod dust3r;
pub mod error;
pub mod weights;

pub use config::{Config, Fusion, HeadType, PriorConfig};
pub use dust3r::{batch_prefix, Network, GlobalPass, LoadOptions, PairOutput, PairPriors, RefineInputs};
pub use error::{Error, Result};
