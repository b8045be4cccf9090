//! The named inputs and outputs of the network's graphs, typed.
//!
//! Every graph input and output belongs to one view of one copy of the pair network and is
//! named `{scope}view{V}.{port}`: `view1.img`, `b2.view2.out`, `crop.view1.pts_point`,
//! `refine.view2.cross.3`. [`PortName::name`] is the one place these names are formatted and
//! [`PortName::parse`] the one place they are read back, so builders, input assembly and
//! output splitting agree by construction; dumps, tests and tools read the same strings.

use std::sync::LazyLock;

/// Which copy of the pair network a name belongs to: the prefix of its node, input and output
/// names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scope {
    /// The single-pair graph and the global pass of a refined pair: no prefix.
    Pair,
    /// Slot `k` of a batched graph of several pairs: `b{k}.`.
    Slot(usize),
    /// The refinement graph's inputs of the crops (images, network priors, point guides):
    /// `crop.`.
    Crop,
    /// The refinement graph's nodes and outputs: `refine.`.
    Refine,
}

impl Scope {
    /// The scope of slot `k` in a graph of `batch` pairs: a batch of one is the plain pair graph.
    pub fn slot(batch: usize, k: usize) -> Scope {
        if batch == 1 {
            Scope::Pair
        } else {
            Scope::Slot(k)
        }
    }

    /// The name prefix: `""`, `b{k}.`, `crop.` or `refine.`.
    pub fn prefix(self) -> String {
        match self {
            Scope::Pair => String::new(),
            Scope::Slot(k) => format!("b{k}."),
            Scope::Crop => "crop.".into(),
            Scope::Refine => "refine.".into(),
        }
    }

    /// The prefix of view `view`'s (0 or 1) names in this scope: `{prefix}view{view + 1}.`. Graph
    /// nodes are named by it followed by their module path.
    pub fn view(self, view: usize) -> String {
        format!("{}view{}.", self.prefix(), view + 1)
    }

    /// Splits a scope prefix off `name`.
    fn strip(name: &str) -> (Scope, &str) {
        for (p, s) in [("crop.", Scope::Crop), ("refine.", Scope::Refine)] {
            if let Some(rest) = name.strip_prefix(p) {
                return (s, rest);
            }
        }
        if let Some((k, rest)) = name.strip_prefix('b').and_then(|r| r.split_once('.')) {
            if let Some(k) = parse_index(k) {
                return (Scope::Slot(k), rest);
            }
        }
        (Scope::Pair, name)
    }
}

/// What a named tensor of one view is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Port {
    /// Input: the normalised RGB image `[H, W, 3]` (`img`).
    Image,
    /// Input: the mono-depth point map fed to the prior branch, `[H, W, 3]` (`pts_mono`).
    PtsMono,
    /// Input: the SMPL point map fed to the prior branch, `[H, W, 3]` (`pts_smpl`).
    PtsSmpl,
    /// Input of the refinement graph: the global points resampled to the crop, `[H, W, 3]`
    /// (`pts_point`).
    PtsPoint,
    /// Output of the global pass with scene tokens, input of the refinement graph: the decoder
    /// stream right after injection point `i`, `[N, Cd]` (`scene.{i}`).
    Scene(usize),
    /// Output: the post-processed map `[H, W, 4]` = (x, y, z, conf) (`out`).
    Out,
    /// Output with `dump`: an intermediate.
    Dump(Dump),
}

/// The intermediates a graph built with `dump` outputs, named as in the golden data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dump {
    /// `patch_embed`: the image's patch tokens.
    PatchEmbed,
    /// `enc.block{i}`: after encoder block i.
    EncBlock(usize),
    /// `enc.out`: after `enc_norm`.
    EncOut,
    /// `pm_mono`: the prior branch's mono point tokens.
    PmMono,
    /// `pm_smpl`: the prior branch's SMPL point tokens.
    PmSmpl,
    /// `ffm.cross`: the FFM's cross-attention output.
    FfmCross,
    /// `ffm.gate`: the FFM's gate (after the sigmoid).
    FfmGate,
    /// `ffm.fused`: the FFM's fused point tokens.
    FfmFused,
    /// `dec.embed`: after `decoder_embed`.
    DecEmbed,
    /// `dec.inject0`: the decoder stream after injection point 0.
    DecInject0,
    /// `pc.block{l}`: after point-token block l (`dec_blocks_pc`).
    PcBlock(usize),
    /// `pcs.block{l}`: after SMPL point-token block l (`dec_blocks_pc_smpl`, fusion `add`).
    PcsBlock(usize),
    /// `dec.block{l}`: after decoder block l (and its injection).
    DecBlock(usize),
    /// `dec.out`: after `dec_norm`.
    DecOut,
    /// `head.proj`: the linear head's projection.
    HeadProj,
    /// `head.raw`: the head's map before post-processing (`[H, W, 4]` in the graph; the golden
    /// layout `[4, H, W]` in [`PairOutput`](crate::PairOutput)).
    HeadRaw,
    /// `points_embed`: the refinement's patch embedding of the point guide.
    PointsEmbed,
    /// `cross.{l}`: the refinement's cross-attention `ref.cross.l` to the scene tokens.
    Cross(usize),
}

