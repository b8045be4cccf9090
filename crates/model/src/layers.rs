//! The network's leaf layers (Linear, LayerNorm, Conv2d, the patch embedding, the ZeroConv) and
//! the loader that uploads their weights.
//!
//! Each layer is built from a [`Vb`] and keeps the Vb's path, so its graph nodes are named
//! `{at}{path}` where `at` is the per-view scope ([`Scope::view`](crate::ports::Scope::view):
//! `view1.`, `b2.view2.`, `refine.view1.`): the same loaded layer serves both views, every
//! slot of a batch and the refinement pass. Weights are converted to the engine layout once
//! (linear weights `[K, N]`, conv weights `[k·k·Cin, Cout]`) and uploaded as shared constants
//! named by their full checkpoint key.

use std::sync::Arc;

use huprior3r_core::{DType, HostTensor};
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::{Constant, Graph, TensorId};
use huprior3r_engine::ops::conv2d::{conv_transpose_weight_from_torch, conv_weight_from_torch, Conv2dParams};
use huprior3r_engine::ops::matmul::weight_texture;

use crate::error::Result;
use crate::weights::LoadOptions;
use crate::weights::Vb;

/// LayerNorm epsilon of every norm in the network (docs/model.md §15.3).
pub(crate) const LN_EPS: f32 = 1e-6;

/// Upload bytes after which the loader waits for the queue.
const UPLOAD_FLUSH_BYTES: u64 = 64 << 20;

/// Turns checkpoint tensors into uploaded constants.
pub(crate) struct Loader<'a> {
    device: &'a Device,
    opts: LoadOptions,
    /// Bytes of every weight uploaded so far, as stored on the device.
    pub weight_bytes: u64,
    /// Bytes queued for upload since the last wait: wgpu keeps a staging copy of each
    /// `write_buffer` until the queue runs, so waiting every so often bounds the host peak.
    pending_upload: u64,
}

