//! The compiled graphs of one model, keyed by what they were compiled for. A plain container:
//! the session (`session.rs`) fills and reads it; the network only owns it.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

use huprior3r_engine::graph::{ExecOptions, Executable};

/// Point-guide executables kept (most recently used first): one per crop box and size, and a
/// video's boxes rarely repeat, so the cache is bounded.
pub(crate) const GUIDE_CACHE: usize = 8;

/// The compiled graphs of one model.
#[derive(Default)]
pub(crate) struct Cache {
    /// How every graph of this model is compiled (see `Network::set_exec_options`).
    pub(crate) exec: ExecOptions,
    pub(crate) graphs: Mutex<HashMap<GraphKey, Arc<Executable>>>,
    pub(crate) guides: Mutex<Vec<(GuideKey, Arc<Executable>)>>,
}

/// Locks a cache, ignoring poisoning (entries are inserted whole).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What a pair graph is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct GraphKey {
    pub(crate) shape1: (usize, usize),
    pub(crate) shape2: (usize, usize),
    pub(crate) dump: bool,
    pub(crate) pass: Pass,
    /// Independent pairs in the graph (slot k in [`Scope::Slot`](crate::ports::Scope::Slot)); 1 = the plain pair graph.
    pub(crate) batch: usize,
}

/// Which graph of a pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Pass {
    Global,
    /// The global pass keeping the scene tokens for refinement.
    GlobalScene,
    Refine,
}

/// What a point-guide graph is compiled for: the global map's `(H, W)`, the box, the crop size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct GuideKey {
    pub(crate) pts: (usize, usize),
    pub(crate) box_net: [usize; 4],
    pub(crate) size: (usize, usize),
}