/// The dumps without an index, by name.
const FIXED_DUMPS: [(&str, Dump); 13] = [
    ("patch_embed", Dump::PatchEmbed),
    ("enc.out", Dump::EncOut),
    ("pm_mono", Dump::PmMono),
    ("pm_smpl", Dump::PmSmpl),
    ("ffm.cross", Dump::FfmCross),
    ("ffm.gate", Dump::FfmGate),
    ("ffm.fused", Dump::FfmFused),
    ("dec.embed", Dump::DecEmbed),
    ("dec.inject0", Dump::DecInject0),
    ("dec.out", Dump::DecOut),
    ("head.proj", Dump::HeadProj),
    ("head.raw", Dump::HeadRaw),
    ("points_embed", Dump::PointsEmbed),
];

/// An indexed dump's variant.
type IndexedDump = fn(usize) -> Dump;

/// The indexed dumps: name prefix, then the index.
const INDEXED_DUMPS: [(&str, IndexedDump); 5] = [
    ("enc.block", Dump::EncBlock),
    ("pc.block", Dump::PcBlock),
    ("pcs.block", Dump::PcsBlock),
    ("dec.block", Dump::DecBlock),
    ("cross.", Dump::Cross),
];

impl Dump {
    fn leaf(self) -> String {
        let (prefix, i) = match self {
            Dump::EncBlock(i) => (INDEXED_DUMPS[0].0, i),
            Dump::PcBlock(i) => (INDEXED_DUMPS[1].0, i),
            Dump::PcsBlock(i) => (INDEXED_DUMPS[2].0, i),
            Dump::DecBlock(i) => (INDEXED_DUMPS[3].0, i),
            Dump::Cross(i) => (INDEXED_DUMPS[4].0, i),
            fixed => {
                let (name, _) = FIXED_DUMPS
                    .iter()
                    .find(|(_, d)| *d == fixed)
                    .expect("every fixed dump is listed");
                return name.to_string();
            }
        };
        format!("{prefix}{i}")
    }

    fn parse(leaf: &str) -> Option<Dump> {
        if let Some(&(_, d)) = FIXED_DUMPS.iter().find(|(n, _)| *n == leaf) {
            return Some(d);
        }
        INDEXED_DUMPS
            .iter()
            .find_map(|(p, make)| leaf.strip_prefix(p).and_then(parse_index).map(make))
    }
}

impl Port {
    fn leaf(self) -> String {
        match self {
            Port::Image => "img".into(),
            Port::PtsMono => "pts_mono".into(),
            Port::PtsSmpl => "pts_smpl".into(),
            Port::PtsPoint => "pts_point".into(),
            Port::Scene(i) => format!("scene.{i}"),
            Port::Out => "out".into(),
            Port::Dump(d) => d.leaf(),
        }
    }

    fn parse(leaf: &str) -> Option<Port> {
        Some(match leaf {
            "img" => Port::Image,
            "pts_mono" => Port::PtsMono,
            "pts_smpl" => Port::PtsSmpl,
            "pts_point" => Port::PtsPoint,
            "out" => Port::Out,
            _ => match leaf.strip_prefix("scene.") {
                Some(i) => Port::Scene(parse_index(i)?),
                None => Port::Dump(Dump::parse(leaf)?),
            },
        })
    }
}

/// A decimal index as [`PortName::name`] writes it (no sign, no leading zeros).
fn parse_index(s: &str) -> Option<usize> {
    let canonical = !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) && (s == "0" || !s.starts_with('0'));
    canonical.then(|| s.parse().ok()).flatten()
}

/// A graph input or output: port `port` of view `view` (0 or 1) in `scope`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PortName {
    /// Which copy of the pair network.
    pub scope: Scope,
    /// The view, 0 or 1 (named `view1` / `view2`).
    pub view: usize,
    /// What the tensor is.
    pub port: Port,
}

