//! Resampling of channels-last maps `[H, W, C] → [Ho, Wo, C]` with PyTorch `F.interpolate`
//! semantics, no antialias (docs/model.md §7.2, docs/model.md §13). Shader: `shaders/resize.wgsl`.
//!
//! - Bilinear, `align_corners` true (the DPT head's ×2 upsamples) or false (the refinement's
//!   paste-back resize). `align_corners = false` uses `src = (dst + 0.5)·in/out − 0.5` clamped at 0
//!   below, `i1 = min(i0 + 1, in − 1)`; `align_corners = true` uses `src = dst·(in − 1)/(out − 1)`
//!   (`out = 1` → `src = 0`). Sizes are given, so the scale is `in/out` (PyTorch with
//!   `scale_factor = 2` uses 1/2, the same value for the ×2 helper).
//! - Bicubic, `align_corners = false`: `src = (dst + 0.5)·in/out − 0.5` *not* clamped, taps
//!   `floor(src) − 1 ..= floor(src) + 2` clamped to the border, Keys cubic convolution weights with
//!   `A = −0.75` (PyTorch's `upsample_bicubic2d`), upsampling or downsampling.
//!
//! The op is split by output rows; a chunk of output rows reads the window of input rows its taps
//! touch ([`Resize::input_window`]).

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
    /// `Params` of `shaders/resize.wgsl`.
    pub struct ResizeParams {
        /// `h`.
        pub h: u32,
        /// `w`.
        pub w: u32,
        /// `c`.
        pub c: u32,
        /// `ho`.
        pub ho: u32,
        /// `wo`.
        pub wo: u32,
        /// Output rows of this launch.
        pub rows: u32,
        /// Global index of its first output row.
        pub out_row0: u32,
        /// Global index of the first input row of the bound window.
        pub in_row0: u32,
        /// `off_in`.
        pub off_in: u32,
        /// `off_out`.
        pub off_out: u32,
        /// Align_corners.
        pub align: u32,
        /// Padding to 16 bytes.
        pub _pad: u32,
    }
}

/// `shaders/resize.wgsl` on top of `resize_common.wgsl`: storage buffers, every interpolation.
pub static RESIZE: KernelFamily = KernelFamily {
    name: "resize",
    source: crate::wgsl_source!("common", "resize_common", "resize"),
    entries: &[EntryPoint::new(
        "resize",
        ResizeParams::LAYOUT,
        &[Binding::PARAMS, Binding::read(1), Binding::read_write(2)],
        [64, 1, 1],
    )],
    constants: &[WgslConst { name: "WG", value: 64 }],
};

/// `shaders/resize_texture.wgsl` on top of `resize_common.wgsl`: bilinear on lavapipe with the
/// input map read through a texture (same bits as `resize`).
pub static RESIZE_TEXTURE: KernelFamily = KernelFamily {
    name: "resize_texture",
    source: crate::wgsl_source!("common", "resize_common", "resize_texture"),
    entries: &[EntryPoint::new(
        "resize_bilinear_texture",
        ResizeParams::LAYOUT,
        &[Binding::PARAMS, Binding::texture(1), Binding::read_write(2)],
        [8, 1, 1],
    )],
    constants: &[WgslConst {
        name: "TEX_PX",
        value: 8,
    }],
};

/// Output pixels per `resize_bilinear_texture` workgroup.
const TEX_PX: usize = RESIZE_TEXTURE.constant("TEX_PX") as usize;

/// Interpolation kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interp {
    /// Bilinear (`align_corners` as PyTorch's).
    Bilinear {
        /// Corner pixels' centres align (PyTorch `align_corners=True`).
        align_corners: bool,
    },
    /// PyTorch bicubic, `A = −0.75`, `align_corners = false`.
    Bicubic,
}

