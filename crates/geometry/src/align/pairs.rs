//! Pair graphs (docs/pipeline.md §1.1–§1.2): which directed image pairs the network sees.
//!
//! Strings follow DUSt3R/MonST3R `make_pairs`: `complete`, `swin-K[-noncyclic]`,
//! `swinstride-K[-noncyclic]` (offsets 1,3,…,2K−1), `swin2stride-K[-noncyclic]` (offsets
//! 1,4,…,3K−2), `logwin-K[-noncyclic]` (offsets ±2^0..±2^(K−1)), `oneref[-R]`, `oneref-mid` /
//! `oneref_mid` (R = N/2). A window that does not parse defaults to 3, as upstream.
//!
//! Order (deterministic; upstream iterates a Python set): the unordered base edges, then — if
//! symmetrised — the same list reversed edge by edge appended, so pair `k` and `k + n_base` are the
//! two directions of one edge. `complete` lists (i, j) with i > j as DUSt3R (for i, for j < i);
//! `swin*`/`logwin` list (min, max) sorted; `oneref*` lists (R, j) for j ≠ R in j order.
//!
//! Symmetrisation (MonST3R): on, except for `oneref*` and a `swin-1` window, unless N == 2 or
//! `force_symmetrize`. Deviations, each deliberate: self-pairs (i, i) are never produced
//! (upstream's cyclic wrap can create them, MonST3R's `oneref` adds (R, R)); `swin-1` means window
//! exactly 1 (upstream's `startswith('swin-1')` also matches `swin-10`); the swin window is clamped
//! to `max(1, ceil((N−1)/2))` as MonST3R's pose_eval/demo do before calling `make_pairs`.

use crate::error::{Error, Result};

/// Which directed image pairs the network runs on (DUSt3R/MonST3R `make_pairs` scene graphs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairGraph {
    /// All unordered pairs.
    Complete,
    /// Sliding window with offsets `1, 1+stride, …` (`k` offsets); stride 1 = `swin`,
    /// 2 = `swinstride`, 3 = `swin2stride`.
    Swin {
        /// Number of offsets.
        k: usize,
        /// Step between offsets after the first.
        stride: usize,
        /// No wrap-around past the last frame.
        noncyclic: bool,
    },
    /// Offsets ±2^0 .. ±2^(k−1).
    Logwin {
        /// Number of powers of two.
        k: usize,
        /// No wrap-around past the last frame.
        noncyclic: bool,
    },
    /// (r, j) for every j ≠ r.
    OneRef {
        /// The reference frame.
        r: usize,
    },
    /// (N/2, j) for every j ≠ N/2.
    OneRefMid,
}

impl std::str::FromStr for PairGraph {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        PairGraph::parse(s)
    }
}

fn window(parts: &[&str]) -> usize {
    parts.get(1).and_then(|p| p.parse::<usize>().ok()).unwrap_or(3)
}

