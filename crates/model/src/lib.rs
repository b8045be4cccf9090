//! huprior3r-model: the DUSt3R-family networks built on the engine — configuration, weight
//! sources (a candle-style builder whose layers know their own checkpoint key path) and the
//! graph builders of the DUSt3R / MonST3R / Align3R / HuPrior3R forward passes.
//!
//! Two words recur: the *network priors* ([`PairPriors`]) are the per-view prior maps (mono
//! depth and SMPL point maps) fed to the network; the *prior branch* is the network's layers
//! that read them (`pm_mono`, `pm_smpl`, `ffm`, `dec_blocks_pc`, configured by
//! [`PriorConfig`]).
//!
//! Layout: [`network`] loads the module tree and builds the graphs from the modules
//! `encoder`, `decoder` (with `head` and `dpt`), `prior_branch` and `refine_branch` (built of
//! `block` and `layers`); [`ports`] names their inputs and outputs; `session` compiles, caches
//! and runs them, `feed` assembles their inputs and splits their outputs.

#![warn(missing_docs)]

mod block;
mod cache;
pub mod config;
mod decoder;
mod dpt;
mod encoder;
pub mod error;
mod feed;
mod head;
pub mod kernels;
mod layers;
pub mod network;
pub mod ports;
mod prior_branch;
mod refine_branch;
mod session;
mod stage;
pub mod weights;

pub use config::{Config, Fusion, HeadType, PriorConfig};
pub use error::{Error, Result};
pub use feed::{batch_prefix, GlobalPass, PairOutput, PairPriors, RefineInputs};
pub use network::{open_model, LoadOptions, Network};
pub use ports::{Dump, Port, PortName, Scope};
pub use prior_branch::detect_prior_branch;