impl PortName {
    /// Port `port` of view `view` in `scope`.
    pub fn new(scope: Scope, view: usize, port: Port) -> PortName {
        PortName { scope, view, port }
    }

    /// The graph name: `{scope}view{V}.{port}`.
    pub fn name(&self) -> String {
        format!("{}{}", self.scope.view(self.view), self.port.leaf())
    }

    /// Reads a graph name back (`None`: not a port name of the pair network).
    pub fn parse(name: &str) -> Option<PortName> {
        let (scope, rest) = Scope::strip(name);
        let (view, leaf) = match rest.split_once('.')? {
            ("view1", leaf) => (0, leaf),
            ("view2", leaf) => (1, leaf),
            _ => return None,
        };
        Some(PortName {
            scope,
            view,
            port: Port::parse(leaf)?,
        })
    }

    /// The name of an input of the single-pair graph as a `&'static str` (images and network
    /// priors; what [`Network::pair_inputs`](crate::Network::pair_inputs) hands out). `None` for
    /// any other port.
    pub fn static_name(&self) -> Option<&'static str> {
        static NAMES: LazyLock<Vec<(PortName, String)>> = LazyLock::new(|| {
            let mut v = Vec::new();
            for port in [Port::Image, Port::PtsMono, Port::PtsSmpl] {
                for view in 0..2 {
                    let p = PortName::new(Scope::Pair, view, port);
                    v.push((p, p.name()));
                }
            }
            v
        });
        NAMES.iter().find(|(p, _)| p == self).map(|(_, n)| n.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_ports() -> Vec<Port> {
        let mut v = vec![Port::Image, Port::PtsMono, Port::PtsSmpl, Port::PtsPoint, Port::Out];
        v.extend([0, 1, 10].map(Port::Scene));
        v.extend(FIXED_DUMPS.iter().map(|(_, d)| Port::Dump(*d)));
        for (_, make) in INDEXED_DUMPS {
            v.extend([0, 3, 11].map(|i| Port::Dump(make(i))));
        }
        v
    }

    #[test]
    fn names_round_trip() {
        for scope in [Scope::Pair, Scope::Slot(0), Scope::Slot(12), Scope::Crop, Scope::Refine] {
            for view in 0..2 {
                for port in all_ports() {
                    let p = PortName::new(scope, view, port);
                    assert_eq!(PortName::parse(&p.name()), Some(p), "{}", p.name());
                }
            }
        }
    }

    #[test]
    fn names_are_the_golden_ones() {
        let n = |scope, view, port| PortName::new(scope, view, port).name();
        assert_eq!(n(Scope::Pair, 0, Port::Image), "view1.img");
        assert_eq!(n(Scope::Slot(2), 0, Port::Image), "b2.view1.img");
        assert_eq!(n(Scope::Crop, 1, Port::PtsPoint), "crop.view2.pts_point");
        assert_eq!(n(Scope::Pair, 1, Port::Scene(3)), "view2.scene.3");
        assert_eq!(n(Scope::Refine, 0, Port::Out), "refine.view1.out");
        assert_eq!(n(Scope::Pair, 1, Port::Dump(Dump::DecBlock(4))), "view2.dec.block4");
        assert_eq!(n(Scope::Refine, 0, Port::Dump(Dump::Cross(0))), "refine.view1.cross.0");
        assert_eq!(n(Scope::Pair, 0, Port::Dump(Dump::HeadRaw)), "view1.head.raw");
        assert_eq!(Scope::slot(1, 0), Scope::Pair);
        assert_eq!(Scope::slot(3, 2).prefix(), "b2.");
    }

    #[test]
    fn other_names_are_not_ports() {
        for s in [
            "view3.img",
            "view1.bogus",
            "view1.enc.block",
            "view1.enc.block01",
            "b.view1.img",
            "view1",
        ] {
            assert_eq!(PortName::parse(s), None, "{s}");
        }
    }

    #[test]
    fn static_names_are_the_formatted_ones() {
        for port in [Port::Image, Port::PtsMono, Port::PtsSmpl] {
            for view in 0..2 {
                let p = PortName::new(Scope::Pair, view, port);
                assert_eq!(p.static_name(), Some(p.name().as_str()));
            }
        }
        assert_eq!(PortName::new(Scope::Crop, 0, Port::Image).static_name(), None);
    }
}