impl<'a> Loader<'a> {
    pub fn new(device: &'a Device, opts: LoadOptions) -> Loader<'a> {
        Loader {
            device,
            opts,
            weight_bytes: 0,
            pending_upload: 0,
        }
    }

    fn constant(&mut self, name: String, t: &HostTensor, dtype: DType) -> Result<Arc<Constant>> {
        let c = Constant::new(&name, t, dtype);
        c.upload(self.device)?;
        self.uploaded(c)
    }

    /// Releases the host copy of an uploaded constant (unless kept) and paces the uploads.
    fn uploaded(&mut self, c: Arc<Constant>) -> Result<Arc<Constant>> {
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

    /// A matrix or conv weight, stored in the load's dtype. On the lavapipe tuning a `[K, N]`
    /// weight the texture kernels read ([`weight_texture`]) goes to the device as a texture
    /// instead of a buffer: the matmul and
    /// conv kernels there read it through `textureLoad` (docs/engine.md §10), and holding it
    /// once keeps the weights' memory what it was. An op that needs such a weight as a buffer
    /// gets one copied from the texture on the device.
    fn matrix(&mut self, vb: &Vb, key: &str, t: &HostTensor) -> Result<Arc<Constant>> {
        let dtype = self.opts.dtype;
        let Some((width, height)) = weight_texture(self.device, &t.shape, dtype) else {
            return self.constant(vb.name(key), t, dtype);
        };
        let c = Constant::new(&vb.name(key), t, dtype);
        c.upload_texture(self.device, width, height)?;
        self.uploaded(c)
    }

    /// A bias or norm parameter: always f32.
    fn vector(&mut self, vb: &Vb, key: &str, n: usize) -> Result<Arc<Constant>> {
        let t = vb.get(key, &[n])?;
        self.constant(vb.name(key), &t, DType::F32)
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

/// `{at}{path}`, or `{at}{path}.{op}` for an op inside the module.
pub(crate) fn node(at: &str, path: &str, op: &str) -> String {
    if op.is_empty() {
        format!("{at}{path}")
    } else {
        format!("{at}{path}.{op}")
    }
}

/// `y = x · W + b` with `W [K, N]`.
pub(crate) struct Linear {
    w: Arc<Constant>,
    b: Arc<Constant>,
    path: String,
}

impl Linear {
    /// `nn.Linear(k, n)`: weight `[n, k]`, bias `[n]`.
    pub fn load(l: &mut Loader, vb: &Vb, k: usize, n: usize) -> Result<Linear> {
        let w = vb.get("weight", &[n, k])?;
        Linear::from_torch(l, vb, &w.data, k, n)
    }

    /// A `Conv1d(k, n, 1)` applied per token: weight `[n, k, 1]`, run as a linear.
    pub fn load_conv1d(l: &mut Loader, vb: &Vb, k: usize, n: usize) -> Result<Linear> {
        let w = vb.get("weight", &[n, k, 1])?;
        Linear::from_torch(l, vb, &w.data, k, n)
    }

    fn from_torch(l: &mut Loader, vb: &Vb, w: &[f32], k: usize, n: usize) -> Result<Linear> {
        let w = l.matrix(vb, "weight", &transpose(w, n, k)?)?;
        Ok(Linear {
            w,
            b: l.vector(vb, "bias", n)?,
            path: vb.path().to_string(),
        })
    }

    fn params(&self, g: &mut Graph) -> Result<(TensorId, Option<TensorId>)> {
        Ok((g.constant(self.w.clone())?, Some(g.constant(self.b.clone())?)))
    }

    pub fn forward(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let (w, b) = self.params(g)?;
        Ok(g.linear(&node(at, &self.path, ""), x, w, b)?)
    }

    /// `gelu(x · W + b)` (an MLP's fc1).
    pub fn forward_gelu(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let (w, b) = self.params(g)?;
        Ok(g.linear_gelu(&node(at, &self.path, ""), x, w, b)?)
    }

    /// `residual + x · W + b`.
    pub fn forward_residual(&self, g: &mut Graph, at: &str, x: TensorId, residual: TensorId) -> Result<TensorId> {
        let (w, b) = self.params(g)?;
        Ok(g.linear_residual(&node(at, &self.path, ""), x, w, b, residual)?)
    }
}

/// A ZeroConv (`Sequential(Conv1d(c, c, 1))`, key `….0.weight`) whose output is added to a
/// token stream.
pub(crate) struct ZeroConv(Linear);

impl ZeroConv {
    /// The ZeroConv at `vb` (its conv under `vb.0`), `c` channels.
    pub fn load(l: &mut Loader, vb: &Vb, c: usize) -> Result<ZeroConv> {
        Ok(ZeroConv(Linear::load_conv1d(l, &vb.key_pp(0), c, c)?))
    }

    /// `acc + Z(x)`.
    pub fn add(&self, g: &mut Graph, at: &str, acc: TensorId, x: TensorId) -> Result<TensorId> {
        let (w, b) = self.0.params(g)?;
        Ok(g.zero_conv_add(&node(at, &self.0.path, ""), acc, x, w, b)?)
    }
}

/// LayerNorm, eps [`LN_EPS`].
pub(crate) struct Norm {
    w: Arc<Constant>,
    b: Arc<Constant>,
    path: String,
}

impl Norm {
    /// `nn.LayerNorm(c)`: weight and bias `[c]`.
    pub fn load(l: &mut Loader, vb: &Vb, c: usize) -> Result<Norm> {
        Ok(Norm {
            w: l.vector(vb, "weight", c)?,
            b: l.vector(vb, "bias", c)?,
            path: vb.path().to_string(),
        })
    }

    pub fn forward(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = g.constant(self.b.clone())?;
        Ok(g.layer_norm(&node(at, &self.path, ""), x, w, b, LN_EPS)?)
    }
}

/// A k×k convolution (weight `[k·k·Cin, Cout]`), or a transposed one with stride = kernel.
pub(crate) struct Conv {
    w: Arc<Constant>,
    b: Option<Arc<Constant>>,
    k: usize,
    path: String,
}

impl Conv {
    /// `nn.Conv2d(cin, cout, k)`: weight `[cout, cin, k, k]` (+ bias `[cout]`).
    pub fn load(l: &mut Loader, vb: &Vb, cin: usize, cout: usize, k: usize, bias: bool) -> Result<Conv> {
        let w = vb.get("weight", &[cout, cin, k, k])?;
        let w = l.matrix(vb, "weight", &conv_weight_from_torch(&w)?)?;
        let b = if bias { Some(l.vector(vb, "bias", cout)?) } else { None };
        Ok(Conv {
            w,
            b,
            k,
            path: vb.path().to_string(),
        })
    }

    /// `nn.ConvTranspose2d(cin, cout, k, stride = k)`: weight `[cin, cout, k, k]`, bias `[cout]`.
    pub fn load_transposed(l: &mut Loader, vb: &Vb, cin: usize, cout: usize, k: usize) -> Result<Conv> {
        let w = vb.get("weight", &[cin, cout, k, k])?;
        let w = l.matrix(vb, "weight", &conv_transpose_weight_from_torch(&w)?)?;
        Ok(Conv {
            w,
            b: Some(l.vector(vb, "bias", cout)?),
            k,
            path: vb.path().to_string(),
        })
    }

    fn params(&self, g: &mut Graph) -> Result<(TensorId, Option<TensorId>)> {
        let w = g.constant(self.w.clone())?;
        let b = self.b.as_ref().map(|b| g.constant(b.clone())).transpose()?;
        Ok((w, b))
    }

    /// Stride `stride`, padding `k/2` (the "same" convs of the DPT head; 1×1 convs have none).
    pub fn forward(&self, g: &mut Graph, at: &str, x: TensorId, stride: usize) -> Result<TensorId> {
        let (w, b) = self.params(g)?;
        Ok(g.conv2d(
            &node(at, &self.path, ""),
            x,
            w,
            b,
            Conv2dParams::new(self.k, stride, self.k / 2),
        )?)
    }

    /// The transposed convolution (stride = kernel, no padding).
    pub fn forward_transposed(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let (w, b) = self.params(g)?;
        Ok(g.conv_transpose2d(&node(at, &self.path, ""), x, w, b, self.k, None)?)
    }
}

/// `PatchEmbed`: a p×p stride-p Conv2d of a 3-channel map into tokens `[(H/p)·(W/p), C]`.
pub(crate) struct PatchEmbed {
    w: Arc<Constant>,
    b: Arc<Constant>,
    patch: usize,
    path: String,
}

impl PatchEmbed {
    /// The conv at `vb` (weight `[c, 3, p, p]`, bias `[c]`).
    pub fn load(l: &mut Loader, vb: &Vb, c: usize, p: usize) -> Result<PatchEmbed> {
        let w = vb.get("weight", &[c, 3, p, p])?;
        let w = l.matrix(vb, "weight", &conv_weight_from_torch(&w)?)?;
        Ok(PatchEmbed {
            w,
            b: l.vector(vb, "bias", c)?,
            patch: p,
            path: vb.path().to_string(),
        })
    }

    /// Map `[H, W, 3]` → tokens.
    pub fn forward(&self, g: &mut Graph, at: &str, x: TensorId) -> Result<TensorId> {
        let w = g.constant(self.w.clone())?;
        let b = g.constant(self.b.clone())?;
        Ok(g.patch_embed(&node(at, &self.path, ""), x, w, b, self.patch)?)
    }
}
