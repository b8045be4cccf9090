//! The prior branch of Align3R / HuPrior3R (docs/model.md §10, docs/model.md §12): the network's
//! layers that read the per-view prior maps ([`PairPriors`](crate::PairPriors)) — the
//! point-map encoders `pm_mono` / `pm_smpl`, the Feature Fusion Modules `ffm{1,2}`, the
//! point-token chains `dec_blocks_pc` (+ `dec_blocks_pc_smpl` for fusion `add`) and the
//! ZeroConvs that inject the point tokens into the decoder streams.

use std::collections::BTreeSet;

use huprior3r_engine::graph::{Graph, TensorId};

use crate::block::{Block, View};
use crate::config::{Config, Fusion, PriorConfig, FFM_HEADS};
use crate::error::{Error, Result};
use crate::kernels::ModelKernels;
use crate::layers::{node, Linear, Loader, PatchEmbed, ZeroConv};
use crate::ports::{Dump, Port};
use crate::stage::Stage;
use crate::weights::Vb;

/// `pm_mono` / `pm_smpl` (docs/model.md §12): a 16×16 patch embedding of a point map and
/// `pm_depth` encoder-style blocks, no norm after. With no blocks it is Align3R's
/// `patch_embed_point_cloud`.
struct PointEncoder {
    proj: PatchEmbed,
    blocks: Vec<Block>,
    rope_base: f32,
}

