//! LayerNorm over the last dimension (docs/model.md §5, §15.3): biased variance, `eps` inside the
//! square root (the network uses 1e-6), affine weight and bias `[C]` (f32, or f16 storage).
//! Statistics are f32 in the kernels, with a shifted two-pass scheme that stays accurate for rows
//! with a large mean. Shaders: `shaders/layer_norm_common.wgsl` (Params) under
//! `shaders/layer_norm.wgsl` (storage buffers: `layer_norm_lavapipe`, `layer_norm_gpu`) and
//! `shaders/layer_norm_texture.wgsl` (`layer_norm_texture`: x, weight and bias through textures on
//! lavapipe where C % 64 == 0 — C % 128 for f16 weights — and the weights are constants; the
//! same bits as `layer_norm_lavapipe`, several times faster since a texel fetch is ~10× cheaper
//! there than a storage load, docs/engine.md §10).

use std::ops::Range;
use std::sync::Arc;

use crate::device::Tuning;
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernel::{
    grid_1d, u32_of, Bind, Binding, EntryPoint, InputRows, Kernel, KernelFamily, KernelParams, Launch, LaunchCtx, Op,
    TensorMeta, WgslConst,
};
use crate::kernel_params;
use huprior3r_core::{DType, HostTensor};

kernel_params! {
    /// `Params` of `shaders/layer_norm.wgsl`.
    pub struct LayerNormParams {
        /// `rows`.
        pub rows: u32,
        /// `c`.
        pub c: u32,
        /// `off_x`.
        pub off_x: u32,
        /// `off_o`.
        pub off_o: u32,
        /// `eps`.
        pub eps: f32,
        /// Padding to 16 bytes.
        pub _pad0: u32,
        /// Padding to 16 bytes.
        pub _pad1: u32,
        /// Padding to 16 bytes.
        pub _pad2: u32,
    }
}

/// Bindings shared by entry points of `layer_norm` (params first).
const LAYER_NORM_BINDINGS: [Binding; 5] = [
    Binding::PARAMS,
    Binding::read(1),
    Binding::read(2),
    Binding::read(3),
    Binding::read_write(4),
];

/// `shaders/layer_norm.wgsl` on top of `layer_norm_common.wgsl`: storage buffers.
pub static LAYER_NORM: KernelFamily = KernelFamily {
    name: "layer_norm",
    source: crate::wgsl_source!("common", "layer_norm_common", "layer_norm"),
    entries: &[
        EntryPoint::new(
            "layer_norm_lavapipe",
            LayerNormParams::LAYOUT,
            &LAYER_NORM_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new(
            "layer_norm_gpu",
            LayerNormParams::LAYOUT,
            &LAYER_NORM_BINDINGS,
            [64, 1, 1],
        ),
    ],
    constants: &[WgslConst {
        name: "CPU_WG",
        value: 8,
    }],
};

/// `shaders/layer_norm_texture.wgsl` on top of `layer_norm_common.wgsl`: x, weight and bias as
/// textures (lavapipe).
pub static LAYER_NORM_TEXTURE: KernelFamily = KernelFamily {
    name: "layer_norm_texture",
    source: crate::wgsl_source!("common", "layer_norm_common", "layer_norm_texture"),
    entries: &[EntryPoint::new(
        "layer_norm_texture",
        LayerNormParams::LAYOUT,
        &[
            Binding::PARAMS,
            Binding::texture(1),
            Binding::texture(2),
            Binding::texture(3),
            Binding::read_write(4),
        ],
        [8, 1, 1],
    )],
    constants: &[WgslConst {
        name: "TEX_WG",
        value: 8,
    }],
};

/// LayerNorm of every row (all leading indices) of a tensor over its last dimension `c`.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    /// Normalised dimension (the last).
    pub c: usize,
    /// Variance epsilon.
    pub eps: f32,
    /// Storage type of weight and bias (both the same).
    pub w_dtype: DType,
    /// Rank ≥ 2: a chunk of first-dimension rows is a whole number of normalised rows.
    pub split: bool,
    /// Force a tuning (tests of both kernels); `None` = the device's.
    pub tuning: Option<Tuning>,
    /// `false` keeps the storage kernel where `layer_norm_texture` would apply (tests of both).
    pub allow_texture: bool,
}

/// Rows per lavapipe workgroup (one per lane).
const CPU_WG: usize = LAYER_NORM.constant("CPU_WG") as usize;
/// Rows per `layer_norm_texture` workgroup.
const TEX_WG: usize = LAYER_NORM_TEXTURE.constant("TEX_WG") as usize;

