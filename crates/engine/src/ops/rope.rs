//! RoPE2D ("RoPE100", docs/model.md §4): the rotary position embedding of the DUSt3R attentions, as
//! a standalone op on a token tensor `[N, C]` (C = heads·dh, channel `h·dh + d`), with positions
//! `[N, 2]` = (y, x) given as an f32 graph input (see [`grid_positions`]). The attention kernels
//! apply the same rotation in-kernel (`ops::attention`). Shader: `shaders/rope.wgsl`.

use std::ops::Range;
use std::sync::Arc;

use super::cases::{Mode, OpCase};
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernel::{
    grid_1d, u32_of, Bind, Binding, EntryPoint, InputRows, Kernel, KernelFamily, KernelParams, Launch, LaunchCtx, Op,
    TensorMeta, WgslConst,
};
use crate::kernel_params;
use huprior3r_core::{DType, HostTensor};

kernel_params! {
    /// `Params` of `shaders/rope.wgsl`.
    pub struct RopeParams {
        /// `rows`.
        pub rows: u32,
        /// `c`.
        pub c: u32,
        /// `dh`.
        pub dh: u32,
        /// `off_x`.
        pub off_x: u32,
        /// `off_p`.
        pub off_p: u32,
        /// `off_o`.
        pub off_o: u32,
        /// `log2_base`.
        pub log2_base: f32,
        /// Padding to 16 bytes.
        pub _pad: u32,
    }
}

/// `shaders/rope.wgsl`.
pub static ROPE: KernelFamily = KernelFamily {
    name: "rope",
    source: crate::wgsl_source!("common", "rope"),
    entries: &[EntryPoint::new(
        "rope2d",
        RopeParams::LAYOUT,
        &[
            Binding::PARAMS,
            Binding::read(1),
            Binding::read(2),
            Binding::read_write(3),
        ],
        [64, 1, 1],
    )],
    constants: &[WgslConst { name: "WG", value: 64 }],
};

/// The RoPE base of every DUSt3R / CroCo attention ("RoPE100").
pub const ROPE_BASE: f32 = 100.0;

/// RoPE2D (CroCo): the first half of each head rotated by the y position, the second by x.
#[derive(Debug, Clone)]
pub struct Rope2d {
    /// Tokens.
    pub n: usize,
    /// Heads.
    pub heads: usize,
    /// Head dimension (a multiple of 4).
    pub dh: usize,
    /// Frequency base.
    pub base: f32,
}

/// Threads per workgroup (one rotation pair each).
const WG: usize = ROPE.constant("WG") as usize;

/// Every pipeline variant.
pub fn all_kernels() -> Vec<Kernel> {
    vec![Kernel::new(&ROPE, "rope2d")]
}

/// Token positions of an `h × w` patch grid: `pos[n = y·w + x] = (y, x)` (docs/model.md §3).
pub fn grid_positions(h: usize, w: usize) -> HostTensor {
    let mut data = Vec::with_capacity(h * w * 2);
    for y in 0..h {
        for x in 0..w {
            data.push(y as f32);
            data.push(x as f32);
        }
    }
    HostTensor {
        shape: vec![h * w, 2],
        data,
    }
}

/// Rotates one head's `dh` values in place (f64), at position `(py, px)`: the docs/model.md §4 formula.
pub fn rope_head_ref(t: &mut [f64], py: f64, px: f64, base: f64) {
    let dh = t.len();
    let d = dh / 2; // dims per axis
    let q = d / 2; // pairs per axis
    for (axis, p) in [py, px].into_iter().enumerate() {
        let o = axis * d;
        for j in 0..q {
            let theta = base.powf(-2.0 * j as f64 / d as f64);
            let (s, c) = (p * theta).sin_cos();
            let a = t[o + j];
            let b = t[o + j + q];
            t[o + j] = a * c - b * s;
            t[o + j + q] = b * c + a * s;
        }
    }
}

/// CPU reference: `x[N, heads·dh]` rotated per head at `pos[N, 2]`, in f64.
pub fn rope2d_ref(x: &[f32], pos: &[f32], n: usize, heads: usize, dh: usize, base: f32) -> Vec<f32> {
    let c = heads * dh;
    let mut out = vec![0f32; n * c];
    let mut t = vec![0f64; dh];
    for i in 0..n {
        for h in 0..heads {
            for (d, v) in t.iter_mut().enumerate() {
                *v = x[i * c + h * dh + d] as f64;
            }
            rope_head_ref(&mut t, pos[2 * i] as f64, pos[2 * i + 1] as f64, base as f64);
            for (d, v) in t.iter().enumerate() {
                out[i * c + h * dh + d] = *v as f32;
            }
        }
    }
    out
}

