//! Convolutions on channels-last maps: `conv2d` (k×k, stride, zero padding, optional bias; the DPT
//! head's 3×3 convs, its 3×3 stride-2 downsampler, and the engine of the patch embeddings) and
//! `conv_transpose2d` with kernel = stride (the DPT's k2/k4 upsamplers). Shaders:
//! `shaders/conv2d.wgsl`, `shaders/conv_transpose2d.wgsl`.
//!
//! Weight layout on the GPU (both ops): a matmul-like `[k·k·Cin, Cout]` matrix, row
//! `(ky·k + kx)·Cin + ci`, so output channels are contiguous and the inner loop over taps reads
//! both the input (channels-last) and the weights contiguously. [`conv_weight_from_torch`] and
//! [`conv_transpose_weight_from_torch`] convert PyTorch's layouts at load. A 1×1, stride-1,
//! unpadded conv *is* a matmul (`[H, W, C]` is `[H·W, C]`) and is routed to [`Graph::matmul_ext`].
//!
//! Both ops split by output rows: a chunk of output rows reads a window of input rows (a halo of
//! `k − s` rows for a conv), whose global first row and element offset reach the kernel.

use std::ops::Range;
use std::sync::Arc;

use super::cases::{CaseKernel, Mode, OpCase};
use super::matmul::Epilogue;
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
    /// `Params` of `shaders/conv2d.wgsl`.
    pub struct ConvParams {
        /// `h`.
        pub h: u32,
        /// `w`.
        pub w: u32,
        /// `cin`.
        pub cin: u32,
        /// `cout`.
        pub cout: u32,
        /// `wo`.
        pub wo: u32,
        /// `k`.
        pub k: u32,
        /// `stride`.
        pub stride: u32,
        /// `pad`.
        pub pad: u32,
        /// `pix0`.
        pub pix0: u32,
        /// `npix`.
        pub npix: u32,
        /// `in_row0`.
        pub in_row0: u32,
        /// `off_x`.
        pub off_x: u32,
        /// `off_o`.
        pub off_o: u32,
        /// `flags`.
        pub flags: u32,
        /// Padding to 16 bytes.
        pub _pad0: u32,
        /// Padding to 16 bytes.
        pub _pad1: u32,
    }
}

kernel_params! {
    /// `Params` of `shaders/conv_transpose2d.wgsl`.
    pub struct ConvTransposeParams {
        /// `h`.
        pub h: u32,
        /// `w`.
        pub w: u32,
        /// `cin`.
        pub cin: u32,
        /// `cout`.
        pub cout: u32,
        /// `k`.
        pub k: u32,
        /// `out_row0`.
        pub out_row0: u32,
        /// `out_rows`.
        pub out_rows: u32,
        /// `in_row0`.
        pub in_row0: u32,
        /// `off_x`.
        pub off_x: u32,
        /// `off_o`.
        pub off_o: u32,
        /// `flags`.
        pub flags: u32,
        /// `ny`.
        pub ny: u32,
    }
}

/// Bindings of the lavapipe conv kernels: params, x, W, bias, out, and the weight's vector
/// views at 6 and 7 (binding 5 is unused, so the views sit where matmul has them).
const LAVAPIPE_BINDINGS: [Binding; 7] = [
    Binding::PARAMS,
    Binding::read(1),
    Binding::read(2),
    Binding::read(3),
    Binding::read_write(4),
    Binding::read(6),
    Binding::read(7),
];
/// Bindings of the GPU conv kernels (no vector views).
const GPU_BINDINGS: [Binding; 5] = [
    Binding::PARAMS,
    Binding::read(1),
    Binding::read(2),
    Binding::read(3),
    Binding::read_write(4),
];

