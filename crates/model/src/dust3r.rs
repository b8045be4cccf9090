//! The DUSt3R / MonST3R network (`AsymmetricCroCo3DStereo`, network.md §3–9) on the engine.
//!
//! The module tree mirrors the checkpoint key tree: `patch_embed`, `enc_blocks.E`, `enc_norm`,
//! `decoder_embed`, `dec_blocks.L` / `dec_blocks2.L`, `dec_norm`, `downstream_head{1,2}`.
//! Loading converts every tensor to the engine layout (linear weights `[K, N]`, conv weights
//! `[k·k·Cin, Cout]`), uploads it once and (unless asked to keep it) drops the host copy.
//! [`Network::build_pair`] emits the static graph of one image pair; [`Network::pair`] compiles it
//! once per pair of shapes and replays it; [`Network::pairs_batched`] runs several pairs of one
//! shape as one graph of independent copies (compiled once per shapes and batch size).

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use huprior3r_core::{DType, HostTensor};
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::{Constant, ExecOptions, Executable, Graph, TensorId};
use huprior3r_engine::ops::conv2d::{conv_transpose_weight_from_torch, conv_weight_from_torch, Conv2dParams};
use huprior3r_engine::ops::rope::grid_positions;

use crate::config::{Config, Fusion, HeadType, PriorConfig, FFM_HEADS};
use crate::weights::{RandomWeights, SafetensorsFile, Vb, WeightSource};

/// How weights are stored on the device, and whether the host copy is kept.
#[derive(Clone, Copy, Debug)]
pub struct LoadOptions {
    /// Storage type of the matrix and conv weights (biases and norms stay f32).
    pub dtype: DType,
    /// Keep each weight's host bytes after upload (needed for CPU reference forwards; doubles
    /// host memory for real models).
    pub keep_host: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            dtype: DType::F32,
            keep_host: false,
        }
    }
}

/// Turns checkpoint tensors into uploaded constants.
struct Loader<'a> {
    device: &'a Device,
    opts: LoadOptions,
    weight_bytes: u64,
    /// Bytes queued for upload since the last wait: wgpu keeps a staging copy of each
    /// `write_buffer` until the queue runs, so waiting every so often bounds the host peak.
    pending_upload: u64,
}

/// Upload bytes after which the loader waits for the queue.
const UPLOAD_FLUSH_BYTES: u64 = 64 << 20;

impl Loader<'_> {
    fn constant(&mut self, name: String, t: &HostTensor, dtype: DType) -> Result<Arc<Constant>> {
        let c = Constant::new(&name, t, dtype);
        c.upload(self.device)?;
        if !self.opts.keep_host {
            c.release_host();
        }
        self.weight_bytes += c.meta.bytes();
        self.pending_upload += c.meta.bytes();
        if self.pending_upload >= UPLOAD_FLUSH_BYTES {
            // An empty submit flushes the queued writes; the wait retires their staging memory.
            self.device.queue().submit([]);
            self.device.wait()?;
            self.pending_upload = 0;
        }
        Ok(c)
    }

    /// A bias or norm parameter: always f32.
    fn vector(&mut self, vb: &Vb, key: &str, n: usize) -> Result<Arc<Constant>> {
        let t = vb.get(key, &[n])?;
        self.constant(vb.name(key), &t, DType::F32)
    }

    fn linear(&mut self, vb: &Vb, k: usize, n: usize) -> Result<Linear> {
        let w = vb.get("weight", &[n, k])?;
        let w = self.constant(vb.name("weight"), &transpose(&w.data, n, k)?, self.opts.dtype)?;
        let b = Some(self.vector(vb, "bias", n)?);
        Ok(Linear { w, b })
    }

    /// A `Conv1d(k, n, 1)` applied per token (a ZeroConv): weight `[n, k, 1]`, run as a linear.
    fn conv1d_linear(&mut self, vb: &Vb, k: usize, n: usize) -> Result<Linear> {
        let w = vb.get("weight", &[n, k, 1])?;
        let w = transpose(&w.data, n, k)?;
        let w = self.constant(vb.name("weight"), &w, self.opts.dtype)?;
        Ok(Linear {
            w,
            b: Some(self.vector(vb, "bias", n)?),
        })
    }

    fn norm(&mut self, vb: &Vb, c: usize) -> Result<Norm> {
        Ok(Norm {
            w: self.vector(vb, "weight", c)?,
            b: self.vector(vb, "bias", c)?,
        })
    }

    /// A Conv2d `[cout, cin, k, k]` (+ bias), read under any of the aliased `weight_keys`.
    fn conv(&mut self, vb: &Vb, weight_keys: &[&str], cin: usize, cout: usize, k: usize, bias: bool) -> Result<Conv> {
        let w = vb.get_alias(weight_keys, &[cout, cin, k, k])?;
        let name = vb.name(
            weight_keys
                .iter()
                .find(|key| vb.contains(key))
                .unwrap_or(&weight_keys[0]),
        );
        let w = self.constant(name, &conv_weight_from_torch(&w)?, self.opts.dtype)?;
        let b = if bias {
            Some(self.vector(vb, "bias", cout)?)
        } else {
            None
        };
        Ok(Conv { w, b, k })
    }

    /// A ConvTranspose2d `[cin, cout, k, k]` + bias with stride = kernel.
    fn conv_transpose(&mut self, vb: &Vb, cin: usize, cout: usize, k: usize) -> Result<Conv> {
        let w = vb.get("weight", &[cin, cout, k, k])?;
        let w = self.constant(
            vb.name("weight"),
            &conv_transpose_weight_from_torch(&w)?,
            self.opts.dtype,
        )?;
        Ok(Conv {
            w,
            b: Some(self.vector(vb, "bias", cout)?),
            k,
        })
    }
}

/// PyTorch `[n, k]` (row-major) → `[k, n]`.
fn transpose(w: &[f32], n: usize, k: usize) -> Result<HostTensor> {
    let mut wt = vec![0f32; k * n];
    for o in 0..n {
        for i in 0..k {
            wt[i * n + o] = w[o * k + i];
        }
    }
    Ok(HostTensor::new(&[k, n], wt)?)
}

/// `y = x · W + b` with `W [K, N]`.
pub struct Linear {
    w: Arc<Constant>,
    b: Option<Arc<Constant>>,
}

fn bias(g: &mut Graph, b: &Option<Arc<Constant>>) -> Result<Option<TensorId>> {
    Ok(b.as_ref().map(|b| g.constant(b.clone())).transpose()?)
}

impl Linear {
    fn forward(&self, g: &mut Graph, name: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = bias(g, &self.b)?;
        Ok(g.linear(name, x, w, b)?)
    }
    fn forward_gelu(&self, g: &mut Graph, name: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = bias(g, &self.b)?;
        Ok(g.linear_gelu(name, x, w, b)?)
    }
    fn forward_residual(&self, g: &mut Graph, name: &str, x: TensorId, residual: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = bias(g, &self.b)?;
        Ok(g.linear_residual(name, x, w, b, residual)?)
    }
}

/// LayerNorm, eps 1e-6 (network.md §14.3).
pub struct Norm {
    w: Arc<Constant>,
    b: Arc<Constant>,
}

pub const LN_EPS: f32 = 1e-6;

impl Norm {
    fn forward(&self, g: &mut Graph, name: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = g.constant(self.b.clone())?;
        Ok(g.layer_norm(name, x, w, b, LN_EPS)?)
    }
}

/// A k×k convolution (weight `[k·k·Cin, Cout]`).
pub struct Conv {
    w: Arc<Constant>,
    b: Option<Arc<Constant>>,
    k: usize,
}

impl Conv {
    /// Stride `stride`, padding `k/2` (the "same" convs of the DPT head; 1×1 convs have none).
    fn forward(&self, g: &mut Graph, name: &str, x: TensorId, stride: usize) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = bias(g, &self.b)?;
        Ok(g.conv2d(name, x, w, b, Conv2dParams::new(self.k, stride, self.k / 2))?)
    }
    fn forward_transposed(&self, g: &mut Graph, name: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = bias(g, &self.b)?;
        Ok(g.conv_transpose2d(name, x, w, b, self.k, None)?)
    }
}

/// Token positions and grid of one view.
#[derive(Clone, Copy)]
pub struct View {
    pub pos: TensorId,
    pub grid: (usize, usize),
}

/// The attention block parameters shared by encoder and decoder self-attention.
pub struct SelfAttention {
    qkv: Linear,
    proj: Linear,
}

/// Encoder `Block` (network.md §5): pre-norm self-attention with RoPE2D, then the MLP.
pub struct Block {
    norm1: Norm,
    attn: SelfAttention,
    norm2: Norm,
    fc1: Linear,
    fc2: Linear,
    heads: usize,
}

fn self_attention(loader: &mut Loader, vb: &Vb, c: usize) -> Result<SelfAttention> {
    Ok(SelfAttention {
        qkv: loader.linear(&vb.pp("qkv"), c, 3 * c)?,
        proj: loader.linear(&vb.pp("proj"), c, c)?,
    })
}

impl Block {
    fn load(loader: &mut Loader, vb: &Vb, c: usize, heads: usize, mlp_ratio: usize) -> Result<Block> {
        Ok(Block {
            norm1: loader.norm(&vb.pp("norm1"), c)?,
            attn: self_attention(loader, &vb.pp("attn"), c)?,
            norm2: loader.norm(&vb.pp("norm2"), c)?,
            fc1: loader.linear(&vb.pp("mlp.fc1"), c, mlp_ratio * c)?,
            fc2: loader.linear(&vb.pp("mlp.fc2"), mlp_ratio * c, c)?,
            heads,
        })
    }

    fn forward(&self, g: &mut Graph, name: &str, x: TensorId, view: View, base: f32) -> Result<TensorId> {
        let x = self_attention_forward(g, name, &self.norm1, &self.attn, self.heads, x, view, base)?;
        mlp_forward(g, name, "norm2", &self.norm2, &self.fc1, &self.fc2, x)
    }
}