impl Op for Rope2d {
    fn kind(&self) -> &'static str {
        "rope"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        // Per pair: 4 multiplies + 2 adds (the angles are not counted).
        3 * (self.n * self.heads * self.dh) as u64
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, _input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        InputRows::Rows(out)
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let rows = ctx.chunk.out_rows;
        let c = self.heads * self.dh;
        let params = RopeParams {
            rows: u32_of(rows),
            c: u32_of(c),
            dh: u32_of(self.dh),
            off_x: ctx.chunk.inputs[0].1,
            off_p: ctx.chunk.inputs[1].1,
            off_o: ctx.chunk.out_off,
            log2_base: (self.base as f64).log2() as f32,
            _pad: 0,
        };
        vec![Launch::new(
            Kernel::new(&ROPE, "rope2d"),
            &params,
            vec![Bind::Input(0), Bind::Input(1), Bind::Output],
            grid_1d((rows * c / 2).div_ceil(WG)),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        HostTensor {
            shape: output.shape.clone(),
            data: rope2d_ref(&inputs[0].data, &inputs[1].data, self.n, self.heads, self.dh, self.base),
        }
    }
}

/// Checks a positions tensor: f32 `[rows, 2]`.
pub(crate) fn check_pos(g: &Graph, pos: TensorId, rows: usize) -> std::result::Result<(), String> {
    let m = g.meta(pos);
    if m.shape != [rows, 2] || m.dtype != DType::F32 {
        return Err(format!(
            "positions must be f32 [{rows}, 2] (y, x), got {} {:?}",
            m.dtype.name(),
            m.shape
        ));
    }
    Ok(())
}

/// Checks a head split `c = heads · dh` with `dh % 4 == 0`; returns dh.
pub(crate) fn check_heads(c: usize, heads: usize) -> std::result::Result<usize, String> {
    if heads == 0 || !c.is_multiple_of(heads) {
        return Err(format!("{c} channels do not split into {heads} heads"));
    }
    let dh = c / heads;
    if !dh.is_multiple_of(4) {
        return Err(format!(
            "head dim {dh} (= {c} channels / {heads} heads) must be a multiple of 4 for RoPE2D"
        ));
    }
    Ok(dh)
}

impl Graph {
    /// RoPE2D of `x[N, heads·dh]` at positions `pos[N, 2]` = (y, x), base `base` (100 in DUSt3R).
    pub fn rope2d(&mut self, name: &str, x: TensorId, pos: TensorId, heads: usize, base: f32) -> Result<TensorId> {
        self.metas(&[x, pos])?;
        let err = |m: String| Error::shape("rope2d", name, m);
        let xm = self.meta(x).clone();
        if xm.shape.len() != 2 || xm.dtype != DType::F32 {
            return Err(err(format!(
                "input must be f32 [N, C], got {} {:?}",
                xm.dtype.name(),
                xm.shape
            )));
        }
        let (n, c) = (xm.shape[0], xm.shape[1]);
        let dh = check_heads(c, heads).map_err(err)?;
        check_pos(self, pos, n).map_err(|m| err(format!("input {:?}: {m}", xm.shape)))?;
        if !(base.is_finite() && base > 0.0) {
            return Err(err(format!("base must be a positive number, got {base}")));
        }
        let op = Rope2d { n, heads, dh, base };
        self.add_node(name, Arc::new(op), &[x, pos], &[n, c])
    }
}

/// Op cases: odd token counts, head dims 4…64, grid and scattered positions; the network's shape
/// (576 tokens, 16 heads of 64) in the perf table.
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::{rand_input, Tol};
    let mut v = Vec::new();
    let mut push = |n: usize, heads: usize, dh: usize, grid_w: Option<usize>, base: f32| {
        let name = format!(
            "rope/n{n}h{heads}d{dh}/{}/base{base}",
            grid_w.map_or("scattered".to_string(), |w| format!("grid-w{w}"))
        );
        v.push(OpCase::new("rope", name, Tol::F32, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &[n, heads * dh], -1.0, 1.0)?;
            let pos_t = match grid_w {
                Some(w) => {
                    let full = grid_positions(n.div_ceil(w), w);
                    HostTensor::new(&[n, 2], full.data[..2 * n].to_vec())?
                }
                None => {
                    let data = (0..2 * n).map(|_| (rng.uniform() * 64.0).floor()).collect();
                    HostTensor::new(&[n, 2], data)?
                }
            };
            let pos = g.input("pos", &[n, 2])?;
            ins.push(("pos".to_string(), pos_t));
            let y = g.rope2d("rope", x, pos, heads, base)?;
            Ok((ins, y))
        }));
    };
    match mode {
        Mode::Test => {
            push(1, 1, 4, Some(1), ROPE_BASE);
            push(7, 3, 8, Some(3), ROPE_BASE);
            push(37, 2, 24, Some(6), ROPE_BASE);
            push(45, 5, 32, None, ROPE_BASE);
            push(20, 4, 64, Some(5), ROPE_BASE);
            push(33, 2, 64, None, 10000.0);
        }
        Mode::Perf => push(576, 16, 64, Some(32), ROPE_BASE),
    }
    v
}
