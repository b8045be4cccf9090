//! Data-movement ops (shader: `shaders/layout.wgsl`), all split by output rows:
//! - pixel shuffle of the DUSt3R linear head (docs/model.md §7.1): tokens `[h·w, C·p²]` → map
//!   `[h·p, w·p, C]`, `out[p·y + i, p·x + j, c] = in[y·w + x, c·p² + i·p + j]`;
//! - channel concat of two tensors along the last dimension, and a channel slice;
//! - 2-D crop of a map `[H, W, C]` (the DPT's refinenet4 crop, docs/model.md §7.2);
//! - 2-D paste of a patch `[h, w, C]` into a map `[H, W, C]` at `(y0, x0)`, optionally only where a
//!   mask `[h, w]` is > 0.5 (the refinement paste-back on box ∩ dilated mask, docs/model.md §13).

use std::ops::Range;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernel::{
    grid_1d, u32_of, Bind, Binding, EntryPoint, InputRows, Kernel, KernelFamily, KernelParams, Launch, LaunchCtx, Op,
    TensorMeta, WgslConst,
};
use crate::kernel_params;
use huprior3r_core::{DType, HostTensor};

kernel_params! {
    /// `Params` of `shaders/layout.wgsl`.
    pub struct LayoutParams {
        /// Output elements of this launch.
        pub n: u32,
        /// `off0`.
        pub off0: u32,
        /// `off1`.
        pub off1: u32,
        /// `off2`.
        pub off2: u32,
        /// `off_o`.
        pub off_o: u32,
        /// Output channels (last dimension).
        pub c: u32,
        /// Output width (maps).
        pub wo: u32,
        /// Row length of in0 (channels; pixel shuffle: C·p²).
        pub ca: u32,
        /// Channels of in1 (concat).
        pub cb: u32,
        /// First channel (slice).
        pub c0: u32,
        /// Patch size (pixel shuffle).
        pub p: u32,
        /// Width of in0 (pixel shuffle: token grid width; crop: input width).
        pub w0: u32,
        /// Patch width (paste).
        pub w1: u32,
        /// Patch height (paste).
        pub h1: u32,
        /// Box origin: crop in the input, paste in the output.
        pub y0: u32,
        /// `x0`.
        pub x0: u32,
        /// Global first output row of this launch.
        pub row0: u32,
        /// Global first row of each input's bound window.
        pub in_row0: u32,
        /// `in_row1`.
        pub in_row1: u32,
        /// `in_row2`.
        pub in_row2: u32,
        /// Paste: 1 = masked.
        pub flags: u32,
        /// Padding to 16 bytes.
        pub _pad0: u32,
        /// Padding to 16 bytes.
        pub _pad1: u32,
        /// Padding to 16 bytes.
        pub _pad2: u32,
    }
}

/// Bindings shared by entry points of `layout` (params first).
const LAYOUT_BINDINGS: [Binding; 3] = [Binding::PARAMS, Binding::read(1), Binding::read_write(4)];

/// `shaders/layout.wgsl`.
pub static LAYOUT: KernelFamily = KernelFamily {
    name: "layout",
    source: crate::wgsl_source!("common", "layout"),
    entries: &[
        EntryPoint::new("pixel_shuffle", LayoutParams::LAYOUT, &LAYOUT_BINDINGS, [256, 1, 1]),
        EntryPoint::new(
            "concat_channels",
            LayoutParams::LAYOUT,
            &[
                Binding::PARAMS,
                Binding::read(1),
                Binding::read(2),
                Binding::read_write(4),
            ],
            [256, 1, 1],
        ),
        EntryPoint::new("slice_channels", LayoutParams::LAYOUT, &LAYOUT_BINDINGS, [256, 1, 1]),
        EntryPoint::new("crop2d", LayoutParams::LAYOUT, &LAYOUT_BINDINGS, [256, 1, 1]),
        EntryPoint::new(
            "paste2d",
            LayoutParams::LAYOUT,
            &[
                Binding::PARAMS,
                Binding::read(1),
                Binding::read(2),
                Binding::read(3),
                Binding::read_write(4),
            ],
            [256, 1, 1],
        ),
    ],
    constants: &[WgslConst { name: "WG", value: 256 }],
};