/// Resize of a channels-last map `[h, w, c]` to `[ho, wo, c]`.
#[derive(Debug, Clone)]
pub struct Resize {
    /// Interpolation.
    pub interp: Interp,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Channels.
    pub c: usize,
    /// Output height.
    pub ho: usize,
    /// Output width.
    pub wo: usize,
    /// `false` keeps the storage kernel where `resize_bilinear_texture` would apply (tests of
    /// both lavapipe kernels).
    pub allow_texture: bool,
}

/// Threads per workgroup.
const WG: usize = RESIZE.constant("WG") as usize;

/// Cubic convolution constant of PyTorch's bicubic.
pub const CUBIC_A: f64 = -0.75;

fn kernel(bicubic: bool, ch_lanes: u32) -> Kernel {
    Kernel::new(&RESIZE, "resize")
        .with("BICUBIC", bicubic as u32)
        .with("CH_LANES", ch_lanes)
}

fn ch_lanes(c: usize) -> u32 {
    if c >= 8 {
        8
    } else {
        1
    }
}

/// Every pipeline variant (bilinear/bicubic × channel lanes).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    for bicubic in [false, true] {
        for lanes in [1, 8] {
            v.push(kernel(bicubic, lanes));
        }
    }
    v.push(Kernel::new(&RESIZE_TEXTURE, "resize_bilinear_texture"));
    v
}

/// `floor(src)` of output index `dst` along an axis of `n_in → n_out` samples, in exact integer
/// arithmetic (used to size the input windows of chunks; see the shader's header).
pub fn src_floor(dst: usize, n_in: usize, n_out: usize, align_corners: bool) -> i64 {
    let (num, den) = if align_corners {
        if n_out <= 1 {
            return 0;
        }
        ((dst * (n_in - 1)) as i64, (n_out - 1) as i64)
    } else {
        (((2 * dst + 1) * n_in) as i64 - n_out as i64, 2 * n_out as i64)
    };
    num.div_euclid(den)
}

/// Source coordinate in f64 (the reference's form of the formulas in the module docs).
pub fn src_coord(dst: usize, n_in: usize, n_out: usize, align_corners: bool) -> f64 {
    if align_corners {
        if n_out <= 1 {
            0.0
        } else {
            dst as f64 * (n_in as f64 - 1.0) / (n_out as f64 - 1.0)
        }
    } else {
        (dst as f64 + 0.5) * (n_in as f64 / n_out as f64) - 0.5
    }
}

/// Bilinear taps of one output index: `[(index, weight); 2]` (PyTorch `upsample_bilinear2d`).
pub fn bilinear_taps(dst: usize, n_in: usize, n_out: usize, align_corners: bool) -> [(usize, f64); 2] {
    let src = src_coord(dst, n_in, n_out, align_corners).max(0.0);
    let i0 = (src.floor() as usize).min(n_in - 1);
    let i1 = (i0 + 1).min(n_in - 1);
    let t = src - i0 as f64;
    [(i0, 1.0 - t), (i1, t)]
}