impl LayerNorm {
    /// Whether a launch of `rows` rows takes `layer_norm_texture`: lavapipe, constant weight and
    /// bias, rows of whole 256-byte texel rows for the copy of x (and for a GPU copy of an f16
    /// weight into its rgba16float texture), and the rows within the texture limit.
    fn texture_path(&self, ctx: &LaunchCtx, tuning: Tuning, rows: usize) -> bool {
        let row_multiple = if self.w_dtype == DType::F16 { 128 } else { 64 };
        self.allow_texture
            && tuning == Tuning::Lavapipe
            && self.c.is_multiple_of(row_multiple)
            && ctx.constant_inputs.get(1) == Some(&true)
            && ctx.constant_inputs.get(2) == Some(&true)
            && rows <= ctx.max_texture_dim as usize
            && self.c / 4 <= ctx.max_texture_dim as usize
    }
    fn kernel(&self, tuning: Tuning) -> Kernel {
        let entry = match tuning {
            Tuning::Lavapipe => "layer_norm_lavapipe",
            Tuning::Gpu => "layer_norm_gpu",
        };
        Kernel::new(&LAYER_NORM, entry).with("W_F16", (self.w_dtype == DType::F16) as u32)
    }
}

/// Every pipeline variant (both tunings, f32/f16 weights).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    for t in [Tuning::Lavapipe, Tuning::Gpu] {
        for d in [DType::F32, DType::F16] {
            let op = LayerNorm {
                c: 1,
                eps: 1e-6,
                w_dtype: d,
                split: true,
                tuning: None,
                allow_texture: true,
            };
            v.push(op.kernel(t));
        }
    }
    v.push(Kernel::new(&LAYER_NORM_TEXTURE, "layer_norm_texture"));
    v
}

/// CPU reference: f64 mean and biased variance per row of `c` values.
pub fn layer_norm_ref(x: &[f32], c: usize, w: &[f32], b: &[f32], eps: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks(c) {
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / c as f64;
        let var = row.iter().map(|&v| (v as f64 - mean) * (v as f64 - mean)).sum::<f64>() / c as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        for (k, &v) in row.iter().enumerate() {
            out.push(((v as f64 - mean) * rstd * w[k] as f64 + b[k] as f64) as f32);
        }
    }
    out
}

