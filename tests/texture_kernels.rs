//! The lavapipe texture kernels of attention, LayerNorm and bilinear resize (`attention_texture`,
//! `layer_norm_texture`, `resize_bilinear_texture`) give exactly the bits of the storage-buffer kernels they replace: same
//! arithmetic in the same order, only the loads differ (docs/engine.md §10.2). Their accuracy
//! against the f64 references is in the op-case tables (tests/ops.rs); this file pins the
//! equality, so switching a shape between the two paths never changes a result.

use huprior3r_engine::device::{Device, Tuning};
use huprior3r_engine::graph::{ExecOptions, Executable, Graph};
use huprior3r_engine::ops::cases::test_device;
use huprior3r_engine::{DType, HostTensor, Rng};

/// Runs `g` and checks its one node ran `entry`.
fn run(dev: &Device, g: &Graph, feeds: &[(String, HostTensor)], entry: &str) -> Vec<f32> {
    let exe = Executable::compile(dev, g, &ExecOptions::default()).unwrap();
    assert_eq!(exe.nodes()[0].entry_points, [entry], "{}", exe.nodes()[0].name);
    let ins: Vec<(&str, &HostTensor)> = feeds.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&ins).unwrap().get("out").unwrap().data.clone()
}

fn assert_same_bits(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    assert!(a.iter().all(|x| x.is_finite()), "{what}: non-finite output");
    let diff = a.iter().zip(b).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
    assert_eq!(
        diff,
        0,
        "{what}: texture and storage kernels differ in {diff} of {} outputs",
        a.len()
    );
}

/// Grid positions (y, x) of `n` tokens on a grid `w` wide.
fn positions(n: usize, w: usize) -> HostTensor {
    let data = (0..n).flat_map(|i| [(i / w) as f32, (i % w) as f32]).collect();
    HostTensor::new(&[n, 2], data).unwrap()
}

#[test]
fn attention_texture_kernel_gives_the_storage_kernel_bits() {
    let (_lock, dev) = test_device();
    assert_eq!(
        dev.tuning(),
        Tuning::Lavapipe,
        "these kernels exist on the lavapipe tuning"
    );
    // (tokens, heads, dh, fused qkv with RoPE): the encoder's layout, the FFM's 96-dim heads, a
    // quarter-layout head dim (24), more than one 96-query block.
    for (n, heads, dh, fused) in [
        (130, 2, 64, true),
        (45, 8, 96, false),
        (37, 8, 24, true),
        (100, 4, 16, false),
    ] {
        let c = heads * dh;
        let mut outs = Vec::new();
        for texture in [true, false] {
            let mut g = Graph::new();
            let feeds;
            let y = if fused {
                let qkv = g.input("qkv", &[n, 3 * c]).unwrap();
                let p = g.input("pos", &[n, 2]).unwrap();
                feeds = vec![
                    ("qkv".to_string(), Rng::new(3).tensor(&[n, 3 * c], -2.0, 2.0)),
                    ("pos".to_string(), positions(n, 9)),
                ];
                g.attention_qkv_ext("a", qkv, heads, 0.125, Some((p, 100.0)), None, texture)
            } else {
                let q = g.input("q", &[n, c]).unwrap();
                let k = g.input("k", &[n + 7, c]).unwrap();
                let v = g.input("v", &[n + 7, c]).unwrap();
                feeds = vec![
                    ("q".to_string(), Rng::new(4).tensor(&[n, c], -2.0, 2.0)),
                    ("k".to_string(), Rng::new(5).tensor(&[n + 7, c], -2.0, 2.0)),
                    ("v".to_string(), Rng::new(6).tensor(&[n + 7, c], -1.0, 1.0)),
                ];
                g.attention_ext("a", q, k, v, heads, 0.1, None, None, texture)
            }
            .unwrap();
            g.output("out", y).unwrap();
            let entry = if texture {
                "attention_texture"
            } else {
                "attention_lavapipe"
            };
            outs.push(run(&dev, &g, &feeds, entry));
        }
        assert_same_bits(
            &format!("attention n{n} h{heads} d{dh} fused={fused}"),
            &outs[0],
            &outs[1],
        );
    }
}

#[test]
fn layer_norm_texture_kernel_gives_the_storage_kernel_bits() {
    let (_lock, dev) = test_device();
    assert_eq!(
        dev.tuning(),
        Tuning::Lavapipe,
        "these kernels exist on the lavapipe tuning"
    );
    for (rows, c, mean, dt) in [
        (37, 1024, 0.0, DType::F32),
        (9, 768, 500.0, DType::F32),
        (5, 256, -20.0, DType::F16),
    ] {
        let mut outs = Vec::new();
        for texture in [true, false] {
            let mut rng = Rng::new(21);
            let mut g = Graph::new();
            let x = g.input("x", &[rows, c]).unwrap();
            let w = g.weight("w", &rng.tensor(&[c], 0.5, 1.5), dt).unwrap();
            let b = g.weight("b", &rng.tensor(&[c], -0.5, 0.5), dt).unwrap();
            let y = g.layer_norm_ext("ln", x, w, b, 1e-6, None, texture).unwrap();
            g.output("out", y).unwrap();
            let mut xt = rng.tensor(&[rows, c], -2.0, 2.0);
            xt.data.iter_mut().for_each(|v| *v += mean);
            let entry = if texture {
                "layer_norm_texture"
            } else {
                "layer_norm_lavapipe"
            };
            outs.push(run(&dev, &g, &[("x".to_string(), xt)], entry));
        }
        assert_same_bits(&format!("layer_norm {rows}x{c} {}", dt.name()), &outs[0], &outs[1]);
    }
}

#[test]
fn resize_texture_kernel_gives_the_storage_kernel_bits() {
    use huprior3r_engine::ops::resize::Interp;
    let (_lock, dev) = test_device();
    assert_eq!(
        dev.tuning(),
        Tuning::Lavapipe,
        "these kernels exist on the lavapipe tuning"
    );
    // The DPT's ×2 upsamples (align_corners) and a downsample without align.
    for (inp, out, align) in [([9, 16, 128], (18, 32), true), ([7, 20, 16], (3, 9), false)] {
        let mut outs = Vec::new();
        for texture in [true, false] {
            let mut g = Graph::new();
            let x = g.input("x", &inp).unwrap();
            let interp = Interp::Bilinear { align_corners: align };
            let y = g.resize_ext("rs", x, out, interp, texture).unwrap();
            g.output("out", y).unwrap();
            let xt = Rng::new(8).tensor(&inp, -2.0, 2.0);
            let entry = if texture { "resize_bilinear_texture" } else { "resize" };
            outs.push(run(&dev, &g, &[("x".to_string(), xt)], entry));
        }
        assert_same_bits(&format!("resize {inp:?} -> {out:?}"), &outs[0], &outs[1]);
    }
}
