//! Patch embedding (docs/model.md §3): a P×P stride-P conv (P = 16) of a channels-last image
//! `[H, W, 3]` to row-major tokens `[h·w, C]`, token `n = y·w + x`, with bias. DUSt3R's
//! `patch_embed.proj` (C = 1024) and Align3R's point-map embed `patch_embed_point_cloud`
//! (C = 768, on a `[H, W, 3]` point map) are both this op.
//!
//! It runs on the conv2d kernel (`shaders/conv2d.wgsl`): with no padding every kernel row of a
//! patch is one contiguous run of P·3 values in both the image and the weight, so the conv's fast
//! path is a plain matmul inner loop. The op keeps its own name (profiles group by it), its own
//! shape checks and its own reference. Weight layout on the GPU: `[P·P·Cin, C]`, row
//! `(ky·P + kx)·Cin + ci` (see [`patch_embed_weight_from_torch`]).

use std::ops::Range;
use std::sync::Arc;

use super::cases::{Mode, OpCase};
use super::conv2d::{check_weight, conv_weight_from_torch, Conv2d};
use crate::device::Tuning;
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernel::{InputRows, Kernel, Launch, LaunchCtx, Op, TensorMeta};
use huprior3r_core::{DType, HostTensor};

/// PyTorch `proj.weight` `[C, Cin, P, P]` (flattened (c, ky, kx) per output channel) → the GPU
/// layout `[P·P·Cin, C]`.
pub fn patch_embed_weight_from_torch(w: &HostTensor) -> Result<HostTensor> {
    conv_weight_from_torch(w)
}

/// The patch embedding: a conv2d with k = s = P, p = 0 whose output rows are tokens.
#[derive(Debug, Clone)]
pub struct PatchEmbed {
    /// The conv it runs as (k = s = P, p = 0, one pixel per output row).
    pub conv: Conv2d,
}

/// Its kernels are the conv2d ones (registered by `conv2d::all_kernels`).
pub fn all_kernels() -> Vec<Kernel> {
    Vec::new()
}

impl Op for PatchEmbed {
    fn kind(&self) -> &'static str {
        "patch_embed"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        self.conv.total_flops()
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _: &[TensorMeta]) -> InputRows {
        self.conv.input_window(input, out)
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        self.conv.chunk_launches(ctx)
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let c = &self.conv;
        HostTensor {
            shape: output.shape.clone(),
            data: patch_embed_ref(
                &inputs[0].data,
                [c.h, c.w, c.cin],
                &inputs[1].data,
                &inputs[2].data,
                c.k,
            ),
        }
    }
}

/// CPU reference from the spec, f64: `tokens[y·w + x, c] = b[c] + Σ_{ci, ky, kx}
/// W[c, ci, ky, kx] · img[P·y + ky, P·x + kx, ci]`, with `W[c, ci, ky, kx]` read from the GPU
/// layout at `((ky·P + kx)·Cin + ci, c)`.
pub fn patch_embed_ref(img: &[f32], [h, w, cin]: [usize; 3], wt: &[f32], bias: &[f32], patch: usize) -> Vec<f32> {
    let c_out = bias.len();
    let (ph, pw) = (h / patch, w / patch);
    let mut out = vec![0f32; ph * pw * c_out];
    for y in 0..ph {
        for x in 0..pw {
            let n = y * pw + x;
            for c in 0..c_out {
                let mut a = bias[c] as f64;
                for ci in 0..cin {
                    for ky in 0..patch {
                        for kx in 0..patch {
                            let px = img[((patch * y + ky) * w + patch * x + kx) * cin + ci];
                            let wv = wt[((ky * patch + kx) * cin + ci) * c_out + c];
                            a += px as f64 * wv as f64;
                        }
                    }
                }
                out[n * c_out + c] = a as f32;
            }
        }
    }
    out
}

impl Graph {
    /// `img[H, W, Cin] → tokens[(H/P)·(W/P), C]` with weight `[P·P·Cin, C]` (f32 or f16) and
    /// bias `[C]`. H and W must be multiples of `patch`.
    pub fn patch_embed(
        &mut self,
        name: &str,
        img: TensorId,
        w: TensorId,
        b: TensorId,
        patch: usize,
    ) -> Result<TensorId> {
        self.patch_embed_ext(name, img, w, b, patch, None)
    }