/// Keys cubic convolution weights for fraction `t` (taps at floor − 1 .. floor + 2).
pub fn cubic_weights(t: f64) -> [f64; 4] {
    let a = CUBIC_A;
    // |s| ≤ 1 and 1 < |s| < 2 pieces of the kernel.
    let near = |s: f64| ((a + 2.0) * s - (a + 3.0)) * s * s + 1.0;
    let far = |s: f64| ((a * s - 5.0 * a) * s + 8.0 * a) * s - 4.0 * a;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// Bicubic taps of one output index: `[(clamped index, weight); 4]` (PyTorch
/// `upsample_bicubic2d`, `align_corners = false`).
pub fn bicubic_taps(dst: usize, n_in: usize, n_out: usize) -> [(usize, f64); 4] {
    let src = src_coord(dst, n_in, n_out, false);
    let f = src.floor();
    let w = cubic_weights(src - f);
    let mut taps = [(0usize, 0.0f64); 4];
    for (k, tap) in taps.iter_mut().enumerate() {
        let i = (f as i64 - 1 + k as i64).clamp(0, n_in as i64 - 1) as usize;
        *tap = (i, w[k]);
    }
    taps
}

/// CPU reference: separable taps, f64 accumulation. `x` is `[h, w, c]`.
pub fn resize_ref(x: &[f32], (h, w, c): (usize, usize, usize), (ho, wo): (usize, usize), interp: Interp) -> Vec<f32> {
    let taps = |d: usize, n_in: usize, n_out: usize| -> Vec<(usize, f64)> {
        match interp {
            Interp::Bilinear { align_corners } => bilinear_taps(d, n_in, n_out, align_corners).to_vec(),
            Interp::Bicubic => bicubic_taps(d, n_in, n_out).to_vec(),
        }
    };
    let mut out = vec![0f32; ho * wo * c];
    for oy in 0..ho {
        let ty = taps(oy, h, ho);
        for ox in 0..wo {
            let tx = taps(ox, w, wo);
            for ch in 0..c {
                let mut acc = 0f64;
                for &(iy, wy) in &ty {
                    for &(ix, wx) in &tx {
                        acc += wy * wx * x[(iy * w + ix) * c + ch] as f64;
                    }
                }
                out[(oy * wo + ox) * c + ch] = acc as f32;
            }
        }
    }
    out
}

impl Resize {
    /// Whether a launch reading `rows` input rows takes `resize_bilinear_texture`: bilinear on
    /// lavapipe, whole texels per pixel (C % 4 == 0) and 256-byte texel rows (W·C % 64 == 0) for
    /// the copy of the map, within the texture limit.
    fn texture_path(&self, ctx: &LaunchCtx, rows: usize) -> bool {
        let max = ctx.max_texture_dim as usize;
        self.allow_texture
            && matches!(self.interp, Interp::Bilinear { .. })
            && ctx.tuning == Tuning::Lavapipe
            && self.c.is_multiple_of(4)
            && (self.w * self.c).is_multiple_of(64)
            && self.w * self.c / 4 <= max
            && rows <= max
    }

    /// The input rows that output rows `out` read (taps are monotone in the output index).
    pub fn input_window(&self, out: Range<usize>) -> Range<usize> {
        let last = self.h as i64 - 1;
        let (lo, hi) = match self.interp {
            Interp::Bilinear { align_corners } => (
                src_floor(out.start, self.h, self.ho, align_corners).clamp(0, last),
                (src_floor(out.end - 1, self.h, self.ho, align_corners) + 1).clamp(0, last),
            ),
            Interp::Bicubic => (
                (src_floor(out.start, self.h, self.ho, false) - 1).clamp(0, last),
                (src_floor(out.end - 1, self.h, self.ho, false) + 2).clamp(0, last),
            ),
        };
        lo as usize..hi as usize + 1
    }
}

impl Op for Resize {
    fn kind(&self) -> &'static str {
        match self.interp {
            Interp::Bilinear { .. } => "resize_bilinear",
            Interp::Bicubic => "resize_bicubic",
        }
    }
    fn flops(&self, _: &[TensorMeta], out: &TensorMeta) -> u64 {
        let per = match self.interp {
            Interp::Bilinear { .. } => 6,
            Interp::Bicubic => 40,
        };
        per * out.numel() as u64
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, _input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        InputRows::Rows(self.input_window(out))
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let c = &ctx.chunk;
        let lanes = ch_lanes(self.c);
        let (bicubic, align) = match self.interp {
            Interp::Bilinear { align_corners } => (false, align_corners),
            Interp::Bicubic => (true, false),
        };
        let params = ResizeParams {
            h: u32_of(self.h),
            w: u32_of(self.w),
            c: u32_of(self.c),
            ho: u32_of(self.ho),
            wo: u32_of(self.wo),
            rows: u32_of(c.out_rows),
            out_row0: u32_of(c.out_row0),
            in_row0: u32_of(c.inputs[0].0),
            off_in: c.inputs[0].1,
            off_out: c.out_off,
            align: align as u32,
            _pad: 0,
        };
        let window = self.input_window(c.out_row0..c.out_row0 + c.out_rows);
        if self.texture_path(ctx, window.len()) {
            return vec![Launch::new(
                Kernel::new(&RESIZE_TEXTURE, "resize_bilinear_texture"),
                &params,
                vec![
                    Bind::Texture {
                        input: 0,
                        offset: params.off_in,
                        width: u32_of(self.w * self.c / 4),
                        height: u32_of(window.len()),
                    },
                    Bind::Output,
                ],
                grid_1d(c.out_rows * self.wo.div_ceil(TEX_PX)),
            )];
        }
        let px_per_wg = WG / lanes as usize;
        let groups = c.out_rows * self.wo.div_ceil(px_per_wg);
        vec![Launch::new(
            kernel(bicubic, lanes),
            &params,
            vec![Bind::Input(0), Bind::Output],
            grid_1d(groups),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        HostTensor {
            shape: output.shape.clone(),
            data: resize_ref(
                &inputs[0].data,
                (self.h, self.w, self.c),
                (self.ho, self.wo),
                self.interp,
            ),
        }
    }
}

impl Graph {
    /// Resizes a channels-last map `[H, W, C]` to `[ho, wo, C]` with `interp`.
    pub fn resize(&mut self, name: &str, x: TensorId, size: (usize, usize), interp: Interp) -> Result<TensorId> {
        self.resize_ext(name, x, size, interp, true)
    }

    /// [`Graph::resize`]; `allow_texture: false` keeps the storage kernel where the lavapipe
    /// texture kernel would apply.
    pub fn resize_ext(
        &mut self,
        name: &str,
        x: TensorId,
        (ho, wo): (usize, usize),
        interp: Interp,
        allow_texture: bool,
    ) -> Result<TensorId> {
        let op_name = match interp {
            Interp::Bilinear { .. } => "resize_bilinear",
            Interp::Bicubic => "resize_bicubic",
        };
        let m = self.metas(&[x])?.remove(0);
        if m.shape.len() != 3 || m.dtype != DType::F32 {
            return Err(Error::shape(
                op_name,
                name,
                format!(
                    "the input must be an f32 channels-last map [H, W, C], got {:?} ({})",
                    m.shape,
                    m.dtype.name()
                ),
            ));
        }
        if ho == 0 || wo == 0 {
            return Err(Error::shape(
                op_name,
                name,
                format!("output size ({ho}, {wo}) must be non-zero (input {:?})", m.shape),
            ));
        }
        let (h, w, c) = (m.shape[0], m.shape[1], m.shape[2]);
        // The kernel's integer source coordinates: (2·d + 1)·n_in must fit an i32.
        if (2 * ho + 1) * h > i32::MAX as usize || (2 * wo + 1) * w > i32::MAX as usize {
            return Err(Error::shape(
                op_name,
                name,
                format!("resize {:?} → ({ho}, {wo}) is too large", m.shape),
            ));
        }
        let op = Resize {
            interp,
            h,
            w,
            c,
            ho,
            wo,
            allow_texture,
        };
        self.add_node(name, Arc::new(op), &[x], &[ho, wo, c])
    }

    /// Bilinear resize of a map `[H, W, C]` to `[ho, wo, C]` (no antialias).
    pub fn resize_bilinear(
        &mut self,
        name: &str,
        x: TensorId,
        size: (usize, usize),
        align_corners: bool,
    ) -> Result<TensorId> {
        self.resize(name, x, size, Interp::Bilinear { align_corners })
    }

    /// Bilinear ×2 upsample `[H, W, C] → [2H, 2W, C]` (`F.interpolate(scale_factor=2)`).
    pub fn upsample2x_bilinear(&mut self, name: &str, x: TensorId, align_corners: bool) -> Result<TensorId> {
        let s = self.metas(&[x])?.remove(0).shape;
        if s.len() != 3 {
            return Err(Error::shape(
                "resize_bilinear",
                name,
                format!("the input must be a channels-last map [H, W, C], got {s:?}"),
            ));
        }
        self.resize_bilinear(name, x, (2 * s[0], 2 * s[1]), align_corners)
    }

    /// PyTorch bicubic resize (`A = −0.75`, `align_corners = false`, no antialias) of a map
    /// `[H, W, C]` to `[ho, wo, C]`.
    pub fn resize_bicubic(&mut self, name: &str, x: TensorId, size: (usize, usize)) -> Result<TensorId> {
        self.resize(name, x, size, Interp::Bicubic)
    }
}

/// Op cases: up- and downsampling, odd and size-1 axes, channel counts below and above the
/// lane-sharing threshold (8), both align modes; the perf table has the DPT head's ×2 upsample
/// (256 ch, 72×128) and the refinement's bicubic (3 ch, 288×512 → 576×1024).
pub fn cases(mode: super::cases::Mode) -> Vec<super::cases::OpCase> {
    use super::cases::{rand_input, Mode, OpCase, Tol};
    let mut v = Vec::new();
    let mut one = |inp: [usize; 3], out: (usize, usize), interp: Interp, texture: bool| {
        let tag = match interp {
            Interp::Bilinear { align_corners: true } => "bilinear_ac",
            Interp::Bilinear { align_corners: false } => "bilinear",
            Interp::Bicubic => "bicubic",
        };
        let name = format!(
            "resize/{tag}{}/{}x{}x{}->{}x{}",
            if texture { "" } else { "/storage" },
            inp[0],
            inp[1],
            inp[2],
            out.0,
            out.1
        );
        v.push(OpCase::new("resize", name, Tol::F32, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &inp, -2.0, 2.0)?;
            Ok((ins, g.resize_ext("rs", x, out, interp, texture)?))
        }));
    };
    // Shapes the lavapipe texture kernel takes (bilinear, C % 4, W·C % 64) run on the storage
    // kernel as well.
    let mut push = |inp: [usize; 3], out: (usize, usize), interp: Interp| {
        one(inp, out, interp, true);
        if matches!(interp, Interp::Bilinear { .. }) && inp[2] % 4 == 0 && (inp[1] * inp[2]) % 64 == 0 {
            one(inp, out, interp, false);
        }
    };
    let bl = |a| Interp::Bilinear { align_corners: a };
    match mode {
        Mode::Test => {
            for interp in [bl(true), bl(false), Interp::Bicubic] {
                push([3, 5, 1], (6, 10), interp);
                push([9, 16, 12], (18, 32), interp);
                push([7, 5, 3], (13, 11), interp);
                push([13, 11, 9], (5, 4), interp);
                push([1, 1, 2], (3, 4), interp);
                push([4, 6, 17], (1, 1), interp);
                push([1, 7, 8], (1, 15), interp);
            }
            push([18, 32, 3], (36, 64), Interp::Bicubic);
            push([5, 8, 4], (10, 16), bl(true));
            // The texture kernel: up and down, both align modes, ragged pixel blocks (Wo % 8).
            push([6, 16, 8], (13, 35), bl(false));
            push([9, 4, 64], (4, 3), bl(true));
            push([5, 8, 32], (10, 16), bl(false));
        }
        Mode::Perf => {
            push([72, 128, 256], (144, 256), bl(true));
            // The DPT head's head.1: ×2 to full resolution, 128 channels.
            push([144, 256, 128], (288, 512), bl(true));
            push([288, 512, 3], (576, 1024), Interp::Bicubic);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f32], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((*x as f64 - y).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    }

    /// docs/model.md §7.2: [0, 1, 2] → [0, .4, .8, 1.2, 1.6, 2] (bilinear, align_corners=True, ×2).
    #[test]
    fn bilinear_align_corners_matches_pytorch() {
        let y = resize_ref(
            &[0.0, 1.0, 2.0],
            (1, 3, 1),
            (1, 6),
            Interp::Bilinear { align_corners: true },
        );
        close(&y, &[0.0, 0.4, 0.8, 1.2, 1.6, 2.0]);
        // The same along H, and with channels.
        let y = resize_ref(
            &[0.0, 10.0, 1.0, 11.0, 2.0, 12.0],
            (3, 1, 2),
            (6, 1),
            Interp::Bilinear { align_corners: true },
        );
        close(&y, &[0.0, 10.0, 0.4, 10.4, 0.8, 10.8, 1.2, 11.2, 1.6, 11.6, 2.0, 12.0]);
    }

    /// align_corners=False ×2 of [0, 1, 2]: src = d/2 − 1/4 clamped at 0 →
    /// [0, .25, .75, 1.25, 1.75, 2] (PyTorch's well-known half-pixel result).
    #[test]
    fn bilinear_half_pixel() {
        let y = resize_ref(
            &[0.0, 1.0, 2.0],
            (1, 3, 1),
            (1, 6),
            Interp::Bilinear { align_corners: false },
        );
        close(&y, &[0.0, 0.25, 0.75, 1.25, 1.75, 2.0]);
        // Output size 1 with align_corners=True samples index 0.
        let y = resize_ref(
            &[3.0, 1.0, 2.0],
            (1, 3, 1),
            (1, 1),
            Interp::Bilinear { align_corners: true },
        );
        close(&y, &[3.0]);
    }

    /// Hand-computed cubic weights (A = −0.75): t = 0.25 → (−0.10546875, 0.87890625, 0.26171875,
    /// −0.03515625), t = 0.5 → (−0.09375, 0.59375, 0.59375, −0.09375); they sum to 1.
    #[test]
    fn cubic_weights_by_hand() {
        let w = cubic_weights(0.25);
        let want = [-0.10546875, 0.87890625, 0.26171875, -0.03515625];
        for k in 0..4 {
            assert!((w[k] - want[k]).abs() < 1e-15, "{w:?}");
        }
        let w = cubic_weights(0.75);
        for k in 0..4 {
            assert!((w[k] - want[3 - k]).abs() < 1e-15, "{w:?}");
        }
        let w = cubic_weights(0.5);
        let want = [-0.09375, 0.59375, 0.59375, -0.09375];
        for k in 0..4 {
            assert!((w[k] - want[k]).abs() < 1e-15, "{w:?}");
        }
        let w = cubic_weights(0.0);
        assert_eq!(w, [0.0, 1.0, 0.0, 0.0]);
    }

    /// Bicubic 4 → 8 of the ramp [0, 1, 2, 3] (scale 1/2: src = d/2 − 1/4, t ∈ {.75, .25}).
    /// By hand with the weights above and the taps clamped to [0, 3]:
    ///   d=0: src −.25, taps (−2,−1,0,1)→(0,0,0,1): w3·1                  = −0.10546875
    ///   d=1: src  .25, taps (−1,0,1,2)→(0,0,1,2): .26171875 − 2·.03515625 =  0.19140625
    ///   d=2: src  .75, taps (0,0,1,2):            .87890625 − 2·.10546875 =  0.66796875
    ///   d=3: src 1.25, taps (0,1,2,3): .87890625 + 2·.26171875 − 3·.03515625 = 1.296875
    /// and d = 4..7 by the symmetry out[7 − d] = 3 − out[d]: 1.703125, 2.33203125, 2.80859375,
    /// 3.10546875 (the overshoot at the borders is the clamped-tap effect). Keys' kernel with
    /// A = −0.75 does not reproduce a ramp exactly even inside (d = 3 gives 1.296875, not 1.25).
    #[test]
    fn bicubic_ramp_4_to_8_by_hand() {
        let want = [
            -0.10546875,
            0.19140625,
            0.66796875,
            1.296875,
            1.703125,
            2.33203125,
            2.80859375,
            3.10546875,
        ];
        let y = resize_ref(&[0.0, 1.0, 2.0, 3.0], (1, 4, 1), (1, 8), Interp::Bicubic);
        close(&y, &want);
        // Along H, with two channels (the second the negated ramp).
        let x = [0.0, -0.0, 1.0, -1.0, 2.0, -2.0, 3.0, -3.0];
        let y = resize_ref(&x, (4, 1, 2), (8, 1), Interp::Bicubic);
        let want2: Vec<f64> = want.iter().flat_map(|&v| [v, -v]).collect();
        close(&y, &want2);
    }

    /// Bicubic 8 → 4 of the ramp 0..7 (scale 2: src = 2d + 1/2, t = 1/2, weights
    /// (−.09375, .59375, .59375, −.09375)): d=0 taps (−1,0,1,2)→(0,0,1,2): .59375 − .1875 = .40625;
    /// d=1, 2 are interior and symmetric: 2.5, 4.5; d=3 by symmetry 7 − .40625 = 6.59375.
    #[test]
    fn bicubic_downsample_by_hand() {
        let x: Vec<f32> = (0..8).map(|v| v as f32).collect();
        let y = resize_ref(&x, (1, 8, 1), (1, 4), Interp::Bicubic);
        close(&y, &[0.40625, 2.5, 4.5, 6.59375]);
    }

    /// A constant map stays constant (weights sum to 1), up and down, both kernels.
    #[test]
    fn constant_stays_constant() {
        let x = vec![1.75f32; 5 * 7 * 3];
        for interp in [
            Interp::Bicubic,
            Interp::Bilinear { align_corners: true },
            Interp::Bilinear { align_corners: false },
        ] {
            for size in [(11, 13), (2, 3), (5, 7), (1, 1)] {
                let y = resize_ref(&x, (5, 7, 3), size, interp);
                assert!(y.iter().all(|&v| (v - 1.75).abs() < 1e-6), "{interp:?} {size:?}");
            }
        }
    }

    /// The exact integer floor agrees with the f64 coordinate, and chunk windows cover every tap.
    #[test]
    fn windows_cover_taps() {
        for (n_in, n_out) in [(3, 6), (7, 13), (13, 5), (1, 4), (4, 1), (288, 576), (9, 18)] {
            for align in [false, true] {
                for d in 0..n_out {
                    // The f64 coordinate may land a rounding error below an exact integer.
                    let src = src_coord(d, n_in, n_out, align);
                    let t = src - src_floor(d, n_in, n_out, align) as f64;
                    assert!((-1e-9..1.0 + 1e-9).contains(&t), "{n_in}->{n_out} d={d}");
                }
            }
            for interp in [
                Interp::Bicubic,
                Interp::Bilinear { align_corners: true },
                Interp::Bilinear { align_corners: false },
            ] {
                let op = Resize {
                    interp,
                    h: n_in,
                    w: 1,
                    c: 1,
                    ho: n_out,
                    wo: 1,
                    allow_texture: true,
                };
                for a in 0..n_out {
                    for b in a + 1..=n_out.min(a + 5) {
                        let win = op.input_window(a..b);
                        for d in a..b {
                            let taps: Vec<(usize, f64)> = match interp {
                                Interp::Bicubic => bicubic_taps(d, n_in, n_out).to_vec(),
                                Interp::Bilinear { align_corners } => {
                                    bilinear_taps(d, n_in, n_out, align_corners).to_vec()
                                }
                            };
                            // Taps of (numerically) zero weight may fall outside.
                            assert!(
                                taps.iter().all(|t| win.contains(&t.0) || t.1.abs() < 1e-9),
                                "{interp:?} {a}..{b}"
                            );
                        }
                    }
                }
            }
        }
    }
}
