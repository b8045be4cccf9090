//! Model-specific kernels: the ops only the DUSt3R-family networks use, registered through this
//! crate's own family table ([`FAMILIES`]) rather than the engine's. Today that is HuPrior3R's
//! gated fusion `a + sigmoid(g) ⊙ b` and DUSt3R's output post-processing, both in
//! `shaders/model_elementwise.wgsl`; their graph builders are the [`ModelKernels`] extension
//! trait on the engine's [`Graph`].
//!
//! The engine compiles any [`KernelFamily`](huprior3r_engine::kernel::KernelFamily), so nothing here is known to the engine; the op-case
//! tests and `huprior3r bench-ops` iterate [`all_families`] (engine + model).

use huprior3r_engine::graph::{Graph, TensorId};
use huprior3r_engine::ops::cases::OpFamily;
use huprior3r_engine::Result;

mod elementwise;

pub use elementwise::{dust3r_post_ref, gated_fusion_ref, ModelElementwise, ModelElementwiseParams, MODEL_ELEMENTWISE};

/// The model crate's op families (shader modules, variants and op cases of each).
pub static FAMILIES: &[OpFamily] = &[OpFamily {
    name: "model_elementwise",
    shaders: &[&MODEL_ELEMENTWISE],
    variants: elementwise::all_kernels,
    cases: elementwise::cases,
}];

/// Every op family a network may use: the engine's table, then this crate's.
pub fn all_families() -> impl Iterator<Item = &'static OpFamily> {
    huprior3r_engine::ops::FAMILIES.iter().chain(FAMILIES.iter())
}

/// Graph builders of the model-specific kernels (`use huprior3r_model::kernels::ModelKernels`).
pub trait ModelKernels {
    /// Gated fusion `a + sigmoid(g) ⊙ b` (HuPrior3R FFM: F_fused = F_mono + G ⊙ F_cross); all
    /// three f32 and of one shape.
    fn gated_fusion(&mut self, name: &str, a: TensorId, g: TensorId, b: TensorId) -> Result<TensorId>;
    /// DUSt3R output post-processing of a `[..., 4]` head output (x, y, z, conf): points scaled
    /// to `expm1(‖v‖)` ("exp" depth mode), confidence `1 + exp(c)`.
    fn dust3r_post(&mut self, name: &str, x: TensorId) -> Result<TensorId>;
}

impl ModelKernels for Graph {
    fn gated_fusion(&mut self, name: &str, a: TensorId, g: TensorId, b: TensorId) -> Result<TensorId> {
        elementwise::gated_fusion(self, name, a, g, b)
    }
    fn dust3r_post(&mut self, name: &str, x: TensorId) -> Result<TensorId> {
        elementwise::dust3r_post(self, name, x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use huprior3r_engine::kernel::KernelFamily;
    use huprior3r_engine::shaders::{check_modules, unused_shader_files};

    fn modules() -> Vec<&'static KernelFamily> {
        all_families().flat_map(|f| f.shaders.iter().copied()).collect()
    }

    /// The contract and naga checks over the model's modules (the engine's own test covers its).
    #[test]
    fn model_modules_match_their_rust_declarations_and_validate() {
        let mods: Vec<&'static KernelFamily> = FAMILIES.iter().flat_map(|f| f.shaders.iter().copied()).collect();
        let variants: Vec<_> = FAMILIES.iter().flat_map(|f| (f.variants)()).collect();
        let cov = check_modules(&mods, &variants).unwrap_or_else(|e| panic!("{}", e.join("\n")));
        println!("model contract coverage: {cov:?}, {} variants", variants.len());
        assert_eq!(
            (cov.modules, cov.entry_points, cov.params_structs),
            (1, 2, 2),
            "{cov:?}"
        );
    }

    /// Every `.wgsl` file of `shaders/` is part of some engine or model module (an unregistered
    /// file would go untested), and family names are unique across both tables.
    #[test]
    fn every_shader_file_is_registered_and_names_are_unique() {
        assert_eq!(unused_shader_files(&modules()), Vec::<String>::new());
        let mut names: Vec<&str> = all_families().map(|f| f.name).collect();
        let n = names.len();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), n, "a family name is in both tables");
        let mut mods: Vec<&str> = modules().iter().map(|m| m.name).collect();
        let n = mods.len();
        mods.sort();
        mods.dedup();
        assert_eq!(mods.len(), n, "a shader module name is used twice");
    }
}
