//! The transformer blocks: the encoder `Block` (docs/model.md §5, also the prior branch's
//! point-token blocks) and the `DecoderBlock` (docs/model.md §6), from their attention and MLP
//! parts.

use huprior3r_engine::graph::{Graph, TensorId};

use crate::error::Result;
use crate::layers::{node, Linear, Loader, Norm};
use crate::weights::Vb;

/// One view's token grid and its RoPE positions in the graph.
#[derive(Clone, Copy)]
pub(crate) struct View {
    /// The positions `[N, 2]` (a graph constant).
    pub pos: TensorId,
    /// Tokens per column and row, `(H/p, W/p)`.
    pub grid: (usize, usize),
}

/// `attn`: multi-head self-attention with RoPE2D; `qkv` and `proj` linears.
pub(crate) struct SelfAttention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
    path: String,
}

impl SelfAttention {
    fn load(l: &mut Loader, vb: &Vb, c: usize, heads: usize) -> Result<SelfAttention> {
        Ok(SelfAttention {
            qkv: Linear::load(l, &vb.pp("qkv"), c, 3 * c)?,
            proj: Linear::load(l, &vb.pp("proj"), c, c)?,
            heads,
            path: vb.path().to_string(),
        })
    }

    /// `x + proj(attention(qkv(n)))`, `n` the normed `x`.
    fn forward(&self, g: &mut Graph, at: &str, n: TensorId, x: TensorId, view: View, base: f32) -> Result<TensorId> {
        let c = g.shape(x)[1];
        let qkv = self.qkv.forward(g, at, n)?;
        let scale = 1.0 / ((c / self.heads) as f32).sqrt();
        let a = g.attention_qkv(
            &node(at, &self.path, ""),
            qkv,
            self.heads,
            scale,
            Some((view.pos, base)),
        )?;
        self.proj.forward_residual(g, at, a, x)
    }
}

/// `cross_attn`: the decoder's attention from its view's tokens to the other view's, RoPE2D on
/// both position sets.
struct CrossAttention {
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    heads: usize,
    path: String,
}

impl CrossAttention {
    fn load(l: &mut Loader, vb: &Vb, c: usize, heads: usize) -> Result<CrossAttention> {
        Ok(CrossAttention {
            projq: Linear::load(l, &vb.pp("projq"), c, c)?,
            projk: Linear::load(l, &vb.pp("projk"), c, c)?,
            projv: Linear::load(l, &vb.pp("projv"), c, c)?,
            proj: Linear::load(l, &vb.pp("proj"), c, c)?,
            heads,
            path: vb.path().to_string(),
        })
    }

    /// `x + proj(attention(projq(n), projk(y), projv(y)))`, `n` the normed `x`, `y` the normed
    /// other view.
    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        g: &mut Graph,
        at: &str,
        n: TensorId,
        y: TensorId,
        x: TensorId,
        (xv, yv): (View, View),
        base: f32,
    ) -> Result<TensorId> {
        let c = g.shape(x)[1];
        let q = self.projq.forward(g, at, n)?;
        let k = self.projk.forward(g, at, y)?;
        let v = self.projv.forward(g, at, y)?;
        let scale = 1.0 / ((c / self.heads) as f32).sqrt();
        let rope = Some((xv.pos, yv.pos, base));
        let a = g.attention(&node(at, &self.path, ""), q, k, v, self.heads, scale, rope)?;
        self.proj.forward_residual(g, at, a, x)
    }
}

/// `mlp`: `fc2(gelu(fc1(·)))`.
struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn load(l: &mut Loader, vb: &Vb, c: usize, ratio: usize) -> Result<Mlp> {
        Ok(Mlp {
            fc1: Linear::load(l, &vb.pp("fc1"), c, ratio * c)?,
            fc2: Linear::load(l, &vb.pp("fc2"), ratio * c, c)?,
        })
    }

    /// `x + fc2(gelu(fc1(n)))`, `n` the normed `x`.
    fn forward(&self, g: &mut Graph, at: &str, n: TensorId, x: TensorId) -> Result<TensorId> {
        let h = self.fc1.forward_gelu(g, at, n)?;
        self.fc2.forward_residual(g, at, h, x)
    }
}

/// Encoder `Block` (docs/model.md §5): pre-norm self-attention with RoPE2D, then the MLP.
pub(crate) struct Block {
    norm1: Norm,
    attn: SelfAttention,
    norm2: Norm,
    mlp: Mlp,
}

impl Block {
    /// The block at `vb`: width `c`, `heads` heads, MLP hidden `mlp_ratio · c`.
    pub fn load(l: &mut Loader, vb: &Vb, c: usize, heads: usize, mlp_ratio: usize) -> Result<Block> {
        Ok(Block {
            norm1: Norm::load(l, &vb.pp("norm1"), c)?,
            attn: SelfAttention::load(l, &vb.pp("attn"), c, heads)?,
            norm2: Norm::load(l, &vb.pp("norm2"), c)?,
            mlp: Mlp::load(l, &vb.pp("mlp"), c, mlp_ratio)?,
        })
    }

    /// Tokens `x [N, C]` of a view on grid `view`.
    pub fn forward(&self, g: &mut Graph, at: &str, x: TensorId, view: View, base: f32) -> Result<TensorId> {
        let n = self.norm1.forward(g, at, x)?;
        let x = self.attn.forward(g, at, n, x, view, base)?;
        let n = self.norm2.forward(g, at, x)?;
        self.mlp.forward(g, at, n, x)
    }
}

/// `DecoderBlock` (docs/model.md §6): self-attention, cross-attention to the other view's
/// `norm_y`-ed tokens, MLP.
pub(crate) struct DecoderBlock {
    norm1: Norm,
    attn: SelfAttention,
    norm2: Norm,
    norm_y: Norm,
    cross_attn: CrossAttention,
    norm3: Norm,
    mlp: Mlp,
}

impl DecoderBlock {
    /// The block at `vb`: width `c`, `heads` heads, MLP hidden `mlp_ratio · c`.
    pub fn load(l: &mut Loader, vb: &Vb, c: usize, heads: usize, mlp_ratio: usize) -> Result<DecoderBlock> {
        Ok(DecoderBlock {
            norm1: Norm::load(l, &vb.pp("norm1"), c)?,
            attn: SelfAttention::load(l, &vb.pp("attn"), c, heads)?,
            norm2: Norm::load(l, &vb.pp("norm2"), c)?,
            norm_y: Norm::load(l, &vb.pp("norm_y"), c)?,
            cross_attn: CrossAttention::load(l, &vb.pp("cross_attn"), c, heads)?,
            norm3: Norm::load(l, &vb.pp("norm3"), c)?,
            mlp: Mlp::load(l, &vb.pp("mlp"), c, mlp_ratio)?,
        })
    }

    /// This view's tokens `x` (grid `xv`) attending to the other view's `y` (grid `yv`).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        g: &mut Graph,
        at: &str,
        x: TensorId,
        y: TensorId,
        xv: View,
        yv: View,
        base: f32,
    ) -> Result<TensorId> {
        let n = self.norm1.forward(g, at, x)?;
        let x = self.attn.forward(g, at, n, x, xv, base)?;
        let y = self.norm_y.forward(g, at, y)?;
        let n = self.norm2.forward(g, at, x)?;
        let x = self.cross_attn.forward(g, at, n, y, x, (xv, yv), base)?;
        let n = self.norm3.forward(g, at, x)?;
        self.mlp.forward(g, at, n, x)
    }
}
