//! Matmul / linear: `out = epilogue(A · W + bias)` with optional GELU and residual-add epilogues,
//! f32 or f16 weight storage. Shaders: `shaders/matmul.wgsl` (the GPU tuning), and for the lavapipe
//! tuning (which needs `Features::SUBGROUP`) `matmul_texture.wgsl` — A and W read through textures,
//! several register-tile variants the tuner chooses between (`crate::tune`) — where K % 64 == 0,
//! N % 4 == 0 and W is a constant, else `matmul_lavapipe.wgsl` (storage buffers, any shape). All
//! share `matmul_common.wgsl`. The ZeroConv add of Align3R and
//! HuPrior3R (a per-token linear accumulated into an existing tensor) is the residual epilogue:
//! [`Graph::zero_conv_add`].

use std::ops::Range;
use std::sync::Arc;

use super::cases::{CaseKernel, Mode, OpCase};
use crate::choices::Tunable;
use crate::device::Tuning;
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernel::{
    grid_1d, u32_of, Bind, Binding, EntryPoint, InputRows, Kernel, KernelFamily, KernelParams, Launch, LaunchCtx, Op,
    TensorMeta, TuningProxy, WgslConst,
};
use crate::kernel_params;
use huprior3r_core::{DType, HostTensor};

kernel_params! {
    /// `Params` of `shaders/matmul.wgsl` (both tunings).
    pub struct MatmulParams {
        /// Rows of A and out in this launch.
        pub m: u32,
        /// Inner dimension.
        pub k: u32,
        /// Output columns.
        pub n: u32,
        /// Element offset of A's first row in its binding.
        pub off_a: u32,
        /// Element offset of the residual's first row.
        pub off_r: u32,
        /// Element offset of the output's first row.
        pub off_o: u32,
        /// 1 = bias, 2 = GELU, 4 = residual.
        pub flags: u32,
        /// Padding to 16 bytes.
        pub _pad: u32,
    }
}

/// `shaders/matmul.wgsl`: the GPU tuning (shared-memory tiles).
pub static MATMUL: KernelFamily = KernelFamily {
    name: "matmul",
    source: crate::wgsl_source!("common", "weights", "matmul_common", "matmul"),
    entries: &[EntryPoint {
        name: "matmul_gpu",
        params: MatmulParams::LAYOUT,
        // params, A, W, bias, residual, out (the weight's vector views 6 and 7 are unused).
        bindings: &[
            Binding::PARAMS,
            Binding::read(1),
            Binding::read(2),
            Binding::read(3),
            Binding::read(4),
            Binding::read_write(5),
        ],
        workgroup_size: [16, 16, 1],
    }],
    constants: &[WgslConst { name: "TM", value: 64 }, WgslConst { name: "TN", value: 64 }],
};

/// `shaders/matmul_lavapipe.wgsl` on top of `matmul.wgsl`: the lavapipe tuning (subgroups). It
/// binds params, A, W, bias, residual, out, the weight's f32 and f16 vector views (6, 7) and A
/// as vectors (8).
pub static MATMUL_LAVAPIPE: KernelFamily = KernelFamily {
    name: "matmul_lavapipe",
    source: crate::wgsl_source!("common", "weights", "matmul_common", "matmul", "matmul_lavapipe"),
    entries: &[
        EntryPoint::new("matmul_lavapipe", MatmulParams::LAYOUT, &LAVAPIPE_BINDINGS, [8, 1, 1]),
        EntryPoint::new("matmul_narrow", MatmulParams::LAYOUT, &LAVAPIPE_BINDINGS, [8, 1, 1]),
    ],
    constants: &[
        WgslConst {
            name: "CPU_ROWS",
            value: 16,
        },
        WgslConst {
            name: "CPU_BAND",
            value: 128,
        },
        WgslConst {
            name: "NARROW_ROWS",
            value: 32,
        },
    ],
};