impl PointEncoder {
    /// The encoder at `vb` whose patch embedding is `proj` (which may sit under an alias).
    fn load(l: &mut Loader, vb: &Vb, proj: &Vb, cfg: &Config, depth: usize) -> Result<PointEncoder> {
        let cd = cfg.dec_embed_dim;
        Ok(PointEncoder {
            proj: PatchEmbed::load(l, proj, cd, cfg.patch_size)?,
            blocks: (0..depth)
                .map(|i| Block::load(l, &vb.pp("blocks").pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                .collect::<Result<_>>()?,
            rope_base: cfg.rope_base,
        })
    }

    fn forward(&self, g: &mut Graph, at: &str, pts: TensorId, view: View) -> Result<TensorId> {
        let mut x = self.proj.forward(g, at, pts)?;
        for blk in &self.blocks {
            x = blk.forward(g, at, x, view, self.rope_base)?;
        }
        Ok(x)
    }
}

/// The Feature Fusion Module of one view (docs/model.md §12): 8-head cross-attention from
/// `[E | F_mono]` to `F_smpl`, a gate MLP, `F_fused = F_mono + sigmoid(gate) ⊙ F_cross`.
struct Ffm {
    q: Linear,
    k: Linear,
    v: Linear,
    proj: Linear,
    gate0: Linear,
    gate2: Linear,
    path: String,
}

/// What the FFM computed, for dumps.
struct FfmOut {
    cross: TensorId,
    gate_logits: TensorId,
    fused: TensorId,
}

impl Ffm {
    fn load(l: &mut Loader, vb: &Vb, ce: usize, cp: usize) -> Result<Ffm> {
        Ok(Ffm {
            q: Linear::load(l, &vb.pp("q"), ce + cp, cp)?,
            k: Linear::load(l, &vb.pp("k"), cp, cp)?,
            v: Linear::load(l, &vb.pp("v"), cp, cp)?,
            proj: Linear::load(l, &vb.pp("proj"), cp, cp)?,
            gate0: Linear::load(l, &vb.pp("gate.0"), 3 * cp, cp)?,
            gate2: Linear::load(l, &vb.pp("gate.2"), cp, cp)?,
            path: vb.path().to_string(),
        })
    }

    fn forward(&self, g: &mut Graph, at: &str, e: TensorId, f_mono: TensorId, f_smpl: TensorId) -> Result<FfmOut> {
        let op = |name: &str| node(at, &self.path, name);
        let cp = g.shape(f_mono)[1];
        let qin = g.concat_channels(&op("q_in"), e, f_mono)?;
        let q = self.q.forward(g, at, qin)?;
        let k = self.k.forward(g, at, f_smpl)?;
        let v = self.v.forward(g, at, f_smpl)?;
        let scale = 1.0 / ((cp / FFM_HEADS) as f32).sqrt();
        let a = g.attention(&op("mha"), q, k, v, FFM_HEADS, scale, None)?;
        let cross = self.proj.forward(g, at, a)?;
        let c1 = g.concat_channels(&op("gate_in.0"), cross, f_mono)?;
        let gin = g.concat_channels(&op("gate_in"), c1, f_smpl)?;
        let h = self.gate0.forward_gelu(g, at, gin)?;
        let gate_logits = self.gate2.forward(g, at, h)?;
        let fused = g.gated_fusion(&op("fuse"), f_mono, gate_logits, cross)?;
        Ok(FfmOut {
            cross,
            gate_logits,
            fused,
        })
    }
}

/// A point-token chain: the blocks `dec_blocks_pc.l` (l < n_pc) and their ZeroConvs
/// `zero_convs.i` (i ≤ n_pc) into the decoder stream.
pub(crate) struct PointChain {
    blocks: Vec<Block>,
    zero_convs: Vec<ZeroConv>,
    rope_base: f32,
}

impl PointChain {
    fn load(l: &mut Loader, vb: &Vb, blocks_key: &str, zc_key: &str, cfg: &Config) -> Result<PointChain> {
        let cd = cfg.dec_embed_dim;
        Ok(PointChain {
            blocks: (0..cfg.n_pc())
                .map(|i| Block::load(l, &vb.pp(blocks_key).pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                .collect::<Result<_>>()?,
            zero_convs: (0..=cfg.n_pc())
                .map(|i| ZeroConv::load(l, &vb.pp(zc_key).pp(i), cd))
                .collect::<Result<_>>()?,
            rope_base: cfg.rope_base,
        })
    }

    /// Block `l` on point tokens `p` (the refinement runs the global chain on its crops).
    pub fn block(&self, g: &mut Graph, at: &str, l: usize, p: TensorId, view: View) -> Result<TensorId> {
        self.blocks[l].forward(g, at, p, view, self.rope_base)
    }
}

/// A view's point tokens entering or following a decoder layer: `P` (fused or mono) and, for
/// `add`, the SMPL chain's `Ps`.
#[derive(Clone, Copy)]
pub(crate) struct PointTokens {
    /// The mono (or FFM-fused) point tokens.
    pub p: TensorId,
    /// The SMPL chain's tokens (fusion `add`).
    pub ps: Option<TensorId>,
}

/// The network's prior branch.
pub(crate) struct PriorBranch {
    pub cfg: PriorConfig,
    pm_mono: PointEncoder,
    pm_smpl: Option<PointEncoder>,
    ffm: Option<[Ffm; 2]>,
    /// `dec_blocks_pc` / `zero_convs`.
    pub chain: PointChain,
    /// `fusion = add`: `dec_blocks_pc_smpl` / `zero_convs_smpl`.
    smpl_chain: Option<PointChain>,
}

/// The prior-branch configuration a checkpoint's tensor names imply (docs/model.md §14.3
/// "Detection"); `None` for a checkpoint without one (DUSt3R / MonST3R).
pub fn detect_prior_branch(names: &BTreeSet<String>) -> Option<PriorConfig> {
    let any = |p: &str| names.iter().any(|n| n.starts_with(p));
    let fusion = if any("ffm1.") {
        Fusion::Ffm
    } else if any("dec_blocks_pc_smpl.") {
        Fusion::Add
    } else if any("pm_mono.") || any("patch_embed_point_cloud.") {
        Fusion::None
    } else {
        return None;
    };
    let pm_depth = names
        .iter()
        .filter_map(|n| {
            n.strip_prefix("pm_mono.blocks.")?
                .split('.')
                .next()?
                .parse::<usize>()
                .ok()
        })
        .max()
        .map_or(0, |m| m + 1);
    Some(PriorConfig { fusion, pm_depth })
}

impl PriorBranch {
    /// The branch under `vb` (the checkpoint root) as `pc` describes it.
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config, pc: PriorConfig) -> Result<PriorBranch> {
        let (ce, cd, p) = (cfg.enc_embed_dim, cfg.dec_embed_dim, cfg.patch_size);
        // `pm_mono.proj` or its Align3R name; both present must agree (docs/model.md §14.2).
        let (mono, align3r) = (vb.pp("pm_mono").pp("proj"), vb.pp("patch_embed_point_cloud").pp("proj"));
        if mono.contains("weight") && align3r.contains("weight") {
            for key in ["weight", "bias"] {
                let shape: &[usize] = if key == "weight" { &[cd, 3, p, p] } else { &[cd] };
                if mono.get(key, shape)?.data != align3r.get(key, shape)?.data {
                    return Err(Error::input(
                        mono.name(key),
                        format!(
                            "differs from its alias {}; a checkpoint may hold either, not two different tensors",
                            align3r.name(key)
                        ),
                    ));
                }
            }
        }
        let pm_mono = PointEncoder::load(
            l,
            &vb.pp("pm_mono"),
            &mono.or_alias(&align3r, "weight"),
            cfg,
            pc.pm_depth,
        )?;
        let pm_smpl = match pc.fusion {
            Fusion::None => None,
            _ => {
                let smpl = vb.pp("pm_smpl");
                Some(PointEncoder::load(l, &smpl, &smpl.pp("proj"), cfg, pc.pm_depth)?)
            }
        };
        let ffm = match pc.fusion {
            Fusion::Ffm => Some([
                Ffm::load(l, &vb.pp("ffm1"), ce, cd)?,
                Ffm::load(l, &vb.pp("ffm2"), ce, cd)?,
            ]),
            _ => None,
        };
        let chain = PointChain::load(l, vb, "dec_blocks_pc", "zero_convs", cfg)?;
        let smpl_chain = match pc.fusion {
            Fusion::Add => Some(PointChain::load(l, vb, "dec_blocks_pc_smpl", "zero_convs_smpl", cfg)?),
            _ => None,
        };
        Ok(PriorBranch {
            cfg: pc,
            pm_mono,
            pm_smpl,
            ffm,
            chain,
            smpl_chain,
        })
    }

    /// Whether the branch reads the SMPL point maps.
    pub fn reads_smpl(&self) -> bool {
        self.pm_smpl.is_some()
    }

    /// View `v`'s point tokens entering the decoder (docs/model.md §12), from its inputs
    /// [`Port::PtsMono`] / [`Port::PtsSmpl`] `[H, W, 3]` and, for the FFM, its encoder output
    /// `enc`; dumps `pm_mono`, `pm_smpl`, `ffm.*`.
    pub fn tokens(
        &self,
        st: &mut Stage,
        v: usize,
        (h, w): (usize, usize),
        view: View,
        enc: TensorId,
    ) -> Result<PointTokens> {
        let at = st.at(v);
        let mono = st.input(v, Port::PtsMono, &[h, w, 3])?;
        let f_mono = self.pm_mono.forward(st.g, &at, mono, view)?;
        st.dump(v, Dump::PmMono, f_mono)?;
        let mut t = PointTokens { p: f_mono, ps: None };
        if let Some(pm_smpl) = &self.pm_smpl {
            let smpl = st.input(v, Port::PtsSmpl, &[h, w, 3])?;
            let f_smpl = pm_smpl.forward(st.g, &at, smpl, view)?;
            st.dump(v, Dump::PmSmpl, f_smpl)?;
            match &self.ffm {
                Some(ffm) => {
                    let o = ffm[v].forward(st.g, &at, enc, f_mono, f_smpl)?;
                    if st.dump {
                        st.dump(v, Dump::FfmCross, o.cross)?;
                        let gate = st.g.sigmoid(&node(&at, &ffm[v].path, "gate"), o.gate_logits)?;
                        st.dump(v, Dump::FfmGate, gate)?;
                        st.dump(v, Dump::FfmFused, o.fused)?;
                    }
                    t.p = o.fused;
                }
                None => t.ps = Some(f_smpl),
            }
        }
        Ok(t)
    }

    /// Point-token block `l` of both chains on view `v`'s tokens; dumps `pc.block{l}`,
    /// `pcs.block{l}`.
    pub fn step(&self, st: &mut Stage, v: usize, l: usize, t: PointTokens, view: View) -> Result<PointTokens> {
        let at = st.at(v);
        let p = self.chain.block(st.g, &at, l, t.p, view)?;
        st.dump(v, Dump::PcBlock(l), p)?;
        let ps = match (t.ps, &self.smpl_chain) {
            (Some(ps), Some(sc)) => {
                let ps = sc.block(st.g, &at, l, ps, view)?;
                st.dump(v, Dump::PcsBlock(l), ps)?;
                Some(ps)
            }
            _ => None,
        };
        Ok(PointTokens { p, ps })
    }

    /// Injection point `i` into view `v`'s decoder stream: `x + Z_i(P)` (`+ Zs_i(Ps)` for
    /// `fusion = add`, in that order).
    pub fn inject(&self, g: &mut Graph, at: &str, i: usize, x: TensorId, t: PointTokens) -> Result<TensorId> {
        let mut x = self.chain.zero_convs[i].add(g, at, x, t.p)?;
        if let (Some(ps), Some(sc)) = (t.ps, &self.smpl_chain) {
            x = sc.zero_convs[i].add(g, at, x, ps)?;
        }
        Ok(x)
    }
}
