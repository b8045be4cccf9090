//! Ops: one module per kernel family. Each op is a struct that knows its shapes (checked by its
//! constructor on [`Graph`](crate::graph::Graph)), its FLOP and byte counts, how its output may be
//! split into row chunks, the kernel launches that compute one chunk, and its CPU reference (the
//! contract is [`crate::kernel`]). Each module also declares its shader modules
//! ([`KernelFamily`](crate::kernel::KernelFamily) statics with their params structs) and its op
//! cases.
//!
//! [`FAMILIES`] is the one table that names every op of the engine: adding an op is one module
//! plus one row. The model crate keeps a table of its own for its model-specific kernels.

use crate::kernel::Kernel;
use cases::OpFamily;

pub mod attention;
pub mod cases;
pub mod conv2d;
pub mod elementwise;
pub mod layer_norm;
pub mod layout;
pub mod matmul;
pub mod patch_embed;
pub mod resize;
pub mod rope;
pub mod softmax;

/// The engine's op families: shader modules, pipeline variants and op cases of each.
pub static FAMILIES: &[OpFamily] = &[
    OpFamily {
        name: "matmul",
        shaders: &[&matmul::MATMUL, &matmul::MATMUL_LAVAPIPE, &matmul::MATMUL_TEXTURE],
        variants: matmul::all_kernels,
        cases: matmul::cases,
    },
    OpFamily {
        name: "elementwise",
        shaders: &[&elementwise::ELEMENTWISE],
        variants: elementwise::all_kernels,
        cases: elementwise::cases,
    },
    OpFamily {
        name: "layer_norm",
        shaders: &[&layer_norm::LAYER_NORM, &layer_norm::LAYER_NORM_TEXTURE],
        variants: layer_norm::all_kernels,
        cases: layer_norm::cases,
    },
    OpFamily {
        name: "softmax",
        shaders: &[&softmax::SOFTMAX],
        variants: softmax::all_kernels,
        cases: softmax::cases,
    },
    OpFamily {
        name: "attention",
        shaders: &[&attention::ATTENTION, &attention::ATTENTION_TEXTURE],
        variants: attention::all_kernels,
        cases: attention::cases,
    },
    OpFamily {
        name: "rope",
        shaders: &[&rope::ROPE],
        variants: rope::all_kernels,
        cases: rope::cases,
    },
    OpFamily {
        name: "conv2d",
        shaders: &[&conv2d::CONV2D, &conv2d::CONV_TRANSPOSE2D, &conv2d::CONV2D_TEXTURE],
        variants: conv2d::all_kernels,
        cases: conv2d::cases,
    },
    OpFamily {
        name: "patch_embed",
        shaders: &[],
        variants: patch_embed::all_kernels,
        cases: patch_embed::cases,
    },
    OpFamily {
        name: "resize",
        shaders: &[&resize::RESIZE, &resize::RESIZE_TEXTURE],
        variants: resize::all_kernels,
        cases: resize::cases,
    },
    OpFamily {
        name: "layout",
        shaders: &[&layout::LAYOUT],
        variants: layout::all_kernels,
        cases: layout::cases,
    },
];

/// Every pipeline variant of every engine family, sorted and deduplicated.
pub fn all_kernels() -> Vec<Kernel> {
    let mut v: Vec<Kernel> = FAMILIES.iter().flat_map(|f| (f.variants)()).collect();
    v.sort();
    v.dedup();
    v
}
