//! Row splitting of the conv family: with a forced 8 KiB storage binding limit, 3×3 convs
//! (stride 1 and 2), transposed convs (k = 2 and 4, chunks that start mid-block) and a patch
//! embedding run as several row chunks, each reading a halo window of its input, and still
//! match the CPU reference.

mod common;
use common::{test_device, test_device_options};

use huprior3r_core::{DType, HostTensor, Rng};
use huprior3r_engine::device::{Device, DeviceOptions, Tuning};
use huprior3r_engine::graph::{ExecOptions, Executable, Graph, TensorId};
use huprior3r_engine::ops::cases::{compare, Tol, CASE_GUARD_BYTES};
use huprior3r_engine::ops::conv2d::{conv_transpose_weight_from_torch, conv_weight_from_torch, Conv2dParams};
use huprior3r_engine::ops::patch_embed::patch_embed_weight_from_torch;

const LIMIT: u64 = 8192;

enum Case {
    Conv {
        hwc: [usize; 3],
        cout: usize,
        ksp: [usize; 3],
    },
    ConvT {
        hwc: [usize; 3],
        cout: usize,
        k: usize,
    },
    Patch {
        hw: [usize; 2],
        c: usize,
        patch: usize,
    },
}

fn build(case: &Case, tuning: Tuning, dt: DType) -> (Graph, HostTensor) {
    let mut rng = Rng::new(42);
    let mut g = Graph::new();
    let (input, y): (HostTensor, TensorId);
    match *case {
        Case::Conv {
            hwc,
            cout,
            ksp: [k, s, p],
        } => {
            input = rng.tensor(&hwc, -1.0, 1.0);
            let x = g.input("x", &hwc).unwrap();
            let w = conv_weight_from_torch(&rng.tensor(&[cout, hwc[2], k, k], -0.3, 0.3)).unwrap();
            let w = g.weight("w", &w, dt).unwrap();
            let b = g.weight("b", &rng.tensor(&[cout], -0.5, 0.5), DType::F32).unwrap();
            let prm = Conv2dParams::new(k, s, p).with_tuning(Some(tuning));
            y = g.conv2d("conv", x, w, Some(b), prm).unwrap();
        }
        Case::ConvT { hwc, cout, k } => {
            input = rng.tensor(&hwc, -1.0, 1.0);
            let x = g.input("x", &hwc).unwrap();
            let w = rng.tensor(&[hwc[2], cout, k, k], -0.3, 0.3);
            let w = g
                .weight("w", &conv_transpose_weight_from_torch(&w).unwrap(), dt)
                .unwrap();
            let b = g.weight("b", &rng.tensor(&[cout], -0.5, 0.5), DType::F32).unwrap();
            y = g.conv_transpose2d("convt", x, w, Some(b), k, Some(tuning)).unwrap();
        }
        Case::Patch { hw, c, patch } => {
            input = rng.tensor(&[hw[0], hw[1], 3], -1.0, 1.0);
            let x = g.input("x", &[hw[0], hw[1], 3]).unwrap();
            let w = rng.tensor(&[c, 3, patch, patch], -0.1, 0.1);
            let w = g.weight("w", &patch_embed_weight_from_torch(&w).unwrap(), dt).unwrap();
            let b = g.weight("b", &rng.tensor(&[c], -0.5, 0.5), DType::F32).unwrap();
            y = g.patch_embed_ext("pe", x, w, b, patch, Some(tuning)).unwrap();
        }
    }
    g.output("out", y).unwrap();
    (g, input)
}

fn opts(dev: &Device) -> ExecOptions {
    let a = dev.storage_alignment();
    ExecOptions {
        guard_bytes: CASE_GUARD_BYTES.div_ceil(a) * a,
        ..ExecOptions::default()
    }
}

#[test]
fn split_convs_match_reference() {
    let cases = [
        // 3×3, stride 1: x is 21·9·12·4 = 9072 bytes.
        Case::Conv {
            hwc: [21, 9, 12],
            cout: 10,
            ksp: [3, 1, 1],
        },
        // 3×3, stride 2, odd rows: the halo of a chunk starts on an odd input row.
        Case::Conv {
            hwc: [23, 10, 12],
            cout: 12,
            ksp: [3, 2, 1],
        },
        // ConvT k4: output [20, 28, 11] splits into chunks of 5 rows (not multiples of 4).
        Case::ConvT {
            hwc: [5, 7, 9],
            cout: 11,
            k: 4,
        },
        // ConvT k2: output [18, 10, 13] splits into two chunks of 9 rows.
        Case::ConvT {
            hwc: [9, 5, 6],
            cout: 13,
            k: 2,
        },
        // Cout = 256 (the CPU tuning's wide kernel): output rows of 5 pixels · 1 KiB, chunks of
        // one row, each a partial 16-pixel block; the weight is exactly 8 KiB.
        Case::Conv {
            hwc: [14, 6, 2],
            cout: 256,
            ksp: [2, 1, 0],
        },
        Case::ConvT {
            hwc: [3, 4, 2],
            cout: 256,
            k: 2,
        },
        // Patch embedding (P = 4) of a [44, 20, 3] image (10560 bytes): 55 tokens in two chunks,
        // the second starting mid patch row (token 28 = row 5, column 3).
        Case::Patch {
            hw: [44, 20],
            c: 6,
            patch: 4,
        },
    ];
    let small = Device::new(&DeviceOptions {
        binding_limit: Some(LIMIT),
        ..test_device_options()
    })
    .expect("a GPU adapter (lavapipe) is needed");
    let mut failures = Vec::new();
    for case in &cases {
        for tuning in [Tuning::Lavapipe, Tuning::Gpu] {
            for dt in [DType::F32, DType::F16] {
                let (g, input) = build(case, tuning, dt);
                let ins = [("x", &input)];
                let unsplit = {
                    let (_lock, dev) = test_device();
                    Executable::compile(&dev, &g, &opts(&dev)).unwrap().launch_count()
                };
                let exe = Executable::compile(&small, &g, &opts(&small)).unwrap();
                let got = exe.run(&ins).unwrap();
                let want = g.run_reference(&ins).unwrap();
                let name = format!("{} {} {}", g.nodes()[0].name, tuning.name(), dt.name());
                let r = compare(&name, got.get("out").unwrap(), &want[0].1);
                println!(
                    "{name:<24} launches {} (unsplit {unsplit})  nmse {:.2e}  max_rel {:.2e}",
                    exe.launch_count(),
                    r.nmse,
                    r.max_rel()
                );
                if exe.launch_count() <= unsplit {
                    failures.push(format!(
                        "{name}: {} launches, no more than unsplit {unsplit}",
                        exe.launch_count()
                    ));
                }
                if let Err(e) = r.check(Tol::F32) {
                    failures.push(e);
                }
                if let Err(e) = exe.check_guards() {
                    failures.push(format!("{name}: {e}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
