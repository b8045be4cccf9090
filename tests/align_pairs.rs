//! Pair-graph rules (docs/pipeline.md §1.1–§1.2) against hand-listed pairs.

use huprior3r_geometry::align::PairGraph;

fn g(s: &str) -> PairGraph {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

fn sym(base: &[(usize, usize)]) -> Vec<(usize, usize)> {
    let mut v = base.to_vec();
    v.extend(base.iter().map(|&(i, j)| (j, i)));
    v
}

#[test]
fn complete() {
    let base = [(1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (3, 2)];
    assert_eq!(g("complete").pairs(4).unwrap(), sym(&base));
}

#[test]
fn swin_cyclic_and_noncyclic() {
    let cyc = [
        (0, 1),
        (0, 2),
        (0, 4),
        (0, 5),
        (1, 2),
        (1, 3),
        (1, 5),
        (2, 3),
        (2, 4),
        (3, 4),
        (3, 5),
        (4, 5),
    ];
    assert_eq!(g("swin-2").pairs(6).unwrap(), sym(&cyc));
    let non = [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4), (3, 5), (4, 5)];
    assert_eq!(g("swin-2-noncyclic").pairs(6).unwrap(), sym(&non));
}

#[test]
fn swinstride_offsets_and_counts() {
    let non = [(0, 1), (0, 3), (1, 2), (1, 4), (2, 3), (2, 5), (3, 4), (4, 5)];
    assert_eq!(g("swinstride-2-noncyclic").pairs(6).unwrap(), sym(&non));
    // 5N − 25 unordered edges (docs/pipeline.md §1.2): TUM 90 frames → 850 directed, Bonn 110 → 1050
    assert_eq!(g("swinstride-5-noncyclic").pairs(90).unwrap().len(), 850);
    assert_eq!(g("swinstride-5-noncyclic").pairs(110).unwrap().len(), 1050);
    assert_eq!(g("swinstride-5-noncyclic").pairs(100).unwrap().len(), 950);
    // swin2stride: offsets 1, 4
    let s2 = [(0, 1), (0, 4), (1, 2), (1, 5), (2, 3), (3, 4), (4, 5)];
    assert_eq!(g("swin2stride-2-noncyclic").pairs(6).unwrap(), sym(&s2));
}

#[test]
fn logwin() {
    let non = [
        (0, 1),
        (0, 2),
        (0, 4),
        (1, 2),
        (1, 3),
        (1, 5),
        (2, 3),
        (2, 4),
        (3, 4),
        (3, 5),
        (4, 5),
    ];
    assert_eq!(g("logwin-3-noncyclic").pairs(6).unwrap(), sym(&non));
    // cyclic: offsets ±1, ±2 mod 7
    let cyc = [
        (0, 1),
        (0, 2),
        (0, 5),
        (0, 6),
        (1, 2),
        (1, 3),
        (1, 6),
        (2, 3),
        (2, 4),
        (3, 4),
        (3, 5),
        (4, 5),
        (4, 6),
        (5, 6),
    ];
    assert_eq!(g("logwin-2").pairs(7).unwrap(), sym(&cyc));
}

#[test]
fn oneref_is_not_symmetrised() {
    assert_eq!(g("oneref").pairs(4).unwrap(), vec![(0, 1), (0, 2), (0, 3)]);
    assert_eq!(g("oneref-2").pairs(4).unwrap(), vec![(2, 0), (2, 1), (2, 3)]);
    assert_eq!(g("oneref-mid").pairs(5).unwrap(), vec![(2, 0), (2, 1), (2, 3), (2, 4)]);
    assert_eq!(g("oneref_mid").pairs(5).unwrap(), vec![(2, 0), (2, 1), (2, 3), (2, 4)]);
    // N == 2 always symmetrises; force_symmetrize too
    assert_eq!(g("oneref").pairs(2).unwrap(), vec![(0, 1), (1, 0)]);
    assert_eq!(
        g("oneref").pairs_with(3, true).unwrap(),
        vec![(0, 1), (0, 2), (1, 0), (2, 0)]
    );
    assert!(g("oneref-7").pairs(4).is_err());
}

#[test]
fn swin1_is_not_symmetrised_and_windows_clamp() {
    assert_eq!(g("swin-1").pairs(4).unwrap(), vec![(0, 1), (0, 3), (1, 2), (2, 3)]);
    assert_eq!(g("swin-1-noncyclic").pairs(4).unwrap(), vec![(0, 1), (1, 2), (2, 3)]);
    assert_eq!(g("swin-10").pairs(30).unwrap().len(), 2 * 300);
    // window clamped to ceil((N−1)/2) = 2 for N = 4, no self-pairs
    assert_eq!(g("swin-3").pairs(4).unwrap(), g("swin-2").pairs(4).unwrap());
    assert!(g("swin-5").pairs(3).unwrap().iter().all(|&(i, j)| i != j));
}

#[test]
fn parsing() {
    assert_eq!(
        g("swin"),
        PairGraph::Swin {
            k: 3,
            stride: 1,
            noncyclic: false
        }
    );
    assert_eq!(
        g("swin-x-noncyclic"),
        PairGraph::Swin {
            k: 3,
            stride: 1,
            noncyclic: true
        }
    );
    assert_eq!(
        g("swinstride-5-noncyclic"),
        PairGraph::Swin {
            k: 5,
            stride: 2,
            noncyclic: true
        }
    );
    assert_eq!(g("logwin-3"), PairGraph::Logwin { k: 3, noncyclic: false });
    for s in [
        "complete",
        "swin-4",
        "swinstride-5-noncyclic",
        "swin2stride-2",
        "logwin-3-noncyclic",
        "oneref-1",
        "oneref-mid",
    ] {
        assert_eq!(g(&g(s).to_string()), g(s), "{s}");
    }
    for bad in ["", "foo", "complete-3", "oneref-x", "swin-0", "oneref-1-2"] {
        assert!(bad.parse::<PairGraph>().is_err(), "{bad:?} should not parse");
    }
    assert!(g("complete").pairs(1).is_err());
}