/// The bindings of the `matmul_lavapipe` entry points.
const LAVAPIPE_BINDINGS: [Binding; 9] = [
    Binding::PARAMS,
    Binding::read(1),
    Binding::read(2),
    Binding::read(3),
    Binding::read(4),
    Binding::read_write(5),
    Binding::read(6),
    Binding::read(7),
    Binding::read(8),
];

/// Rows the tuner times a tall matmul's variants on (a multiple of 16, 24, 32 and 48, the
/// variants' row blocks).
const TUNING_ROWS: usize = 192;

/// Widest output the lavapipe narrow kernel serves (`NV = N/4 ≤ 4`): below this the broadcast
/// kernel's column lanes sit mostly idle.
const NARROW_MAX_N: usize = 16;

/// The bindings of every `matmul_texture` entry point: params, A and W textures, bias, residual, out.
const TEXTURE_BINDINGS: &[Binding] = &[
    Binding::PARAMS,
    Binding::texture(1),
    Binding::texture(2),
    Binding::read(3),
    Binding::read(4),
    Binding::read_write(5),
];

const fn texture_entry(name: &'static str) -> EntryPoint {
    EntryPoint::new(name, MatmulParams::LAYOUT, TEXTURE_BINDINGS, [8, 1, 1])
}

/// The variants of `shaders/matmul_texture.wgsl` (written by `tools/gen_matmul_texture.py`):
/// (name, entry point, rows per workgroup, vec4 per lane). The first is the default where the
/// tuner has not measured.
pub const MATMUL_TEXTURE_VARIANTS: &[(&str, &str, usize, usize)] = &[
    ("r32v1", "matmul_texture_r32v1", 32, 1),
    ("r16v2", "matmul_texture_r16v2", 16, 2),
    ("r24v2", "matmul_texture_r24v2", 24, 2),
    ("r32v2", "matmul_texture_r32v2", 32, 2),
    ("r48v1", "matmul_texture_r48v1", 48, 1),
    ("r16v4", "matmul_texture_r16v4", 16, 4),
];

/// `shaders/matmul_texture.wgsl` on top of `matmul_common.wgsl`: the lavapipe texture kernels.
pub static MATMUL_TEXTURE: KernelFamily = KernelFamily {
    name: "matmul_texture",
    source: crate::wgsl_source!("common", "matmul_common", "matmul_texture"),
    entries: &[
        texture_entry("matmul_texture_r32v1"),
        texture_entry("matmul_texture_r16v2"),
        texture_entry("matmul_texture_r24v2"),
        texture_entry("matmul_texture_r32v2"),
        texture_entry("matmul_texture_r48v1"),
        texture_entry("matmul_texture_r16v4"),
    ],
    constants: &[],
};

/// Optional epilogues of a matmul, applied in this order: bias, GELU, residual add.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Epilogue {
    /// Apply exact GELU after the bias.
    pub gelu: bool,
}

/// `out[M, N] = epilogue(A[M, K] · W[K, N] + bias)`.
#[derive(Debug, Clone)]
pub struct MatMul {
    /// Rows of A (all of them; chunks take a share).
    pub m: usize,
    /// Inner dimension.
    pub k: usize,
    /// Output columns.
    pub n: usize,
    /// Weight storage type.
    pub w_dtype: DType,
    /// With a bias input (input 2).
    pub bias: bool,
    /// GELU epilogue.
    pub gelu: bool,
    /// Residual-add epilogue (the last input).
    pub residual: bool,
    /// Force a tuning (tests of both kernels); `None` = the device's.
    pub tuning: Option<Tuning>,
    /// Force a `matmul_texture` variant (tests of every variant, the tuner's timing runs);
    /// `None` = the device's measured choice, else the default.
    pub variant: Option<&'static str>,
}

