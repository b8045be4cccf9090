//! Kernel correctness: every case of the op-case tables (the engine's `ops::FAMILIES` and the
//! model crate's `kernels::FAMILIES`) against its CPU reference on the GPU adapter (lavapipe in
//! CI). A missing adapter fails these tests.

use huprior3r_engine::ops::cases::{run_family, test_device, OpFamily};

fn family(name: &str) {
    let row: &OpFamily = huprior3r_model::kernels::all_families()
        .find(|f| f.name == name)
        .unwrap_or_else(|| panic!("no op family `{name}`"));
    let (_lock, dev) = test_device();
    println!(
        "adapter: {} ({:?}), tuning {}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    let failures = run_family(&dev, row);
    assert!(
        failures.is_empty(),
        "{} failing case(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// One test per family below; a family added to a table without a test here fails this one.
#[test]
fn every_family_has_a_test() {
    const TESTED: &[&str] = &[
        "matmul",
        "elementwise",
        "layer_norm",
        "softmax",
        "attention",
        "rope",
        "conv2d",
        "patch_embed",
        "resize",
        "layout",
        "model_elementwise",
    ];
    for f in huprior3r_model::kernels::all_families() {
        assert!(
            TESTED.contains(&f.name),
            "family `{}` has no test in tests/ops.rs",
            f.name
        );
    }
}

#[test]
fn matmul() {
    family("matmul");
}

#[test]
fn elementwise() {
    family("elementwise");
}

#[test]
fn layer_norm() {
    family("layer_norm");
}

#[test]
fn softmax() {
    family("softmax");
}

#[test]
fn attention() {
    family("attention");
}

#[test]
fn rope() {
    family("rope");
}

#[test]
fn conv2d() {
    family("conv2d");
}

#[test]
fn patch_embed() {
    family("patch_embed");
}

#[test]
fn resize() {
    family("resize");
}

#[test]
fn layout() {
    family("layout");
}

/// The model-specific kernels (gated fusion, DUSt3R post-processing).
#[test]
fn model_elementwise() {
    family("model_elementwise");
}
