//! Batched pair inference (`Network::pairs_batched`, `reconstruct --batch-size`): a batch of pairs
//! run as one graph gives, bit for bit, what each pair gives alone; bad batches fail naming the
//! pair; a batched reconstruction writes the same bytes as an unbatched one and resumes.

mod common;
use common::{fixture, run_reconstruct as run, scratch, summary_json, test_device, write_frames};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use huprior3r_core::{HostTensor, Rng};
use huprior3r_model::{LoadOptions, Network, PairOutput, PairPriors};

const HW: (usize, usize) = (48, 64);

fn image(rng: &mut Rng, (h, w): (usize, usize)) -> HostTensor {
    rng.tensor(&[h, w, 3], -1.0, 1.0)
}

fn priors(rng: &mut Rng, (h, w): (usize, usize)) -> PairPriors {
    let mut map = || rng.tensor(&[h, w, 3], 0.1, 2.0);
    PairPriors {
        pts_mono: [map(), map()],
        pts_smpl: [map(), map()],
    }
}

fn assert_same(what: &str, a: &PairOutput, b: &PairOutput) {
    for (name, x, y) in [
        ("pts3d", &a.pts3d, &b.pts3d),
        ("conf", &a.conf, &b.conf),
        ("pts3d_in_other_view", &a.pts3d_in_other_view, &b.pts3d_in_other_view),
        ("conf2", &a.conf2, &b.conf2),
    ] {
        assert_eq!(x.shape, y.shape, "{what} {name}: shape");
        let bits = |t: &HostTensor| t.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert!(bits(x) == bits(y), "{what} {name}: batched and single outputs differ");
    }
    assert!(a.intermediates.is_empty() && b.intermediates.is_empty());
}

/// Three pairs batched == each pair alone, for a model without and one with a prior branch;
/// a batch of one is the single-pair executable itself.
#[test]
fn batched_pairs_are_bit_identical_to_single_pairs() {
    let (_g, device) = test_device();
    for (case, with_priors) in [("dust3r_tiny_linear", false), ("huprior3r_tiny_ffm", true)] {
        let model = Network::load(&device, &fixture(case), LoadOptions::default()).unwrap();
        let mut rng = Rng::new(7);
        let pairs: Vec<(HostTensor, HostTensor, Option<PairPriors>)> = (0..3)
            .map(|_| {
                let (a, b) = (image(&mut rng, HW), image(&mut rng, HW));
                (a, b, with_priors.then(|| priors(&mut rng, HW)))
            })
            .collect();
        let refs: Vec<(&HostTensor, &HostTensor, Option<&PairPriors>)> =
            pairs.iter().map(|(a, b, p)| (a, b, p.as_ref())).collect();
        let batched = model.pairs_batched(&refs).unwrap();
        assert_eq!(batched.len(), 3);
        for (k, ((a, b, p), o)) in pairs.iter().zip(&batched).enumerate() {
            let single = model.pair_with_priors(a, b, p.as_ref(), false).unwrap();
            assert_same(&format!("{case} pair {k}"), o, &single);
        }
        // The pairs differ, so a slot mix-up would show.
        assert!(
            batched[0].pts3d.data != batched[1].pts3d.data,
            "{case}: pairs 0 and 1 gave the same points"
        );
        // Batch 1 = today's graph (same cache entry, same names).
        let one = model.pairs_batched(&refs[1..2]).unwrap();
        assert_same(&format!("{case} batch of one"), &one[0], &batched[1]);
        assert!(Arc::ptr_eq(
            &model.batched_executable(HW, HW, 1).unwrap(),
            &model.executable(HW, HW, false).unwrap()
        ));
        // Slot k's tensors are prefixed b{k}.
        let g = model.build_batched(HW, HW, 3).unwrap();
        let (_, _, named) = model.batched_inputs(&refs).unwrap();
        assert!(named.iter().any(|(n, _)| n == "b2.view1.img"), "{named:?}");
        assert_eq!(
            g.nodes().len(),
            3 * model.build_pair(HW, HW, false).unwrap().nodes().len()
        );
    }
}