#[allow(clippy::too_many_arguments)]
fn self_attention_forward(
    g: &mut Graph,
    name: &str,
    norm: &Norm,
    attn: &SelfAttention,
    heads: usize,
    x: TensorId,
    view: View,
    base: f32,
) -> Result<TensorId> {
    let c = g.shape(x)[1];
    let n = norm.forward(g, &format!("{name}.norm1"), x)?;
    let qkv = attn.qkv.forward(g, &format!("{name}.attn.qkv"), n)?;
    let scale = 1.0 / ((c / heads) as f32).sqrt();
    let a = g.attention_qkv(&format!("{name}.attn"), qkv, heads, scale, Some((view.pos, base)))?;
    attn.proj.forward_residual(g, &format!("{name}.attn.proj"), a, x)
}

fn mlp_forward(
    g: &mut Graph,
    name: &str,
    norm_name: &str,
    norm: &Norm,
    fc1: &Linear,
    fc2: &Linear,
    x: TensorId,
) -> Result<TensorId> {
    let n = norm.forward(g, &format!("{name}.{norm_name}"), x)?;
    let h = fc1.forward_gelu(g, &format!("{name}.mlp.fc1"), n)?;
    fc2.forward_residual(g, &format!("{name}.mlp.fc2"), h, x)
}

/// `DecoderBlock` (network.md §6): self-attention, cross-attention to the other view's
/// `norm_y`-ed tokens, MLP.
pub struct DecoderBlock {
    norm1: Norm,
    attn: SelfAttention,
    norm2: Norm,
    norm_y: Norm,
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    norm3: Norm,
    fc1: Linear,
    fc2: Linear,
    heads: usize,
}

impl DecoderBlock {
    fn load(loader: &mut Loader, vb: &Vb, c: usize, heads: usize, mlp_ratio: usize) -> Result<DecoderBlock> {
        let ca = vb.pp("cross_attn");
        Ok(DecoderBlock {
            norm1: loader.norm(&vb.pp("norm1"), c)?,
            attn: self_attention(loader, &vb.pp("attn"), c)?,
            norm2: loader.norm(&vb.pp("norm2"), c)?,
            norm_y: loader.norm(&vb.pp("norm_y"), c)?,
            projq: loader.linear(&ca.pp("projq"), c, c)?,
            projk: loader.linear(&ca.pp("projk"), c, c)?,
            projv: loader.linear(&ca.pp("projv"), c, c)?,
            proj: loader.linear(&ca.pp("proj"), c, c)?,
            norm3: loader.norm(&vb.pp("norm3"), c)?,
            fc1: loader.linear(&vb.pp("mlp.fc1"), c, mlp_ratio * c)?,
            fc2: loader.linear(&vb.pp("mlp.fc2"), mlp_ratio * c, c)?,
            heads,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        g: &mut Graph,
        name: &str,
        x: TensorId,
        y: TensorId,
        xv: View,
        yv: View,
        base: f32,
    ) -> Result<TensorId> {
        let x = self_attention_forward(g, name, &self.norm1, &self.attn, self.heads, x, xv, base)?;
        let c = g.shape(x)[1];
        let y_ = self.norm_y.forward(g, &format!("{name}.norm_y"), y)?;
        let n = self.norm2.forward(g, &format!("{name}.norm2"), x)?;
        let q = self.projq.forward(g, &format!("{name}.cross_attn.projq"), n)?;
        let k = self.projk.forward(g, &format!("{name}.cross_attn.projk"), y_)?;
        let v = self.projv.forward(g, &format!("{name}.cross_attn.projv"), y_)?;
        let scale = 1.0 / ((c / self.heads) as f32).sqrt();
        let a = g.attention(
            &format!("{name}.cross_attn"),
            q,
            k,
            v,
            self.heads,
            scale,
            Some((xv.pos, yv.pos, base)),
        )?;
        let x = self
            .proj
            .forward_residual(g, &format!("{name}.cross_attn.proj"), a, x)?;
        mlp_forward(g, name, "norm3", &self.norm3, &self.fc1, &self.fc2, x)
    }
}

/// `pm_mono` / `pm_smpl` (huprior3r.md §3): a 16×16 patch embedding of a point map and
/// `pm_depth` encoder-style blocks, no norm after. With no blocks it is Align3R's
/// `patch_embed_point_cloud`.
pub struct PointEncoder {
    proj: Conv,
    blocks: Vec<Block>,
}

impl PointEncoder {
    fn forward(&self, g: &mut Graph, name: &str, pts: TensorId, view: View, base: f32) -> Result<TensorId> {
        let w = g.constant(self.proj.w.clone())?;
        let b = bias(g, &self.proj.b)?;
        let p = self.proj.k;
        let mut x = g.patch_embed(&format!("{name}.proj"), pts, w, b.unwrap(), p)?;
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(g, &format!("{name}.blocks.{i}"), x, view, base)?;
        }
        Ok(x)
    }
}

/// The Feature Fusion Module of one view (huprior3r.md §3): 8-head cross-attention from
/// `[E | F_mono]` to `F_smpl`, a gate MLP, `F_fused = F_mono + sigmoid(gate) ⊙ F_cross`.
pub struct Ffm {
    q: Linear,
    k: Linear,
    v: Linear,
    proj: Linear,
    gate0: Linear,
    gate2: Linear,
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
            q: l.linear(&vb.pp("q"), ce + cp, cp)?,
            k: l.linear(&vb.pp("k"), cp, cp)?,
            v: l.linear(&vb.pp("v"), cp, cp)?,
            proj: l.linear(&vb.pp("proj"), cp, cp)?,
            gate0: l.linear(&vb.pp("gate.0"), 3 * cp, cp)?,
            gate2: l.linear(&vb.pp("gate.2"), cp, cp)?,
        })
    }

    fn forward(&self, g: &mut Graph, name: &str, e: TensorId, f_mono: TensorId, f_smpl: TensorId) -> Result<FfmOut> {
        let cp = g.shape(f_mono)[1];
        let qin = g.concat_channels(&format!("{name}.q_in"), e, f_mono)?;
        let q = self.q.forward(g, &format!("{name}.q"), qin)?;
        let k = self.k.forward(g, &format!("{name}.k"), f_smpl)?;
        let v = self.v.forward(g, &format!("{name}.v"), f_smpl)?;
        let scale = 1.0 / ((cp / FFM_HEADS) as f32).sqrt();
        let a = g.attention(&format!("{name}.mha"), q, k, v, FFM_HEADS, scale, None)?;
        let cross = self.proj.forward(g, &format!("{name}.proj"), a)?;
        let c1 = g.concat_channels(&format!("{name}.gate_in.0"), cross, f_mono)?;
        let gin = g.concat_channels(&format!("{name}.gate_in"), c1, f_smpl)?;
        let h = self.gate0.forward_gelu(g, &format!("{name}.gate.0"), gin)?;
        let gate_logits = self.gate2.forward(g, &format!("{name}.gate.2"), h)?;
        let fused = g.gated_fusion(&format!("{name}.fuse"), f_mono, gate_logits, cross)?;
        Ok(FfmOut {
            cross,
            gate_logits,
            fused,
        })
    }
}

/// A point-token chain: `dec_blocks_pc` and its ZeroConvs `Z_0 … Z_{n_pc}`.
pub struct PointChain {
    blocks: Vec<Block>,
    zero_convs: Vec<Linear>,
}