/// A data-movement op on channels-last tensors (no arithmetic).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Input `[h·w, c·p²]` → output `[h·p, w·p, c]`.
    PixelShuffle {
        /// Token grid height.
        h: usize,
        /// Token grid width.
        w: usize,
        /// Patch size.
        p: usize,
        /// Output channels.
        c: usize,
    },
    /// `[..., ca] ++ [..., cb]` → `[..., ca + cb]`.
    Concat {
        /// Channels of the first input.
        ca: usize,
        /// Channels of the second input.
        cb: usize,
        /// Splittable by rows (rank ≥ 2).
        split: bool,
    },
    /// `[..., cin]` → `[..., c0..c1]`.
    Slice {
        /// Input channels.
        cin: usize,
        /// First channel kept.
        c0: usize,
        /// One past the last channel kept.
        c1: usize,
        /// Splittable by rows (rank ≥ 2).
        split: bool,
    },
    /// Map `[h, w, c]` → rows `y0..y0 + ho`, cols `x0..x0 + wo`.
    Crop {
        /// Input height.
        h: usize,
        /// Input width.
        w: usize,
        /// Channels.
        c: usize,
        /// First row.
        y0: usize,
        /// First column.
        x0: usize,
        /// Output height.
        ho: usize,
        /// Output width.
        wo: usize,
    },
    /// Base `[h, w, c]`, patch `[ph, pw, c]` at `(y0, x0)`, optional mask `[ph, pw]` (input 2).
    Paste {
        /// Base height.
        h: usize,
        /// Base width.
        w: usize,
        /// Channels.
        c: usize,
        /// Patch height.
        ph: usize,
        /// Patch width.
        pw: usize,
        /// Row of the patch's top-left pixel in the base.
        y0: usize,
        /// Its column.
        x0: usize,
        /// Paste only where the mask is non-zero.
        mask: bool,
    },
}

/// Threads per workgroup (one output element each).
const WG: usize = LAYOUT.constant("WG") as usize;
const ENTRIES: [&str; 5] = [
    "pixel_shuffle",
    "concat_channels",
    "slice_channels",
    "crop2d",
    "paste2d",
];

/// Every pipeline variant (one per entry point).
pub fn all_kernels() -> Vec<Kernel> {
    ENTRIES.iter().map(|e| Kernel::new(&LAYOUT, e)).collect()
}

/// A window of patch rows for output rows `out` of a paste: the box rows they cover, or (when
/// they cover none) one row, never read, so the binding is not empty.
fn patch_rows(out: &Range<usize>, y0: usize, ph: usize) -> Range<usize> {
    let lo = out.start.saturating_sub(y0).min(ph);
    let hi = out.end.saturating_sub(y0).min(ph);
    if lo < hi {
        lo..hi
    } else {
        let r = lo.min(ph - 1);
        r..r + 1
    }
}

