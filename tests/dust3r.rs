//! The DUSt3R network against the official PyTorch forward (golden data from the official code in
//! `tests/fixtures/dust3r_tiny_linear`) and, where no golden data exists (other sizes, the DPT
//! head, portrait and odd grids), against the same graph run through the ops' CPU references.

mod common;
use common::{nchw_to_hwc, test_device, test_device_options};
use std::path::PathBuf;

use huprior3r::DType;
use huprior3r_core::{HostTensor, Rng};
use huprior3r_engine::ops::cases::{compare, Tol};
use huprior3r_model::weights::{SafetensorsFile, WeightSource};
use huprior3r_model::{Config, HeadType, LoadOptions, Network, PairOutput};

fn fixture() -> PathBuf {
    common::fixture("dust3r_tiny_linear")
}

fn golden_inputs() -> (HostTensor, HostTensor) {
    let f = SafetensorsFile::open(&fixture().join("inputs.safetensors")).unwrap();
    let a = f.get("view1.img", &[1, 3, 48, 64]).unwrap();
    let b = f.get("view2.img", &[1, 3, 48, 64]).unwrap();
    (nchw_to_hwc(&a), nchw_to_hwc(&b))
}

/// Every golden tensor this engine produces, with the engine's name for it.
fn golden_pairs(out: &PairOutput) -> Vec<(String, String, HostTensor)> {
    let mut v = vec![
        ("view1.pts3d".to_string(), "view1.pts3d".to_string(), out.pts3d.clone()),
        ("view1.conf".into(), "view1.conf".into(), out.conf.clone()),
        (
            "view2.pts3d_in_other_view".into(),
            "view2.pts3d_in_other_view".into(),
            out.pts3d_in_other_view.clone(),
        ),
        ("view2.conf".into(), "view2.conf".into(), out.conf2.clone()),
    ];
    for (name, t) in &out.intermediates {
        v.push((name.clone(), name.clone(), t.clone()));
    }
    // The head's input list: enc.out, dec.block0 (raw), dec.out (dec_norm of the last block).
    for view in ["view1", "view2"] {
        for (i, src) in ["enc.out", "dec.block0", "dec.out"].iter().enumerate() {
            let t = out
                .intermediates
                .iter()
                .find(|(n, _)| *n == format!("{view}.{src}"))
                .unwrap()
                .1
                .clone();
            v.push((format!("{view}.head_in.{i}"), format!("{view}.{src}"), t));
        }
    }
    v
}

/// Runs the golden pair with weights stored as `dtype`; returns (golden name, max-abs / max|ref|).
fn golden_errors(dtype: DType) -> Vec<(String, f64)> {
    let (_guard, device) = test_device();
    let model = Network::load(
        &device,
        &fixture(),
        LoadOptions {
            dtype,
            keep_host: false,
        },
    )
    .unwrap();
    let (a, b) = golden_inputs();
    let out = model.pair(&a, &b, true).unwrap();
    let gold = SafetensorsFile::open(&fixture().join("outputs.safetensors")).unwrap();
    let pairs = golden_pairs(&out);
    // 4 outputs + 2 views × (patch_embed, 2 enc blocks, enc.out, dec.embed, 2 dec blocks, dec.out,
    // head.proj, head.raw, 3 head inputs).
    assert_eq!(
        pairs.len(),
        4 + 2 * 13,
        "{:?}",
        pairs.iter().map(|p| &p.0).collect::<Vec<_>>()
    );
    let mut errs = Vec::new();
    for (gname, _, t) in pairs {
        let want = gold.get(&gname, &t.shape).unwrap_or_else(|e| panic!("{gname}: {e}"));
        let r = compare(&gname, &t, &want);
        assert!(r.nonfinite == 0, "{gname}: {} non-finite values", r.nonfinite);
        errs.push((gname, r.max_rel()));
    }
    errs
}

#[test]
fn golden_tiny_linear_f32_matches_the_official_forward() {
    let errs = golden_errors(DType::F32);
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    for (n, e) in &errs {
        println!("f32 weights  {n:32} max|Δ|/max|ref| = {e:.2e}");
    }
    println!("f32 weights: worst {worst:.2e} over {} tensors", errs.len());
    for (n, e) in &errs {
        assert!(*e <= 1e-4, "{n}: max|Δ|/max|ref| = {e:.3e} > 1e-4");
    }
}