impl PointChain {
    fn load(l: &mut Loader, vb: &Vb, blocks_key: &str, zc_key: &str, cfg: &Config) -> Result<PointChain> {
        let cd = cfg.dec_embed_dim;
        Ok(PointChain {
            blocks: (0..cfg.n_pc())
                .map(|i| Block::load(l, &vb.pp(blocks_key).pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                .collect::<Result<_>>()?,
            zero_convs: (0..=cfg.n_pc())
                .map(|i| l.conv1d_linear(&vb.pp(zc_key).pp(i).pp(0), cd, cd))
                .collect::<Result<_>>()?,
        })
    }
}

/// The depth / human prior branch (network.md §10, huprior3r.md §3).
pub struct PriorBranch {
    pub cfg: PriorConfig,
    pm_mono: PointEncoder,
    pm_smpl: Option<PointEncoder>,
    ffm: Option<[Ffm; 2]>,
    chain: PointChain,
    /// `fusion = add`: `dec_blocks_pc_smpl` / `zero_convs_smpl`.
    smpl_chain: Option<PointChain>,
}

/// The prior point maps of one pair at network resolution, channels-last `[H, W, 3]`
/// (normalised as huprior3r.md §2; SMPL zero outside the body).
#[derive(Clone, Debug)]
pub struct PairPriors {
    pub pts_mono: [HostTensor; 2],
    /// Unused by `fusion = none` (Align3R).
    pub pts_smpl: [HostTensor; 2],
}

/// Graph-building context: the graph, whether to dump intermediates, and the name prefixes of
/// inputs (`""`, `"crop."` or a batch slot's `"b{k}."`) and of nodes and dumps (`""`,
/// `"refine."` or `"b{k}."`).
struct Stage<'a> {
    g: &'a mut Graph,
    dump: bool,
    inp: &'a str,
    out: &'a str,
}

/// A view's point tokens entering the decoder: `P0` (fused or mono) and, for `add`, the SMPL
/// chain's `Ps0`.
#[derive(Clone, Copy)]
struct PriorTokens {
    p0: TensorId,
    ps0: Option<TensorId>,
}

/// The prior configuration a checkpoint's tensors imply (huprior3r.md §5 "Detection").
pub fn detect_prior(names: &std::collections::BTreeSet<String>) -> Option<PriorConfig> {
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
    fn load(l: &mut Loader, vb: &Vb, cfg: &Config, pc: PriorConfig) -> Result<PriorBranch> {
        let (ce, cd, p) = (cfg.enc_embed_dim, cfg.dec_embed_dim, cfg.patch_size);
        let encoder = |l: &mut Loader, key: &str, proj: Conv| -> Result<PointEncoder> {
            Ok(PointEncoder {
                proj,
                blocks: (0..pc.pm_depth)
                    .map(|i| Block::load(l, &vb.pp(key).pp("blocks").pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                    .collect::<Result<_>>()?,
            })
        };
        // `pm_mono.proj` or its Align3R name; both present must agree (huprior3r.md §5).
        let (a, b) = ("pm_mono.proj", "patch_embed_point_cloud.proj");
        if vb.contains(&format!("{a}.weight")) && vb.contains(&format!("{b}.weight")) {
            for key in ["weight", "bias"] {
                let shape: &[usize] = if key == "weight" { &[cd, 3, p, p] } else { &[cd] };
                let x = vb.pp(a).get(key, shape)?;
                let y = vb.pp(b).get(key, shape)?;
                if x.data != y.data {
                    return Err(Error::Input {
                        name: format!("{a}.{key}"),
                        msg: format!(
                            "differs from its alias {b}.{key}; a checkpoint may hold either, not two different tensors"
                        ),
                    });
                }
            }
        }
        let mono_key = if vb.contains(&format!("{a}.weight")) || !vb.contains(&format!("{b}.weight")) {
            a
        } else {
            b
        };
        let proj = l.conv(&vb.pp(mono_key), &["weight"], 3, cd, p, true)?;
        let pm_mono = encoder(l, "pm_mono", proj)?;
        let pm_smpl = match pc.fusion {
            Fusion::None => None,
            _ => {
                let proj = l.conv(&vb.pp("pm_smpl.proj"), &["weight"], 3, cd, p, true)?;
                Some(encoder(l, "pm_smpl", proj)?)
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
}

/// `ref.cross.{l}` (huprior3r.md §4): crop point tokens attend to the global scene tokens of the
/// same view; no RoPE (the grids differ).
pub struct RefCross {
    norm_q: Norm,
    norm_kv: Norm,
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    heads: usize,
}

impl RefCross {
    fn forward(&self, g: &mut Graph, name: &str, p: TensorId, scene: TensorId) -> Result<TensorId> {
        let nq = self.norm_q.forward(g, &format!("{name}.norm_q"), p)?;
        let nkv = self.norm_kv.forward(g, &format!("{name}.norm_kv"), scene)?;
        let q = self.projq.forward(g, &format!("{name}.projq"), nq)?;
        let k = self.projk.forward(g, &format!("{name}.projk"), nkv)?;
        let v = self.projv.forward(g, &format!("{name}.projv"), nkv)?;
        let c = g.shape(q)[1];
        let scale = 1.0 / ((c / self.heads) as f32).sqrt();
        let a = g.attention(&format!("{name}.attn"), q, k, v, self.heads, scale, None)?;
        self.proj.forward(g, &format!("{name}.proj"), a)
    }
}

/// The refinement network under `ref.` (huprior3r.md §4–5).
pub struct RefineBranch {
    patch_embed_points: Conv,
    zero_conv_points: Linear,
    zero_convs: Vec<Linear>,
    decoder_embed: Linear,
    dec_blocks: [Vec<DecoderBlock>; 2],
    dec_norm: Norm,
    heads: [Head; 2],
    cross: Vec<RefCross>,
}

/// The refinement pass's own inputs per view: the crop's image and priors (graph inputs
/// `crop.view{V}.img`, `.pts_mono`, `.pts_smpl`) and the global points resampled to the crop
/// (`crop.view{V}.pts_point`, see [`Network::point_guide`]), all `[H, W, 3]`, plus the global pass's
/// scene tokens ([`GlobalPass::scene`]).
#[derive(Clone, Debug)]
pub struct RefineInputs {
    pub img: [HostTensor; 2],
    pub priors: PairPriors,
    pub pts_point: [HostTensor; 2],
}

/// A global pass that kept what refinement needs.
#[derive(Clone, Debug)]
pub struct GlobalPass {
    pub out: PairOutput,
    /// `scene[v][i]` = view v's decoder stream right after injection point i, `[N, Cd]`.
    pub scene: [Vec<HostTensor>; 2],
}

/// `LinearPts3d` (network.md §7.1).
pub struct LinearHead {
    proj: Linear,
    patch: usize,
}

/// `FeatureFusionBlock_custom` of the DPT head: two residual conv units and a 1×1 out conv.
pub struct RefineNet {
    /// `resConfUnit1`: absent for refinenet4, whose single-input call never runs it.
    rcu1: Option<[Conv; 2]>,
    rcu2: [Conv; 2],
    out_conv: Conv,
}

/// `DPTOutputAdapter_fix` (network.md §7.2).
pub struct DptHead {
    act: Vec<Vec<Conv>>,
    layer_rn: Vec<Conv>,
    refinenets: Vec<RefineNet>,
    head0: Conv,
    head2: Conv,
    head4: Conv,
    hooks: [usize; 4],
}

pub enum Head {
    Linear(LinearHead),
    Dpt(DptHead),
}

/// The fixed DPT widths (network.md §7.2): whatever the trunk, these do not change.
const DPT_LAYER_DIMS: [usize; 4] = [96, 192, 384, 768];
const DPT_FEATURES: usize = 256;
const DPT_LAST: usize = 128;

impl DptHead {
    fn load(loader: &mut Loader, vb: &Vb, cfg: &Config) -> Result<DptHead> {
        let dpt = vb.pp("dpt");
        let ap = dpt.pp("act_postprocess");
        let dims_in = [
            cfg.enc_embed_dim,
            cfg.dec_embed_dim,
            cfg.dec_embed_dim,
            cfg.dec_embed_dim,
        ];
        let d = DPT_LAYER_DIMS;
        let act = vec![
            vec![
                loader.conv(&ap.pp("0.0"), &["weight"], dims_in[0], d[0], 1, true)?,
                loader.conv_transpose(&ap.pp("0.1"), d[0], d[0], 4)?,
            ],
            vec![
                loader.conv(&ap.pp("1.0"), &["weight"], dims_in[1], d[1], 1, true)?,
                loader.conv_transpose(&ap.pp("1.1"), d[1], d[1], 2)?,
            ],
            vec![loader.conv(&ap.pp("2.0"), &["weight"], dims_in[2], d[2], 1, true)?],
            vec![
                loader.conv(&ap.pp("3.0"), &["weight"], dims_in[3], d[3], 1, true)?,
                loader.conv(&ap.pp("3.1"), &["weight"], d[3], d[3], 3, true)?,
            ],
        ];
        let scratch = dpt.pp("scratch");
        let mut layer_rn = Vec::new();
        for (k, &cin) in d.iter().enumerate() {
            // HF safetensors keep `layer{k}_rn`; a .pth also has the alias `layer_rn.{k-1}`.
            let a = format!("layer{}_rn.weight", k + 1);
            let b = format!("layer_rn.{k}.weight");
            layer_rn.push(loader.conv(&scratch, &[&a, &b], cin, DPT_FEATURES, 3, false)?);
        }
        let f = DPT_FEATURES;
        let mut rcu = |vb: &Vb| -> Result<[Conv; 2]> {
            Ok([
                loader.conv(&vb.pp("conv1"), &["weight"], f, f, 3, true)?,
                loader.conv(&vb.pp("conv2"), &["weight"], f, f, 3, true)?,
            ])
        };
        let mut refine = Vec::new();
        for k in 1..=4 {
            let r = scratch.pp(format!("refinenet{k}"));
            let rcu1 = if k == 4 {
                None
            } else {
                Some(rcu(&r.pp("resConfUnit1"))?)
            };
            let rcu2 = rcu(&r.pp("resConfUnit2"))?;
            refine.push((rcu1, rcu2, r));
        }
        let mut refinenets = Vec::new();
        for (rcu1, rcu2, r) in refine {
            refinenets.push(RefineNet {
                rcu1,
                rcu2,
                out_conv: loader.conv(&r.pp("out_conv"), &["weight"], f, f, 1, true)?,
            });
        }
        let h = dpt.pp("head");
        Ok(DptHead {
            act,
            layer_rn,
            refinenets,
            head0: loader.conv(&h.pp(0), &["weight"], f, DPT_LAST, 3, true)?,
            head2: loader.conv(&h.pp(2), &["weight"], DPT_LAST, DPT_LAST, 3, true)?,
            head4: loader.conv(&h.pp(4), &["weight"], DPT_LAST, 4, 1, true)?,
            hooks: cfg.dpt_hooks(),
        })
    }

    /// `RCU(x) = conv2(relu(conv1(relu(x)))) + x`.
    fn rcu(g: &mut Graph, name: &str, convs: &[Conv; 2], x: TensorId) -> Result<TensorId> {
        let r = g.relu(&format!("{name}.relu1"), x)?;
        let c = convs[0].forward(g, &format!("{name}.conv1"), r, 1)?;
        let r = g.relu(&format!("{name}.relu2"), c)?;
        let c = convs[1].forward(g, &format!("{name}.conv2"), r, 1)?;
        Ok(g.add(&format!("{name}.skip"), c, x)?)
    }

    /// `out_conv(up2(RCU2(a + RCU1(b))))`, the 1×1 out_conv run before the align_corners ×2
    /// upsample (they commute exactly: the bilinear weights sum to 1), at a quarter of the cost.
    fn refine(g: &mut Graph, name: &str, r: &RefineNet, a: TensorId, b: Option<TensorId>) -> Result<TensorId> {
        let mut x = a;
        if let (Some(b), Some(rcu1)) = (b, &r.rcu1) {
            let res = Self::rcu(g, &format!("{name}.resConfUnit1"), rcu1, b)?;
            x = g.add(&format!("{name}.add"), x, res)?;
        }
        let x = Self::rcu(g, &format!("{name}.resConfUnit2"), &r.rcu2, x)?;
        let x = r.out_conv.forward(g, &format!("{name}.out_conv"), x, 1)?;
        Ok(g.upsample2x_bilinear(&format!("{name}.up"), x, true)?)
    }

    /// Decoder entries (`dec[0]` = enc_norm output, …, `dec[L]` = dec_norm output) → `[H, W, 4]`.
    fn forward(&self, g: &mut Graph, name: &str, dec: &[TensorId], (h, w): (usize, usize)) -> Result<TensorId> {
        let mut layers = Vec::new();
        for (k, &hook) in self.hooks.iter().enumerate() {
            let tok = dec[hook];
            let c = g.shape(tok)[1];
            let p = format!("{name}.dpt.act_postprocess.{k}");
            let mut x = g.reshape(&format!("{p}.tokens_to_map"), tok, &[h, w, c])?;
            for (j, conv) in self.act[k].iter().enumerate() {
                let nm = format!("{p}.{j}");
                x = match (k, j) {
                    (0, 1) | (1, 1) => conv.forward_transposed(g, &nm, x)?,
                    (3, 1) => conv.forward(g, &nm, x, 2)?,
                    _ => conv.forward(g, &nm, x, 1)?,
                };
            }
            let rn = self.layer_rn[k].forward(g, &format!("{name}.dpt.scratch.layer{}_rn", k + 1), x, 1)?;
            layers.push(rn);
        }
        let s = format!("{name}.dpt.scratch");
        let p4 = Self::refine(g, &format!("{s}.refinenet4"), &self.refinenets[3], layers[3], None)?;
        // Upsample first, then crop to L3's grid (odd h or w): network.md §7.2.
        let p4 = if g.shape(p4)[..2] == [h, w] {
            p4
        } else {
            g.crop2d(&format!("{s}.refinenet4.crop"), p4, 0..h, 0..w)?
        };
        let p3 = Self::refine(g, &format!("{s}.refinenet3"), &self.refinenets[2], p4, Some(layers[2]))?;
        let p2 = Self::refine(g, &format!("{s}.refinenet2"), &self.refinenets[1], p3, Some(layers[1]))?;
        let p1 = Self::refine(g, &format!("{s}.refinenet1"), &self.refinenets[0], p2, Some(layers[0]))?;
        let x = self.head0.forward(g, &format!("{name}.dpt.head.0"), p1, 1)?;
        let x = g.upsample2x_bilinear(&format!("{name}.dpt.head.1"), x, true)?;
        let x = self.head2.forward(g, &format!("{name}.dpt.head.2"), x, 1)?;
        let x = g.relu(&format!("{name}.dpt.head.3"), x)?;
        self.head4.forward(g, &format!("{name}.dpt.head.4"), x, 1)
    }
}

/// A loaded DUSt3R-family model.
pub struct Network {
    pub cfg: Config,
    device: Device,
    patch_embed: Conv,
    enc_blocks: Vec<Block>,
    enc_norm: Norm,
    decoder_embed: Linear,
    dec_blocks: [Vec<DecoderBlock>; 2],
    dec_norm: Norm,
    heads: [Head; 2],
    prior: Option<PriorBranch>,
    refine: Option<RefineBranch>,
    /// Bytes of all weights as stored on the device.
    pub weight_bytes: u64,
    pub opts: LoadOptions,
    cache: Mutex<HashMap<PairKey, Arc<Executable>>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct PairKey {
    shape1: (usize, usize),
    shape2: (usize, usize),
    dump: bool,
    pass: Pass,
    /// Independent pairs in the graph (slot k's names prefixed `b{k}.`); 1 = the plain pair graph.
    batch: usize,
}

/// Which graph of a pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Pass {
    Global,
    /// The global pass keeping the scene tokens for refinement.
    GlobalScene,
    Refine,
}

/// Keys a checkpoint may hold that the inference forward never reads (network.md §16.11).
fn expected_unused(key: &str) -> bool {
    key == "mask_token"
        || key.contains(".dpt.scratch.refinenet4.resConfUnit1.")
        || key.contains(".dpt.scratch.layer_rn.")
}

/// One pair's results (network.md §8), channels-last.
#[derive(Clone, Debug)]
pub struct PairOutput {
    /// View 1's points in view 1's frame, `[H1, W1, 3]`.
    pub pts3d: HostTensor,
    /// View 1's confidence `[H1, W1]` (≥ 1).
    pub conf: HostTensor,
    /// View 2's points in view 1's frame, `[H2, W2, 3]`.
    pub pts3d_in_other_view: HostTensor,
    /// View 2's confidence `[H2, W2]`.
    pub conf2: HostTensor,
    /// With `dump`: the encoder output and every decoder layer's output of both views, named as in
    /// the golden data (`view1.enc.out`, `view2.dec.block0`, …; `viewV.head.raw` is `[4, H, W]`).
    pub intermediates: Vec<(String, HostTensor)>,
}

impl Network {
    /// Loads a model: a folder with `config.json` and `model.safetensors` (the Hugging Face
    /// layout), or a single `.safetensors` whose metadata holds the config JSON under `config`.
    pub fn load(device: &Device, path: &Path, opts: LoadOptions) -> Result<Network> {
        let (mut cfg, file) = open_model(path)?;
        let detected = detect_prior(&file.names());
        match (cfg.prior, detected) {
            (Some(stated), Some(found)) if stated != found => {
                return Err(Error::Input {
                    name: path.display().to_string(),
                    msg: format!(
                        "config states fusion `{}` with pm_depth {}, but the tensors are those of fusion `{}` with pm_depth {}",
                        stated.fusion.name(),
                        stated.pm_depth,
                        found.fusion.name(),
                        found.pm_depth
                    ),
                })
            }
            (Some(_), None) => {
                return Err(Error::Input {
                    name: path.display().to_string(),
                    msg: "config states a prior branch (fusion / pm_depth) but the checkpoint has no pm_mono / patch_embed_point_cloud tensors".into(),
                })
            }
            _ => cfg.prior = detected,
        }
        cfg.refine = file.names().iter().any(|n| n.starts_with("ref."));
        let file = Arc::new(file);
        let model = Network::from_source(device, cfg, file.clone(), opts)?;
        let unexpected: Vec<String> = file.unused().into_iter().filter(|k| !expected_unused(k)).collect();
        if !unexpected.is_empty() {
            return Err(Error::Input {
                name: path.display().to_string(),
                msg: format!(
                    "holds {} tensors this {} architecture does not use (a checkpoint of another architecture?): {}{}",
                    unexpected.len(),
                    model.cfg.head_type.name(),
                    unexpected.iter().take(5).cloned().collect::<Vec<_>>().join(", "),
                    if unexpected.len() > 5 { ", …" } else { "" }
                ),
            });
        }
        Ok(model)
    }

    /// A model of `cfg` with seeded random weights (benchmarks, tests).
    pub fn random(device: &Device, cfg: Config, seed: u64, opts: LoadOptions) -> Result<Network> {
        Network::from_source(device, cfg, Arc::new(RandomWeights { seed }), opts)
    }

    /// Builds the module tree from any weight source.
    pub fn from_source(device: &Device, cfg: Config, src: Arc<dyn WeightSource>, opts: LoadOptions) -> Result<Network> {
        cfg.validate("model config")?;
        let vb = Vb::new(src);
        let mut l = Loader {
            device,
            opts,
            weight_bytes: 0,
            pending_upload: 0,
        };
        let (ce, cd, p) = (cfg.enc_embed_dim, cfg.dec_embed_dim, cfg.patch_size);
        let patch_embed = l.conv(&vb.pp("patch_embed.proj"), &["weight"], 3, ce, p, true)?;
        let enc_blocks = (0..cfg.enc_depth)
            .map(|i| Block::load(&mut l, &vb.pp("enc_blocks").pp(i), ce, cfg.enc_num_heads, cfg.mlp_ratio))
            .collect::<Result<Vec<_>>>()?;
        let enc_norm = l.norm(&vb.pp("enc_norm"), ce)?;
        let decoder_embed = l.linear(&vb.pp("decoder_embed"), ce, cd)?;
        let dec = |key: &str, l: &mut Loader| {
            (0..cfg.dec_depth)
                .map(|i| DecoderBlock::load(l, &vb.pp(key).pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                .collect::<Result<Vec<_>>>()
        };
        let dec_blocks = [dec("dec_blocks", &mut l)?, dec("dec_blocks2", &mut l)?];
        let dec_norm = l.norm(&vb.pp("dec_norm"), cd)?;
        let head = |v: usize, l: &mut Loader| -> Result<Head> {
            let hv = vb.pp(format!("downstream_head{v}"));
            Ok(match cfg.head_type {
                HeadType::Linear => Head::Linear(LinearHead {
                    proj: l.linear(&hv.pp("proj"), cd, 4 * p * p)?,
                    patch: p,
                }),
                HeadType::Dpt => Head::Dpt(DptHead::load(l, &hv, &cfg)?),
            })
        };
        let heads = [head(1, &mut l)?, head(2, &mut l)?];
        let prior = match cfg.prior {
            Some(pc) => Some(PriorBranch::load(&mut l, &vb, &cfg, pc)?),
            None => None,
        };
        let refine = if cfg.refine {
            let r = vb.pp("ref");
            let ref_dec = |key: &str, l: &mut Loader| {
                (0..cfg.dec_depth)
                    .map(|i| DecoderBlock::load(l, &r.pp(key).pp(i), cd, cfg.dec_num_heads, cfg.mlp_ratio))
                    .collect::<Result<Vec<_>>>()
            };
            let ref_head = |v: usize, l: &mut Loader| -> Result<Head> {
                let hv = r.pp(format!("downstream_head{v}"));
                Ok(match cfg.head_type {
                    HeadType::Linear => Head::Linear(LinearHead {
                        proj: l.linear(&hv.pp("proj"), cd, 4 * p * p)?,
                        patch: p,
                    }),
                    HeadType::Dpt => Head::Dpt(DptHead::load(l, &hv, &cfg)?),
                })
            };
            let mut cross = Vec::new();
            for i in 0..cfg.n_pc() {
                let c = r.pp("cross").pp(i);
                cross.push(RefCross {
                    norm_q: l.norm(&c.pp("norm_q"), cd)?,
                    norm_kv: l.norm(&c.pp("norm_kv"), cd)?,
                    projq: l.linear(&c.pp("projq"), cd, cd)?,
                    projk: l.linear(&c.pp("projk"), cd, cd)?,
                    projv: l.linear(&c.pp("projv"), cd, cd)?,
                    proj: l.linear(&c.pp("proj"), cd, cd)?,
                    heads: cfg.dec_num_heads,
                });
            }
            Some(RefineBranch {
                patch_embed_points: l.conv(&r.pp("patch_embed_points.proj"), &["weight"], 3, cd, p, true)?,
                zero_conv_points: l.conv1d_linear(&r.pp("zero_conv_points.0"), cd, cd)?,
                zero_convs: (0..=cfg.n_pc())
                    .map(|i| l.conv1d_linear(&r.pp("zero_convs").pp(i).pp(0), cd, cd))
                    .collect::<Result<_>>()?,
                decoder_embed: l.linear(&r.pp("decoder_embed"), ce, cd)?,
                dec_blocks: [ref_dec("dec_blocks", &mut l)?, ref_dec("dec_blocks2", &mut l)?],
                dec_norm: l.norm(&r.pp("dec_norm"), cd)?,
                heads: [ref_head(1, &mut l)?, ref_head(2, &mut l)?],
                cross,
            })
        } else {
            None
        };
        // Weight uploads were queued; finish them so upload errors surface at load.
        device.wait()?;
        Ok(Network {
            weight_bytes: l.weight_bytes,
            opts,
            cfg,
            device: device.clone(),
            patch_embed,
            enc_blocks,
            enc_norm,
            decoder_embed,
            dec_blocks,
            dec_norm,
            heads,
            prior,
            refine,
            cache: Mutex::new(HashMap::new()),
        })
    }

    /// Checks an image shape `(H, W)` for this model.
    fn check_shape(&self, what: &str, (h, w): (usize, usize)) -> Result<()> {
        let p = self.cfg.patch_size;
        if h < p || w < p || h % p != 0 || w % p != 0 {
            return Err(Error::Input {
                name: what.to_string(),
                msg: format!("image of {w}×{h} (W×H): both sides must be positive multiples of the patch size {p}"),
            });
        }
        Ok(())
    }

    /// The static graph of one pair: inputs `view1.img [H1, W1, 3]` and `view2.img [H2, W2, 3]`
    /// (normalised RGB, channels-last) and, with a prior branch, `view{1,2}.pts_mono` /
    /// `view{1,2}.pts_smpl [H, W, 3]`; outputs `view1.out` / `view2.out` `[H, W, 4]` = (x, y, z,
    /// conf) after post-processing, with `dump` the intermediates of [`PairOutput`], and with
    /// `scene` the scene tokens the refinement pass reads (`view{V}.scene.{i}`, i = 0..=n_pc).
    pub fn build_pair(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Graph> {
        self.build_pair_ext(s1, s2, dump, false)
    }

    fn build_pair_ext(&self, s1: (usize, usize), s2: (usize, usize), dump: bool, scene: bool) -> Result<Graph> {
        let mut graph = Graph::new();
        self.build_pair_into(&mut graph, "", s1, s2, dump, scene)?;
        Ok(graph)
    }

    /// Adds one pair network to `graph`, every input, node and output name prefixed by `pre`
    /// (`""` for the single-pair graph, `"b{k}."` for slot k of a batch).
    #[allow(clippy::too_many_arguments)]
    fn build_pair_into(
        &self,
        graph: &mut Graph,
        pre: &str,
        s1: (usize, usize),
        s2: (usize, usize),
        dump: bool,
        scene: bool,
    ) -> Result<()> {
        let cfg = &self.cfg;
        let base = cfg.rope_base;
        let mut st = Stage {
            g: graph,
            dump,
            inp: pre,
            out: pre,
        };
        let (views, enc) = self.encode_pair(&mut st, [s1, s2])?;
        let pts = self.prior_tokens(&mut st, [s1, s2], &views, &enc)?;
        let g = &mut *st.g;
        // Decoders in lock-step: both read the other's previous layer (network.md §6).
        let mut f = Vec::new();
        for v in 0..2 {
            let d = self
                .decoder_embed
                .forward(g, &format!("{pre}view{}.decoder_embed", v + 1), enc[v])?;
            if dump {
                g.output(&format!("{pre}view{}.dec.embed", v + 1), d)?;
            }
            f.push(d);
        }
        // Point-token streams of each view: (mono or fused chain, SMPL chain for `add`).
        let mut streams: Vec<(TensorId, Option<TensorId>)> = Vec::new();
        if let (Some(pb), Some(pt)) = (&self.prior, &pts) {
            for v in 0..2 {
                streams.push((pt[v].p0, pt[v].ps0));
                f[v] = self.inject(g, pre, pb, v, 0, f[v], streams[v])?;
                if dump {
                    g.output(&format!("{pre}view{}.dec.inject0", v + 1), f[v])?;
                }
                if scene {
                    g.output(&format!("{pre}view{}.scene.0", v + 1), f[v])?;
                }
            }
        }
        let n_pc = cfg.n_pc();
        let dec = self.decoder_lockstep(g, pre, &self.dec_blocks, f, &enc, &views, dump, |g, v, l, x| {
            let Some(pb) = self.prior.as_ref().filter(|_| l < n_pc) else {
                return Ok(x);
            };
            let vn = v + 1;
            let (p, ps) = streams[v];
            let p = pb.chain.blocks[l].forward(g, &format!("{pre}view{vn}.dec_blocks_pc.{l}"), p, views[v], base)?;
            if dump {
                g.output(&format!("{pre}view{vn}.pc.block{l}"), p)?;
            }
            let ps = match (ps, &pb.smpl_chain) {
                (Some(ps), Some(sc)) => {
                    let ps = sc.blocks[l].forward(
                        g,
                        &format!("{pre}view{vn}.dec_blocks_pc_smpl.{l}"),
                        ps,
                        views[v],
                        base,
                    )?;
                    if dump {
                        g.output(&format!("{pre}view{vn}.pcs.block{l}"), ps)?;
                    }
                    Some(ps)
                }
                _ => None,
            };
            streams[v] = (p, ps);
            let x = self.inject(g, pre, pb, v, l + 1, x, streams[v])?;
            if scene {
                g.output(&format!("{pre}view{vn}.scene.{}", l + 1), x)?;
            }
            Ok(x)
        })?;
        let mut st = Stage {
            g,
            dump,
            inp: pre,
            out: pre,
        };
        self.heads_out(&mut st, &self.dec_norm, &self.heads, dec, &views)
    }

    /// The two decoders in lock-step (network.md §6): at layer l both read the other's layer l−1;
    /// `inject(g, v, l, x)` adds what follows block l of view v (the prior / refinement injections).
    /// Returns each view's entries `[enc, block 0, …, block L−1]` (dumped as `{out}view{V}.dec.block{l}`).
    #[allow(clippy::too_many_arguments)]
    fn decoder_lockstep(
        &self,
        g: &mut Graph,
        out: &str,
        blocks: &[Vec<DecoderBlock>; 2],
        mut f: Vec<TensorId>,
        enc: &[TensorId],
        views: &[View],
        dump: bool,
        mut inject: impl FnMut(&mut Graph, usize, usize, TensorId) -> Result<TensorId>,
    ) -> Result<[Vec<TensorId>; 2]> {
        let key = ["dec_blocks", "dec_blocks2"];
        let mut dec: [Vec<TensorId>; 2] = [vec![enc[0]], vec![enc[1]]];
        for l in 0..self.cfg.dec_depth {
            let mut next = Vec::new();
            for v in 0..2 {
                let (vn, o) = (v + 1, 1 - v);
                let name = format!("{out}view{vn}.{}.{l}", key[v]);
                let x = blocks[v][l].forward(g, &name, f[v], f[o], views[v], views[o], self.cfg.rope_base)?;
                let x = inject(g, v, l, x)?;
                if dump {
                    g.output(&format!("{out}view{vn}.dec.block{l}"), x)?;
                }
                next.push(x);
            }
            for v in 0..2 {
                dec[v].push(next[v]);
            }
            f = next;
        }
        Ok(dec)
    }

    /// Patch embedding, encoder and enc_norm of both views (inputs `{inp}view{V}.img`).
    fn encode_pair(&self, st: &mut Stage, shapes: [(usize, usize); 2]) -> Result<(Vec<View>, Vec<TensorId>)> {
        let p = self.cfg.patch_size;
        let base = self.cfg.rope_base;
        let (g, dump, inp, out) = (&mut *st.g, st.dump, st.inp, st.out);
        let mut views = Vec::new();
        let mut enc = Vec::new();
        for (v, (h, w)) in [(1, shapes[0]), (2, shapes[1])] {
            self.check_shape(&format!("{inp}view{v}.img"), (h, w))?;
            let img = g.input(&format!("{inp}view{v}.img"), &[h, w, 3])?;
            let grid = (h / p, w / p);
            let pos = g.weight(
                &format!("{out}view{v}.pos"),
                &grid_positions(grid.0, grid.1),
                DType::F32,
            )?;
            let view = View { pos, grid };
            let pw = g.constant(self.patch_embed.w.clone())?;
            let pb = bias(g, &self.patch_embed.b)?;
            let mut x = g.patch_embed(&format!("{out}view{v}.patch_embed"), img, pw, pb.unwrap(), p)?;
            if dump {
                g.output(&format!("{out}view{v}.patch_embed"), x)?;
            }
            for (i, b) in self.enc_blocks.iter().enumerate() {
                x = b.forward(g, &format!("{out}view{v}.enc_blocks.{i}"), x, view, base)?;
                if dump {
                    g.output(&format!("{out}view{v}.enc.block{i}"), x)?;
                }
            }
            let e = self.enc_norm.forward(g, &format!("{out}view{v}.enc_norm"), x)?;
            if dump {
                g.output(&format!("{out}view{v}.enc.out"), e)?;
            }
            views.push(view);
            enc.push(e);
        }
        Ok((views, enc))
    }

    /// The prior branch's point tokens of both views (and the FFM), huprior3r.md §3; inputs
    /// `{inp}view{V}.pts_mono` / `.pts_smpl`.
    fn prior_tokens(
        &self,
        st: &mut Stage,
        shapes: [(usize, usize); 2],
        views: &[View],
        enc: &[TensorId],
    ) -> Result<Option<[PriorTokens; 2]>> {
        let Some(pb) = &self.prior else { return Ok(None) };
        let base = self.cfg.rope_base;
        let (g, dump, inp, out) = (&mut *st.g, st.dump, st.inp, st.out);
        let mut per_view = Vec::new();
        for (v, (h, w)) in [(1, shapes[0]), (2, shapes[1])] {
            let view = views[v - 1];
            let mono = g.input(&format!("{inp}view{v}.pts_mono"), &[h, w, 3])?;
            let f_mono = pb
                .pm_mono
                .forward(g, &format!("{out}view{v}.pm_mono"), mono, view, base)?;
            if dump {
                g.output(&format!("{out}view{v}.pm_mono"), f_mono)?;
            }
            let mut t = PriorTokens { p0: f_mono, ps0: None };
            if let Some(pm_smpl) = &pb.pm_smpl {
                let smpl = g.input(&format!("{inp}view{v}.pts_smpl"), &[h, w, 3])?;
                let f_smpl = pm_smpl.forward(g, &format!("{out}view{v}.pm_smpl"), smpl, view, base)?;
                if dump {
                    g.output(&format!("{out}view{v}.pm_smpl"), f_smpl)?;
                }
                match &pb.ffm {
                    Some(ffm) => {
                        let o = ffm[v - 1].forward(g, &format!("{out}view{v}.ffm{v}"), enc[v - 1], f_mono, f_smpl)?;
                        if dump {
                            g.output(&format!("{out}view{v}.ffm.cross"), o.cross)?;
                            let gate = g.sigmoid(&format!("{out}view{v}.ffm{v}.gate"), o.gate_logits)?;
                            g.output(&format!("{out}view{v}.ffm.gate"), gate)?;
                            g.output(&format!("{out}view{v}.ffm.fused"), o.fused)?;
                        }
                        t.p0 = o.fused;
                    }
                    None => t.ps0 = Some(f_smpl),
                }
            }
            per_view.push(t);
        }
        Ok(Some([per_view[0], per_view[1]]))
    }

    /// `dec_norm` on the last decoder entry, the heads and post-processing: outputs
    /// `{out}view{V}.out` (and the dumps).
    fn heads_out(
        &self,
        st: &mut Stage,
        dec_norm: &Norm,
        heads: &[Head; 2],
        mut dec: [Vec<TensorId>; 2],
        views: &[View],
    ) -> Result<()> {
        let (g, dump, out) = (&mut *st.g, st.dump, st.out);
        for (v, d) in dec.iter_mut().enumerate() {
            let last = *d.last().unwrap();
            let n = dec_norm.forward(g, &format!("{out}view{}.dec_norm", v + 1), last)?;
            if dump {
                g.output(&format!("{out}view{}.dec.out", v + 1), n)?;
            }
            *d.last_mut().unwrap() = n;
        }
        for v in 0..2 {
            let name = format!("{out}view{}.downstream_head{}", v + 1, v + 1);
            let (gh, gw) = views[v].grid;
            let raw = match &heads[v] {
                Head::Linear(hd) => {
                    let proj = hd.proj.forward(g, &format!("{name}.proj"), *dec[v].last().unwrap())?;
                    if dump {
                        g.output(&format!("{out}view{}.head.proj", v + 1), proj)?;
                    }
                    g.pixel_shuffle(&format!("{name}.pixel_shuffle"), proj, (gh, gw), hd.patch)?
                }
                Head::Dpt(hd) => hd.forward(g, &name, &dec[v], (gh, gw))?,
            };
            if dump {
                g.output(&format!("{out}view{}.head.raw", v + 1), raw)?;
            }
            let o = g.dust3r_post(&format!("{out}view{}.postprocess", v + 1), raw)?;
            g.output(&format!("{out}view{}.out", v + 1), o)?;
        }
        Ok(())
    }

    /// Injection point `i` into view `v`'s decoder stream: `x + Z_i(P)` (`+ Zs_i(Ps)` for
    /// `fusion = add`, in that order).
    #[allow(clippy::too_many_arguments)]
    fn inject(
        &self,
        g: &mut Graph,
        pre: &str,
        pb: &PriorBranch,
        v: usize,
        i: usize,
        x: TensorId,
        (p, ps): (TensorId, Option<TensorId>),
    ) -> Result<TensorId> {
        let vn = v + 1;
        let z = &pb.chain.zero_convs[i];
        let (w, b) = (g.constant(z.w.clone())?, bias(g, &z.b)?);
        let mut x = g.zero_conv_add(&format!("{pre}view{vn}.zero_convs.{i}"), x, p, w, b)?;
        if let (Some(ps), Some(sc)) = (ps, &pb.smpl_chain) {
            let z = &sc.zero_convs[i];
            let (w, b) = (g.constant(z.w.clone())?, bias(g, &z.b)?);
            x = g.zero_conv_add(&format!("{pre}view{vn}.zero_convs_smpl.{i}"), x, ps, w, b)?;
        }
        Ok(x)
    }

    /// The compiled graph for a pair of shapes, compiled on first use and cached.
    pub fn executable(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, dump, Pass::Global)
    }

    fn executable_for(
        &self,
        s1: (usize, usize),
        s2: (usize, usize),
        dump: bool,
        pass: Pass,
    ) -> Result<Arc<Executable>> {
        self.compiled(PairKey {
            shape1: s1,
            shape2: s2,
            dump,
            pass,
            batch: 1,
        })
    }

    fn compiled(&self, key: PairKey) -> Result<Arc<Executable>> {
        if let Some(e) = self.cache.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return Ok(e.clone());
        }
        let (s1, s2, dump) = (key.shape1, key.shape2, key.dump);
        let g = match (key.pass, key.batch) {
            (Pass::Global, 1) => self.build_pair_ext(s1, s2, dump, false)?,
            (Pass::Global, b) => self.build_batched(s1, s2, b)?,
            (Pass::GlobalScene, _) => self.build_pair_ext(s1, s2, dump, true)?,
            (Pass::Refine, _) => self.build_refine(s1, s2, dump)?,
        };
        let exe = Arc::new(Executable::compile(&self.device, &g, &ExecOptions::default())?);
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, exe.clone());
        Ok(exe)
    }

    /// The global graph of `batch` independent pairs of the shapes `s1` / `s2` (no dumps): slot k
    /// is the pair network with every name prefixed by [`batch_prefix`] (`b{k}.view1.img`, …,
    /// `b{k}.view2.out`), all slots reading the same weight constants. One slot is exactly the
    /// graph of [`Network::build_pair`], names unprefixed.
    pub fn build_batched(&self, s1: (usize, usize), s2: (usize, usize), batch: usize) -> Result<Graph> {
        if batch == 0 {
            return Err(Error::Input {
                name: "batch".into(),
                msg: "a batch needs at least one pair".into(),
            });
        }
        let mut graph = Graph::new();
        for k in 0..batch {
            self.build_pair_into(&mut graph, &batch_prefix(batch, k), s1, s2, false, false)?;
        }
        Ok(graph)
    }

    /// The compiled graph of [`Network::build_batched`], compiled once per (shapes, batch) and
    /// cached; batch 1 is the same executable as [`Network::executable`] without dumps.
    pub fn batched_executable(&self, s1: (usize, usize), s2: (usize, usize), batch: usize) -> Result<Arc<Executable>> {
        if batch == 0 {
            return Err(Error::Input {
                name: "batch".into(),
                msg: "a batch needs at least one pair".into(),
            });
        }
        self.compiled(PairKey {
            shape1: s1,
            shape2: s2,
            dump: false,
            pass: Pass::Global,
            batch,
        })
    }

    /// Checks every pair of a batch (errors name the pair's index) and that all pairs share one
    /// pair of shapes; the named inputs of [`Network::batched_executable`].
    #[allow(clippy::type_complexity)]
    pub fn batched_inputs<'a>(
        &self,
        pairs: &[(&'a HostTensor, &'a HostTensor, Option<&'a PairPriors>)],
    ) -> Result<((usize, usize), (usize, usize), Vec<(String, &'a HostTensor)>)> {
        if pairs.is_empty() {
            return Err(Error::Input {
                name: "batch".into(),
                msg: "a batch needs at least one pair".into(),
            });
        }
        let b = pairs.len();
        let mut shapes = None;
        let mut named = Vec::new();
        for (k, &(img1, img2, priors)) in pairs.iter().enumerate() {
            let (s1, s2, inputs) = self.pair_inputs(img1, img2, priors).map_err(|e| match e {
                Error::Input { name, msg } => Error::Input {
                    name: format!("batch pair {k}: {name}"),
                    msg,
                },
                e => Error::Batch {
                    pair: k,
                    source: Box::new(e),
                },
            })?;
            match shapes {
                None => shapes = Some((s1, s2)),
                Some((a, c)) if (a, c) != (s1, s2) => {
                    return Err(Error::Input {
                        name: format!("batch pair {k}"),
                        msg: format!(
                            "views of {}×{} and {}×{} (W×H), pair 0's are {}×{} and {}×{}: one batch runs one graph, so all its pairs need the same shapes",
                            s1.1, s1.0, s2.1, s2.0, a.1, a.0, c.1, c.0
                        ),
                    })
                }
                Some(_) => {}
            }
            let pre = batch_prefix(b, k);
            named.extend(inputs.into_iter().map(|(n, t)| (format!("{pre}{n}"), t)));
        }
        let (s1, s2) = shapes.ok_or_else(|| Error::Graph("empty batch".into()))?;
        Ok((s1, s2, named))
    }

    /// Runs several independent pairs of one pair of shapes as one graph (the global pass, no
    /// dumps); `priors` as in [`Network::pair_with_priors`]. The outputs are in the pairs' order
    /// and equal, bit for bit, what each pair gives alone.
    pub fn pairs_batched(&self, pairs: &[(&HostTensor, &HostTensor, Option<&PairPriors>)]) -> Result<Vec<PairOutput>> {
        let (s1, s2, named) = self.batched_inputs(pairs)?;
        let b = pairs.len();
        let exe = self.batched_executable(s1, s2, b)?;
        let refs: Vec<(&str, &HostTensor)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
        let mut per: Vec<Vec<(String, HostTensor)>> = (0..b).map(|_| Vec::new()).collect();
        for (name, t) in exe.run(&refs)?.0 {
            let k = if b == 1 {
                0
            } else {
                name.strip_prefix('b')
                    .and_then(|r| r.split_once('.'))
                    .and_then(|(k, _)| k.parse::<usize>().ok())
                    .filter(|&k| k < b)
                    .ok_or_else(|| Error::Graph(format!("batched graph output `{name}` names no slot")))?
            };
            per[k].push((name, t));
        }
        per.into_iter()
            .enumerate()
            .map(|(k, outs)| split_outputs(outs, &batch_prefix(b, k)))
            .collect()
    }

    /// The compiled refinement graph for a pair of crop shapes (the network shapes of the views).
    pub fn refine_executable(&self, s1: (usize, usize), s2: (usize, usize)) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, false, Pass::Refine)
    }

    /// The compiled global graph that keeps the scene tokens.
    pub fn global_scene_executable(&self, s1: (usize, usize), s2: (usize, usize)) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, false, Pass::GlobalScene)
    }

    /// Whether the model has the refinement network (`ref.*`).
    pub fn has_refine(&self) -> bool {
        self.refine.is_some()
    }

    fn refine_branch(&self) -> Result<&RefineBranch> {
        self.refine.as_ref().ok_or_else(|| Error::Input {
            name: "--refine".into(),
            msg: "this checkpoint has no refinement network (no ref.* tensors); run without refinement".into(),
        })
    }

    /// The refinement graph (huprior3r.md §4): the global encoder, pm_mono, pm_smpl and ffm on the
    /// crop inputs `crop.view{V}.*`, the point guide, `ref.*` decoders with `ref.cross` attention
    /// to the scene tokens `view{V}.scene.{i}`, the `ref.` heads; outputs `refine.view{V}.out`.
    pub fn build_refine(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Graph> {
        let rb = self.refine_branch()?;
        let pb = self
            .prior
            .as_ref()
            .ok_or_else(|| Error::Graph("refinement needs the prior branch".into()))?;
        let cfg = &self.cfg;
        let (base, cd, n_pc, p) = (cfg.rope_base, cfg.dec_embed_dim, cfg.n_pc(), cfg.patch_size);
        let mut graph = Graph::new();
        let mut st = Stage {
            g: &mut graph,
            dump,
            inp: "crop.",
            out: "refine.",
        };
        let (views, enc) = self.encode_pair(&mut st, [s1, s2])?;
        let pts = self
            .prior_tokens(&mut st, [s1, s2], &views, &enc)?
            .ok_or_else(|| Error::Graph("refinement needs the prior tokens".into()))?;
        let g = &mut *st.g;
        let mut scene = Vec::new();
        let mut f = Vec::new();
        let mut pc = Vec::new();
        for (v, (h, w)) in [s1, s2].into_iter().enumerate() {
            let vn = v + 1;
            let n = (h / p) * (w / p);
            // ref.cross.{l} reads the scene tokens after injection point l + 1 (1..=n_pc).
            scene.push(
                (1..=n_pc)
                    .map(|i| g.input(&format!("view{vn}.scene.{i}"), &[n, cd]))
                    .collect::<huprior3r_engine::Result<Vec<_>>>()?,
            );
            let guide = g.input(&format!("crop.view{vn}.pts_point"), &[h, w, 3])?;
            let pw = g.constant(rb.patch_embed_points.w.clone())?;
            let pbias = bias(g, &rb.patch_embed_points.b)?;
            let fp = g.patch_embed(
                &format!("refine.view{vn}.patch_embed_points"),
                guide,
                pw,
                pbias.unwrap(),
                p,
            )?;
            if dump {
                g.output(&format!("refine.view{vn}.points_embed"), fp)?;
            }
            let d = rb
                .decoder_embed
                .forward(g, &format!("refine.view{vn}.decoder_embed"), enc[v])?;
            let z = &rb.zero_convs[0];
            let (zw, zb) = (g.constant(z.w.clone())?, bias(g, &z.b)?);
            let d = g.zero_conv_add(&format!("refine.view{vn}.zero_convs.0"), d, pts[v].p0, zw, zb)?;
            let z = &rb.zero_conv_points;
            let (zw, zb) = (g.constant(z.w.clone())?, bias(g, &z.b)?);
            let d = g.zero_conv_add(&format!("refine.view{vn}.zero_conv_points"), d, fp, zw, zb)?;
            if dump {
                g.output(&format!("refine.view{vn}.dec.inject0"), d)?;
            }
            f.push(d);
            pc.push(pts[v].p0);
        }
        let dec = self.decoder_lockstep(g, "refine.", &rb.dec_blocks, f, &enc, &views, dump, |g, v, l, x| {
            if l >= n_pc {
                return Ok(x);
            }
            let vn = v + 1;
            // The GLOBAL dec_blocks_pc on the crop's point tokens.
            pc[v] =
                pb.chain.blocks[l].forward(g, &format!("refine.view{vn}.dec_blocks_pc.{l}"), pc[v], views[v], base)?;
            let c = rb.cross[l].forward(g, &format!("refine.view{vn}.cross.{l}"), pc[v], scene[v][l])?;
            if dump {
                g.output(&format!("refine.view{vn}.cross.{l}"), c)?;
            }
            let z = &rb.zero_convs[l + 1];
            let (zw, zb) = (g.constant(z.w.clone())?, bias(g, &z.b)?);
            Ok(g.zero_conv_add(&format!("refine.view{vn}.zero_convs.{}", l + 1), x, c, zw, zb)?)
        })?;
        let mut st = Stage {
            g,
            dump,
            inp: "crop.",
            out: "refine.",
        };
        self.heads_out(&mut st, &rb.dec_norm, &rb.heads, dec, &views)?;
        Ok(graph)
    }

    /// The global pass of a pair that keeps the scene tokens refinement attends to (read back,
    /// not recomputed).
    pub fn global_pass(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<GlobalPass> {
        self.refine_branch()?;
        let (s1, s2, inputs) = self.pair_inputs(img1, img2, priors)?;
        let exe = self.executable_for(s1, s2, dump, Pass::GlobalScene)?;
        let mut outs = exe.run(&inputs)?.0;
        let mut scene: [Vec<HostTensor>; 2] = [Vec::new(), Vec::new()];
        for (v, sv) in scene.iter_mut().enumerate() {
            for i in 0..=self.cfg.n_pc() {
                let name = format!("view{}.scene.{i}", v + 1);
                let k = outs
                    .iter()
                    .position(|(n, _)| *n == name)
                    .ok_or_else(|| Error::Graph(format!("global pass lacks `{name}`")))?;
                sv.push(outs.remove(k).1);
            }
        }
        Ok(GlobalPass {
            out: split_outputs(outs, "")?,
            scene,
        })
    }

    /// The refinement pass of a pair (huprior3r.md §4): `refine.view1.pts3d_crop` etc. as a
    /// [`PairOutput`] over the crops (in view 1's crop camera frame, like the global outputs).
    pub fn refine_pair(&self, global: &GlobalPass, inputs: &RefineInputs, dump: bool) -> Result<PairOutput> {
        let (s1, s2, named) = self.refine_inputs(global, inputs)?;
        let refs: Vec<(&str, &HostTensor)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
        let exe = self.executable_for(s1, s2, dump, Pass::Refine)?;
        split_outputs(exe.run(&refs)?.0, "refine.")
    }

    /// The refinement graph's named inputs (checked): the crop images and priors under `crop.`,
    /// the point guides `crop.view{V}.pts_point`, and the scene tokens `view{V}.scene.{i}`,
    /// i = 1..=n_pc (the ones `ref.cross` reads).
    #[allow(clippy::type_complexity)]
    pub fn refine_inputs<'a>(
        &self,
        global: &'a GlobalPass,
        inputs: &'a RefineInputs,
    ) -> Result<((usize, usize), (usize, usize), Vec<(String, &'a HostTensor)>)> {
        self.refine_branch()?;
        let (s1, s2, crop) = self.pair_inputs(&inputs.img[0], &inputs.img[1], Some(&inputs.priors))?;
        let mut named: Vec<(String, &HostTensor)> = crop.into_iter().map(|(k, t)| (format!("crop.{k}"), t)).collect();
        for (v, s) in [s1, s2].into_iter().enumerate() {
            let name = format!("crop.view{}.pts_point", v + 1);
            if inputs.pts_point[v].shape != [s.0, s.1, 3] {
                return Err(Error::Input {
                    name,
                    msg: format!(
                        "shape {:?}, the crop needs [{}, {}, 3]",
                        inputs.pts_point[v].shape, s.0, s.1
                    ),
                });
            }
            named.push((name, &inputs.pts_point[v]));
        }
        for v in 0..2 {
            if global.scene[v].len() != self.cfg.n_pc() + 1 {
                return Err(Error::Input {
                    name: format!("view{}.scene", v + 1),
                    msg: format!(
                        "{} scene token sets, the model needs {}",
                        global.scene[v].len(),
                        self.cfg.n_pc() + 1
                    ),
                });
            }
            for (i, t) in global.scene[v].iter().enumerate().skip(1) {
                named.push((format!("view{}.scene.{i}", v + 1), t));
            }
        }
        Ok((s1, s2, named))
    }

    /// `X_point = bicubic(X[y0:y1, x0:x1], size = (H, W))` (PyTorch bicubic, a = −0.75,
    /// align_corners = false, taps clamped at the box border) on the engine: the global points of
    /// a view resampled to its crop. `box_net = [x0, y0, x1, y1]`, end-exclusive.
    pub fn point_guide(&self, pts: &HostTensor, box_net: [usize; 4], (h, w): (usize, usize)) -> Result<HostTensor> {
        let [x0, y0, x1, y1] = box_net;
        let (ph, pw) = match pts.shape.as_slice() {
            &[a, b, 3] => (a, b),
            s => {
                return Err(Error::Input {
                    name: "global points".into(),
                    msg: format!("expected [H, W, 3], got {s:?}"),
                })
            }
        };
        if x0 >= x1 || y0 >= y1 || x1 > pw || y1 > ph {
            return Err(Error::Input {
                name: "box_net".into(),
                msg: format!("box {box_net:?} is empty or outside the {pw}×{ph} map"),
            });
        }
        let mut g = Graph::new();
        let x = g.input("pts", &[ph, pw, 3])?;
        let c = g.crop2d("point_guide.crop", x, y0..y1, x0..x1)?;
        let r = g.resize_bicubic("point_guide.bicubic", c, (h, w))?;
        g.output("guide", r)?;
        let exe = Executable::compile(&self.device, &g, &ExecOptions::default())?;
        let out = exe.run(&[("pts", pts)])?;
        Ok(out.get("guide")?.clone())
    }

    /// Runs one pair of normalised images `[H, W, 3]` (see `preprocess`) through a model
    /// without a prior branch (DUSt3R / MonST3R).
    pub fn pair(&self, img1: &HostTensor, img2: &HostTensor, dump: bool) -> Result<PairOutput> {
        self.pair_with_priors(img1, img2, None, dump)
    }

    /// Runs one pair; `priors` are required exactly when the model has a prior branch
    /// (Align3R / HuPrior3R).
    pub fn pair_with_priors(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<PairOutput> {
        let (s1, s2, inputs) = self.pair_inputs(img1, img2, priors)?;
        let exe = self.executable(s1, s2, dump)?;
        let outs = exe.run(&inputs)?;
        split_outputs(outs.0, "")
    }

    /// The same pair through the ops' CPU references (needs `keep_host`): the oracle of the
    /// network tests where no golden data exists.
    pub fn pair_reference(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<PairOutput> {
        let (s1, s2, inputs) = self.pair_inputs(img1, img2, priors)?;
        let g = self.build_pair(s1, s2, dump)?;
        split_outputs(g.run_reference(&inputs)?, "")
    }

    /// Checks images and priors against the model; the named graph inputs (also what a profile
    /// of [`Network::executable`] needs).
    #[allow(clippy::type_complexity)]
    pub fn pair_inputs<'a>(
        &self,
        img1: &'a HostTensor,
        img2: &'a HostTensor,
        priors: Option<&'a PairPriors>,
    ) -> Result<((usize, usize), (usize, usize), Vec<(&'static str, &'a HostTensor)>)> {
        let s1 = image_shape("view1.img", img1)?;
        let s2 = image_shape("view2.img", img2)?;
        let mut inputs = vec![("view1.img", img1), ("view2.img", img2)];
        match (&self.prior, priors) {
            (None, None) => {}
            (None, Some(_)) => {
                return Err(Error::Input {
                    name: "priors".into(),
                    msg: "this model has no depth-prior branch (a DUSt3R / MonST3R checkpoint); run it without priors"
                        .into(),
                })
            }
            (Some(pb), None) => {
                return Err(Error::Input {
                    name: "priors".into(),
                    msg: format!(
                        "this {} model (fusion `{}`) needs its priors: a mono-depth point map{} per view",
                        if pb.cfg.fusion == Fusion::None && pb.cfg.pm_depth == 0 {
                            "Align3R"
                        } else {
                            "HuPrior3R"
                        },
                        pb.cfg.fusion.name(),
                        if pb.cfg.fusion == Fusion::None {
                            ""
                        } else {
                            " and an SMPL point map"
                        }
                    ),
                })
            }
            (Some(pb), Some(pr)) => {
                let names = [
                    ["view1.pts_mono", "view2.pts_mono"],
                    ["view1.pts_smpl", "view2.pts_smpl"],
                ];
                let maps: [&[HostTensor; 2]; 2] = [&pr.pts_mono, &pr.pts_smpl];
                let used = if pb.pm_smpl.is_some() { 2 } else { 1 };
                for k in 0..used {
                    for (v, s) in [s1, s2].into_iter().enumerate() {
                        let t = &maps[k][v];
                        if t.shape != [s.0, s.1, 3] {
                            return Err(Error::Input {
                                name: names[k][v].into(),
                                msg: format!("shape {:?}, the view's image needs [{}, {}, 3]", t.shape, s.0, s.1),
                            });
                        }
                        inputs.push((names[k][v], t));
                    }
                }
            }
        }
        Ok((s1, s2, inputs))
    }

    /// The prior branch's configuration, if the model has one.
    pub fn prior_config(&self) -> Option<PriorConfig> {
        self.prior.as_ref().map(|p| p.cfg)
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Storage type of the matrix weights.
    pub fn dtype(&self) -> DType {
        self.opts.dtype
    }
}

/// The name prefix of slot `k` in a graph of `batch` pairs: `""` for a single pair, else `b{k}.`.
pub fn batch_prefix(batch: usize, k: usize) -> String {
    if batch == 1 {
        String::new()
    } else {
        format!("b{k}.")
    }
}

fn image_shape(what: &str, t: &HostTensor) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        &[h, w, 3] => Ok((h, w)),
        s => Err(Error::Input {
            name: what.to_string(),
            msg: format!("expected a normalised RGB image [H, W, 3], got shape {s:?}"),
        }),
    }
}

/// Splits the `[H, W, 4]` post-processed maps into points and confidence; converts the dumped
/// `head.raw` maps to the golden layout `[4, H, W]`.
fn split_outputs(outs: Vec<(String, HostTensor)>, prefix: &str) -> Result<PairOutput> {
    let mut pts = [None, None];
    let mut conf = [None, None];
    let mut intermediates = Vec::new();
    for (name, t) in outs {
        let v = if name.strip_prefix(prefix).unwrap_or(&name).starts_with("view1.") {
            0
        } else {
            1
        };
        if name == format!("{prefix}view1.out") || name == format!("{prefix}view2.out") {
            let (h, w) = (t.shape[0], t.shape[1]);
            let mut p = Vec::with_capacity(h * w * 3);
            let mut c = Vec::with_capacity(h * w);
            for px in t.data.chunks_exact(4) {
                p.extend_from_slice(&px[..3]);
                c.push(px[3]);
            }
            pts[v] = Some(HostTensor::new(&[h, w, 3], p)?);
            conf[v] = Some(HostTensor::new(&[h, w], c)?);
        } else if name.ends_with(".head.raw") {
            let (h, w, c) = (t.shape[0], t.shape[1], t.shape[2]);
            let mut d = vec![0f32; t.numel()];
            for y in 0..h {
                for x in 0..w {
                    for k in 0..c {
                        d[(k * h + y) * w + x] = t.data[(y * w + x) * c + k];
                    }
                }
            }
            intermediates.push((name, HostTensor::new(&[c, h, w], d)?));
        } else {
            intermediates.push((name, t));
        }
    }
    let missing = || Error::Graph("pair graph lacks its view outputs".into());
    let [p1, p2] = pts;
    let [c1, c2] = conf;
    Ok(PairOutput {
        pts3d: p1.ok_or_else(missing)?,
        conf: c1.ok_or_else(missing)?,
        pts3d_in_other_view: p2.ok_or_else(missing)?,
        conf2: c2.ok_or_else(missing)?,
        intermediates,
    })
}

/// Resolves a model path to its config and weights file.
pub fn open_model(path: &Path) -> Result<(Config, SafetensorsFile)> {
    let io = |p: &Path, e| Error::Io {
        path: p.display().to_string(),
        source: e,
    };
    if path.is_dir() {
        let cfg_path = path.join("config.json");
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| io(&cfg_path, e))?;
        let cfg = Config::from_json(&text, &cfg_path.display().to_string())?;
        let st = path.join("model.safetensors");
        if !st.exists() {
            return Err(Error::Input {
                name: path.display().to_string(),
                msg: "model folder has no model.safetensors".into(),
            });
        }
        Ok((cfg, SafetensorsFile::open(&st)?))
    } else {
        let file = SafetensorsFile::open(path)?;
        let text = file.metadata().get("config").ok_or_else(|| Error::Input {
            name: path.display().to_string(),
            msg: "a single-file model needs its config JSON under the safetensors metadata key `config` (or pass a folder with config.json)".into(),
        })?;
        let cfg = Config::from_json(text, &format!("{} (metadata `config`)", path.display()))?;
        Ok((cfg, file))
    }
}