/// `shaders/conv2d.wgsl`.
pub static CONV2D: KernelFamily = KernelFamily {
    name: "conv2d",
    source: crate::wgsl_source!("common", "weights", "conv2d_common", "conv2d"),
    entries: &[
        EntryPoint::new("conv2d_lavapipe", ConvParams::LAYOUT, &LAVAPIPE_BINDINGS, [8, 1, 1]),
        EntryPoint::new(
            "conv2d_lavapipe_wide",
            ConvParams::LAYOUT,
            &LAVAPIPE_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new("conv2d_gpu", ConvParams::LAYOUT, &GPU_BINDINGS, [16, 16, 1]),
    ],
    constants: &[
        WgslConst {
            name: "CPU_PIX",
            value: 16,
        },
        WgslConst { name: "TM", value: 64 },
        WgslConst { name: "TN", value: 64 },
    ],
};

/// Bindings of every `conv2d_texture` entry point: params, map and weight textures, bias, out.
const TEXTURE_BINDINGS: &[Binding] = &[
    Binding::PARAMS,
    Binding::texture(1),
    Binding::texture(2),
    Binding::read(3),
    Binding::read_write(4),
];

const fn texture_entry(name: &'static str) -> EntryPoint {
    EntryPoint::new(name, ConvParams::LAYOUT, TEXTURE_BINDINGS, [8, 1, 1])
}

/// The variants of `shaders/conv2d_texture.wgsl` (written by `tools/gen_conv_texture.py`):
/// (name, entry point, pixels per workgroup, vec4 per lane); the first is the default.
pub const CONV2D_TEXTURE_VARIANTS: &[(&str, &str, usize, usize)] = &[
    ("r32v1", "conv2d_texture_r32v1", 32, 1),
    ("r16v2", "conv2d_texture_r16v2", 16, 2),
    ("r32v2", "conv2d_texture_r32v2", 32, 2),
];

/// `shaders/conv2d_texture.wgsl` on top of `conv2d_common.wgsl`: the lavapipe texture convs.
pub static CONV2D_TEXTURE: KernelFamily = KernelFamily {
    name: "conv2d_texture",
    source: crate::wgsl_source!("common", "conv2d_common", "conv2d_texture"),
    entries: &[
        texture_entry("conv2d_texture_r32v1"),
        texture_entry("conv2d_texture_r16v2"),
        texture_entry("conv2d_texture_r32v2"),
    ],
    constants: &[],
};

/// `shaders/conv_transpose2d.wgsl`.
pub static CONV_TRANSPOSE2D: KernelFamily = KernelFamily {
    name: "conv_transpose2d",
    source: crate::wgsl_source!("common", "weights", "conv_transpose2d"),
    entries: &[
        EntryPoint::new(
            "conv_transpose2d_lavapipe",
            ConvTransposeParams::LAYOUT,
            &LAVAPIPE_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new(
            "conv_transpose2d_lavapipe_wide",
            ConvTransposeParams::LAYOUT,
            &LAVAPIPE_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new(
            "conv_transpose2d_gpu",
            ConvTransposeParams::LAYOUT,
            &GPU_BINDINGS,
            [16, 16, 1],
        ),
    ],
    constants: &[
        WgslConst {
            name: "CPU_PIX",
            value: 16,
        },
        WgslConst { name: "TM", value: 64 },
        WgslConst { name: "TN", value: 64 },
    ],
};

/// Geometry of a conv2d: square `kernel`, `stride`, symmetric zero `padding`; `tuning` forces a
/// kernel tuning (tests of both), `None` = the device's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dParams {
    /// Kernel size (square).
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Symmetric zero padding.
    pub padding: usize,
    /// Forced kernel tuning; `None` = the device's.
    pub tuning: Option<Tuning>,
    /// Forced `conv2d_texture` variant (lavapipe; tests of every variant); `None` = measured.
    pub variant: Option<&'static str>,
}

impl Conv2dParams {
    /// A `kernel`×`kernel` conv with `stride` and `padding`, the device's tuning.
    pub fn new(kernel: usize, stride: usize, padding: usize) -> Conv2dParams {
        Conv2dParams {
            kernel,
            stride,
            padding,
            tuning: None,
            variant: None,
        }
    }
    /// With a forced `conv2d_texture` variant (one of [`CONV2D_TEXTURE_VARIANTS`]) on the
    /// lavapipe tuning, where the texture path applies.
    pub fn with_texture_variant(mut self, variant: &'static str) -> Conv2dParams {
        self.tuning = Some(Tuning::Lavapipe);
        self.variant = Some(variant);
        self
    }
    /// With a forced tuning (tests of both kernels).
    pub fn with_tuning(mut self, tuning: Option<Tuning>) -> Conv2dParams {
        self.tuning = tuning;
        self
    }
}

/// PyTorch Conv2d weight `[Cout, Cin, k, k]` → the GPU layout `[k·k·Cin, Cout]`, element
/// `((ky·k + kx)·Cin + ci, co)`. Also the patch-embedding weight (`[C, 3, P, P]`).
pub fn conv_weight_from_torch(w: &HostTensor) -> Result<HostTensor> {
    let [cout, cin, k, _] = dims4(w, "conv_weight_from_torch", "[Cout, Cin, k, k]")?;
    taps_major(w, cin, cout, k, |ci, co, ky, kx| ((co * cin + ci) * k + ky) * k + kx)
}

/// PyTorch ConvTranspose2d weight `[Cin, Cout, k, k]` → the GPU layout `[k·k·Cin, Cout]`,
/// element `((i·k + j)·Cin + ci, co)`.
pub fn conv_transpose_weight_from_torch(w: &HostTensor) -> Result<HostTensor> {
    let [cin, cout, k, _] = dims4(w, "conv_transpose_weight_from_torch", "[Cin, Cout, k, k]")?;
    taps_major(w, cin, cout, k, |ci, co, i, j| ((ci * cout + co) * k + i) * k + j)
}

/// Gathers `w` into `[k·k·Cin, Cout]` (row `(ky·k + kx)·Cin + ci`), reading element
/// (ci, co, ky, kx) at `src(ci, co, ky, kx)`.
fn taps_major(
    w: &HostTensor,
    cin: usize,
    cout: usize,
    k: usize,
    src: impl Fn(usize, usize, usize, usize) -> usize,
) -> Result<HostTensor> {
    let mut out = vec![0f32; w.numel()];
    for ky in 0..k {
        for kx in 0..k {
            for ci in 0..cin {
                let row = ((ky * k + kx) * cin + ci) * cout;
                for co in 0..cout {
                    out[row + co] = w.data[src(ci, co, ky, kx)];
                }
            }
        }
    }
    Ok(HostTensor::new(&[k * k * cin, cout], out)?)
}

fn dims4(w: &HostTensor, what: &str, want: &str) -> Result<[usize; 4]> {
    match w.shape.as_slice() {
        &[a, b, kh, kw] if kh == kw && w.data.len() == a * b * kh * kw => Ok([a, b, kh, kw]),
        s => Err(Error::input(
            what,
            format!("expected a square-kernel weight {want}, got shape {s:?}"),
        )),
    }
}

/// The conv2d kernel's geometry. Its output is addressed by the flat pixel index
/// `q = oy·Wo + ox`, so the same op serves `[Ho, Wo, Cout]` maps (a row = `Wo` pixels) and the
/// patch embeddings' `[h·w, C]` tokens (a row = one pixel).
#[derive(Debug, Clone)]
pub struct Conv2d {
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel size.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding.
    pub pad: usize,
    /// Weight storage type.
    pub w_dtype: DType,
    /// With a bias input.
    pub bias: bool,
    /// Forced tuning; `None` = the device's.
    pub tuning: Option<Tuning>,
    /// Output pixels per output row of the node (`Wo` for a map, 1 for tokens).
    pub pix_per_row: usize,
    /// Force a `conv2d_texture` variant (tests of every variant, the tuner's timing runs);
    /// `None` = the device's measured choice, else the default.
    pub variant: Option<&'static str>,
}

/// Output pixels the tuner times a large conv's variants on (whole output rows, at least this
/// many; a multiple of every variant's pixel block).
const TUNING_PIXELS: usize = 4096;

/// The GPU tile (TM = TN, both convs).
const GPU_TILE: usize = CONV2D.constant("TM") as usize;

/// Output pixels per workgroup of the CPU kernels.
const CPU_PIX: usize = CONV2D.constant("CPU_PIX") as usize;

/// Channel band of the CPU kernels: 256 (the `_wide` kernels, 8 vec4 per lane) when it divides
/// Cout, else 128 (4 vec4 per lane), so the network's 128/384-channel maps waste no lanes.
fn cpu_band(cout: usize) -> usize {
    if cout.is_multiple_of(256) {
        256
    } else {
        128
    }
}

fn cpu_groups(pixels: usize, cout: usize) -> usize {
    pixels.div_ceil(CPU_PIX) * cout.div_ceil(cpu_band(cout))
}

fn conv_kernel(file: &'static KernelFamily, tuning: Tuning, dt: DType, cout: usize) -> Kernel {
    let wide = cpu_band(cout) == 256;
    let conv = std::ptr::eq(file, &CONV2D);
    let entry = match (conv, tuning, wide) {
        (true, Tuning::Lavapipe, false) => "conv2d_lavapipe",
        (true, Tuning::Lavapipe, true) => "conv2d_lavapipe_wide",
        (true, Tuning::Gpu, _) => "conv2d_gpu",
        (_, Tuning::Lavapipe, false) => "conv_transpose2d_lavapipe",
        (_, Tuning::Lavapipe, true) => "conv_transpose2d_lavapipe_wide",
        (_, Tuning::Gpu, _) => "conv_transpose2d_gpu",
    };
    let k = Kernel::new(file, entry).with("W_F16", (dt == DType::F16) as u32);
    match tuning {
        // Cout % 4 == 0: the weights are also read as vectors of 4 (bindings 5 and 6).
        Tuning::Lavapipe => k.with("W_VEC", cout.is_multiple_of(4) as u32),
        Tuning::Gpu => k,
    }
}

/// Every pipeline variant of both convs (validated by naga).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    for file in [&CONV2D, &CONV_TRANSPOSE2D] {
        for t in [Tuning::Lavapipe, Tuning::Gpu] {
            for d in [DType::F32, DType::F16] {
                for cout in [3, 4, 256] {
                    v.push(conv_kernel(file, t, d, cout));
                }
            }
        }
    }
    for (_, entry, _, _) in CONV2D_TEXTURE_VARIANTS {
        v.push(Kernel::new(&CONV2D_TEXTURE, entry));
    }
    v
}

