//! Row splitting of the layer_norm, softmax, resize and layout ops: with a forced 4 KiB storage
//! binding limit the planner runs each op in several chunks (windows of input rows with offsets
//! and row origins in the params), and the result must still match the CPU reference.

mod common;
use common::test_device_options;
use std::sync::{Mutex, MutexGuard, OnceLock};

use huprior3r_core::Rng;
use huprior3r_engine::ops::cases::{compare, Tol};
use huprior3r_engine::{Device, DeviceOptions, ExecOptions, Executable, Graph, HostTensor, Result, TensorId};

const LIMIT: u64 = 4096;

fn split_device() -> (MutexGuard<'static, ()>, Device) {
    static DEV: OnceLock<std::result::Result<Device, String>> = OnceLock::new();
    static LOCK: Mutex<()> = Mutex::new(());
    let guard = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let dev = DEV.get_or_init(|| {
        Device::new(&DeviceOptions {
            binding_limit: Some(LIMIT),
            ..test_device_options()
        })
        .map_err(|e| e.to_string())
    });
    match dev {
        Ok(d) => (guard, d.clone()),
        Err(e) => panic!("{e}"),
    }
}

type Inputs = Vec<(String, HostTensor)>;

fn input(g: &mut Graph, rng: &mut Rng, ins: &mut Inputs, name: &str, shape: &[usize]) -> TensorId {
    let t = rng.tensor(shape, -2.0, 2.0);
    ins.push((name.to_string(), t));
    g.input(name, shape).unwrap()
}

/// Builds a one-op graph, checks it runs in more than `min_launches` chunks under the small
/// binding limit, and compares the result (and the guard bands) with the CPU reference.
fn check(what: &str, min_launches: usize, build: impl Fn(&mut Graph, &mut Rng, &mut Inputs) -> Result<TensorId>) {
    let (_lock, dev) = split_device();
    let mut g = Graph::new();
    let mut rng = Rng::new(7);
    let mut ins = Vec::new();
    let out = build(&mut g, &mut rng, &mut ins).unwrap();
    g.output("out", out).unwrap();
    let align = dev.storage_alignment();
    let opts = ExecOptions {
        guard_bytes: 1024u64.div_ceil(align) * align,
        ..ExecOptions::default()
    };
    let exe = Executable::compile(&dev, &g, &opts).unwrap();
    let launches = exe.launch_count();
    let given: Vec<(&str, &HostTensor)> = ins.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let got = exe.run(&given).unwrap();
    let want = g.run_reference(&given).unwrap();
    let r = compare(what, got.get("out").unwrap(), &want[0].1);
    println!(
        "{what:<50} launches {launches:>3}  nmse {:.2e}  max_rel {:.2e}",
        r.nmse,
        r.max_rel()
    );
    assert!(
        launches > min_launches,
        "{what}: {launches} launches, expected a split run (> {min_launches})"
    );
    exe.check_guards().unwrap();
    r.check(Tol::F32).unwrap();
}

#[test]
fn layer_norm_splits() {
    check("layer_norm [64, 40]", 2, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[64, 40]);
        let w = g.weight("w", &rng.tensor(&[40], 0.5, 1.5), huprior3r_engine::DType::F32)?;
        let b = g.weight("b", &rng.tensor(&[40], -0.5, 0.5), huprior3r_engine::DType::F32)?;
        g.layer_norm("ln", x, w, b, 1e-6)
    });
    // A map: one first-dimension row holds several normalised rows.
    check("layer_norm [9, 7, 24]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[9, 7, 24]);
        let w = g.weight("w", &rng.tensor(&[24], 0.5, 1.5), huprior3r_engine::DType::F16)?;
        let b = g.weight("b", &rng.tensor(&[24], -0.5, 0.5), huprior3r_engine::DType::F16)?;
        g.layer_norm("ln", x, w, b, 1e-6)
    });
}

#[test]
fn softmax_splits() {
    check("softmax [50, 33]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[50, 33]);
        g.softmax("sm", x)
    });
}

#[test]
fn resize_splits() {
    check("bilinear ac [12,10,8] -> [24,20]", 2, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[12, 10, 8]);
        g.upsample2x_bilinear("up", x, true)
    });
    check("bilinear [30,9,4] -> [11,5]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[30, 9, 4]);
        g.resize_bilinear("down", x, (11, 5), false)
    });
    check("bicubic [10,9,5] -> [23,17]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[10, 9, 5]);
        g.resize_bicubic("bc", x, (23, 17))
    });
    check("bicubic [48,8,3] -> [13,11]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[48, 8, 3]);
        g.resize_bicubic("bc", x, (13, 11))
    });
}

#[test]
fn paste2d_splits() {
    // The patch itself exceeds the limit; chunks above and below the box bind one unread row.
    check("paste2d [40,20,4] <- [16,17,4] @ (12,3) + mask", 3, |g, rng, ins| {
        let base = input(g, rng, ins, "base", &[40, 20, 4]);
        let patch = input(g, rng, ins, "patch", &[16, 17, 4]);
        let mask = input(g, rng, ins, "mask", &[16, 17]);
        g.paste2d("paste", base, patch, (12, 3), Some(mask))
    });
    check("paste2d [24,20,4] <- [4,6,4] @ (19,14)", 1, |g, rng, ins| {
        let base = input(g, rng, ins, "base", &[24, 20, 4]);
        let patch = input(g, rng, ins, "patch", &[4, 6, 4]);
        g.paste2d("paste", base, patch, (19, 14), None)
    });
}

#[test]
fn layout_splits() {
    check("pixel_shuffle [30, 64] (6x5, p4) -> [24,20,4]", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[30, 64]);
        g.pixel_shuffle("ps", x, (6, 5), 4)
    });
    check("crop2d [30,12,3] rows 3..27 cols 2..11", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[30, 12, 3]);
        g.crop2d("crop", x, 3..27, 2..11)
    });
    check("concat [40,20] + [40,13]", 1, |g, rng, ins| {
        let a = input(g, rng, ins, "a", &[40, 20]);
        let b = input(g, rng, ins, "b", &[40, 13]);
        g.concat_channels("cat", a, b)
    });
    check("slice [60,21] 4..19", 1, |g, rng, ins| {
        let x = input(g, rng, ins, "x", &[60, 21]);
        g.slice_channels("sl", x, 4..19)
    });
}
