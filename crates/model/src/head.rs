//! The downstream heads `downstream_head{1,2}` (docs/model.md §7): decoder tokens → the raw
//! 4-channel map (x, y, z, conf) before post-processing.

use huprior3r_engine::graph::TensorId;

use crate::config::{Config, HeadType};
use crate::dpt::DptHead;
use crate::error::Result;
use crate::layers::{node, Linear, Loader};
use crate::ports::Dump;
use crate::stage::Stage;
use crate::weights::Vb;

/// One view's head.
pub(crate) enum Head {
    /// `LinearPts3d` (docs/model.md §7.1): one Linear to `4·p²` per token, then pixel shuffle.
    Linear {
        /// `proj`.
        proj: Linear,
        /// The patch size.
        patch: usize,
        /// The head's path (the pixel shuffle is named under it).
        path: String,
    },
    /// `DPTOutputAdapter_fix` (docs/model.md §7.2).
    Dpt(Box<DptHead>),
}

impl Head {
    /// The head at `vb` (`downstream_head{V}`, or `ref.downstream_head{V}`).
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config) -> Result<Head> {
        let (cd, p) = (cfg.dec_embed_dim, cfg.patch_size);
        Ok(match cfg.head_type {
            HeadType::Linear => Head::Linear {
                proj: Linear::load(l, &vb.pp("proj"), cd, 4 * p * p)?,
                patch: p,
                path: vb.path().to_string(),
            },
            HeadType::Dpt => Head::Dpt(Box::new(DptHead::load(l, vb, cfg)?)),
        })
    }

    /// View `v`'s raw map `[H, W, 4]` from its decoder entries `dec` (`[enc, block 0, …,
    /// dec_norm(block L−1)]`) on token grid `grid`; dumps `head.proj` (linear head).
    pub fn forward(&self, st: &mut Stage, v: usize, dec: &[TensorId], grid: (usize, usize)) -> Result<TensorId> {
        let at = st.at(v);
        match self {
            Head::Linear { proj, patch, path } => {
                let x = proj.forward(st.g, &at, *dec.last().expect("the decoder output"))?;
                st.dump(v, Dump::HeadProj, x)?;
                Ok(st.g.pixel_shuffle(&node(&at, path, "pixel_shuffle"), x, grid, *patch)?)
            }
            Head::Dpt(hd) => hd.forward(st.g, &at, dec, grid),
        }
    }
}
