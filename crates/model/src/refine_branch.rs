//! The refinement network under `ref.` (docs/model.md §13–§14): a second decoder and heads run on
//! crops around the person, fed the crop's encoder and prior-branch tokens (the global
//! weights), a patch embedding of the global points resampled to the crop (the point guide),
//! and cross-attention `ref.cross.l` from the crop's point tokens to the global pass's scene
//! tokens of the same view.

use huprior3r_engine::graph::{Graph, TensorId};

use crate::block::View;
use crate::config::Config;
use crate::decoder::Decoder;
use crate::error::Result;
use crate::layers::{node, Linear, Loader, Norm, PatchEmbed, ZeroConv};
use crate::ports::{Dump, Port, PortName, Scope};
use crate::prior_branch::{PointTokens, PriorBranch};
use crate::stage::Stage;
use crate::weights::Vb;

/// `ref.cross.{l}`: crop point tokens attend to the global scene tokens of the same view; no
/// RoPE (the grids differ).
struct RefCross {
    norm_q: Norm,
    norm_kv: Norm,
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    heads: usize,
    path: String,
}

impl RefCross {
    fn load(l: &mut Loader, vb: &Vb, c: usize, heads: usize) -> Result<RefCross> {
        Ok(RefCross {
            norm_q: Norm::load(l, &vb.pp("norm_q"), c)?,
            norm_kv: Norm::load(l, &vb.pp("norm_kv"), c)?,
            projq: Linear::load(l, &vb.pp("projq"), c, c)?,
            projk: Linear::load(l, &vb.pp("projk"), c, c)?,
            projv: Linear::load(l, &vb.pp("projv"), c, c)?,
            proj: Linear::load(l, &vb.pp("proj"), c, c)?,
            heads,
            path: vb.path().to_string(),
        })
    }

    fn forward(&self, g: &mut Graph, at: &str, p: TensorId, scene: TensorId) -> Result<TensorId> {
        let nq = self.norm_q.forward(g, at, p)?;
        let nkv = self.norm_kv.forward(g, at, scene)?;
        let q = self.projq.forward(g, at, nq)?;
        let k = self.projk.forward(g, at, nkv)?;
        let v = self.projv.forward(g, at, nkv)?;
        let c = g.shape(q)[1];
        let scale = 1.0 / ((c / self.heads) as f32).sqrt();
        let a = g.attention(&node(at, &self.path, "attn"), q, k, v, self.heads, scale, None)?;
        self.proj.forward(g, at, a)
    }
}

/// The refinement network.
pub(crate) struct RefineBranch {
    patch_embed_points: PatchEmbed,
    zero_conv_points: ZeroConv,
    /// `ref.zero_convs.i`, i ≤ n_pc: injection 0 of the crop's point tokens, then of each
    /// `ref.cross` output.
    zero_convs: Vec<ZeroConv>,
    decoder: Decoder,
    cross: Vec<RefCross>,
}

impl RefineBranch {
    /// The network under `vb` (the checkpoint root; its tensors are under `ref.`, its graph
    /// nodes in [`Scope::Refine`]).
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config) -> Result<RefineBranch> {
        let r = vb.key_pp("ref");
        let (cd, p) = (cfg.dec_embed_dim, cfg.patch_size);
        let cross = (0..cfg.n_pc())
            .map(|i| RefCross::load(l, &r.pp("cross").pp(i), cd, cfg.dec_num_heads))
            .collect::<Result<_>>()?;
        Ok(RefineBranch {
            cross,
            patch_embed_points: PatchEmbed::load(l, &r.pp("patch_embed_points").key_pp("proj"), cd, p)?,
            zero_conv_points: ZeroConv::load(l, &r.pp("zero_conv_points"), cd)?,
            zero_convs: (0..=cfg.n_pc())
                .map(|i| ZeroConv::load(l, &r.pp("zero_convs").pp(i), cd))
                .collect::<Result<_>>()?,
            decoder: Decoder::load(l, &r, cfg)?,
        })
    }

    /// The refinement's decoders and heads on the crops (`st` in the refinement scopes), given
    /// the crops' encoder outputs `enc` and prior-branch tokens `pts`: inputs the point guides
    /// [`Port::PtsPoint`] and the global scene tokens [`Port::Scene`] i = 1..=n_pc (which
    /// `ref.cross` reads); outputs [`Port::Out`] in [`Scope::Refine`].
    pub fn forward(
        &self,
        st: &mut Stage,
        pb: &PriorBranch,
        shapes: [(usize, usize); 2],
        views: [View; 2],
        enc: [TensorId; 2],
        pts: [PointTokens; 2],
    ) -> Result<()> {
        let n_pc = self.cross.len();
        let mut scene = Vec::new();
        let mut f = [enc[0]; 2];
        let mut pc = [pts[0].p, pts[1].p];
        for (v, (h, w)) in shapes.into_iter().enumerate() {
            let at = st.at(v);
            let (gh, gw) = views[v].grid;
            let cd = st.g.shape(pts[v].p)[1];
            // ref.cross.{l} reads the scene tokens after injection point l + 1 (1..=n_pc), the
            // global pass's outputs.
            let mut sv = Vec::new();
            for i in 1..=n_pc {
                let name = PortName::new(Scope::Pair, v, Port::Scene(i)).name();
                sv.push(st.g.input(&name, &[gh * gw, cd])?);
            }
            scene.push(sv);
            let guide = st.input(v, Port::PtsPoint, &[h, w, 3])?;
            let fp = self.patch_embed_points.forward(st.g, &at, guide)?;
            st.dump(v, Dump::PointsEmbed, fp)?;
            let d = self.decoder.embed(st, v, enc[v])?;
            let d = self.zero_convs[0].add(st.g, &at, d, pts[v].p)?;
            let d = self.zero_conv_points.add(st.g, &at, d, fp)?;
            st.dump(v, Dump::DecInject0, d)?;
            f[v] = d;
        }
        let dec = self.decoder.lockstep(st, f, enc, views, |st, v, l, x| {
            if l >= n_pc {
                return Ok(x);
            }
            let at = st.at(v);
            // The global dec_blocks_pc on the crop's point tokens.
            pc[v] = pb.chain.block(st.g, &at, l, pc[v], views[v])?;
            let c = self.cross[l].forward(st.g, &at, pc[v], scene[v][l])?;
            st.dump(v, Dump::Cross(l), c)?;
            self.zero_convs[l + 1].add(st.g, &at, x, c)
        })?;
        self.decoder.heads_out(st, dec, views)
    }
}