#[test]
fn bad_batches_name_the_pair() {
    let (_g, device) = test_device();
    let mut rng = Rng::new(9);
    let model = Network::load(&device, &fixture("huprior3r_tiny_ffm"), LoadOptions::default()).unwrap();
    let small = (32, 48);
    let (a, b, c, d) = (
        image(&mut rng, HW),
        image(&mut rng, HW),
        image(&mut rng, small),
        image(&mut rng, small),
    );
    let (p, q) = (priors(&mut rng, HW), priors(&mut rng, small));
    // Mixed shapes in one batch.
    let e = model
        .pairs_batched(&[(&a, &b, Some(&p)), (&c, &d, Some(&q))])
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch pair 1") && e.contains("same shapes"), "{e}");
    // A missing prior in pair 1.
    let e = model
        .pairs_batched(&[(&a, &b, Some(&p)), (&b, &a, None), (&a, &a, Some(&p))])
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch pair 1") && e.contains("priors"), "{e}");
    // A wrongly shaped prior in pair 2 names the pair and the tensor.
    let e = model
        .pairs_batched(&[(&a, &b, Some(&p)), (&b, &a, Some(&p)), (&a, &b, Some(&q))])
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch pair 2") && e.contains("view1.pts_mono"), "{e}");
    // Priors to a model without a prior branch, in pair 0.
    let plain = Network::load(&device, &fixture("dust3r_tiny_linear"), LoadOptions::default()).unwrap();
    let e = plain
        .pairs_batched(&[(&a, &b, Some(&p)), (&a, &b, None)])
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch pair 0") && e.contains("no depth-prior branch"), "{e}");
    let e = plain.pairs_batched(&[]).unwrap_err().to_string();
    assert!(e.contains("at least one pair"), "{e}");
}

/// The files whose bytes must not depend on the batch size.
fn outputs(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut names = vec![
        "poses_tum.txt".to_string(),
        "intrinsics.json".into(),
        "fused.ply".into(),
    ];
    for k in 0..4 {
        names.push(format!("depth_{k:04}.npy"));
        names.push(format!("conf_{k:04}.npy"));
    }
    names
        .into_iter()
        .map(|n| {
            let b = std::fs::read(out.join(&n)).unwrap_or_else(|e| panic!("{n}: {e}"));
            (n, b)
        })
        .collect()
}

#[test]
fn batched_reconstruct_matches_unbatched_and_resumes() {
    let dir = scratch("batch", "rec");
    let fr = dir.join("frames");
    std::fs::create_dir_all(&fr).unwrap();
    write_frames(&fr, 4, (64, 48));
    let one = dir.join("one");
    let r = run(&fr, &one, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(summary_json(&one)["config"]["batch_size"], 1);
    let three = dir.join("three");
    let r = run(&fr, &three, &["--batch-size", "3"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = summary_json(&three);
    assert_eq!(s["config"]["batch_size"], 3);
    assert_eq!(s["pairs"], 12);
    assert_eq!(s["pairs_computed"], 12);
    let want = outputs(&one);
    assert!(outputs(&three) == want, "batch 3 and batch 1 outputs differ");
    // Every cached prediction is the same bytes.
    for e in std::fs::read_dir(one.join("cache")).unwrap() {
        let name = e.unwrap().file_name();
        assert_eq!(
            std::fs::read(one.join("cache").join(&name)).unwrap(),
            std::fs::read(three.join("cache").join(&name)).unwrap(),
            "{name:?}"
        );
    }
    // Resume: drop three predictions (two of them adjacent, so a batch meets cached pairs on
    // both sides), re-run batched: only those are computed, the outputs do not change.
    let mut cache: Vec<PathBuf> = std::fs::read_dir(three.join("cache"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    cache.sort();
    assert_eq!(cache.len(), 12);
    for k in [2, 3, 7] {
        std::fs::remove_file(&cache[k]).unwrap();
    }
    let r = run(&fr, &three, &["--batch-size", "3"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = summary_json(&three);
    assert_eq!(s["pairs_computed"], 3);
    assert_eq!(s["pairs_cached"], 9);
    assert!(outputs(&three) == want, "resumed batched outputs differ");
    // All cached: nothing computed.
    let r = run(&fr, &three, &["--batch-size", "5"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(summary_json(&three)["pairs_cached"], 12);
    assert!(outputs(&three) == want);
    // 0 is refused, naming the flag.
    let r = run(&fr, &dir.join("zero"), &["--batch-size", "0"]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("--batch-size"), "{e}");
}
