//! The DPT head `DPTOutputAdapter_fix` (docs/model.md §7.2): four decoder entries reassembled into
//! maps (`act_postprocess`), projected to 256 channels (`scratch.layer{k}_rn`), fused coarse
//! to fine by the `FeatureFusionBlock`s `scratch.refinenet4 … 1`, and the output convs `head`.

use huprior3r_engine::graph::{Graph, TensorId};

use crate::config::Config;
use crate::error::Result;
use crate::layers::{node, Conv, Loader};
use crate::weights::Vb;

/// The fixed DPT widths (docs/model.md §7.2): whatever the trunk, these do not change.
const DPT_LAYER_DIMS: [usize; 4] = [96, 192, 384, 768];
const DPT_FEATURES: usize = 256;
const DPT_LAST: usize = 128;

/// How an `act_postprocess` conv resamples its map.
#[derive(Clone, Copy)]
enum Resample {
    /// Stride 1.
    Keep,
    /// A transposed conv, stride = kernel.
    Up,
    /// Stride 2.
    Down,
}

/// `act_postprocess.{k}`: tokens → map, a 1×1 conv to the stage width, then the stage's
/// resampling conv (×4 and ×2 up, none, ×2 down).
struct Reassemble {
    convs: Vec<(Conv, Resample)>,
    path: String,
}

impl Reassemble {
    fn load(l: &mut Loader, vb: &Vb, k: usize, cin: usize) -> Result<Reassemble> {
        let d = DPT_LAYER_DIMS[k];
        let mut convs = vec![(Conv::load(l, &vb.pp(0), cin, d, 1, true)?, Resample::Keep)];
        match k {
            0 => convs.push((Conv::load_transposed(l, &vb.pp(1), d, d, 4)?, Resample::Up)),
            1 => convs.push((Conv::load_transposed(l, &vb.pp(1), d, d, 2)?, Resample::Up)),
            3 => convs.push((Conv::load(l, &vb.pp(1), d, d, 3, true)?, Resample::Down)),
            _ => {}
        }
        Ok(Reassemble {
            convs,
            path: vb.path().to_string(),
        })
    }

    fn forward(&self, g: &mut Graph, at: &str, tokens: TensorId, (h, w): (usize, usize)) -> Result<TensorId> {
        let c = g.shape(tokens)[1];
        let mut x = g.reshape(&node(at, &self.path, "tokens_to_map"), tokens, &[h, w, c])?;
        for (conv, resample) in &self.convs {
            x = match resample {
                Resample::Keep => conv.forward(g, at, x, 1)?,
                Resample::Up => conv.forward_transposed(g, at, x)?,
                Resample::Down => conv.forward(g, at, x, 2)?,
            };
        }
        Ok(x)
    }
}

/// `ResidualConvUnit_custom`: `conv2(relu(conv1(relu(x)))) + x`.
struct ResidualConvUnit {
    conv1: Conv,
    conv2: Conv,
    path: String,
}

impl ResidualConvUnit {
    fn load(l: &mut Loader, vb: &Vb) -> Result<ResidualConvUnit> {
        let f = DPT_FEATURES;
        Ok(ResidualConvUnit {
            conv1: Conv::load(l, &vb.pp("conv1"), f, f, 3, true)?,
            conv2: Conv::load(l, &vb.pp("conv2"), f, f, 3, true)?,
            path: vb.path().to_string(),
        })
    }

    fn forward(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let r = g.relu(&node(at, &self.path, "relu1"), x)?;
        let c = self.conv1.forward(g, at, r, 1)?;
        let r = g.relu(&node(at, &self.path, "relu2"), c)?;
        let c = self.conv2.forward(g, at, r, 1)?;
        Ok(g.add(&node(at, &self.path, "skip"), c, x)?)
    }
}

/// `FeatureFusionBlock_custom` (`scratch.refinenet{k}`): the coarser path plus the residual of
/// this level's map, a residual unit, a 1×1 out conv and a ×2 upsample.
struct FeatureFusionBlock {
    /// `resConfUnit1`: absent for refinenet4, whose single-input call never runs it.
    rcu1: Option<ResidualConvUnit>,
    rcu2: ResidualConvUnit,
    out_conv: Conv,
    path: String,
}

impl FeatureFusionBlock {
    fn load(l: &mut Loader, vb: &Vb, with_rcu1: bool) -> Result<FeatureFusionBlock> {
        let rcu1 = if with_rcu1 {
            Some(ResidualConvUnit::load(l, &vb.pp("resConfUnit1"))?)
        } else {
            None
        };
        Ok(FeatureFusionBlock {
            rcu1,
            rcu2: ResidualConvUnit::load(l, &vb.pp("resConfUnit2"))?,
            out_conv: Conv::load(l, &vb.pp("out_conv"), DPT_FEATURES, DPT_FEATURES, 1, true)?,
            path: vb.path().to_string(),
        })
    }