impl Op for Layout {
    fn kind(&self) -> &'static str {
        match self {
            Layout::PixelShuffle { .. } => "pixel_shuffle",
            Layout::Concat { .. } => "concat_channels",
            Layout::Slice { .. } => "slice_channels",
            Layout::Crop { .. } => "crop2d",
            Layout::Paste { .. } => "paste2d",
        }
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        0
    }
    fn splittable(&self) -> bool {
        match self {
            Layout::Concat { split, .. } | Layout::Slice { split, .. } => *split,
            _ => true,
        }
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        match self {
            Layout::PixelShuffle { w, p, .. } => {
                let t0 = out.start / p;
                let t1 = (out.end - 1) / p + 1;
                InputRows::Rows(t0 * w..t1 * w)
            }
            Layout::Concat { .. } | Layout::Slice { .. } => InputRows::Rows(out),
            Layout::Crop { y0, .. } => InputRows::Rows(y0 + out.start..y0 + out.end),
            Layout::Paste { ph, y0, .. } => {
                if input == 0 {
                    InputRows::Rows(out)
                } else {
                    InputRows::Rows(patch_rows(&out, *y0, *ph))
                }
            }
        }
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let ch = &ctx.chunk;
        let n = ch.out_rows * ctx.output.row_elems();
        let mut lp = LayoutParams {
            n: u32_of(n),
            off_o: ch.out_off,
            row0: u32_of(ch.out_row0),
            ..LayoutParams::default()
        };
        let mut in_row = [0; 3];
        let mut off = [0; 3];
        for (k, &(row, o)) in ch.inputs.iter().enumerate() {
            in_row[k] = u32_of(row);
            off[k] = o;
        }
        [lp.in_row0, lp.in_row1, lp.in_row2] = in_row;
        [lp.off0, lp.off1, lp.off2] = off;
        let mut bindings = vec![Bind::Input(0), Bind::Input(0), Bind::Input(0), Bind::Output];
        let entry = match *self {
            Layout::PixelShuffle { w, p, c, .. } => {
                lp.c = u32_of(c);
                lp.wo = u32_of(w * p);
                lp.ca = u32_of(c * p * p);
                lp.p = u32_of(p);
                lp.w0 = u32_of(w);
                "pixel_shuffle"
            }
            Layout::Concat { ca, cb, .. } => {
                lp.c = u32_of(ca + cb);
                lp.ca = u32_of(ca);
                lp.cb = u32_of(cb);
                bindings[1] = Bind::Input(1);
                "concat_channels"
            }
            Layout::Slice { cin, c0, c1, .. } => {
                lp.c = u32_of(c1 - c0);
                lp.ca = u32_of(cin);
                lp.c0 = u32_of(c0);
                "slice_channels"
            }
            Layout::Crop { w, c, y0, x0, wo, .. } => {
                lp.c = u32_of(c);
                lp.wo = u32_of(wo);
                lp.ca = u32_of(c);
                lp.w0 = u32_of(w);
                lp.y0 = u32_of(y0);
                lp.x0 = u32_of(x0);
                "crop2d"
            }
            Layout::Paste {
                w,
                c,
                ph,
                pw,
                y0,
                x0,
                mask,
                ..
            } => {
                lp.c = u32_of(c);
                lp.wo = u32_of(w);
                lp.ca = u32_of(c);
                lp.w0 = u32_of(w);
                lp.w1 = u32_of(pw);
                lp.h1 = u32_of(ph);
                lp.y0 = u32_of(y0);
                lp.x0 = u32_of(x0);
                lp.flags = mask as u32;
                bindings[1] = Bind::Input(1);
                if mask {
                    bindings[2] = Bind::Input(2);
                }
                "paste2d"
            }
        };
        vec![Launch::new(
            Kernel::new(&LAYOUT, entry),
            &lp,
            bindings,
            grid_1d(n.div_ceil(WG)),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let x = &inputs[0].data;
        let data: Vec<f32> = match *self {
            Layout::PixelShuffle { h, w, p, c } => {
                let mut out = vec![0f32; h * p * w * p * c];
                for y in 0..h {
                    for xx in 0..w {
                        let tok = &x[(y * w + xx) * c * p * p..][..c * p * p];
                        for ch in 0..c {
                            for i in 0..p {
                                for j in 0..p {
                                    out[((p * y + i) * (w * p) + p * xx + j) * c + ch] = tok[ch * p * p + i * p + j];
                                }
                            }
                        }
                    }
                }
                out
            }
            Layout::Concat { ca, cb, .. } => {
                let b = &inputs[1].data;
                x.chunks(ca)
                    .zip(b.chunks(cb))
                    .flat_map(|(ra, rb)| ra.iter().chain(rb).copied())
                    .collect()
            }
            Layout::Slice { cin, c0, c1, .. } => x.chunks(cin).flat_map(|r| r[c0..c1].to_vec()).collect(),
            Layout::Crop {
                w, c, y0, x0, ho, wo, ..
            } => {
                let mut out = Vec::with_capacity(ho * wo * c);
                for y in y0..y0 + ho {
                    out.extend_from_slice(&x[(y * w + x0) * c..(y * w + x0 + wo) * c]);
                }
                out
            }
            Layout::Paste {
                w,
                c,
                ph,
                pw,
                y0,
                x0,
                mask,
                ..
            } => {
                let mut out = x.clone();
                let patch = &inputs[1].data;
                for py in 0..ph {
                    for px in 0..pw {
                        // Paste only where mask > 0.5 (a NaN mask value keeps the base).
                        if mask && inputs[2].data[py * pw + px].partial_cmp(&0.5) != Some(std::cmp::Ordering::Greater) {
                            continue;
                        }
                        let o = ((y0 + py) * w + x0 + px) * c;
                        let s = (py * pw + px) * c;
                        out[o..o + c].copy_from_slice(&patch[s..s + c]);
                    }
                }
                out
            }
        };
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

impl Graph {
    fn layout_f32(&self, op: &'static str, name: &str, ts: &[TensorId]) -> Result<()> {
        for m in self.metas(ts)? {
            if m.dtype != DType::F32 {
                return Err(Error::shape(op, name, format!("input {:?} must be f32", m.shape)));
            }
        }
        Ok(())
    }

    /// Pixel shuffle of linear-head tokens `[h·w, C·p²]` (token `n = y·w + x`) into the
    /// channels-last map `[h·p, w·p, C]`: `out[p·y + i, p·x + j, c] = x[y·w + x, c·p² + i·p + j]`.
    pub fn pixel_shuffle(&mut self, name: &str, x: TensorId, (h, w): (usize, usize), p: usize) -> Result<TensorId> {
        self.layout_f32("pixel_shuffle", name, &[x])?;
        let s = self.shape(x).to_vec();
        let pp = p * p;
        if p == 0 || s.len() != 2 || s[0] != h * w || !s[1].is_multiple_of(pp.max(1)) || s[1] == 0 {
            return Err(Error::shape(
                "pixel_shuffle",
                name,
                format!(
                    "input {s:?} must be [h·w, C·p²] = [{}, C·{pp}] for the grid ({h}, {w}) and p = {p}",
                    h * w
                ),
            ));
        }
        let c = s[1] / pp;
        self.add_node(
            name,
            Arc::new(Layout::PixelShuffle { h, w, p, c }),
            &[x],
            &[h * p, w * p, c],
        )
    }

    /// Concatenates `a [..., Ca]` and `b [..., Cb]` (same leading dimensions) along the last
    /// dimension into `[..., Ca + Cb]`.
    pub fn concat_channels(&mut self, name: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.layout_f32("concat_channels", name, &[a, b])?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        if sa.len() != sb.len() || sa[..sa.len() - 1] != sb[..sb.len() - 1] {
            return Err(Error::shape(
                "concat_channels",
                name,
                format!("{sa:?} and {sb:?} must agree on every dimension but the last"),
            ));
        }
        let (ca, cb) = (*sa.last().unwrap(), *sb.last().unwrap());
        let mut out = sa.clone();
        *out.last_mut().unwrap() = ca + cb;
        let op = Layout::Concat {
            ca,
            cb,
            split: sa.len() >= 2,
        };
        self.add_node(name, Arc::new(op), &[a, b], &out)
    }

    /// Channels `range` of the last dimension of `x`.
    pub fn slice_channels(&mut self, name: &str, x: TensorId, range: Range<usize>) -> Result<TensorId> {
        self.layout_f32("slice_channels", name, &[x])?;
        let s = self.shape(x).to_vec();
        let cin = *s.last().unwrap();
        if range.start >= range.end || range.end > cin {
            return Err(Error::shape(
                "slice_channels",
                name,
                format!("channel range {range:?} is empty or outside the input {s:?}"),
            ));
        }
        let mut out = s.clone();
        *out.last_mut().unwrap() = range.len();
        let op = Layout::Slice {
            cin,
            c0: range.start,
            c1: range.end,
            split: s.len() >= 2,
        };
        self.add_node(name, Arc::new(op), &[x], &out)
    }

    /// Rows `rows` and columns `cols` of a channels-last map `[H, W, C]`.
    pub fn crop2d(&mut self, name: &str, x: TensorId, rows: Range<usize>, cols: Range<usize>) -> Result<TensorId> {
        self.layout_f32("crop2d", name, &[x])?;
        let s = self.shape(x).to_vec();
        if s.len() != 3 || rows.start >= rows.end || cols.start >= cols.end || rows.end > s[0] || cols.end > s[1] {
            return Err(Error::shape(
                "crop2d",
                name,
                format!("crop rows {rows:?}, cols {cols:?} is empty or outside the map {s:?} (must be [H, W, C])"),
            ));
        }
        let op = Layout::Crop {
            h: s[0],
            w: s[1],
            c: s[2],
            y0: rows.start,
            x0: cols.start,
            ho: rows.len(),
            wo: cols.len(),
        };
        self.add_node(name, Arc::new(op), &[x], &[rows.len(), cols.len(), s[2]])
    }

    /// A copy of `base [H, W, C]` with `patch [h, w, C]` written at rows `y0..y0 + h`, cols
    /// `x0..x0 + w` — only where `mask [h, w]` (or `[h, w, 1]`) is > 0.5 when a mask is given.
    pub fn paste2d(
        &mut self,
        name: &str,
        base: TensorId,
        patch: TensorId,
        (y0, x0): (usize, usize),
        mask: Option<TensorId>,
    ) -> Result<TensorId> {
        let mut ins = vec![base, patch];
        ins.extend(mask);
        self.layout_f32("paste2d", name, &ins)?;
        let (sb, sp) = (self.shape(base).to_vec(), self.shape(patch).to_vec());
        if sb.len() != 3 || sp.len() != 3 || sb[2] != sp[2] {
            return Err(Error::shape(
                "paste2d",
                name,
                format!("base {sb:?} and patch {sp:?} must be maps [H, W, C] with the same C"),
            ));
        }
        if y0 + sp[0] > sb[0] || x0 + sp[1] > sb[1] {
            return Err(Error::shape(
                "paste2d",
                name,
                format!("patch {sp:?} at ({y0}, {x0}) extends outside the base {sb:?}"),
            ));
        }
        if let Some(m) = mask {
            let sm = self.shape(m);
            if sm != [sp[0], sp[1]] && sm != [sp[0], sp[1], 1] {
                return Err(Error::shape(
                    "paste2d",
                    name,
                    format!("mask {sm:?} must be [h, w] or [h, w, 1] for the patch {sp:?}"),
                ));
            }
        }
        let op = Layout::Paste {
            h: sb[0],
            w: sb[1],
            c: sb[2],
            ph: sp[0],
            pw: sp[1],
            y0,
            x0,
            mask: mask.is_some(),
        };
        self.add_node(name, Arc::new(op), &ins, &sb)
    }
}

/// Op cases: odd sizes, size-1 axes, every op; the perf table has the linear head's pixel
/// shuffle ([576, 1024], p = 16 → [288, 512, 4]).
pub fn cases(mode: super::cases::Mode) -> Vec<super::cases::OpCase> {
    use super::cases::{rand_input, Mode, OpCase, Tol};
    let mut v = Vec::new();
    let ps = |v: &mut Vec<OpCase>, h: usize, w: usize, p: usize, c: usize| {
        v.push(OpCase::new(
            "layout",
            format!("pixel_shuffle/{h}x{w}/p{p}/c{c}"),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let x = rand_input(g, rng, &mut ins, "x", &[h * w, c * p * p], -1.0, 1.0)?;
                Ok((ins, g.pixel_shuffle("ps", x, (h, w), p)?))
            },
        ));
    };
    match mode {
        Mode::Perf => {
            ps(&mut v, 18, 32, 16, 4);
            return v;
        }
        Mode::Test => {
            ps(&mut v, 2, 3, 4, 4);
            ps(&mut v, 3, 5, 3, 2);
            ps(&mut v, 1, 1, 1, 1);
            ps(&mut v, 4, 2, 16, 4);
        }
    }
    let shp = |s: &[usize]| format!("{s:?}").replace(' ', "");
    for (sa, cb) in [(vec![7, 5, 3], 4), (vec![1, 1], 1), (vec![9, 33], 17), (vec![5], 2)] {
        let mut sb = sa.clone();
        *sb.last_mut().unwrap() = cb;
        v.push(OpCase::new(
            "layout",
            format!("concat/{}+{}", shp(&sa), shp(&sb)),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let a = rand_input(g, rng, &mut ins, "a", &sa, -1.0, 1.0)?;
                let b = rand_input(g, rng, &mut ins, "b", &sb, -1.0, 1.0)?;
                Ok((ins, g.concat_channels("cat", a, b)?))
            },
        ));
    }
    for (s, r) in [
        (vec![7, 5, 9], 2..7),
        (vec![3, 1], 0..1),
        (vec![11, 40], 0..23),
        (vec![4, 3, 6], 5..6),
    ] {
        v.push(OpCase::new(
            "layout",
            format!("slice/{}/{r:?}", shp(&s)),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let x = rand_input(g, rng, &mut ins, "x", &s, -1.0, 1.0)?;
                Ok((ins, g.slice_channels("sl", x, r.clone())?))
            },
        ));
    }
    for (s, rows, cols) in [
        (vec![22, 33, 5], 0..21, 0..32),
        (vec![9, 7, 3], 2..5, 1..6),
        (vec![4, 4, 1], 3..4, 0..4),
        (vec![5, 6, 16], 0..5, 5..6),
    ] {
        v.push(OpCase::new(
            "layout",
            format!("crop2d/{}/{rows:?}x{cols:?}", shp(&s)),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let x = rand_input(g, rng, &mut ins, "x", &s, -1.0, 1.0)?;
                Ok((ins, g.crop2d("crop", x, rows.clone(), cols.clone())?))
            },
        ));
    }
    for (base, patch, at, mask) in [
        ([13, 17, 3], [5, 7], (4, 6), false),
        ([13, 17, 3], [5, 7], (8, 10), true),
        ([6, 5, 1], [6, 5], (0, 0), true),
        ([9, 11, 4], [1, 1], (8, 10), false),
        ([7, 9, 2], [3, 4], (0, 5), true),
    ] {
        v.push(OpCase::new(
            "layout",
            format!(
                "paste2d/{}<-{}@{at:?}{}",
                shp(&base),
                shp(&patch),
                if mask { "+mask" } else { "" }
            ),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let b = rand_input(g, rng, &mut ins, "base", &base, -1.0, 1.0)?;
                let ps = [patch[0], patch[1], base[2]];
                let p = rand_input(g, rng, &mut ins, "patch", &ps, 2.0, 3.0)?;
                let m = if mask {
                    // Values in [0, 1): about half the box is pasted.
                    Some(rand_input(g, rng, &mut ins, "mask", &patch, 0.0, 1.0)?)
                } else {
                    None
                };
                Ok((ins, g.paste2d("paste", b, p, at, m)?))
            },
        ));
    }
    v
}

