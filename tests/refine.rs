//! The human-centric refinement network (docs/model.md §13) against the independent PyTorch
//! reference (tools/reference/refine_ref.py → tests/fixtures/huprior3r_tiny_ffm_refine), the
//! engine's bicubic kernel against PyTorch's values, and the zero-ZeroConv identity.

mod common;
use common::{fixture, nchw_to_hwc, test_device};

use huprior3r_core::HostTensor;
use huprior3r_engine::ops::cases::compare;
use huprior3r_model::weights::{SafetensorsFile, WeightSource};
use huprior3r_model::{LoadOptions, Network, PairOutput, PairPriors, RefineInputs};

fn outputs(prefix: &str, out: &PairOutput, crop: bool) -> Vec<(String, HostTensor)> {
    let sfx = if crop { "_crop" } else { "" };
    let mut v = vec![
        (format!("{prefix}view1.pts3d{sfx}"), out.pts3d.clone()),
        (format!("{prefix}view1.conf{sfx}"), out.conf.clone()),
        (
            format!("{prefix}view2.pts3d_in_other_view{sfx}"),
            out.pts3d_in_other_view.clone(),
        ),
        (format!("{prefix}view2.conf{sfx}"), out.conf2.clone()),
    ];
    v.extend(out.intermediates.iter().cloned());
    v
}

#[test]
fn refinement_matches_the_reference() {
    let dir = fixture("huprior3r_tiny_ffm_refine");
    let (_g, device) = test_device();
    let model = Network::load(&device, &dir, LoadOptions::default()).unwrap();
    assert!(model.has_refine());
    let inp = SafetensorsFile::open(&dir.join("inputs.safetensors")).unwrap();
    let gold = SafetensorsFile::open(&dir.join("outputs.safetensors")).unwrap();
    let t = |n: &str, s: &[usize]| inp.get(n, s).unwrap();
    let img = |p: &str, v: usize| nchw_to_hwc(&t(&format!("{p}view{v}.img"), &[1, 3, 48, 64]));
    let map = |p: &str, v: usize, k: &str| t(&format!("{p}view{v}.pts_{k}"), &[48, 64, 3]);
    let priors = |p: &str| PairPriors {
        pts_mono: [map(p, 1, "mono"), map(p, 2, "mono")],
        pts_smpl: [map(p, 1, "smpl"), map(p, 2, "smpl")],
    };
    let global = model
        .global_pass(&img("", 1), &img("", 2), Some(&priors("")), true)
        .unwrap();
    // The point guide on the engine (crop + PyTorch bicubic) from the engine's global points.
    let boxes: Vec<[usize; 4]> = {
        let bytes = std::fs::read(dir.join("inputs.safetensors")).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        (1..=2)
            .map(|v| {
                let d: Vec<i32> =
                    bytemuck::pod_collect_to_vec(st.tensor(&format!("crop.view{v}.box_net")).unwrap().data());
                [d[0] as usize, d[1] as usize, d[2] as usize, d[3] as usize]
            })
            .collect()
    };
    let guide1 = model.point_guide(&global.out.pts3d, boxes[0], (48, 64)).unwrap();
    let guide2 = model
        .point_guide(&global.out.pts3d_in_other_view, boxes[1], (48, 64))
        .unwrap();
    let mut errs = Vec::new();
    let mut check = |name: &str, got: &HostTensor| {
        if !gold.contains(name) {
            return;
        }
        let want = gold.get(name, &got.shape).unwrap_or_else(|e| panic!("{name}: {e}"));
        let r = compare(name, got, &want);
        assert_eq!(r.nonfinite, 0, "{name}");
        errs.push((name.to_string(), r.max_rel()));
    };
    for (n, x) in outputs("", &global.out, false) {
        check(&n, &x);
    }
    for v in 0..2 {
        for (i, s) in global.scene[v].iter().enumerate() {
            check(&format!("view{}.scene.{i}", v + 1), s);
        }
    }
    check("crop.view1.pts_point", &guide1);
    check("crop.view2.pts_point", &guide2);
    let inputs = RefineInputs {
        img: [img("crop.", 1), img("crop.", 2)],
        priors: priors("crop."),
        pts_point: [guide1, guide2],
    };
    let refined = model.refine_pair(&global, &inputs, true).unwrap();
    for (n, x) in outputs("refine.", &refined, true) {
        check(&n, &x);
    }
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    println!("{} tensors compared, worst max|Δ|/max|ref| = {worst:.2e}", errs.len());
    for (n, e) in &errs {
        println!("  {n:40} {e:.2e}");
    }
    for n in [
        "refine.view1.pts3d_crop",
        "refine.view2.conf_crop",
        "refine.view1.cross.1",
        "refine.view2.points_embed",
        "view2.scene.2",
        "crop.view2.pts_point",
    ] {
        assert!(errs.iter().any(|e| e.0 == n), "{n} not compared");
    }
    for (n, e) in &errs {
        assert!(*e <= 1e-4, "{n}: {e:.3e} > 1e-4");
    }
}