    /// `out_conv(up2(RCU2(a + RCU1(b))))`, the 1×1 out_conv run before the align_corners ×2
    /// upsample (they commute exactly: the bilinear weights sum to 1), at a quarter of the cost.
    fn forward(&self, g: &mut Graph, at: &str, a: TensorId, b: Option<TensorId>) -> Result<TensorId> {
        let mut x = a;
        if let (Some(b), Some(rcu1)) = (b, &self.rcu1) {
            let res = rcu1.forward(g, at, b)?;
            x = g.add(&node(at, &self.path, "add"), x, res)?;
        }
        let x = self.rcu2.forward(g, at, x)?;
        let x = self.out_conv.forward(g, at, x, 1)?;
        Ok(g.upsample2x_bilinear(&node(at, &self.path, "up"), x, true)?)
    }
}

/// `DPTOutputAdapter_fix` (docs/model.md §7.2) under `downstream_head{V}.dpt`.
pub(crate) struct DptHead {
    act: Vec<Reassemble>,
    layer_rn: Vec<Conv>,
    /// `refinenet1 … refinenet4`.
    fusion: Vec<FeatureFusionBlock>,
    /// `head.0`, `head.2`, `head.4` (`head.1` is the ×2 upsample, `head.3` a ReLU).
    head: [Conv; 3],
    head_path: String,
    hooks: [usize; 4],
}

impl DptHead {
    /// The head under `vb` (its tensors under `vb.dpt`).
    pub fn load(l: &mut Loader, vb: &Vb, cfg: &Config) -> Result<DptHead> {
        let dpt = vb.pp("dpt");
        let (ce, cd) = (cfg.enc_embed_dim, cfg.dec_embed_dim);
        let ap = dpt.pp("act_postprocess");
        let act = [ce, cd, cd, cd]
            .into_iter()
            .enumerate()
            .map(|(k, cin)| Reassemble::load(l, &ap.pp(k), k, cin))
            .collect::<Result<_>>()?;
        let scratch = dpt.pp("scratch");
        let mut layer_rn = Vec::new();
        for (k, &cin) in DPT_LAYER_DIMS.iter().enumerate() {
            // HF safetensors keep `layer{k}_rn`; a .pth also has the alias `layer_rn.{k-1}`.
            let vb = scratch
                .pp(format!("layer{}_rn", k + 1))
                .or_alias(&scratch.pp("layer_rn").pp(k), "weight");
            layer_rn.push(Conv::load(l, &vb, cin, DPT_FEATURES, 3, false)?);
        }
        let fusion = (1..=4)
            .map(|k| FeatureFusionBlock::load(l, &scratch.pp(format!("refinenet{k}")), k != 4))
            .collect::<Result<_>>()?;
        let h = dpt.pp("head");
        let (f, last) = (DPT_FEATURES, DPT_LAST);
        Ok(DptHead {
            act,
            layer_rn,
            fusion,
            head: [
                Conv::load(l, &h.pp(0), f, last, 3, true)?,
                Conv::load(l, &h.pp(2), last, last, 3, true)?,
                Conv::load(l, &h.pp(4), last, 4, 1, true)?,
            ],
            head_path: h.path().to_string(),
            hooks: cfg.dpt_hooks(),
        })
    }

    /// Decoder entries (`dec[0]` = enc_norm output, …, `dec[L]` = dec_norm output) on a token
    /// grid `(h, w)` → `[16h, 16w, 4]`.
    pub fn forward(&self, g: &mut Graph, at: &str, dec: &[TensorId], (h, w): (usize, usize)) -> Result<TensorId> {
        let mut layers = Vec::new();
        for (k, &hook) in self.hooks.iter().enumerate() {
            let x = self.act[k].forward(g, at, dec[hook], (h, w))?;
            layers.push(self.layer_rn[k].forward(g, at, x, 1)?);
        }
        let [r1, r2, r3, r4] = [0, 1, 2, 3].map(|k| &self.fusion[k]);
        let p4 = r4.forward(g, at, layers[3], None)?;
        // Upsample first, then crop to L3's grid (odd h or w): docs/model.md §7.2.
        let p4 = if g.shape(p4)[..2] == [h, w] {
            p4
        } else {
            g.crop2d(&node(at, &r4.path, "crop"), p4, 0..h, 0..w)?
        };
        let p3 = r3.forward(g, at, p4, Some(layers[2]))?;
        let p2 = r2.forward(g, at, p3, Some(layers[1]))?;
        let p1 = r1.forward(g, at, p2, Some(layers[0]))?;
        let x = self.head[0].forward(g, at, p1, 1)?;
        let x = g.upsample2x_bilinear(&node(at, &self.head_path, "1"), x, true)?;
        let x = self.head[1].forward(g, at, x, 1)?;
        let x = g.relu(&node(at, &self.head_path, "3"), x)?;
        self.head[2].forward(g, at, x, 1)
    }
}
