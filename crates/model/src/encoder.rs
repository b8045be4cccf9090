//! The ViT encoder (docs/model.md §4–§5): `patch_embed`, `enc_blocks.E`, `enc_norm`. Both views
//! run the same weights; the refinement pass runs them again on the crops.

use huprior3r_core::DType;
use huprior3r_engine::graph::TensorId;
use huprior3r_engine::ops::rope::grid_positions;

use crate::block::{Block, View};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::layers::{Loader, Norm, PatchEmbed};
use crate::ports::{Dump, Port};
use crate::stage::Stage;
use crate::weights::Vb;

/// The encoder of one view.
pub(crate) struct Encoder {
    patch_embed: PatchEmbed,
    blocks: Vec<Block>,
    norm: Norm,
    patch: usize,
    rope_base: f32,
}

impl Encoder {
    /// `patch_embed.proj`, `enc_blocks.*`, `enc_norm` under `vb`.
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config) -> Result<Encoder> {
        let (ce, p) = (cfg.enc_embed_dim, cfg.patch_size);
        Ok(Encoder {
            // The graph names the embedding `patch_embed`, without the conv's `.proj`.
            patch_embed: PatchEmbed::load(l, &vb.pp("patch_embed").key_pp("proj"), ce, p)?,
            blocks: (0..cfg.enc_depth)
                .map(|i| Block::load(l, &vb.pp("enc_blocks").pp(i), ce, cfg.enc_num_heads, cfg.mlp_ratio))
                .collect::<Result<_>>()?,
            norm: Norm::load(l, &vb.pp("enc_norm"), ce)?,
            patch: p,
            rope_base: cfg.rope_base,
        })
    }

    /// Checks an image shape `(H, W)` for this model (`what`: the input's name).
    pub fn check_shape(&self, what: &str, (h, w): (usize, usize)) -> Result<()> {
        let p = self.patch;
        if h < p || w < p || h % p != 0 || w % p != 0 {
            return Err(Error::input(
                what,
                format!("image of {w}×{h} (W×H): both sides must be positive multiples of the patch size {p}"),
            ));
        }
        Ok(())
    }

    /// View `v`'s image input `[H, W, 3]`, its token grid and the encoder output (after
    /// `enc_norm`); dumps `patch_embed`, `enc.block{i}`, `enc.out`.
    pub fn forward(&self, st: &mut Stage, v: usize, (h, w): (usize, usize)) -> Result<(View, TensorId)> {
        let p = self.patch;
        self.check_shape(&st.input_name(v, Port::Image), (h, w))?;
        let img = st.input(v, Port::Image, &[h, w, 3])?;
        let at = st.at(v);
        let grid = (h / p, w / p);
        let pos =
            st.g.weight(&format!("{at}pos"), &grid_positions(grid.0, grid.1), DType::F32)?;
        let view = View { pos, grid };
        let mut x = self.patch_embed.forward(st.g, &at, img)?;
        st.dump(v, Dump::PatchEmbed, x)?;
        for (i, b) in self.blocks.iter().enumerate() {
            x = b.forward(st.g, &at, x, view, self.rope_base)?;
            st.dump(v, Dump::EncBlock(i), x)?;
        }
        let e = self.norm.forward(st.g, &at, x)?;
        st.dump(v, Dump::EncOut, e)?;
        Ok((view, e))
    }
}