/// Rows × columns of one lavapipe workgroup (written by `tools/gen_matmul_lavapipe.py`).
const CPU_ROWS: usize = MATMUL_LAVAPIPE.constant("CPU_ROWS") as usize;
const CPU_BAND: usize = MATMUL_LAVAPIPE.constant("CPU_BAND") as usize;
const NARROW_ROWS: usize = MATMUL_LAVAPIPE.constant("NARROW_ROWS") as usize;
/// The GPU tile (TM = TN).
const GPU_TILE: usize = MATMUL.constant("TM") as usize;

impl MatMul {
    /// `a_vec`: A may be read as vec4 (K % 4 == 0 and the chunk's A offset is a multiple of 4);
    /// only the CPU kernel reads A that way.
    fn kernel(&self, tuning: Tuning, a_vec: bool) -> Kernel {
        let k = match tuning {
            Tuning::Lavapipe => Kernel::new(&MATMUL_LAVAPIPE, "matmul_lavapipe").with("A_VEC", a_vec as u32),
            Tuning::Gpu => Kernel::new(&MATMUL, "matmul_gpu"),
        };
        k.with("W_F16", (self.w_dtype == DType::F16) as u32)
            .with("W_VEC", self.n.is_multiple_of(4) as u32)
    }
    /// `matmul_narrow` (lavapipe, N ≤ 16, N and K multiples of 4).
    fn narrow_kernel(&self) -> Kernel {
        Kernel::new(&MATMUL_LAVAPIPE, "matmul_narrow")
            .with("A_VEC", 1)
            .with("W_F16", (self.w_dtype == DType::F16) as u32)
            .with("W_VEC", 1)
            .with("NV", (self.n / 4) as u32)
    }
    fn input_index(&self) -> (Option<usize>, Option<usize>) {
        let b = self.bias.then_some(2);
        let r = self.residual.then_some(2 + self.bias as usize);
        (b, r)
    }
    /// The tuning the launch uses: forced, else the device's; lavapipe needs subgroups.
    fn tuning(&self, ctx: &LaunchCtx) -> Tuning {
        match self.tuning.unwrap_or(ctx.tuning) {
            Tuning::Lavapipe if !ctx.subgroups => Tuning::Gpu,
            t => t,
        }
    }
    /// Whether this matmul takes the texture path: a constant W read through a texture
    /// ([`weight_texture_ok`]) and K a multiple of 64 (whole 256-byte texel rows for the copy of
    /// A). Chunks taller than the texture limit take several launches.
    fn texture_path(&self, ctx: &LaunchCtx, rows: usize) -> bool {
        self.k.is_multiple_of(64)
            && ctx.constant_inputs.get(1) == Some(&true)
            && weight_texture_ok(
                &[self.k, self.n],
                self.w_dtype,
                self.tuning(ctx),
                ctx.subgroups,
                ctx.max_texture_dim,
            )
            && rows > 0
    }
    fn tune_key(&self) -> String {
        format!(
            "matmul_texture/{}/m{}k{}n{}",
            self.w_dtype.name(),
            self.m,
            self.k,
            self.n
        )
    }
    /// The texture variant to launch: forced, else measured, else the default.
    fn texture_variant(&self, ctx: &LaunchCtx) -> &'static (&'static str, &'static str, usize, usize) {
        let want = self.variant.or_else(|| {
            ctx.variants
                .get(&self.tune_key())
                .and_then(|v| MATMUL_TEXTURE_VARIANTS.iter().find(|t| t.0 == v).map(|t| t.0))
        });
        want.and_then(|w| MATMUL_TEXTURE_VARIANTS.iter().find(|t| t.0 == w))
            .unwrap_or(&MATMUL_TEXTURE_VARIANTS[0])
    }
}

/// Whether a `[K, N]` weight of `dtype` is read through a texture on a device of this tuning,
/// subgroup support and texture limit: the lavapipe tuning with subgroups, both sides within the
/// limit, and rows of a multiple of 256 bytes (N % 64 for f32, N % 128 for f16), so a GPU copy can
/// always turn the texture into a buffer (or back) for an op that reads the weight the other way.
/// Loaders upload exactly these weights as textures only; the texture kernels take exactly these.
pub fn weight_texture_ok(shape: &[usize], dtype: DType, tuning: Tuning, subgroups: bool, max: u32) -> bool {
    let max = max as usize;
    tuning == Tuning::Lavapipe
        && subgroups
        && shape.len() == 2
        && dtype
            .buffer_bytes(shape[1])
            .is_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64)
        && shape[1] / 4 <= max
        && shape[0] <= max
}

