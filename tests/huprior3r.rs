//! Align3R and HuPrior3R (every fusion variant) against golden files of the independent PyTorch
//! reference in tools/reference/ (written from docs/model.md §10–§14), and the
//! identities of docs/model.md §12 on the engine, bit for bit.

mod common;
use common::{fixture, nchw_to_hwc, test_device};
use std::collections::BTreeSet;
use std::sync::Arc;

use huprior3r::DType;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_engine::ops::cases::compare;
use huprior3r_model::weights::{RandomWeights, SafetensorsFile, WeightSource};
use huprior3r_model::{Config, Fusion, HeadType, LoadOptions, Network, PairOutput, PairPriors, PriorConfig};

fn all_outputs(out: &PairOutput) -> Vec<(String, HostTensor)> {
    let mut v = vec![
        ("view1.pts3d".to_string(), out.pts3d.clone()),
        ("view1.conf".into(), out.conf.clone()),
        ("view2.pts3d_in_other_view".into(), out.pts3d_in_other_view.clone()),
        ("view2.conf".into(), out.conf2.clone()),
    ];
    v.extend(out.intermediates.iter().cloned());
    v
}

/// Runs a golden case; returns (tensor, max|Δ|/max|ref|) for every tensor both sides have, and
/// the golden tensors the engine did not produce.
fn golden_case(case: &str, expect: PriorConfig, dtype: DType) -> (Vec<(String, f64)>, Vec<String>) {
    let dir = fixture(case);
    let (_g, device) = test_device();
    let model = Network::load(
        &device,
        &dir,
        LoadOptions {
            dtype,
            keep_host: false,
        },
    )
    .unwrap();
    assert_eq!(model.prior_config(), Some(expect), "{case}: detected prior branch");
    let inp = SafetensorsFile::open(&dir.join("inputs.safetensors")).unwrap();
    let img = |v: usize| nchw_to_hwc(&inp.get(&format!("view{v}.img"), &[1, 3, 48, 64]).unwrap());
    let map = |v: usize, k: &str| {
        let name = format!("view{v}.pts_{k}");
        if inp.contains(&name) {
            inp.get(&name, &[48, 64, 3]).unwrap()
        } else {
            HostTensor::zeros(&[48, 64, 3])
        }
    };
    let priors = PairPriors {
        pts_mono: [map(1, "mono"), map(2, "mono")],
        pts_smpl: [map(1, "smpl"), map(2, "smpl")],
    };
    let out = model.pair_with_priors(&img(1), &img(2), Some(&priors), true).unwrap();
    let gold = SafetensorsFile::open(&dir.join("outputs.safetensors")).unwrap();
    let mut errs = Vec::new();
    let mut seen = BTreeSet::new();
    for (name, t) in all_outputs(&out) {
        if !gold.contains(&name) {
            continue;
        }
        let want = gold
            .get(&name, &t.shape)
            .unwrap_or_else(|e| panic!("{case} {name}: {e}"));
        let r = compare(&name, &t, &want);
        assert_eq!(r.nonfinite, 0, "{case} {name}: non-finite values");
        errs.push((name.clone(), r.max_rel()));
        seen.insert(name);
    }
    let missing = gold
        .names()
        .into_iter()
        .filter(|n| !seen.contains(n) && !n.ends_with(".pos") && !n.contains("head_in"))
        .collect();
    (errs, missing)
}

fn check_golden(case: &str, fusion: Fusion, pm_depth: usize) {
    let (errs, missing) = golden_case(case, PriorConfig { fusion, pm_depth }, DType::F32);
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    println!(
        "{case}: {} tensors compared, worst max|Δ|/max|ref| = {worst:.2e}",
        errs.len()
    );
    for (n, e) in &errs {
        println!("  {n:30} {e:.2e}");
        assert!(*e <= 1e-4, "{case} {n}: {e:.3e} > 1e-4");
    }
    assert!(
        missing.is_empty(),
        "{case}: golden tensors the engine does not produce: {missing:?}"
    );
    // Every FFM intermediate is among them for the ffm case.
    if fusion == Fusion::Ffm {
        for n in ["view1.ffm.cross", "view2.ffm.gate", "view1.ffm.fused", "view2.pm_smpl"] {
            assert!(errs.iter().any(|e| e.0 == n), "{n} not compared");
        }
    }
}

#[test]
fn align3r_tiny_matches_the_reference() {
    check_golden("align3r_tiny", Fusion::None, 0);
}

#[test]
fn huprior3r_tiny_none_matches_the_reference() {
    check_golden("huprior3r_tiny_none", Fusion::None, 1);
}

#[test]
fn huprior3r_tiny_add_matches_the_reference() {
    check_golden("huprior3r_tiny_add", Fusion::Add, 1);
}

#[test]
fn huprior3r_tiny_ffm_matches_the_reference() {
    check_golden("huprior3r_tiny_ffm", Fusion::Ffm, 1);
}

#[test]
fn huprior3r_tiny_ffm_with_f16_weights_stays_close() {
    let (errs, _) = golden_case(
        "huprior3r_tiny_ffm",
        PriorConfig {
            fusion: Fusion::Ffm,
            pm_depth: 1,
        },
        DType::F16,
    );
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    println!("huprior3r_tiny_ffm, f16 weights: worst max|Δ|/max|ref| = {worst:.2e}");
    // f16 rounds each weight by ≤ 2^-11 relative; over 10 blocks the outputs move by ~1e-3.
    assert!(worst <= 2e-2, "f16 weights: worst {worst:.3e}");
}

/// Random weights with some tensors zeroed.
struct Zeroed {
    inner: RandomWeights,
    zero: fn(&str) -> bool,
}

