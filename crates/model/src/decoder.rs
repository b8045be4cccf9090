//! The decoders and heads (docs/model.md §6–§8): `decoder_embed`, the two views' decoders
//! `dec_blocks` / `dec_blocks2` run in lock-step, `dec_norm`, `downstream_head{1,2}` and the
//! post-processing. The refinement network has its own copy under `ref.`; both are this type,
//! loaded at a different prefix.

use huprior3r_engine::graph::TensorId;

use crate::block::{DecoderBlock, View};
use crate::config::Config;
use crate::error::Result;
use crate::head::Head;
use crate::kernels::ModelKernels;
use crate::layers::{Linear, Loader, Norm};
use crate::ports::{Dump, Port};
use crate::stage::Stage;
use crate::weights::Vb;

/// Decoders and heads of both views.
pub(crate) struct Decoder {
    embed: Linear,
    /// `dec_blocks` (view 1) and `dec_blocks2` (view 2).
    blocks: [Vec<DecoderBlock>; 2],
    norm: Norm,
    heads: [Head; 2],
    rope_base: f32,
}

impl Decoder {
    /// `decoder_embed`, `dec_blocks`, `dec_blocks2`, `dec_norm` and `downstream_head{1,2}` under
    /// `vb`.
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config) -> Result<Decoder> {
        let (ce, cd) = (cfg.enc_embed_dim, cfg.dec_embed_dim);
        let embed = Linear::load(l, &vb.pp("decoder_embed"), ce, cd)?;
        let mut stack = |key: &str| {
            (0..cfg.dec_depth)
                .map(|i| DecoderBlock::load(l, &vb.pp(key).pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                .collect::<Result<Vec<_>>>()
        };
        let blocks = [stack("dec_blocks")?, stack("dec_blocks2")?];
        let norm = Norm::load(l, &vb.pp("dec_norm"), cd)?;
        let mut head = |v: usize| Head::load(l, &vb.pp(format!("downstream_head{v}")), cfg);
        let heads = [head(1)?, head(2)?];
        Ok(Decoder {
            embed,
            blocks,
            norm,
            heads,
            rope_base: cfg.rope_base,
        })
    }

    /// View `v`'s encoder output projected to the decoder width.
    pub fn embed(&self, st: &mut Stage, v: usize, enc: TensorId) -> Result<TensorId> {
        let at = st.at(v);
        self.embed.forward(st.g, &at, enc)
    }

    /// The two decoders in lock-step (docs/model.md §6): at layer l both read the other's layer
    /// l−1. `f` are the streams entering block 0; `inject(st, v, l, x)` adds what follows block l
    /// of view v (the prior branch's or the refinement's injections). Returns each view's entries
    /// `[enc, block 0, …, block L−1]` (dumped as `dec.block{l}`).
    pub fn lockstep(
        &self,
        st: &mut Stage,
        mut f: [TensorId; 2],
        enc: [TensorId; 2],
        views: [View; 2],
        mut inject: impl FnMut(&mut Stage, usize, usize, TensorId) -> Result<TensorId>,
    ) -> Result<[Vec<TensorId>; 2]> {
        let mut dec: [Vec<TensorId>; 2] = [vec![enc[0]], vec![enc[1]]];
        for l in 0..self.blocks[0].len() {
            let mut next = [f[0]; 2];
            for v in 0..2 {
                let o = 1 - v;
                let at = st.at(v);
                let x = self.blocks[v][l].forward(st.g, &at, f[v], f[o], views[v], views[o], self.rope_base)?;
                let x = inject(st, v, l, x)?;
                st.dump(v, Dump::DecBlock(l), x)?;
                next[v] = x;
            }
            for v in 0..2 {
                dec[v].push(next[v]);
            }
            f = next;
        }
        Ok(dec)
    }

    /// `dec_norm` on the last decoder entry, the heads and the post-processing: outputs
    /// [`Port::Out`] (and dumps `dec.out`, `head.raw`).
    pub fn heads_out(&self, st: &mut Stage, mut dec: [Vec<TensorId>; 2], views: [View; 2]) -> Result<()> {
        for (v, d) in dec.iter_mut().enumerate() {
            let at = st.at(v);
            let last = d.last_mut().expect("the decoder entries");
            *last = self.norm.forward(st.g, &at, *last)?;
            st.dump(v, Dump::DecOut, *last)?;
        }
        for v in 0..2 {
            let raw = self.heads[v].forward(st, v, &dec[v], views[v].grid)?;
            st.dump(v, Dump::HeadRaw, raw)?;
            let at = st.at(v);
            let o = st.g.dust3r_post(&format!("{at}postprocess"), raw)?;
            st.output(v, Port::Out, o)?;
        }
        Ok(())
    }
}