/// The texture (texels wide × rows) a `[K, N]` weight is read through on `device`, if any
/// ([`weight_texture_ok`]).
pub fn weight_texture(device: &crate::device::Device, shape: &[usize], dtype: DType) -> Option<(u32, u32)> {
    let subgroups = device.features().contains(wgpu::Features::SUBGROUP);
    weight_texture_ok(shape, dtype, device.tuning(), subgroups, device.max_texture_dim())
        .then(|| ((shape[1] / 4) as u32, shape[0] as u32))
}

/// Every pipeline variant (both tunings, f32/f16 weights, vector loads on/off, every texture
/// variant).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    for (t, a_vec) in [
        (Tuning::Lavapipe, false),
        (Tuning::Lavapipe, true),
        (Tuning::Gpu, false),
    ] {
        for d in [DType::F32, DType::F16] {
            let op = MatMul {
                m: 1,
                k: 1,
                n: 1,
                w_dtype: d,
                bias: false,
                gelu: false,
                residual: false,
                tuning: None,
                variant: None,
            };
            v.push(op.kernel(t, a_vec));
        }
    }
    for (_, entry, _, _) in MATMUL_TEXTURE_VARIANTS {
        v.push(Kernel::new(&MATMUL_TEXTURE, entry));
    }
    for d in [DType::F32, DType::F16] {
        for n in (4..=NARROW_MAX_N).step_by(4) {
            let op = MatMul {
                m: 1,
                k: 4,
                n,
                w_dtype: d,
                bias: false,
                gelu: false,
                residual: false,
                tuning: None,
                variant: None,
            };
            v.push(op.narrow_kernel());
        }
    }
    v
}

/// Whether an output of `n` columns takes the lavapipe narrow kernel (with K a multiple of 4).
fn narrow_ok(n: usize) -> bool {
    n <= NARROW_MAX_N && n.is_multiple_of(4)
}