impl Conv2d {
    /// Output height.
    pub fn ho(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }
    /// Output width.
    pub fn wo(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }
    pub(crate) fn total_flops(&self) -> u64 {
        2 * (self.ho() * self.wo() * self.cout * self.k * self.k * self.cin) as u64
    }
    /// Input rows that output pixels `q` (flat) read: output rows `q0/Wo ..= (q1−1)/Wo` need
    /// `[oy0·s − p, oy1·s − p + k)` clipped to `[0, H)` (never empty).
    fn input_rows_for_pixels(&self, q: Range<usize>) -> Range<usize> {
        let wo = self.wo();
        let (oy0, oy1) = (q.start / wo, (q.end - 1) / wo);
        let lo = (oy0 * self.stride).saturating_sub(self.pad);
        let hi = (oy1 * self.stride + self.k).saturating_sub(self.pad).min(self.h);
        let lo = lo.min(self.h - 1);
        lo..hi.max(lo + 1)
    }
    pub(crate) fn input_window(&self, input: usize, out: Range<usize>) -> InputRows {
        if input == 0 {
            let n = self.pix_per_row;
            InputRows::Rows(self.input_rows_for_pixels(out.start * n..out.end * n))
        } else {
            InputRows::Whole
        }
    }
    /// Whether the texture kernels take a window of `rows` input rows: a constant weight read
    /// through a texture ([`super::matmul::weight_texture_ok`]), Cin % 4 == 0 and W·Cin % 64 == 0
    /// (whole texels per pixel and whole 256-byte texel rows for the copy of the map: the DPT's
    /// 96-channel `layer1_rn` qualifies), and the map's texture within the size limit.
    fn texture_path(&self, ctx: &LaunchCtx, rows: usize) -> bool {
        let max = ctx.max_texture_dim;
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        ctx.constant_inputs.get(1) == Some(&true)
            && map_texture_ok(self.w, self.cin)
            && super::matmul::weight_texture_ok(
                &[self.k * self.k * self.cin, self.cout],
                self.w_dtype,
                tuning,
                ctx.subgroups,
                max,
            )
            && self.w * self.cin / 4 <= max as usize
            && rows <= max as usize
    }
    fn tune_key(&self) -> String {
        format!(
            "conv2d_texture/{}/{}x{}x{}->{}/k{}s{}p{}",
            self.w_dtype.name(),
            self.h,
            self.w,
            self.cin,
            self.cout,
            self.k,
            self.stride,
            self.pad
        )
    }
    pub(crate) fn chunk_launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        let pix0 = ctx.chunk.out_row0 * self.pix_per_row;
        let npix = ctx.chunk.out_rows * self.pix_per_row;
        let (in_row0, off_x) = ctx.chunk.inputs[0];
        let params = ConvParams {
            h: u32_of(self.h),
            w: u32_of(self.w),
            cin: u32_of(self.cin),
            cout: u32_of(self.cout),
            wo: u32_of(self.wo()),
            k: u32_of(self.k),
            stride: u32_of(self.stride),
            pad: u32_of(self.pad),
            pix0: u32_of(pix0),
            npix: u32_of(npix),
            in_row0: u32_of(in_row0),
            off_x,
            off_o: ctx.chunk.out_off,
            flags: self.bias as u32,
            _pad0: 0,
            _pad1: 0,
        };
        let window = self.input_rows_for_pixels(pix0..pix0 + npix);
        if self.texture_path(ctx, window.len()) {
            let want = self.variant.or_else(|| ctx.variants.get(&self.tune_key()));
            let &(_, entry, rows, vecs) = want
                .and_then(|w| CONV2D_TEXTURE_VARIANTS.iter().find(|v| v.0 == w))
                .unwrap_or(&CONV2D_TEXTURE_VARIANTS[0]);
            // The window starts at in_row0 (the texture's row 0) and ends at the last row the
            // chunk's pixels reach.
            let height = window.end - in_row0;
            let groups = npix.div_ceil(rows) * (self.cout / 4).div_ceil(8 * vecs);
            return vec![Launch::new(
                Kernel::new(&CONV2D_TEXTURE, entry),
                &params,
                vec![
                    Bind::Texture {
                        input: 0,
                        offset: off_x,
                        width: u32_of(self.w * self.cin / 4),
                        height: u32_of(height),
                    },
                    Bind::Texture {
                        input: 1,
                        offset: 0,
                        width: u32_of(self.cout / 4),
                        height: u32_of(self.k * self.k * self.cin),
                    },
                    Bind::Input(if self.bias { 2 } else { 0 }),
                    Bind::Output,
                ],
                grid_1d(groups),
            )];
        }
        let groups = match tuning {
            Tuning::Lavapipe => cpu_groups(npix, self.cout),
            Tuning::Gpu => npix.div_ceil(GPU_TILE) * self.cout.div_ceil(GPU_TILE),
        };
        vec![Launch::new(
            conv_kernel(&CONV2D, tuning, self.w_dtype, self.cout),
            &params,
            vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(if self.bias { 2 } else { 0 }),
                Bind::Output,
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(1),
            ],
            grid_1d(groups),
        )]
    }
}