impl Op for LayerNorm {
    fn kind(&self) -> &'static str {
        "layer_norm"
    }
    fn flops(&self, _: &[TensorMeta], out: &TensorMeta) -> u64 {
        // Sum, shifted moments (3), normalise + affine (4) per element.
        8 * out.numel() as u64
    }
    fn splittable(&self) -> bool {
        self.split
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        if input == 0 {
            InputRows::Rows(out)
        } else {
            InputRows::Whole
        }
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        let rows = if self.split {
            ctx.chunk.out_rows * ctx.output.row_elems() / self.c
        } else {
            ctx.output.numel() / self.c
        };
        let params = LayerNormParams {
            rows: u32_of(rows),
            c: u32_of(self.c),
            off_x: ctx.chunk.inputs[0].1,
            off_o: ctx.chunk.out_off,
            eps: self.eps,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        if self.texture_path(ctx, tuning, rows) {
            let c4 = u32_of(self.c / 4);
            return vec![Launch::new(
                Kernel::new(&LAYER_NORM_TEXTURE, "layer_norm_texture"),
                &params,
                vec![
                    Bind::Texture {
                        input: 0,
                        offset: params.off_x,
                        width: c4,
                        height: u32_of(rows),
                    },
                    Bind::Texture {
                        input: 1,
                        offset: 0,
                        width: c4,
                        height: 1,
                    },
                    Bind::Texture {
                        input: 2,
                        offset: 0,
                        width: c4,
                        height: 1,
                    },
                    Bind::Output,
                ],
                grid_1d(rows.div_ceil(TEX_WG)),
            )];
        }
        let groups = match tuning {
            Tuning::Lavapipe => rows.div_ceil(CPU_WG),
            Tuning::Gpu => rows,
        };
        vec![Launch::new(
            self.kernel(tuning),
            &params,
            vec![Bind::Input(0), Bind::Input(1), Bind::Input(2), Bind::Output],
            grid_1d(groups),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        HostTensor {
            shape: output.shape.clone(),
            data: layer_norm_ref(&inputs[0].data, self.c, &inputs[1].data, &inputs[2].data, self.eps),
        }
    }
}

impl Graph {
    /// LayerNorm of `x` over its last dimension C with `weight`, `bias` of shape `[C]`.
    pub fn layer_norm(
        &mut self,
        name: &str,
        x: TensorId,
        weight: TensorId,
        bias: TensorId,
        eps: f32,
    ) -> Result<TensorId> {
        self.layer_norm_ext(name, x, weight, bias, eps, None, true)
    }

    /// [`Graph::layer_norm`] with a forced kernel tuning (`None` = the device's); `allow_texture:
    /// false` keeps the storage kernel where the texture kernel would apply.
    pub fn layer_norm_ext(
        &mut self,
        name: &str,
        x: TensorId,
        weight: TensorId,
        bias: TensorId,
        eps: f32,
        tuning: Option<Tuning>,
        allow_texture: bool,
    ) -> Result<TensorId> {
        let err = |m: String| Error::shape("layer_norm", name, m);
        let ms = self.metas(&[x, weight, bias])?;
        let xs = ms[0].shape.clone();
        if ms[0].dtype != DType::F32 {
            return Err(err("the input must be f32".into()));
        }
        let c = *xs.last().unwrap();
        for (what, m) in [("weight", &ms[1]), ("bias", &ms[2])] {
            if m.shape != [c] {
                return Err(err(format!(
                    "{what} {:?} must be [C] = [{c}] for the input {xs:?}",
                    m.shape
                )));
            }
        }
        if ms[1].dtype != ms[2].dtype {
            return Err(err(format!(
                "weight ({}) and bias ({}) must have the same storage type",
                ms[1].dtype.name(),
                ms[2].dtype.name()
            )));
        }
        if !(eps.is_finite() && eps > 0.0) {
            return Err(err(format!("eps must be finite and > 0, got {eps}")));
        }
        let op = LayerNorm {
            c,
            eps,
            w_dtype: ms[1].dtype,
            split: xs.len() >= 2,
            tuning,
            allow_texture,
        };
        self.add_node(name, Arc::new(op), &[x, weight, bias], &xs)
    }
}

/// Op cases: odd shapes, a map, rows with a large mean, f16 affine parameters, both tunings, and
/// on lavapipe the storage kernel beside the texture kernel wherever the latter applies (C % 64;
/// C % 128 with f16); the perf table has the encoder (C = 1024) and decoder (C = 768) shapes at
/// 576 tokens on both lavapipe kernels.
pub fn cases(mode: super::cases::Mode) -> Vec<super::cases::OpCase> {
    use super::cases::{rand_input, Mode, OpCase, Tol, TUNINGS};
    let mut v = Vec::new();
    let mut one = |shape: Vec<usize>, mean: f32, dt: DType, tuning: Option<Tuning>, texture: bool| {
        let c = *shape.last().unwrap();
        let multiple = if dt == DType::F16 { 128 } else { 64 };
        let path = match tuning {
            Some(Tuning::Gpu) => "",
            _ if texture && c.is_multiple_of(multiple) => "/texture",
            _ => "/storage",
        };
        let name = format!(
            "layer_norm/{}{path}/{}/{}{}",
            tuning.map_or("device", |t| t.name()),
            dt.name(),
            format!("{shape:?}").replace(' ', ""),
            if mean != 0.0 {
                format!("+mean{mean}")
            } else {
                String::new()
            }
        );
        v.push(OpCase::new("layer_norm", name, Tol::F32, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &shape, -2.0, 2.0)?;
            if mean != 0.0 {
                // Rows around `mean` with a spread of ±2 (and a per-row offset).
                let t = &mut ins[0].1;
                for (r, row) in t.data.chunks_mut(c).enumerate() {
                    for v in row {
                        *v += mean + (r % 7) as f32;
                    }
                }
            }
            let w = g.weight("w", &rng.tensor(&[c], 0.5, 1.5), dt)?;
            let b = g.weight("b", &rng.tensor(&[c], -0.5, 0.5), dt)?;
            let y = g.layer_norm_ext("ln", x, w, b, 1e-6, tuning, texture)?;
            Ok((ins, y))
        }));
        c.is_multiple_of(multiple) && tuning != Some(Tuning::Gpu)
    };
    // A lavapipe case the texture kernel takes runs on the storage kernel too.
    let mut push = |shape: Vec<usize>, mean: f32, dt: DType, tuning: Option<Tuning>| {
        if one(shape.clone(), mean, dt, tuning, true) {
            one(shape, mean, dt, tuning, false);
        }
    };
    match mode {
        Mode::Test => {
            let shapes: [&[usize]; 8] = [
                &[1, 1],
                &[7, 13],
                &[3, 5, 37],
                &[65, 129],
                &[9, 1024],
                &[1, 768],
                &[2, 3, 64],
                &[13, 192],
            ];
            for s in shapes {
                for t in TUNINGS {
                    push(s.to_vec(), 0.0, DType::F32, Some(t));
                }
            }
            for t in TUNINGS {
                push(vec![17, 768], 1000.0, DType::F32, Some(t));
                push(vec![5, 3, 33], -300.0, DType::F32, Some(t));
                push(vec![11, 130], 0.0, DType::F16, Some(t));
                push(vec![4, 7], 0.0, DType::F16, Some(t));
                push(vec![3, 256], -50.0, DType::F16, Some(t));
            }
            push(vec![6, 40], 0.0, DType::F32, None);
        }
        Mode::Perf => {
            push(vec![576, 1024], 0.0, DType::F32, None);
            push(vec![576, 768], 0.0, DType::F32, None);
        }
    }
    v
}