impl PairGraph {
    /// Parses a scene-graph string (see the module doc).
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::Input {
            name: "scene graph".into(),
            msg: format!(
                "unknown pair graph `{s}` (expected complete, swin-K, swinstride-K, swin2stride-K, logwin-K \
                 [each optionally -noncyclic], oneref[-R], oneref-mid)"
            ),
        };
        let t = s.trim();
        let parts: Vec<&str> = t.split('-').collect();
        let noncyclic = t.ends_with("noncyclic");
        let head = parts[0];
        Ok(match head {
            "complete" if parts.len() == 1 => PairGraph::Complete,
            "swin" | "swinstride" | "swin2stride" => {
                let stride = match head {
                    "swin" => 1,
                    "swinstride" => 2,
                    _ => 3,
                };
                let k = window(&parts);
                if k == 0 {
                    return Err(bad());
                }
                PairGraph::Swin { k, stride, noncyclic }
            }
            "logwin" => {
                let k = window(&parts);
                if k == 0 {
                    return Err(bad());
                }
                PairGraph::Logwin { k, noncyclic }
            }
            "oneref_mid" if parts.len() == 1 => PairGraph::OneRefMid,
            "oneref" => match parts.get(1) {
                None => PairGraph::OneRef { r: 0 },
                Some(&"mid") if parts.len() == 2 => PairGraph::OneRefMid,
                Some(p) if parts.len() == 2 => PairGraph::OneRef {
                    r: p.parse().map_err(|_| bad())?,
                },
                _ => return Err(bad()),
            },
            _ => return Err(bad()),
        })
    }

    /// Whether `pairs` appends the reversed edges (MonST3R's rule, `force` = `force_symmetrize`).
    pub fn symmetrized(&self, n_frames: usize, force: bool) -> bool {
        let skip = match self {
            PairGraph::OneRef { .. } | PairGraph::OneRefMid => true,
            PairGraph::Swin { stride: 1, .. } => self.clamped(n_frames) == 1,
            _ => false,
        };
        !skip || n_frames == 2 || force
    }

    fn clamped(&self, n: usize) -> usize {
        match *self {
            PairGraph::Swin { k, .. } => k.min((n.saturating_sub(1)).div_ceil(2).max(1)),
            PairGraph::Logwin { k, .. } => k,
            _ => 0,
        }
    }

    /// The unordered base edges, before symmetrisation.
    pub fn base_edges(&self, n: usize) -> Result<Vec<(usize, usize)>> {
        if n < 2 {
            return Err(Error::Input {
                name: "frames".into(),
                msg: format!("a pair graph needs at least 2 frames, got {n}"),
            });
        }
        let mut set = std::collections::BTreeSet::new();
        let mut add = |a: usize, b: usize| {
            if a != b {
                set.insert((a.min(b), a.max(b)));
            }
        };
        match *self {
            PairGraph::Complete => {
                let mut v = Vec::new();
                for i in 0..n {
                    for j in 0..i {
                        v.push((i, j));
                    }
                }
                return Ok(v);
            }
            PairGraph::Swin { stride, noncyclic, .. } => {
                let k = self.clamped(n);
                for i in 0..n {
                    for off in (1..=stride * k).step_by(stride) {
                        let j = i + off;
                        let j = if noncyclic { j } else { j % n };
                        if j < n {
                            add(i, j);
                        }
                    }
                }
            }
            PairGraph::Logwin { k, noncyclic } => {
                for i in 0..n as i64 {
                    for e in 0..k.min(62) {
                        let off = 1i64 << e;
                        for j in [i - off, i + off] {
                            let j = if noncyclic { j } else { j.rem_euclid(n as i64) };
                            if j >= 0 && j < n as i64 {
                                add(i as usize, j as usize);
                            }
                        }
                    }
                }
            }
            PairGraph::OneRef { .. } | PairGraph::OneRefMid => {
                let r = match *self {
                    PairGraph::OneRef { r } => r,
                    _ => n / 2,
                };
                if r >= n {
                    return Err(Error::Input {
                        name: "scene graph".into(),
                        msg: format!("oneref reference {r} is not a frame index (have {n} frames)"),
                    });
                }
                return Ok((0..n).filter(|&j| j != r).map(|j| (r, j)).collect());
            }
        }
        Ok(set.into_iter().collect())
    }

    /// The directed pairs (i, j) to run, in a fixed order (module doc), with MonST3R's
    /// symmetrisation rule (`force_symmetrize` = false).
    pub fn pairs(&self, n_frames: usize) -> Result<Vec<(usize, usize)>> {
        self.pairs_with(n_frames, false)
    }

    /// As [`PairGraph::pairs`] with an explicit `force_symmetrize`.
    pub fn pairs_with(&self, n_frames: usize, force_symmetrize: bool) -> Result<Vec<(usize, usize)>> {
        let mut v = self.base_edges(n_frames)?;
        if self.symmetrized(n_frames, force_symmetrize) {
            let rev: Vec<_> = v.iter().map(|&(i, j)| (j, i)).collect();
            v.extend(rev);
        }
        Ok(v)
    }
}

impl std::fmt::Display for PairGraph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let nc = |b: bool| if b { "-noncyclic" } else { "" };
        match *self {
            PairGraph::Complete => write!(f, "complete"),
            PairGraph::Swin { k, stride, noncyclic } => {
                let name = ["swin", "swinstride", "swin2stride"][(stride.clamp(1, 3)) - 1];
                write!(f, "{name}-{k}{}", nc(noncyclic))
            }
            PairGraph::Logwin { k, noncyclic } => write!(f, "logwin-{k}{}", nc(noncyclic)),
            PairGraph::OneRef { r } => write!(f, "oneref-{r}"),
            PairGraph::OneRefMid => write!(f, "oneref-mid"),
        }
    }
}
