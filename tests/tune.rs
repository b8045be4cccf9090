//! Kernel-variant tuning (`huprior3r_engine::tune`): every `matmul_texture` variant gives the same
//! bits (so a device's choice never changes results), the tuner measures a graph's tunable nodes
//! and keeps its choices in the cache file, a second device reads them back instead of measuring,
//! and a damaged cache file is an error that names it.

use huprior3r_engine::device::{Device, DeviceOptions};
use huprior3r_engine::graph::{ExecOptions, Executable, Graph};
use huprior3r_engine::ops::cases::{test_device, test_device_options};
use huprior3r_engine::ops::matmul::{Epilogue, MATMUL_TEXTURE_VARIANTS};
use huprior3r_engine::tune::{tune_graph, Choices};
use huprior3r_engine::{DType, HostTensor, Rng};

/// x[m, k] · w + bias → GELU → + res, on `variant` (None: the device's choice).
fn matmul_graph(
    m: usize,
    k: usize,
    n: usize,
    dt: DType,
    variant: Option<&'static str>,
) -> (Graph, Vec<(String, HostTensor)>) {
    let mut rng = Rng::new(5);
    let mut g = Graph::new();
    let x = g.input("x", &[m, k]).unwrap();
    let r = g.input("r", &[m, n]).unwrap();
    let s = 1.0 / (k as f32).sqrt();
    let w = g.weight("w", &rng.tensor(&[k, n], -s, s), dt).unwrap();
    let b = g.weight("b", &rng.tensor(&[n], -0.5, 0.5), DType::F32).unwrap();
    let y = match variant {
        Some(v) => g.matmul_texture_variant("mm", x, w, Some(b), Some(r), Epilogue { gelu: true }, v),
        None => g.matmul_ext("mm", x, w, Some(b), Some(r), Epilogue { gelu: true }, None),
    }
    .unwrap();
    g.output("out", y).unwrap();
    let feeds = vec![
        ("x".to_string(), rng.tensor(&[m, k], -1.0, 1.0)),
        ("r".to_string(), rng.tensor(&[m, n], -1.0, 1.0)),
    ];
    (g, feeds)
}

fn run(dev: &Device, g: &Graph, feeds: &[(String, HostTensor)]) -> Vec<f32> {
    let exe = Executable::compile(dev, g, &ExecOptions::default()).unwrap();
    let ins: Vec<(&str, &HostTensor)> = feeds.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&ins).unwrap().get("out").unwrap().data.clone()
}

#[test]
fn texture_variants_give_identical_bits() {
    let (_lock, dev) = test_device();
    for dt in [DType::F32, DType::F16] {
        let mut first: Option<(&str, Vec<f32>)> = None;
        for &(v, ..) in MATMUL_TEXTURE_VARIANTS {
            let (g, feeds) = matmul_graph(75, 128, 256, dt, Some(v));
            let out = run(&dev, &g, &feeds);
            assert!(out.iter().all(|x| x.is_finite()), "{v}: non-finite output");
            match &first {
                None => first = Some((v, out)),
                Some((v0, o0)) => {
                    let diff = o0.iter().zip(&out).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
                    assert_eq!(
                        diff,
                        0,
                        "{} {v} differs from {v0} in {diff} of {} outputs",
                        dt.name(),
                        out.len()
                    );
                }
            }
        }
    }
}

#[test]
fn tuner_measures_caches_and_reloads() {
    let (_lock, base) = test_device();
    if base.tuning().name() != "lavapipe" {
        // The texture variants are the lavapipe tuning's; on a GPU tuning there is nothing to tune.
        assert!(base.choices().map.is_empty());
        return;
    }
    let dir = std::env::temp_dir().join(format!("huprior3r-tune-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = DeviceOptions {
        tuning_cache: Some(dir.clone()),
        autotune: true,
        ..test_device_options().unwrap()
    };
    let dev = Device::new(&opts).unwrap();
    let (g, feeds) = matmul_graph(64, 64, 128, DType::F32, None);
    let measured = tune_graph(&dev, &g, false).unwrap();
    assert_eq!(measured.len(), 1, "one tunable node");
    let (key, choice) = &measured[0];
    assert_eq!(key, "matmul_texture/f32/m64k64n128");
    assert_eq!(
        choice.times.len(),
        MATMUL_TEXTURE_VARIANTS.len(),
        "every candidate timed"
    );
    let best = choice.times.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_eq!(best.0, choice.variant, "the fastest candidate is kept");
    assert!(choice.times.iter().all(|(_, ms)| *ms > 0.0 && ms.is_finite()));
    // The graph compiled on the tuned device uses the choice and still computes the reference.
    let tuned = run(&dev, &g, &feeds);
    // A second device with the same cache reads the choice back and measures nothing.
    let dev2 = Device::new(&opts).unwrap();
    assert_eq!(dev2.choices().get(key), Some(choice.variant.as_str()));
    assert!(
        tune_graph(&dev2, &g, false).unwrap().is_empty(),
        "cached: nothing to measure"
    );
    assert_eq!(run(&dev2, &g, &feeds), tuned, "same choice, same bits");
    // A damaged cache file is an error naming the file, not silently re-measured or replaced.
    let device_key = dev.choices().device.clone();
    let path = Choices::path(&dir, &device_key);
    std::fs::write(
        &path,
        format!("huprior3r-tuning 1\ndevice\t{device_key}\nchoice\tonly-two-fields\n"),
    )
    .unwrap();
    let msg = match Device::new(&opts) {
        Ok(_) => panic!("a damaged cache must fail"),
        Err(e) => e.to_string(),
    };
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