#[test]
fn golden_tiny_linear_f16_weights_stay_close() {
    let errs = golden_errors(DType::F16);
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    for (n, e) in &errs {
        println!("f16 weights  {n:32} max|Δ|/max|ref| = {e:.2e}");
    }
    println!("f16 weights: worst {worst:.2e} over {} tensors", errs.len());
    // The golden weights are multiples of 2^-7 and so exact in f16: the f16 path must land at the
    // same f32 noise floor. (f16 rounding of arbitrary weights is tested against the CPU reference
    // with the same rounded weights below.)
    for (n, e) in &errs {
        assert!(*e <= 1e-4, "{n}: max|Δ|/max|ref| = {e:.3e} > 1e-4 with f16 weights");
    }
}

fn tiny(head_type: HeadType) -> Config {
    Config {
        enc_embed_dim: 48,
        enc_depth: 2,
        enc_num_heads: 2,
        dec_embed_dim: 32,
        dec_depth: 4,
        dec_num_heads: 2,
        mlp_ratio: 2,
        patch_size: 16,
        head_type,
        img_size: (64, 64),
        rope_base: 100.0,
        prior: None,
        refine: false,
    }
}

fn image(rng: &mut Rng, h: usize, w: usize) -> HostTensor {
    rng.tensor(&[h, w, 3], -1.0, 1.0)
}

/// GPU pair vs the CPU-reference pair of the same random-weight model.
fn check_against_reference(cfg: Config, s1: (usize, usize), s2: (usize, usize), seed: u64, dtype: DType) {
    let (_guard, device) = test_device();
    let model = Network::random(&device, cfg, seed, LoadOptions { dtype, keep_host: true }).unwrap();
    let mut rng = Rng::new(seed);
    let (a, b) = (image(&mut rng, s1.0, s1.1), image(&mut rng, s2.0, s2.1));
    let got = model.pair(&a, &b, true).unwrap();
    let want = model.pair_reference(&a, &b, None, true).unwrap();
    assert_eq!(got.pts3d.shape, [s1.0, s1.1, 3]);
    assert_eq!(got.pts3d_in_other_view.shape, [s2.0, s2.1, 3]);
    assert_eq!(got.conf2.shape, [s2.0, s2.1]);
    let mut all = vec![
        ("pts3d", &got.pts3d, &want.pts3d),
        ("conf", &got.conf, &want.conf),
        (
            "pts3d_in_other_view",
            &got.pts3d_in_other_view,
            &want.pts3d_in_other_view,
        ),
        ("conf2", &got.conf2, &want.conf2),
    ];
    assert_eq!(got.intermediates.len(), want.intermediates.len());
    for ((n, g), (_, w)) in got.intermediates.iter().zip(&want.intermediates) {
        all.push((n.as_str(), g, w));
    }
    for (n, g, w) in all {
        let r = compare(n, g, w);
        println!("{n:28} max|Δ|/max|ref| = {:.2e}", r.max_rel());
        r.check(Tol::F32).unwrap_or_else(|e| panic!("{n}: {e}"));
    }
    // Conf is 1 + exp(·) ≥ 1 and points are finite: the post-processing ran.
    assert!(got.conf.data.iter().all(|&c| c >= 1.0));
}

#[test]
fn dpt_head_landscape_and_portrait_with_odd_grids_matches_the_cpu_reference() {
    // 80×48 (W×H) gives a 3×5 grid and 48×80 a 5×3 grid: Nq ≠ Nk in cross-attention, odd h and
    // w in the DPT (refinenet4's crop).
    check_against_reference(tiny(HeadType::Dpt), (48, 80), (80, 48), 7, DType::F32);
}

#[test]
fn dpt_head_even_grid_matches_the_cpu_reference() {
    check_against_reference(tiny(HeadType::Dpt), (64, 64), (64, 64), 11, DType::F32);
}

#[test]
fn dpt_head_with_f16_weights_matches_the_cpu_reference_of_the_rounded_weights() {
    check_against_reference(tiny(HeadType::Dpt), (48, 64), (64, 48), 13, DType::F16);
}

#[test]
fn linear_head_other_sizes_match_the_cpu_reference() {
    let mut cfg = tiny(HeadType::Linear);
    cfg.dec_depth = 3;
    check_against_reference(cfg, (32, 80), (64, 48), 3, DType::F32);
}