impl Op for MatMul {
    fn kind(&self) -> &'static str {
        "matmul"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        2 * (self.m * self.k * self.n) as u64
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        let (b, _) = self.input_index();
        if input == 1 || Some(input) == b {
            InputRows::Whole
        } else {
            // A and the residual share the output's leading dimension.
            InputRows::Rows(out)
        }
    }
    fn tunable(&self, ctx: &LaunchCtx) -> Option<Tunable> {
        if self.variant.is_some() || !self.texture_path(ctx, self.m) {
            return None;
        }
        Some(Tunable {
            key: self.tune_key(),
            candidates: MATMUL_TEXTURE_VARIANTS.iter().map(|v| v.0).collect(),
        })
    }
    fn with_variant(&self, name: &str) -> Option<Arc<dyn Op>> {
        let v = MATMUL_TEXTURE_VARIANTS.iter().find(|v| v.0 == name)?;
        Some(Arc::new(MatMul {
            variant: Some(v.0),
            ..self.clone()
        }))
    }
    fn tuning_proxy(&self, inputs: &[TensorMeta], _output: &TensorMeta) -> Option<TuningProxy> {
        // TUNING_ROWS rows (a multiple of every variant's row block) in place of M: each row is
        // the same work, and the shape's K and N (which set how the tiles fit) stay.
        if self.m <= 2 * TUNING_ROWS {
            return None;
        }
        let mut shapes: Vec<Vec<usize>> = inputs.iter().map(|m| m.shape.clone()).collect();
        shapes[0] = vec![TUNING_ROWS, self.k];
        if let (_, Some(r)) = self.input_index() {
            shapes[r] = vec![TUNING_ROWS, self.n];
        }
        Some(TuningProxy {
            op: Arc::new(MatMul {
                m: TUNING_ROWS,
                ..self.clone()
            }),
            inputs: shapes,
            output: vec![TUNING_ROWS, self.n],
        })
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning(ctx);
        let out_rows_total = ctx.output.rows();
        let m = self.m / out_rows_total * ctx.chunk.out_rows;
        let (b, r) = self.input_index();
        let mut flags = 0;
        if b.is_some() {
            flags |= 1;
        }
        if self.gelu {
            flags |= 2;
        }
        if r.is_some() {
            flags |= 4;
        }
        let off_a = ctx.chunk.inputs[0].1;
        let off_r = r.map_or(0, |r| ctx.chunk.inputs[r].1);
        let params = MatmulParams {
            m: u32_of(m),
            k: u32_of(self.k),
            n: u32_of(self.n),
            off_a,
            off_r,
            off_o: ctx.chunk.out_off,
            flags,
            _pad: 0,
        };
        if self.texture_path(ctx, m) {
            let &(_, entry, rows, vecs) = self.texture_variant(ctx);
            // A's texture holds at most max_texture_dim rows: taller chunks take several launches.
            let step = ctx.max_texture_dim as usize;
            return (0..m)
                .step_by(step)
                .map(|row0| {
                    let mr = step.min(m - row0);
                    let p = MatmulParams {
                        m: u32_of(mr),
                        off_a: off_a + u32_of(row0 * self.k),
                        off_r: off_r + u32_of(row0 * self.n),
                        off_o: ctx.chunk.out_off + u32_of(row0 * self.n),
                        ..params
                    };
                    let groups = mr.div_ceil(rows) * (self.n / 4).div_ceil(8 * vecs);
                    Launch::new(
                        Kernel::new(&MATMUL_TEXTURE, entry),
                        &p,
                        vec![
                            Bind::Texture {
                                input: 0,
                                offset: p.off_a,
                                width: u32_of(self.k / 4),
                                height: u32_of(mr),
                            },
                            Bind::Texture {
                                input: 1,
                                offset: 0,
                                width: u32_of(self.n / 4),
                                height: u32_of(self.k),
                            },
                            Bind::Input(b.unwrap_or(0)),
                            Bind::Input(r.unwrap_or(0)),
                            Bind::Output,
                        ],
                        grid_1d(groups),
                    )
                })
                .collect();
        }
        let a_vec = self.k.is_multiple_of(4) && off_a.is_multiple_of(4);
        let narrow = tuning == Tuning::Lavapipe && a_vec && narrow_ok(self.n);
        let groups = match tuning {
            Tuning::Lavapipe if narrow => m.div_ceil(NARROW_ROWS),
            Tuning::Lavapipe => m.div_ceil(CPU_ROWS) * self.n.div_ceil(CPU_BAND),
            Tuning::Gpu => m.div_ceil(GPU_TILE) * self.n.div_ceil(GPU_TILE),
        };
        let kernel = if narrow {
            self.narrow_kernel()
        } else {
            self.kernel(tuning, a_vec)
        };
        vec![Launch::new(
            kernel,
            &params,
            vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(b.unwrap_or(0)),
                Bind::Input(r.unwrap_or(0)),
                Bind::Output,
                Bind::Input(1),
                Bind::Input(1),
                // A as vectors; without A_VEC the (16-byte padded) weight stands in, since
                // a vec4 view needs at least 16 bytes.
                Bind::Input(if a_vec { 0 } else { 1 }),
            ],
            grid_1d(groups),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let (b, r) = self.input_index();
        let bias = b.map(|i| inputs[i]);
        let res = r.map(|i| inputs[i]);
        let data = matmul_ref(
            &inputs[0].data,
            &inputs[1].data,
            self.m,
            self.k,
            self.n,
            bias.map(|b| &b.data[..]),
            self.gelu,
            res.map(|r| &r.data[..]),
        );
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

/// CPU reference: f64 accumulation, bias, exact-erf GELU, residual.
#[allow(clippy::too_many_arguments)]
pub fn matmul_ref(
    a: &[f32],
    w: &[f32],
    m: usize,
    k: usize,
    n: usize,
    bias: Option<&[f32]>,
    gelu: bool,
    res: Option<&[f32]>,
) -> Vec<f32> {
    let mut out = vec![0f32; m * n];
    let mut acc = vec![0f64; n];
    for i in 0..m {
        acc.iter_mut().for_each(|x| *x = 0.0);
        for kk in 0..k {
            let av = a[i * k + kk] as f64;
            let wrow = &w[kk * n..(kk + 1) * n];
            for (x, &wv) in acc.iter_mut().zip(wrow) {
                *x += av * wv as f64;
            }
        }
        for j in 0..n {
            let mut v = acc[j];
            if let Some(b) = bias {
                v += b[j] as f64;
            }
            if gelu {
                v = super::elementwise::gelu_ref(v);
            }
            if let Some(r) = res {
                v += r[i * n + j] as f64;
            }
            out[i * n + j] = v as f32;
        }
    }
    out
}

impl Graph {
    /// `x[..., K] · w[K, N] (+ bias[N]) (→ GELU) (+ residual[..., N])`. The weight may be f16.
    #[allow(clippy::too_many_arguments)]
    pub fn matmul_ext(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        residual: Option<TensorId>,
        epilogue: Epilogue,
        tuning: Option<Tuning>,
    ) -> Result<TensorId> {
        self.matmul_node(name, x, w, bias, residual, epilogue, tuning, None)
    }

    /// [`Graph::matmul_ext`] on the lavapipe tuning, forced to `matmul_texture` variant `variant`
    /// (one of [`MATMUL_TEXTURE_VARIANTS`]) where the texture path applies: the op-case tests of
    /// every variant.
    #[allow(clippy::too_many_arguments)]
    pub fn matmul_texture_variant(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        residual: Option<TensorId>,
        epilogue: Epilogue,
        variant: &'static str,
    ) -> Result<TensorId> {
        if !MATMUL_TEXTURE_VARIANTS.iter().any(|v| v.0 == variant) {
            return Err(Error::shape("matmul", name, format!("no texture variant `{variant}`")));
        }
        let wm = self.meta(w).clone();
        let k = wm.shape[0];
        if !k.is_multiple_of(64) || !weight_texture_ok(&wm.shape, wm.dtype, Tuning::Lavapipe, true, u32::MAX) {
            return Err(Error::shape(
                "matmul",
                name,
                format!(
                    "texture variant `{variant}` forced, but weight {:?} {} does not take the texture path",
                    wm.shape,
                    wm.dtype.name()
                ),
            ));
        }
        self.matmul_node(
            name,
            x,
            w,
            bias,
            residual,
            epilogue,
            Some(Tuning::Lavapipe),
            Some(variant),
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn matmul_node(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        residual: Option<TensorId>,
        epilogue: Epilogue,
        tuning: Option<Tuning>,
        variant: Option<&'static str>,
    ) -> Result<TensorId> {
        let err = |m: String| Error::shape("matmul", name, m);
        let xs = self.shape(x).to_vec();
        let wm = self.meta(w).clone();
        if wm.shape.len() != 2 {
            return Err(err(format!("weight must be [K, N], got {:?}", wm.shape)));
        }
        let (k, n) = (wm.shape[0], wm.shape[1]);
        if *xs.last().unwrap() != k {
            return Err(err(format!(
                "input {:?} has last dim {}, weight [K, N] = {:?} needs K = {k}",
                xs,
                xs.last().unwrap(),
                wm.shape
            )));
        }
        if self.meta(x).dtype != DType::F32 {
            return Err(err("the input must be f32".into()));
        }
        let m: usize = xs[..xs.len() - 1].iter().product();
        let mut out = xs.clone();
        *out.last_mut().unwrap() = n;
        let mut inputs = vec![x, w];
        if let Some(b) = bias {
            if self.shape(b) != [n] || self.meta(b).dtype != DType::F32 {
                return Err(err(format!(
                    "bias must be f32 [{n}], got {:?} {}",
                    self.shape(b),
                    self.meta(b).dtype.name()
                )));
            }
            inputs.push(b);
        }
        if let Some(r) = residual {
            if self.shape(r) != out.as_slice() {
                return Err(err(format!(
                    "residual {:?} must match the output {:?}",
                    self.shape(r),
                    out
                )));
            }
            inputs.push(r);
        }
        let op = MatMul {
            m,
            k,
            n,
            w_dtype: wm.dtype,
            bias: bias.is_some(),
            gelu: epilogue.gelu,
            residual: residual.is_some(),
            tuning,
            variant,
        };
        self.add_node(name, Arc::new(op), &inputs, &out)
    }

    /// Linear layer: `x · w + bias`.
    pub fn linear(&mut self, name: &str, x: TensorId, w: TensorId, bias: Option<TensorId>) -> Result<TensorId> {
        self.matmul_ext(name, x, w, bias, None, Epilogue::default(), None)
    }

    /// Linear layer followed by exact GELU (the MLP's fc1).
    pub fn linear_gelu(&mut self, name: &str, x: TensorId, w: TensorId, bias: Option<TensorId>) -> Result<TensorId> {
        self.matmul_ext(name, x, w, bias, None, Epilogue { gelu: true }, None)
    }

    /// Linear layer added to a residual stream: `residual + x · w + bias`.
    pub fn linear_residual(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        residual: TensorId,
    ) -> Result<TensorId> {
        self.matmul_ext(name, x, w, bias, Some(residual), Epilogue::default(), None)
    }

    /// ZeroConv add: `acc + x · w + bias`, a per-token linear (a 1×1 Conv1d) accumulated into `acc`.
    pub fn zero_conv_add(
        &mut self,
        name: &str,
        acc: TensorId,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
    ) -> Result<TensorId> {
        self.matmul_ext(name, x, w, bias, Some(acc), Epilogue::default(), None)
    }
}

/// Op cases (see `ops::cases`): odd shapes × both tunings × both weight types × epilogues in the
/// test table; the ViT-L shapes (M = 576, K = 1024, N ∈ {1024, 3072, 4096}) in the perf table.
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::TUNINGS;
    let mut v = Vec::new();
    let mut push = |m, k, n, dt, tuning: Option<Tuning>, bias, gelu, res| {
        let kernel = tuning.map_or(CaseKernel::Device, CaseKernel::Tuning);
        push_case(&mut v, m, k, n, dt, kernel, bias, gelu, res)
    };
    match mode {
        Mode::Test => {
            let shapes = [
                (1, 1, 1),
                (7, 13, 5),
                (37, 45, 70),
                (65, 33, 129),
                (130, 96, 257),
                (9, 128, 128),
            ];
            for (i, &(m, k, n)) in shapes.iter().enumerate() {
                for t in TUNINGS {
                    for dt in [DType::F32, DType::F16] {
                        push(m, k, n, dt, Some(t), i % 2 == 0, i % 3 == 1, i % 3 != 0);
                    }
                }
            }
            push(37, 45, 70, DType::F32, Some(Tuning::Lavapipe), true, true, true);
            push(37, 45, 70, DType::F32, Some(Tuning::Gpu), true, true, true);
            // Narrow outputs (N ≤ 16, N and K multiples of 4): the lavapipe narrow kernel, every
            // NV, ragged row blocks (not multiples of 32), both weight types, every epilogue.
            let narrow = [(1000, 32, 4), (37, 8, 12), (65, 36, 16), (33, 4, 8), (1, 12, 4)];
            for (i, &(m, k, n)) in narrow.iter().enumerate() {
                for t in TUNINGS {
                    for dt in [DType::F32, DType::F16] {
                        push(m, k, n, dt, Some(t), i % 2 == 0, i % 3 == 1, i % 3 != 0);
                    }
                }
            }
            // The texture path (K % 64 == 0, N % 4 == 0): every variant, ragged row blocks and
            // column bands, both weight types, every epilogue.
            // (f32 rows are whole 256 bytes at N % 64, f16 at N % 128; 192 and 320 leave a
            // ragged last band for the wider variants.)
            let tex_shapes = [
                (37, 64, 192, DType::F32),
                (130, 128, 320, DType::F32),
                (9, 192, 128, DType::F16),
                (50, 64, 384, DType::F16),
            ];
            for (vi, &(variant, ..)) in MATMUL_TEXTURE_VARIANTS.iter().enumerate() {
                for (si, &(m, k, n, dt)) in tex_shapes.iter().enumerate() {
                    let e = (vi + si) % 3;
                    push_case(
                        &mut v,
                        m,
                        k,
                        n,
                        dt,
                        CaseKernel::Texture(variant),
                        e != 1,
                        e == 2,
                        e != 0,
                    );
                }
            }
        }
        Mode::Perf => {
            // Every ViT-L shape: encoder (1024 wide), decoder (768) and the embed between them,
            // at one view's 576 tokens and two views' 1152.
            let kn = [
                (1024, 3072),
                (1024, 1024),
                (1024, 4096),
                (4096, 1024),
                (1024, 768),
                (768, 2304),
                (768, 768),
                (768, 3072),
                (3072, 768),
            ];
            for m in [576, 1152] {
                for &(k, n) in &kn {
                    for dt in [DType::F32, DType::F16] {
                        push(m, k, n, dt, None, true, false, false);
                    }
                }
            }
            // The DPT head's last 1×1 conv (32 → 4 channels at 512×288): the narrow kernel.
            push(512 * 288, 32, 4, DType::F32, None, true, false, false);
        }
    }
    v
}

/// One matmul case: `x[m, k] · w[k, n]` with the given epilogues on `kernel`.
#[allow(clippy::too_many_arguments)]
fn push_case(
    v: &mut Vec<OpCase>,
    m: usize,
    k: usize,
    n: usize,
    dt: DType,
    kernel: CaseKernel,
    bias: bool,
    gelu: bool,
    res: bool,
) {
    use super::cases::{rand_input, Tol};
    let label = kernel.label();
    let name = format!(
        "matmul/{label}/{}/m{m}k{k}n{n}{}{}{}",
        dt.name(),
        if bias { "+bias" } else { "" },
        if gelu { "+gelu" } else { "" },
        if res { "+res" } else { "" }
    );
    let tol = if dt == DType::F16 { Tol::F16 } else { Tol::F32 };
    v.push(OpCase::new("matmul", name, tol, move |g, rng| {
        let mut ins = Vec::new();
        let x = rand_input(g, rng, &mut ins, "x", &[m, k], -1.0, 1.0)?;
        let s = 1.0 / (k as f32).sqrt();
        let w = g.weight("w", &rng.tensor(&[k, n], -s, s), dt)?;
        let b = if bias {
            Some(g.weight("b", &rng.tensor(&[n], -0.5, 0.5), DType::F32)?)
        } else {
            None
        };
        let r = if res {
            Some(rand_input(g, rng, &mut ins, "res", &[m, n], -1.0, 1.0)?)
        } else {
            None
        };
        let epilogue = Epilogue { gelu };
        let y = match kernel {
            CaseKernel::Device => g.matmul_ext("mm", x, w, b, r, epilogue, None)?,
            CaseKernel::Tuning(t) => g.matmul_ext("mm", x, w, b, r, epilogue, Some(t))?,
            CaseKernel::Texture(variant) => g.matmul_texture_variant("mm", x, w, b, r, epilogue, variant)?,
        };
        Ok((ins, y))
    }));
}
