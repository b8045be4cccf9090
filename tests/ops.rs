//! Kernel correctness: every case of the op-case table (`huprior3r_engine::ops::cases`) against its CPU
//! reference on the GPU adapter (lavapipe in CI). A missing adapter fails these tests.

use huprior3r_engine::ops::cases::{run_family, test_device};

fn family(name: &str) {
    let (_lock, dev) = test_device();
    println!(
        "adapter: {} ({:?}), tuning {}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    let failures = run_family(&dev, name);
    assert!(
        failures.is_empty(),
        "{} failing case(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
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