impl WeightSource for Zeroed {
    fn get(&self, name: &str, shape: &[usize]) -> huprior3r_model::Result<HostTensor> {
        let t = self.inner.get(name, shape)?;
        Ok(if (self.zero)(name) {
            HostTensor::zeros(&t.shape)
        } else {
            t
        })
    }
    fn contains(&self, name: &str) -> bool {
        self.inner.contains(name)
    }
    fn describe(&self) -> String {
        "random weights, some zeroed".into()
    }
}

fn tiny(prior: Option<PriorConfig>) -> Config {
    Config {
        enc_embed_dim: 64,
        enc_depth: 2,
        enc_num_heads: 4,
        dec_embed_dim: 64,
        dec_depth: 6,
        dec_num_heads: 4,
        mlp_ratio: 2,
        patch_size: 16,
        head_type: HeadType::Dpt,
        img_size: (64, 64),
        rope_base: 100.0,
        prior,
        refine: false,
    }
}

fn run(cfg: Config, zero: fn(&str) -> bool, inputs: &(HostTensor, HostTensor, PairPriors)) -> PairOutput {
    let (_g, device) = test_device();
    let has_prior = cfg.prior.is_some();
    let src = Arc::new(Zeroed {
        inner: RandomWeights { seed: 77 },
        zero,
    });
    let m = Network::from_source(&device, cfg, src, LoadOptions::default()).unwrap();
    let pr = has_prior.then_some(&inputs.2);
    m.pair_with_priors(&inputs.0, &inputs.1, pr, false).unwrap()
}

fn inputs() -> (HostTensor, HostTensor, PairPriors) {
    let mut r = Rng::new(5);
    let (s1, s2) = ([48, 64, 3], [64, 48, 3]);
    (
        r.tensor(&s1, -1.0, 1.0),
        r.tensor(&s2, -1.0, 1.0),
        PairPriors {
            pts_mono: [r.tensor(&s1, 0.0, 1.0), r.tensor(&s2, 0.0, 1.0)],
            pts_smpl: [r.tensor(&s1, 0.0, 1.0), r.tensor(&s2, 0.0, 1.0)],
        },
    )
}

fn same_bits(a: &PairOutput, b: &PairOutput, what: &str) {
    assert_eq!(a.pts3d.data, b.pts3d.data, "{what}: view1.pts3d");
    assert_eq!(a.conf.data, b.conf.data, "{what}: view1.conf");
    assert_eq!(
        a.pts3d_in_other_view.data, b.pts3d_in_other_view.data,
        "{what}: view2.pts3d_in_other_view"
    );
    assert_eq!(a.conf2.data, b.conf2.data, "{what}: view2.conf");
}

#[test]
fn zero_ffm_output_projections_make_ffm_equal_none_bit_for_bit() {
    let inp = inputs();
    for pm_depth in [0, 1] {
        let ffm = Some(PriorConfig {
            fusion: Fusion::Ffm,
            pm_depth,
        });
        let none = Some(PriorConfig {
            fusion: Fusion::None,
            pm_depth,
        });
        let zero_proj: fn(&str) -> bool = |n| n.starts_with("ffm1.proj.") || n.starts_with("ffm2.proj.");
        let a = run(tiny(ffm), zero_proj, &inp);
        let b = run(tiny(none), |_| false, &inp);
        same_bits(&a, &b, &format!("ffm (proj = 0) vs none, pm_depth {pm_depth}"));
        // …and the FFM does change the result when its projections are not zero.
        let c = run(tiny(ffm), |_| false, &inp);
        assert_ne!(c.pts3d.data, b.pts3d.data);
    }
}

#[test]
fn zero_zero_convs_make_every_variant_equal_dust3r_bit_for_bit() {
    let inp = inputs();
    let plain = run(tiny(None), |_| false, &inp);
    let zero_zc: fn(&str) -> bool = |n| n.starts_with("zero_convs.") || n.starts_with("zero_convs_smpl.");
    for fusion in [Fusion::None, Fusion::Add, Fusion::Ffm] {
        let cfg = tiny(Some(PriorConfig { fusion, pm_depth: 1 }));
        same_bits(
            &run(cfg, zero_zc, &inp),
            &plain,
            &format!("{} with zero ZeroConvs vs DUSt3R", fusion.name()),
        );
    }
}

#[test]
fn a_prior_model_without_priors_and_mismatched_priors_are_errors() {
    let (_g, device) = test_device();
    let m = Network::load(&device, &fixture("huprior3r_tiny_ffm"), LoadOptions::default()).unwrap();
    let mut r = Rng::new(1);
    let img = r.tensor(&[48, 64, 3], -1.0, 1.0);
    let e = m.pair(&img, &img, false).unwrap_err().to_string();
    assert!(e.contains("needs its priors") && e.contains("SMPL"), "{e}");
    let bad = PairPriors {
        pts_mono: [HostTensor::zeros(&[48, 64, 3]), HostTensor::zeros(&[48, 64, 3])],
        pts_smpl: [HostTensor::zeros(&[48, 64, 3]), HostTensor::zeros(&[32, 64, 3])],
    };
    let e = m
        .pair_with_priors(&img, &img, Some(&bad), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("view2.pts_smpl") && e.contains("[32, 64, 3]"), "{e}");
    drop((m, _g));
    // A DUSt3R model given priors says so.
    let (_g, device) = test_device();
    let d = Network::load(&device, &fixture("dust3r_tiny_linear"), LoadOptions::default()).unwrap();
    let e = d
        .pair_with_priors(&img, &img, Some(&bad), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no depth-prior branch"), "{e}");
}
