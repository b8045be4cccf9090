//! Helpers shared by the network tests: fixture paths and the golden files' NCHW images.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use huprior3r::tensor::HostTensor;

/// `tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// A golden image `[1, 3, H, W]` (NCHW) → the engine's `[H, W, 3]`.
pub fn nchw_to_hwc(t: &HostTensor) -> HostTensor {
    let (h, w) = (t.shape[2], t.shape[3]);
    let mut d = vec![0f32; h * w * 3];
    for c in 0..3 {
        for i in 0..h * w {
            d[i * 3 + c] = t.data[c * h * w + i];
        }
    }
    HostTensor::new(&[h, w, 3], d).unwrap()
}