#[test]
fn the_bicubic_kernel_matches_pytorch() {
    let (_g, device) = test_device();
    let f = SafetensorsFile::open(&fixture("bicubic_cases.safetensors")).unwrap();
    let mut k = 0;
    while f.contains(&format!("case{k}.in")) {
        let shape_of = |n: &str| {
            let bytes = std::fs::read(fixture("bicubic_cases.safetensors")).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            st.tensor(n).unwrap().shape().to_vec()
        };
        let (si, so) = (shape_of(&format!("case{k}.in")), shape_of(&format!("case{k}.out")));
        let x = f.get(&format!("case{k}.in"), &si).unwrap();
        let want = f.get(&format!("case{k}.out"), &so).unwrap();
        let mut g = huprior3r_engine::Graph::new();
        let i = g.input("x", &si).unwrap();
        let r = g.resize_bicubic("bicubic", i, (so[0], so[1])).unwrap();
        g.output("y", r).unwrap();
        let exe = huprior3r_engine::Executable::compile(&device, &g, &Default::default()).unwrap();
        let got = exe.run(&[("x", &x)]).unwrap();
        let r = compare("bicubic", got.get("y").unwrap(), &want);
        println!("case{k} {si:?} → {so:?}: max|Δ|/max|ref| = {:.2e}", r.max_rel());
        assert!(r.max_rel() <= 1e-5, "case{k}: {:.3e}", r.max_rel());
        k += 1;
    }
    assert!(k >= 8, "only {k} cases");
}

/// Random weights with some tensors zeroed and the `ref.*` trunk readable under plain names.
struct Src {
    inner: huprior3r_model::weights::RandomWeights,
    zero: fn(&str) -> bool,
    /// Serve `decoder_embed.*`, `dec_blocks*`, `dec_norm.*`, `downstream_head*` from `ref.*`.
    plain_from_ref: bool,
}

impl WeightSource for Src {
    fn get(&self, name: &str, shape: &[usize]) -> huprior3r_model::Result<HostTensor> {
        let refd = [
            "decoder_embed.",
            "dec_blocks.",
            "dec_blocks2.",
            "dec_norm.",
            "downstream_head",
        ];
        let key = if self.plain_from_ref && refd.iter().any(|p| name.starts_with(p)) {
            format!("ref.{name}")
        } else {
            name.to_string()
        };
        let t = self.inner.get(&key, shape)?;
        Ok(if (self.zero)(&key) {
            HostTensor::zeros(&t.shape)
        } else {
            t
        })
    }
    fn contains(&self, name: &str) -> bool {
        self.inner.contains(name)
    }
    fn describe(&self) -> String {
        "test weights".into()
    }
}

#[test]
fn zero_ref_zero_convs_make_the_refined_crop_a_plain_pass_of_ref_bit_for_bit() {
    use huprior3r_core::Rng;
    use huprior3r_model::{Config, Fusion, HeadType, PriorConfig};
    use std::sync::Arc;
    let cfg = Config {
        enc_embed_dim: 64,
        enc_depth: 2,
        enc_num_heads: 4,
        dec_embed_dim: 32,
        dec_depth: 6,
        dec_num_heads: 4,
        mlp_ratio: 2,
        patch_size: 16,
        head_type: HeadType::Dpt,
        img_size: (64, 64),
        rope_base: 100.0,
        prior: Some(PriorConfig {
            fusion: Fusion::Ffm,
            pm_depth: 1,
        }),
        refine: true,
    };
    let (_g, device) = test_device();
    let zero: fn(&str) -> bool = |n| n.starts_with("ref.zero_convs.") || n.starts_with("ref.zero_conv_points.");
    let src = |zero, plain_from_ref| {
        Arc::new(Src {
            inner: huprior3r_model::weights::RandomWeights { seed: 8 },
            zero,
            plain_from_ref,
        })
    };
    let full = Network::from_source(&device, cfg.clone(), src(zero, false), LoadOptions::default()).unwrap();
    let plain_cfg = Config {
        prior: None,
        refine: false,
        ..cfg
    };
    let plain = Network::from_source(&device, plain_cfg, src(|_| false, true), LoadOptions::default()).unwrap();
    let mut r = Rng::new(4);
    let (s1, s2) = ([48, 64, 3], [64, 48, 3]);
    let priors = |r: &mut Rng| PairPriors {
        pts_mono: [r.tensor(&s1, 0.0, 1.0), r.tensor(&s2, 0.0, 1.0)],
        pts_smpl: [r.tensor(&s1, 0.0, 1.0), r.tensor(&s2, 0.0, 1.0)],
    };
    let (a, b, pa) = (r.tensor(&s1, -1.0, 1.0), r.tensor(&s2, -1.0, 1.0), priors(&mut r));
    let global = full.global_pass(&a, &b, Some(&pa), false).unwrap();
    let inputs = RefineInputs {
        img: [r.tensor(&s1, -1.0, 1.0), r.tensor(&s2, -1.0, 1.0)],
        priors: priors(&mut r),
        pts_point: [r.tensor(&s1, -2.0, 2.0), r.tensor(&s2, -2.0, 2.0)],
    };
    let refined = full.refine_pair(&global, &inputs, false).unwrap();
    let want = plain.pair(&inputs.img[0], &inputs.img[1], false).unwrap();
    assert_eq!(refined.pts3d.data, want.pts3d.data);
    assert_eq!(refined.conf.data, want.conf.data);
    assert_eq!(refined.pts3d_in_other_view.data, want.pts3d_in_other_view.data);
    assert_eq!(refined.conf2.data, want.conf2.data);
}