    /// [`Graph::patch_embed`] with a forced kernel tuning (tests).
    pub fn patch_embed_ext(
        &mut self,
        name: &str,
        img: TensorId,
        w: TensorId,
        b: TensorId,
        patch: usize,
        tuning: Option<Tuning>,
    ) -> Result<TensorId> {
        self.metas(&[img, w, b])?;
        let err = |m: String| Error::shape("patch_embed", name, m);
        let m = self.meta(img);
        if m.shape.len() != 3 || m.dtype != DType::F32 {
            return Err(err(format!(
                "the image must be an f32 channels-last [H, W, C] map, got {} {:?}",
                m.dtype.name(),
                m.shape
            )));
        }
        let xs = m.shape.clone();
        let (h, wd, cin) = (xs[0], xs[1], xs[2]);
        if patch == 0 || h % patch != 0 || wd % patch != 0 {
            return Err(err(format!(
                "image height {h} and width {wd} (shape {xs:?}) must both be multiples of the patch size {patch}"
            )));
        }
        let cout = check_weight(self, "patch_embed", name, w, Some(b), patch * patch, cin, &xs)?;
        let conv = Conv2d {
            h,
            w: wd,
            cin,
            cout,
            k: patch,
            stride: patch,
            pad: 0,
            w_dtype: self.meta(w).dtype,
            bias: true,
            tuning,
            pix_per_row: 1,
            variant: None,
        };
        let n = (h / patch) * (wd / patch);
        self.add_node(name, Arc::new(PatchEmbed { conv }), &[img, w, b], &[n, cout])
    }
}

/// Op cases: several patch grids and channel counts (ragged bands), P ∈ {8, 16}, f32/f16, both
/// tunings; the DUSt3R and Align3R embeddings at 512×288 in the perf table.
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::{rand_input, Tol, TUNINGS};
    let mut v = Vec::new();
    let push = |v: &mut Vec<OpCase>, [h, w, c]: [usize; 3], patch: usize, dt: DType, tuning: Option<Tuning>| {
        let name = format!(
            "patch_embed/{}/{}/{h}x{w}x3->{c}/p{patch}",
            tuning.map_or("device", |t| t.name()),
            dt.name()
        );
        let tol = if dt == DType::F16 { Tol::F16 } else { Tol::F32 };
        v.push(OpCase::new("patch_embed", name, tol, move |g, rng| {
            let mut ins = Vec::new();
            let img = rand_input(g, rng, &mut ins, "img", &[h, w, 3], -1.0, 1.0)?;
            let sc = 1.0 / ((3 * patch * patch) as f32).sqrt();
            let wt = patch_embed_weight_from_torch(&rng.tensor(&[c, 3, patch, patch], -sc, sc))?;
            let wt = g.weight("w", &wt, dt)?;
            let b = g.weight("b", &rng.tensor(&[c], -0.5, 0.5), DType::F32)?;
            let y = g.patch_embed_ext("pe", img, wt, b, patch, tuning)?;
            Ok((ins, y))
        }));
    };
    match mode {
        Mode::Test => {
            let shapes: [([usize; 3], usize); 5] = [
                ([16, 16, 1], 16),
                ([32, 48, 20], 16),
                ([48, 32, 130], 16),
                ([24, 40, 9], 8),
                ([16, 80, 7], 16),
            ];
            for (i, &(hwc, patch)) in shapes.iter().enumerate() {
                for t in TUNINGS {
                    let dt = if i % 2 == 0 { DType::F32 } else { DType::F16 };
                    push(&mut v, hwc, patch, dt, Some(t));
                }
            }
            // C % 256 == 0: the CPU tuning's wide (256-channel band) conv kernel, one and two bands.
            push(&mut v, [16, 40, 256], 8, DType::F32, Some(Tuning::Lavapipe));
            push(&mut v, [32, 16, 512], 16, DType::F16, Some(Tuning::Lavapipe));
        }
        Mode::Perf => {
            push(&mut v, [288, 512, 1024], 16, DType::F32, None);
            push(&mut v, [288, 512, 768], 16, DType::F32, None);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_multiple_sizes_are_errors() {
        let mut g = Graph::new();
        let img = g.input("img", &[40, 32, 3]).unwrap();
        let w = g.weight("w", &HostTensor::zeros(&[768, 8]), DType::F32).unwrap();
        let b = g.weight("b", &HostTensor::zeros(&[8]), DType::F32).unwrap();
        let e = g.patch_embed("pe", img, w, b, 16).unwrap_err().to_string();
        assert!(e.contains("40") && e.contains("32") && e.contains("16"), "{e}");
        let img = g.input("img2", &[32, 32, 3]).unwrap();
        let y = g.patch_embed("pe", img, w, b, 16).unwrap();
        assert_eq!(g.shape(y), &[4, 8]);
    }
}