/// Reshape: the same elements under another shape (a view; the planner gives it its input's
/// storage, so it costs nothing on the device).
#[derive(Debug, Clone)]
pub struct Reshape;

impl Op for Reshape {
    fn kind(&self) -> &'static str {
        "reshape"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        0
    }
    fn bytes(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        0
    }
    fn is_view(&self) -> bool {
        true
    }
    fn launches(&self, _ctx: &LaunchCtx) -> Vec<Launch> {
        Vec::new()
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        HostTensor {
            shape: output.shape.clone(),
            data: inputs[0].data.clone(),
        }
    }
}

impl Graph {
    /// `x` under a new shape with the same number of elements (e.g. tokens `[h·w, C]` ↔ map `[h, w, C]`).
    pub fn reshape(&mut self, name: &str, x: TensorId, shape: &[usize]) -> Result<TensorId> {
        let xs = self.shape(x).to_vec();
        if xs.iter().product::<usize>() != shape.iter().product::<usize>() {
            return Err(Error::shape(
                "reshape",
                name,
                format!("{xs:?} and {shape:?} hold different numbers of elements"),
            ));
        }
        if self.meta(x).dtype != DType::F32 {
            return Err(Error::shape("reshape", name, "only f32 tensors can be reshaped"));
        }
        self.add_node(name, Arc::new(Reshape), &[x], shape)
    }
}