#[test]
fn the_plan_is_reused_for_pairs_of_the_same_shape() {
    let (_guard, device) = test_device();
    let model = Network::random(&device, tiny(HeadType::Linear), 5, LoadOptions::default()).unwrap();
    let e1 = model.executable((48, 64), (48, 64), false).unwrap();
    let e2 = model.executable((48, 64), (48, 64), false).unwrap();
    assert!(std::sync::Arc::ptr_eq(&e1, &e2));
    let mut rng = Rng::new(1);
    let (a, b) = (image(&mut rng, 48, 64), image(&mut rng, 48, 64));
    let r1 = model.pair(&a, &b, false).unwrap();
    let r2 = model.pair(&a, &b, false).unwrap();
    assert_eq!(r1.pts3d.data, r2.pts3d.data, "same input, same bits");
    let (c, d) = (image(&mut rng, 48, 64), image(&mut rng, 48, 64));
    let r3 = model.pair(&c, &d, false).unwrap();
    assert_ne!(r1.pts3d.data, r3.pts3d.data);
}

#[test]
fn dpt_maps_over_a_small_binding_limit_are_split_and_give_the_same_answer() {
    use huprior3r::{Device, DeviceOptions};
    let cfg = tiny(HeadType::Dpt);
    let (s1, s2) = ((208, 256), (48, 64));
    let mut rng = Rng::new(21);
    let (a, b) = (image(&mut rng, s1.0, s1.1), image(&mut rng, s2.0, s2.1));
    let (guard, device) = test_device();
    let model = Network::random(&device, cfg.clone(), 21, LoadOptions::default()).unwrap();
    let whole = model.pair(&a, &b, false).unwrap();
    let launches = model.executable(s1, s2, false).unwrap().launch_count();
    drop((model, device, guard));
    // 24 MiB: the largest DPT weight (act_postprocess.3.1, 21.2 MB) fits, but view 1's 128-channel
    // full-resolution maps (208·256·128·4 B = 27.3 MB) do not, so the planner must split those
    // ops into row chunks — the situation of the real 512×512 head under lavapipe's 128 MiB.
    let small = Device::new(&DeviceOptions {
        binding_limit: Some(24 << 20),
        ..test_device_options()
    })
    .unwrap();
    let model = Network::random(&small, cfg, 21, LoadOptions::default()).unwrap();
    let split = model.pair(&a, &b, false).unwrap();
    let split_launches = model.executable(s1, s2, false).unwrap().launch_count();
    assert!(
        split_launches > launches,
        "{split_launches} launches split vs {launches} whole"
    );
    for (n, g, w) in [
        ("pts3d", &split.pts3d, &whole.pts3d),
        ("conf", &split.conf, &whole.conf),
        (
            "pts3d_in_other_view",
            &split.pts3d_in_other_view,
            &whole.pts3d_in_other_view,
        ),
    ] {
        compare(n, g, w).check(Tol::F32).unwrap_or_else(|e| panic!("{n}: {e}"));
    }
}

/// The released ViT-L/ViT-B 512 DPT shapes at 512×288 with random weights (slow on lavapipe:
/// minutes; `cargo test --release --test dust3r -- --ignored`). The benchmark `bench-pair
/// --preset dust3r_512_dpt --size 512x288` runs the same forward with timings.
#[test]
#[ignore]
fn vit_large_512_dpt_runs_at_512x288() {
    let (_guard, device) = test_device();
    let model = Network::random(
        &device,
        Config::preset("dust3r_512_dpt").unwrap(),
        1,
        LoadOptions::default(),
    )
    .unwrap();
    let exe = model.executable((288, 512), (288, 512), false).unwrap();
    let limit = device.binding_limit();
    for b in &exe.plan().buffers {
        // Buffers may exceed a binding; every binding window is checked by the planner.
        assert!(b.size <= device.max_buffer_size());
    }
    let mut rng = Rng::new(4);
    let (a, b) = (image(&mut rng, 288, 512), image(&mut rng, 288, 512));
    let out = model.pair(&a, &b, false).unwrap();
    assert_eq!(out.pts3d.shape, [288, 512, 3]);
    assert!(out.pts3d.data.iter().chain(&out.conf.data).all(|x| x.is_finite()));
    assert!(out.conf.data.iter().all(|&c| c >= 1.0));
    println!("binding limit {limit} B, {} launches", exe.launch_count());
}