impl Op for Conv2d {
    fn kind(&self) -> &'static str {
        "conv2d"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        self.total_flops()
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        self.input_window(input, out)
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        self.chunk_launches(ctx)
    }
    fn tunable(&self, ctx: &LaunchCtx) -> Option<Tunable> {
        if self.variant.is_some() || !self.texture_path(ctx, self.h) {
            return None;
        }
        Some(Tunable {
            key: self.tune_key(),
            candidates: CONV2D_TEXTURE_VARIANTS.iter().map(|v| v.0).collect(),
        })
    }
    fn with_variant(&self, name: &str) -> Option<Arc<dyn Op>> {
        let v = CONV2D_TEXTURE_VARIANTS.iter().find(|v| v.0 == name)?;
        Some(Arc::new(Conv2d {
            variant: Some(v.0),
            ..self.clone()
        }))
    }
    fn tuning_proxy(&self, inputs: &[TensorMeta], output: &TensorMeta) -> Option<TuningProxy> {
        // A band of whole output rows holding at least TUNING_PIXELS pixels, from the input rows
        // it reads: the same work per pixel, the width and channels (which set how the tiles fit)
        // unchanged.
        let (ho, wo) = (self.ho(), self.wo());
        let rows = TUNING_PIXELS.div_ceil(wo);
        if 2 * rows >= ho || inputs[0].shape.len() != 3 {
            return None;
        }
        let h = (rows - 1) * self.stride + self.k - 2 * self.pad;
        if h == 0 || h > self.h {
            return None;
        }
        let op = Conv2d { h, ..self.clone() };
        let mut shapes: Vec<Vec<usize>> = inputs.iter().map(|m| m.shape.clone()).collect();
        shapes[0] = vec![h, self.w, self.cin];
        let out = if output.shape.len() == 3 {
            vec![op.ho(), wo, self.cout]
        } else {
            vec![op.ho() * wo, self.cout]
        };
        Some(TuningProxy {
            op: Arc::new(op),
            inputs: shapes,
            output: out,
        })
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let bias = self.bias.then(|| &inputs[2].data[..]);
        let data = conv2d_ref(
            &inputs[0].data,
            [self.h, self.w, self.cin],
            &inputs[1].data,
            self.cout,
            [self.k, self.stride, self.pad],
            bias,
        );
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

/// Whether an `[H, W, Cin]` map can be copied into the texture the conv2d texture kernels read
/// (texel (ix·Cin/4 + c, iy)): whole texels per pixel and rows of whole 256 bytes.
fn map_texture_ok(w: usize, cin: usize) -> bool {
    cin.is_multiple_of(4) && (w * cin).is_multiple_of(64)
}

/// CPU reference of conv2d from its definition, f64 accumulation:
/// `out[oy, ox, co] = b[co] + Σ_{ky, kx, ci} x[oy·s − p + ky, ox·s − p + kx, ci] · W[ky, kx, ci, co]`
/// with zero padding; `x` is `[H, W, Cin]`, `w` the GPU layout `[k·k·Cin, Cout]`.
pub fn conv2d_ref(
    x: &[f32],
    [h, w, cin]: [usize; 3],
    wt: &[f32],
    cout: usize,
    [k, s, p]: [usize; 3],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let ho = (h + 2 * p - k) / s + 1;
    let wo = (w + 2 * p - k) / s + 1;
    let mut out = vec![0f32; ho * wo * cout];
    let mut acc = vec![0f64; cout];
    for oy in 0..ho {
        for ox in 0..wo {
            match bias {
                Some(b) => acc.iter_mut().zip(b).for_each(|(a, &b)| *a = b as f64),
                None => acc.iter_mut().for_each(|a| *a = 0.0),
            }
            for ky in 0..k {
                let iy = (oy * s + ky) as isize - p as isize;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for kx in 0..k {
                    let ix = (ox * s + kx) as isize - p as isize;
                    if ix < 0 || ix >= w as isize {
                        continue;
                    }
                    for ci in 0..cin {
                        let xv = x[(iy as usize * w + ix as usize) * cin + ci] as f64;
                        let row = &wt[((ky * k + kx) * cin + ci) * cout..][..cout];
                        for (a, &wv) in acc.iter_mut().zip(row) {
                            *a += xv * wv as f64;
                        }
                    }
                }
            }
            let o = &mut out[(oy * wo + ox) * cout..][..cout];
            for (o, &a) in o.iter_mut().zip(&acc) {
                *o = a as f32;
            }
        }
    }
    out
}

/// Transposed convolution with kernel = stride = `k`, no padding: `[H, W, Cin] → [k·H, k·W, Cout]`.
#[derive(Debug, Clone)]
pub struct ConvTranspose2d {
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel size = stride.
    pub k: usize,
    /// Weight storage type.
    pub w_dtype: DType,
    /// With a bias input.
    pub bias: bool,
    /// Forced tuning; `None` = the device's.
    pub tuning: Option<Tuning>,
}

impl Op for ConvTranspose2d {
    fn kind(&self) -> &'static str {
        "conv_transpose2d"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        2 * (self.h * self.w * self.k * self.k * self.cin * self.cout) as u64
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        if input == 0 {
            InputRows::Rows(out.start / self.k..(out.end - 1) / self.k + 1)
        } else {
            InputRows::Whole
        }
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        let (in_row0, off_x) = ctx.chunk.inputs[0];
        let rows = ctx.chunk.out_rows;
        let ny = rows.div_ceil(self.k);
        let params = ConvTransposeParams {
            h: u32_of(self.h),
            w: u32_of(self.w),
            cin: u32_of(self.cin),
            cout: u32_of(self.cout),
            k: u32_of(self.k),
            out_row0: u32_of(ctx.chunk.out_row0),
            out_rows: u32_of(rows),
            in_row0: u32_of(in_row0),
            off_x,
            off_o: ctx.chunk.out_off,
            flags: self.bias as u32,
            ny: u32_of(ny),
        };
        let phases = self.k * self.k;
        let groups = match tuning {
            Tuning::Lavapipe => cpu_groups(ny * self.w, self.cout) * phases,
            Tuning::Gpu => (ny * self.w).div_ceil(GPU_TILE) * phases * self.cout.div_ceil(GPU_TILE),
        };
        vec![Launch::new(
            conv_kernel(&CONV_TRANSPOSE2D, tuning, self.w_dtype, self.cout),
            &params,
            vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(if self.bias { 2 } else { 0 }),
                Bind::Output,
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(1),
            ],
            grid_1d(groups),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let bias = self.bias.then(|| &inputs[2].data[..]);
        let data = conv_transpose2d_ref(
            &inputs[0].data,
            [self.h, self.w, self.cin],
            &inputs[1].data,
            self.cout,
            self.k,
            bias,
        );
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

/// CPU reference of the kernel = stride transposed conv, f64:
/// `out[k·y + i, k·x + j, co] = b[co] + Σ_ci x[y, x, ci] · W[i, j, ci, co]`, `w` in the GPU layout.
pub fn conv_transpose2d_ref(
    x: &[f32],
    [h, w, cin]: [usize; 3],
    wt: &[f32],
    cout: usize,
    k: usize,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let (ho, wo) = (k * h, k * w);
    let mut out = vec![0f32; ho * wo * cout];
    let mut acc = vec![0f64; cout];
    for y in 0..h {
        for xx in 0..w {
            let xs = &x[(y * w + xx) * cin..][..cin];
            for i in 0..k {
                for j in 0..k {
                    match bias {
                        Some(b) => acc.iter_mut().zip(b).for_each(|(a, &b)| *a = b as f64),
                        None => acc.iter_mut().for_each(|a| *a = 0.0),
                    }
                    for (ci, &xv) in xs.iter().enumerate() {
                        let row = &wt[((i * k + j) * cin + ci) * cout..][..cout];
                        for (a, &wv) in acc.iter_mut().zip(row) {
                            *a += xv as f64 * wv as f64;
                        }
                    }
                    let (oy, ox) = (k * y + i, k * xx + j);
                    let o = &mut out[(oy * wo + ox) * cout..][..cout];
                    for (o, &a) in o.iter_mut().zip(&acc) {
                        *o = a as f32;
                    }
                }
            }
        }
    }
    out
}

/// Checks a conv weight / bias pair against the input channels; returns `Cout`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check_weight(
    g: &Graph,
    op: &'static str,
    name: &str,
    w: TensorId,
    bias: Option<TensorId>,
    taps: usize,
    cin: usize,
    x_shape: &[usize],
) -> Result<usize> {
    let err = |m: String| Error::shape(op, name, m);
    let wm = g.meta(w);
    if wm.shape.len() != 2 || wm.shape[0] != taps * cin {
        return Err(err(format!(
            "weight must be [k·k·Cin, Cout] = [{}, Cout] for input {:?} (k·k = {taps}), got {:?}",
            taps * cin,
            x_shape,
            wm.shape
        )));
    }
    let cout = wm.shape[1];
    if let Some(b) = bias {
        if g.shape(b) != [cout] || g.meta(b).dtype != DType::F32 {
            return Err(err(format!(
                "bias must be f32 [{cout}] for weight {:?}, got {} {:?}",
                wm.shape,
                g.meta(b).dtype.name(),
                g.shape(b)
            )));
        }
    }
    Ok(cout)
}

fn check_map(g: &Graph, op: &'static str, name: &str, x: TensorId, what: &str) -> Result<()> {
    let m = g.meta(x);
    if m.shape.len() != 3 || m.dtype != DType::F32 {
        return Err(Error::shape(
            op,
            name,
            format!(
                "{what} must be an f32 channels-last map [H, W, C], got {} {:?}",
                m.dtype.name(),
                m.shape
            ),
        ));
    }
    Ok(())
}

impl Graph {
    /// `conv2d(x[H, W, Cin], w[k·k·Cin, Cout]) (+ bias[Cout]) → [Ho, Wo, Cout]`, zero padding,
    /// `Ho = (H + 2p − k)/s + 1`. The weight (see [`conv_weight_from_torch`]) may be f16. A 1×1,
    /// stride-1, unpadded conv runs as a matmul.
    pub fn conv2d(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        params: Conv2dParams,
    ) -> Result<TensorId> {
        self.metas(&[x, w])?;
        if let Some(b) = bias {
            self.metas(&[b])?;
        }
        let err = |m: String| Error::shape("conv2d", name, m);
        check_map(self, "conv2d", name, x, "the input")?;
        let xs = self.shape(x).to_vec();
        let (h, wd, cin) = (xs[0], xs[1], xs[2]);
        let Conv2dParams {
            kernel: k,
            stride: s,
            padding: p,
            tuning,
            variant,
        } = params;
        if let Some(v) = variant {
            let wm = self.meta(w).clone();
            if !CONV2D_TEXTURE_VARIANTS.iter().any(|t| t.0 == v) {
                return Err(err(format!("no texture variant `{v}`")));
            }
            if !map_texture_ok(wd, cin)
                || !super::matmul::weight_texture_ok(&wm.shape, wm.dtype, Tuning::Lavapipe, true, u32::MAX)
            {
                return Err(err(format!(
                    "texture variant `{v}` forced, but Cin {cin} / weight {:?} {} do not take the texture path",
                    wm.shape,
                    wm.dtype.name()
                )));
            }
        }
        if k == 0 || s == 0 {
            return Err(err(format!("kernel {k} and stride {s} must be at least 1")));
        }
        let cout = check_weight(self, "conv2d", name, w, bias, k * k, cin, &xs)?;
        if h + 2 * p < k || wd + 2 * p < k {
            return Err(err(format!(
                "input {xs:?} with padding {p} is smaller than the {k}×{k} kernel"
            )));
        }
        if k == 1 && s == 1 && p == 0 {
            return self.matmul_ext(name, x, w, bias, None, Epilogue::default(), tuning);
        }
        let op = Conv2d {
            h,
            w: wd,
            cin,
            cout,
            k,
            stride: s,
            pad: p,
            w_dtype: self.meta(w).dtype,
            bias: bias.is_some(),
            tuning,
            pix_per_row: 0,
            variant,
        };
        let (ho, wo) = (op.ho(), op.wo());
        let op = Conv2d { pix_per_row: wo, ..op };
        let mut inputs = vec![x, w];
        inputs.extend(bias);
        self.add_node(name, Arc::new(op), &inputs, &[ho, wo, cout])
    }

    /// Transposed conv with kernel = stride = `kernel`, no padding:
    /// `x[H, W, Cin] → [k·H, k·W, Cout]`, `out[k·y+i, k·x+j, co] = b[co] + Σ_ci x[y,x,ci]·W[i,j,ci,co]`.
    /// The weight is `[k·k·Cin, Cout]` (see [`conv_transpose_weight_from_torch`]), f32 or f16.
    pub fn conv_transpose2d(
        &mut self,
        name: &str,
        x: TensorId,
        w: TensorId,
        bias: Option<TensorId>,
        kernel: usize,
        tuning: Option<Tuning>,
    ) -> Result<TensorId> {
        self.metas(&[x, w])?;
        if let Some(b) = bias {
            self.metas(&[b])?;
        }
        check_map(self, "conv_transpose2d", name, x, "the input")?;
        let xs = self.shape(x).to_vec();
        let k = kernel;
        if k == 0 {
            return Err(Error::shape(
                "conv_transpose2d",
                name,
                format!("kernel must be at least 1 (input {xs:?})"),
            ));
        }
        let cout = check_weight(self, "conv_transpose2d", name, w, bias, k * k, xs[2], &xs)?;
        let op = ConvTranspose2d {
            h: xs[0],
            w: xs[1],
            cin: xs[2],
            cout,
            k,
            w_dtype: self.meta(w).dtype,
            bias: bias.is_some(),
            tuning,
        };
        let mut inputs = vec![x, w];
        inputs.extend(bias);
        self.add_node(name, Arc::new(op), &inputs, &[k * xs[0], k * xs[1], cout])
    }
}

/// Op cases: odd sizes, k ∈ {1, 3, 5, 16}, strides 1–3 and 16, with/without bias, f32/f16
/// weights, both tunings; the DPT head's shapes in the perf table.
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::{rand_input, Tol, TUNINGS};
    let mut v = Vec::new();
    #[allow(clippy::too_many_arguments)]
    let conv = |v: &mut Vec<OpCase>,
                [h, w, cin, cout]: [usize; 4],
                [k, s, p]: [usize; 3],
                bias: bool,
                dt: DType,
                kernel: CaseKernel| {
        let name = format!(
            "conv2d/{}/{}/{h}x{w}x{cin}->{cout}/k{k}s{s}p{p}{}",
            kernel.label(),
            dt.name(),
            if bias { "+bias" } else { "" }
        );
        let tol = if dt == DType::F16 { Tol::F16 } else { Tol::F32 };
        v.push(OpCase::new("conv2d", name, tol, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &[h, w, cin], -1.0, 1.0)?;
            let sc = 1.0 / ((k * k * cin) as f32).sqrt();
            let wt = conv_weight_from_torch(&rng.tensor(&[cout, cin, k, k], -sc, sc))?;
            let wt = g.weight("w", &wt, dt)?;
            let b = if bias {
                Some(g.weight("b", &rng.tensor(&[cout], -0.5, 0.5), DType::F32)?)
            } else {
                None
            };
            let params = Conv2dParams::new(k, s, p);
            let params = match kernel {
                CaseKernel::Device => params,
                CaseKernel::Tuning(t) => params.with_tuning(Some(t)),
                CaseKernel::Texture(variant) => params.with_texture_variant(variant),
            };
            let y = g.conv2d("conv", x, wt, b, params)?;
            Ok((ins, y))
        }));
    };
    let convt = |v: &mut Vec<OpCase>,
                 [h, w, cin, cout]: [usize; 4],
                 k: usize,
                 bias: bool,
                 dt: DType,
                 tuning: Option<Tuning>| {
        let name = format!(
            "conv_transpose2d/{}/{}/{h}x{w}x{cin}->{cout}/k{k}{}",
            tuning.map_or("device", |t| t.name()),
            dt.name(),
            if bias { "+bias" } else { "" }
        );
        let tol = if dt == DType::F16 { Tol::F16 } else { Tol::F32 };
        v.push(OpCase::new("conv2d", name, tol, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &[h, w, cin], -1.0, 1.0)?;
            let sc = 1.0 / (cin as f32).sqrt();
            let wt = conv_transpose_weight_from_torch(&rng.tensor(&[cin, cout, k, k], -sc, sc))?;
            let wt = g.weight("w", &wt, dt)?;
            let b = if bias {
                Some(g.weight("b", &rng.tensor(&[cout], -0.5, 0.5), DType::F32)?)
            } else {
                None
            };
            let y = g.conv_transpose2d("convt", x, wt, b, k, tuning)?;
            Ok((ins, y))
        }));
    };
    match mode {
        Mode::Test => {
            // ([H, W, Cin, Cout], [k, s, p], bias)
            let shapes: [([usize; 4], [usize; 3], bool); 11] = [
                ([1, 1, 1, 1], [1, 1, 0], true),       // → matmul
                ([5, 7, 6, 9], [1, 1, 0], false),      // → matmul
                ([7, 9, 5, 6], [3, 1, 1], true),       // odd everything
                ([11, 13, 12, 130], [3, 1, 1], false), // ragged second band
                ([9, 16, 16, 128], [3, 2, 1], true),   // the s2 downsampler shape class
                ([5, 7, 3, 10], [1, 2, 0], true),      // 1×1 strided (conv kernel)
                ([6, 5, 4, 7], [1, 1, 1], true),       // 1×1 padded: a bias-only border
                ([32, 48, 3, 20], [16, 16, 0], true),  // patch-embed-like
                ([3, 4, 2, 5], [5, 1, 2], true),       // kernel larger than the map
                ([1, 1, 4, 8], [3, 1, 1], false),      // a single pixel
                ([10, 11, 8, 16], [3, 3, 0], true),    // stride 3, no padding
            ];
            for (i, &(hwc, ksp, bias)) in shapes.iter().enumerate() {
                for t in TUNINGS {
                    let dt = if i % 2 == 0 { DType::F32 } else { DType::F16 };
                    conv(&mut v, hwc, ksp, bias, dt, CaseKernel::Tuning(t));
                }
            }
            conv(
                &mut v,
                [7, 9, 5, 6],
                [3, 1, 1],
                true,
                DType::F16,
                CaseKernel::Tuning(Tuning::Lavapipe),
            );
            // Cout % 256 == 0: the CPU tuning's wide (256-channel band) kernels, interior and
            // border blocks, one and two bands.
            conv(
                &mut v,
                [6, 19, 8, 256],
                [3, 1, 1],
                true,
                DType::F32,
                CaseKernel::Tuning(Tuning::Lavapipe),
            );
            conv(
                &mut v,
                [7, 9, 5, 512],
                [3, 2, 1],
                false,
                DType::F16,
                CaseKernel::Tuning(Tuning::Lavapipe),
            );
            // The texture path (W·Cin % 64 == 0, Cin % 4 == 0, Cout % 4 == 0): every variant,
            // borders, strides, ragged pixel blocks and channel bands, both weight types, Cin not
            // a multiple of 64 (96 as the DPT's layer1_rn, and 12).
            let tex: [([usize; 4], [usize; 3], bool, DType); 5] = [
                ([7, 9, 64, 64], [3, 1, 1], true, DType::F32),
                ([9, 10, 128, 128], [3, 2, 1], false, DType::F16),
                ([5, 6, 64, 192], [3, 1, 0], true, DType::F32),
                ([6, 8, 96, 64], [3, 1, 1], true, DType::F32),
                ([5, 16, 12, 64], [3, 2, 1], false, DType::F32),
            ];
            for &(name, ..) in CONV2D_TEXTURE_VARIANTS {
                for &(hwc, ksp, bias, dt) in &tex {
                    conv(&mut v, hwc, ksp, bias, dt, CaseKernel::Texture(name));
                }
            }
            let tshapes: [([usize; 4], usize, bool); 5] = [
                ([1, 1, 1, 1], 2, true),
                ([5, 7, 6, 9], 2, true),
                ([3, 4, 13, 130], 4, false),
                ([4, 9, 16, 96], 4, true),
                ([2, 3, 20, 33], 3, true),
            ];
            for (i, &(hwc, k, bias)) in tshapes.iter().enumerate() {
                for t in TUNINGS {
                    let dt = if i % 2 == 0 { DType::F32 } else { DType::F16 };
                    convt(&mut v, hwc, k, bias, dt, Some(t));
                }
            }
            convt(&mut v, [3, 5, 6, 256], 2, true, DType::F32, Some(Tuning::Lavapipe));
            convt(&mut v, [2, 3, 5, 512], 4, false, DType::F16, Some(Tuning::Lavapipe));
        }
        Mode::Perf => {
            // refinenet RCU conv, layer1_rn (96 → 256, no bias), head.2 (full resolution),
            // act_postprocess.3.1, act_postprocess.0.1.
            for dt in [DType::F32, DType::F16] {
                conv(&mut v, [72, 128, 256, 256], [3, 1, 1], true, dt, CaseKernel::Device);
            }
            conv(
                &mut v,
                [72, 128, 96, 256],
                [3, 1, 1],
                false,
                DType::F32,
                CaseKernel::Device,
            );
            conv(
                &mut v,
                [288, 512, 128, 128],
                [3, 1, 1],
                true,
                DType::F32,
                CaseKernel::Device,
            );
            conv(
                &mut v,
                [18, 32, 768, 768],
                [3, 2, 1],
                true,
                DType::F32,
                CaseKernel::Device,
            );
            convt(&mut v, [18, 32, 96, 96], 4, true, DType::F32, None);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use huprior3r_core::Rng;

    /// conv2d straight from PyTorch's NCHW / OIHW definitions, to check the layout conversion.
    fn torch_conv2d(x: &[f32], [cin, h, w]: [usize; 3], wt: &[f32], cout: usize, [k, s, p]: [usize; 3]) -> Vec<f64> {
        let ho = (h + 2 * p - k) / s + 1;
        let wo = (w + 2 * p - k) / s + 1;
        let mut out = vec![0f64; cout * ho * wo];
        for co in 0..cout {
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut a = 0f64;
                    for ci in 0..cin {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * s + ky) as isize - p as isize;
                                let ix = (ox * s + kx) as isize - p as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    a += x[(ci * h + iy as usize) * w + ix as usize] as f64
                                        * wt[((co * cin + ci) * k + ky) * k + kx] as f64;
                                }
                            }
                        }
                    }
                    out[(co * ho + oy) * wo + ox] = a;
                }
            }
        }
        out
    }

    fn nchw_to_hwc(x: &[f32], c: usize, hw: usize) -> Vec<f32> {
        let mut o = vec![0f32; x.len()];
        for ch in 0..c {
            for i in 0..hw {
                o[i * c + ch] = x[ch * hw + i];
            }
        }
        o
    }

    #[test]
    fn conv_weight_conversion_matches_torch_definition() {
        let mut rng = Rng::new(7);
        let (cin, h, w, cout, k, s, p) = (3, 7, 6, 5, 3, 2, 1);
        let x = rng.vec(cin * h * w, -1.0, 1.0);
        let wt = rng.tensor(&[cout, cin, k, k], -1.0, 1.0);
        let want = torch_conv2d(&x, [cin, h, w], &wt.data, cout, [k, s, p]);
        let gw = conv_weight_from_torch(&wt).unwrap();
        assert_eq!(gw.shape, vec![k * k * cin, cout]);
        let got = conv2d_ref(
            &nchw_to_hwc(&x, cin, h * w),
            [h, w, cin],
            &gw.data,
            cout,
            [k, s, p],
            None,
        );
        let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        let want = nchw_to_hwc(&want.iter().map(|&v| v as f32).collect::<Vec<_>>(), cout, ho * wo);
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn conv_transpose_weight_conversion_matches_torch_definition() {
        let mut rng = Rng::new(8);
        let (cin, h, w, cout, k) = (4, 3, 5, 6, 2);
        let x = rng.vec(cin * h * w, -1.0, 1.0);
        let wt = rng.tensor(&[cin, cout, k, k], -1.0, 1.0);
        // PyTorch: out[co, k·y+i, k·x+j] = Σ_ci x[ci, y, x] · W[ci, co, i, j].
        let (ho, wo) = (k * h, k * w);
        let mut want = vec![0f32; cout * ho * wo];
        for co in 0..cout {
            for y in 0..h {
                for xx in 0..w {
                    for i in 0..k {
                        for j in 0..k {
                            let mut a = 0f64;
                            for ci in 0..cin {
                                a += x[(ci * h + y) * w + xx] as f64
                                    * wt.data[((ci * cout + co) * k + i) * k + j] as f64;
                            }
                            want[(co * ho + k * y + i) * wo + k * xx + j] = a as f32;
                        }
                    }
                }
            }
        }
        let gw = conv_transpose_weight_from_torch(&wt).unwrap();
        let got = conv_transpose2d_ref(&nchw_to_hwc(&x, cin, h * w), [h, w, cin], &gw.data, cout, k, None);
        let want = nchw_to_hwc(&want, cout, ho * wo);
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let mut g = Graph::new();
        let x = g.input("x", &[4, 4, 3]).unwrap();
        let w = g.weight("w", &HostTensor::zeros(&[9 * 2, 5]), DType::F32).unwrap();
        let e = g
            .conv2d("c", x, w, None, Conv2dParams::new(3, 1, 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("[4, 4, 3]") && e.contains("[18, 5]"), "{e}");
        let w = g.weight("w2", &HostTensor::zeros(&[25 * 3, 5]), DType::F32).unwrap();
        let e = g
            .conv2d("c", x, w, None, Conv2dParams::new(5, 1, 0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("smaller"), "{e}");
        assert!(conv_weight_from_torch(&HostTensor::zeros(&[2, 3, 4])).is_err());
    }
}
