//! Multi-head attention with in-kernel RoPE2D (docs/model.md §4–§6, §15.2, §15.5):
//! `out[Nq, C] = concat_h softmax(scale · RoPE(q_h) · RoPE(k_h)ᵀ) · v_h`, softmax over keys in f32
//! with a running max (online softmax; no `[Nq, Nk]` logits). Two input forms:
//! - [`Graph::attention`]: separate `q [Nq, C]`, `k [Nk, C]`, `v [Nk, C]` (decoder cross-attention,
//!   or any attention), RoPE with `q` at `qpos [Nq, 2]` and `k` at `kpos [Nk, 2]`;
//! - [`Graph::attention_qkv`]: the fused `qkv [N, 3C]` of the self-attention, rows `[q | k | v]`,
//!   each head-major `h·dh + d` (docs/model.md §5), read in place (no split copy).
//!
//! Channels are head-major (`h·dh + d`) in and out, so the output feeds `attn.proj` directly.
//! Shaders: `shaders/attention_common.wgsl` (the kernels) under two binding modules —
//! `shaders/attention.wgsl` (q, k, v in storage buffers) and `shaders/attention_texture.wgsl`
//! (q, k, v copied into textures; lavapipe only). Four entry points:
//! - `attention_texture` (`Tuning::Lavapipe`, dh ≤ 96, row strides multiples of 64 elements so a
//!   token row is whole 256-byte texel rows, at most `max_texture_dim` rows): the
//!   `attention_lavapipe` kernel reading q, k, v through `textureLoad`, ~10× cheaper than a storage
//!   load on lavapipe (docs/engine.md §10); the same arithmetic, so the same bits. Every ViT-L
//!   attention (C = 1024, 768) and the FFM's 8 × 96 heads take it.
//! - `attention_lavapipe` (`Tuning::Lavapipe`, dh ≤ 96): 8 lanes × 12 queries of one head per workgroup,
//!   q and accumulators in registers, keys/values read once per workgroup as vec4 broadcasts, keys
//!   in blocks of 8 with one rescale per block, RoPE of q at load and of each key once per
//!   workgroup (polynomial sin/cos). On lavapipe (Mesa 22.3) a storage load is a per-lane loop
//!   unless its address is a compile-time constant, so the speed is set by how many queries share
//!   each loaded key element; and registers stay registers only with literal indices (the kernel
//!   spells its loops out, see the shader).
//! - `attention_lavapipe_loop` (`Tuning::Lavapipe`, 96 < dh ≤ 256): the same scheme with loops; correct,
//!   slow on lavapipe.
//! - `attention_gpu` (`Tuning::Gpu`): one query per thread, 64 per workgroup, key/value tiles in
//!   shared memory, keys rotated while the tile loads.
//!
//! Row splitting: output rows are query rows. Separate form: q and qpos are windowed, k, v and
//! kpos bound whole. Fused form: qkv (which holds every key and value) and pos are bound whole and
//! only the output is windowed, so a fused attention whose output exceeds the binding limit cannot
//! be split (qkv is 3× the output) and the planner reports it; build such graphs with the separate
//! form.

use std::ops::Range;
use std::sync::Arc;

use super::cases::{Mode, OpCase};
use super::rope::{check_heads, check_pos, rope_head_ref};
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
    /// `Params` of `shaders/attention.wgsl`.
    pub struct AttentionParams {
        /// `nq`.
        pub nq: u32,
        /// `nk`.
        pub nk: u32,
        /// `heads`.
        pub heads: u32,
        /// `q_base`.
        pub q_base: u32,
        /// `q_stride`.
        pub q_stride: u32,
        /// `k_base`.
        pub k_base: u32,
        /// `k_stride`.
        pub k_stride: u32,
        /// `v_base`.
        pub v_base: u32,
        /// `v_stride`.
        pub v_stride: u32,
        /// `qpos_base`.
        pub qpos_base: u32,
        /// `kpos_base`.
        pub kpos_base: u32,
        /// `o_base`.
        pub o_base: u32,
        /// `o_stride`.
        pub o_stride: u32,
        /// `scale`.
        pub scale: f32,
        /// `log2_base`.
        pub log2_base: f32,
        /// Padding to 16 bytes.
        pub _pad: u32,
    }
}

/// Bindings shared by entry points of `attention` (params first).
const ATTENTION_BINDINGS: [Binding; 7] = [
    Binding::PARAMS,
    Binding::read(1),
    Binding::read(2),
    Binding::read(3),
    Binding::read(4),
    Binding::read(5),
    Binding::read_write(6),
];

/// The bindings of `attention_texture`: q, k, v as textures.
const ATTENTION_TEXTURE_BINDINGS: [Binding; 7] = [
    Binding::PARAMS,
    Binding::texture(1),
    Binding::texture(2),
    Binding::texture(3),
    Binding::read(4),
    Binding::read(5),
    Binding::read_write(6),
];

/// `shaders/attention.wgsl` on top of `attention_common.wgsl`: q, k, v in storage buffers.
pub static ATTENTION: KernelFamily = KernelFamily {
    name: "attention",
    source: crate::wgsl_source!("common", "attention_common", "attention"),
    entries: &[
        EntryPoint::new(
            "attention_lavapipe",
            AttentionParams::LAYOUT,
            &ATTENTION_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new(
            "attention_lavapipe_loop",
            AttentionParams::LAYOUT,
            &ATTENTION_BINDINGS,
            [8, 1, 1],
        ),
        EntryPoint::new(
            "attention_gpu",
            AttentionParams::LAYOUT,
            &ATTENTION_BINDINGS,
            [64, 1, 1],
        ),
    ],
    constants: &[
        WgslConst { name: "CQ", value: 96 },
        WgslConst { name: "QL", value: 2 },
        WgslConst { name: "GQ", value: 64 },
    ],
};

/// `shaders/attention_texture.wgsl` on top of `attention_common.wgsl`: q, k, v through textures.
pub static ATTENTION_TEXTURE: KernelFamily = KernelFamily {
    name: "attention_texture",
    source: crate::wgsl_source!("common", "attention_common", "attention_texture"),
    entries: &[EntryPoint::new(
        "attention_texture",
        AttentionParams::LAYOUT,
        &ATTENTION_TEXTURE_BINDINGS,
        [8, 1, 1],
    )],
    constants: &[WgslConst { name: "CQ", value: 96 }],
};

/// Largest head dim the kernels hold in registers (`NQ = dh/4 ≤ 64`).
pub const MAX_HEAD_DIM: usize = 256;

/// Multi-head attention `softmax(q·kᵀ·scale)·v` per head, optionally with RoPE2D on q and k.
#[derive(Debug, Clone)]
pub struct Attention {
    /// Queries.
    pub nq: usize,
    /// Keys (and values).
    pub nk: usize,
    /// Heads.
    pub heads: usize,
    /// Head dimension (a multiple of 4).
    pub dh: usize,
    /// Score scale.
    pub scale: f32,
    /// RoPE2D base, when q and k are rotated.
    pub rope: Option<f32>,
    /// Inputs are `[qkv (, pos)]` instead of `[q, k, v (, qpos, kpos)]`.
    pub fused: bool,
    /// Force a tuning (tests of both kernels); `None` = the device's.
    pub tuning: Option<Tuning>,
    /// `false` keeps q, k, v in storage buffers where the texture kernel would apply (tests of
    /// both lavapipe kernels).
    pub allow_texture: bool,
}

/// Head dims up to this use the unrolled lavapipe kernel (`attention_lavapipe_body`, NQ ≤ 24 =
/// `QS` in attention_common.wgsl): the FFM's 96-dim heads included.
const CPU_UNROLLED_MAX_DH: usize = 96;

/// Elements per row stride that make a token row whole 256-byte rows of rgba32float texels (the
/// buffer-to-texture copy's row pitch).
const TEXTURE_STRIDE_MULTIPLE: usize = 64;

/// Whether an attention of `c` channels per q/k/v row (`3c`-element rows for the fused qkv) with
/// head dim `dh` over `rows` query or key rows takes `attention_texture` on this tuning and
/// texture limit.
pub fn texture_path_ok(tuning: Tuning, c: usize, dh: usize, rows: usize, max_texture_dim: u32) -> bool {
    tuning == Tuning::Lavapipe
        && dh <= CPU_UNROLLED_MAX_DH
        && c.is_multiple_of(TEXTURE_STRIDE_MULTIPLE)
        && rows <= max_texture_dim as usize
}

fn kernel(tuning: Tuning, dh: usize, rope: bool, texture: bool) -> Kernel {
    let (family, entry) = match tuning {
        Tuning::Lavapipe if texture => (&ATTENTION_TEXTURE, "attention_texture"),
        Tuning::Lavapipe if dh <= CPU_UNROLLED_MAX_DH => (&ATTENTION, "attention_lavapipe"),
        Tuning::Lavapipe => (&ATTENTION, "attention_lavapipe_loop"),
        Tuning::Gpu => (&ATTENTION, "attention_gpu"),
    };
    Kernel::new(family, entry)
        .with("NQ", (dh / 4) as u32)
        .with("ROPE", rope as u32)
}

/// Queries per workgroup of each entry point (attention.wgsl: CQ, 8 lanes × QL, GQ), from the
/// declared constants the contract test checks against the shader.
fn queries_per_workgroup(kernel: &Kernel) -> usize {
    let c = |name| ATTENTION.constant(name) as usize;
    match kernel.entry {
        "attention_lavapipe" => c("CQ"),
        "attention_texture" => ATTENTION_TEXTURE.constant("CQ") as usize,
        "attention_lavapipe_loop" => kernel.entry_point().workgroup_size[0] as usize * c("QL"),
        _ => c("GQ"),
    }
}

/// Every pipeline variant the op can select (validated by naga).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v = Vec::new();
    for t in [Tuning::Lavapipe, Tuning::Gpu] {
        for dh in (4..=MAX_HEAD_DIM).step_by(4) {
            for rope in [false, true] {
                v.push(kernel(t, dh, rope, false));
                if t == Tuning::Lavapipe && dh <= CPU_UNROLLED_MAX_DH {
                    v.push(kernel(t, dh, rope, true));
                }
            }
        }
    }
    v
}

impl Attention {
    fn c(&self) -> usize {
        self.heads * self.dh
    }
}

impl Op for Attention {
    fn kind(&self) -> &'static str {
        "attention"
    }
    fn flops(&self, _: &[TensorMeta], _: &TensorMeta) -> u64 {
        // QKᵀ and P·V: 2 multiply-adds per (query, key, channel).
        4 * (self.nq * self.nk * self.c()) as u64
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        // Query rows (q, qpos) follow the output rows; keys, values and their positions are read
        // whole. The fused qkv holds the keys and values of every token in the same rows as the
        // queries, so it is bound whole and only the output is windowed.
        if !self.fused && (input == 0 || input == 3) {
            InputRows::Rows(out)
        } else {
            InputRows::Whole
        }
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        let c = self.c();
        let ch = &ctx.chunk;
        let rows = ch.out_rows;
        let rope = self.rope.is_some();
        // (q_base, q_stride, k_base, k_stride, v_base, v_stride, qpos_base)
        let (qb, qs, kb, ks, vb, vs, pb) = if self.fused {
            let s = 3 * c;
            (ch.out_row0 * s, s, c, s, 2 * c, s, ch.out_row0 * 2)
        } else {
            let pb = if rope { ch.inputs[3].1 as usize } else { 0 };
            (ch.inputs[0].1 as usize, c, 0, c, 0, c, pb)
        };
        // The kernels read q/k/v/out as vec4 and positions as vec2, so every element offset must
        // be a multiple of 4 (positions: 2). It is: C and dh are multiples of 4, and a window
        // offset is a row start (a multiple of 16 bytes; 8 for positions) modulo the storage
        // alignment, a power of two.
        debug_assert!(
            qb % 4 == 0 && ch.out_off.is_multiple_of(4) && c.is_multiple_of(4) && pb % 2 == 0,
            "attention: misaligned chunk offsets q {qb}, out {}, qpos {pb}",
            ch.out_off
        );
        let log2_base = self.rope.map_or(0.0, |b| (b as f64).log2() as f32);
        let params = AttentionParams {
            nq: u32_of(rows),
            nk: u32_of(self.nk),
            heads: u32_of(self.heads),
            q_base: u32_of(qb),
            q_stride: u32_of(qs),
            k_base: u32_of(kb),
            k_stride: u32_of(ks),
            v_base: u32_of(vb),
            v_stride: u32_of(vs),
            qpos_base: u32_of(pb),
            kpos_base: 0,
            o_base: ch.out_off,
            o_stride: u32_of(c),
            scale: (self.scale as f64 * std::f64::consts::LOG2_E) as f32,
            log2_base,
            _pad: 0,
        };
        let bindings = if self.fused {
            let pos = if rope { 1 } else { 0 };
            vec![
                Bind::Input(0),
                Bind::Input(0),
                Bind::Input(0),
                Bind::Input(pos),
                Bind::Input(pos),
                Bind::Output,
            ]
        } else {
            let (qp, kp) = if rope { (3, 4) } else { (0, 0) };
            vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Input(2),
                Bind::Input(qp),
                Bind::Input(kp),
                Bind::Output,
            ]
        };
        let texture = self.allow_texture && texture_path_ok(tuning, c, self.dh, rows.max(self.nk), ctx.max_texture_dim);
        let kernel = kernel(tuning, self.dh, rope, texture);
        let per = queries_per_workgroup(&kernel);
        let grid = grid_1d(rows.div_ceil(per) * self.heads);
        if !texture {
            return vec![Launch::new(kernel, &params, bindings, grid)];
        }
        // One texture row per token row: the row part of each base goes into the texture's
        // offset, the column part stays in the params (attention_texture.wgsl).
        let view = |input: usize, base: usize, stride: usize, height: usize| {
            let row0 = base / stride * stride;
            (
                Bind::Texture {
                    input,
                    offset: u32_of(row0),
                    width: u32_of(stride / 4),
                    height: u32_of(height),
                },
                u32_of(base - row0),
            )
        };
        let (q_in, k_in, v_in) = if self.fused { (0, 0, 0) } else { (0, 1, 2) };
        let (qt, q_col) = view(q_in, qb, qs, rows);
        let (kt, k_col) = view(k_in, kb, ks, self.nk);
        let (vt, v_col) = view(v_in, vb, vs, self.nk);
        let params = AttentionParams {
            q_base: q_col,
            k_base: k_col,
            v_base: v_col,
            ..params
        };
        let mut bindings = bindings;
        bindings[0] = qt;
        bindings[1] = kt;
        bindings[2] = vt;
        vec![Launch::new(kernel, &params, bindings, grid)]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let c = self.c();
        let (q, k, v, qpos, kpos, stride, ko, vo) = if self.fused {
            let qkv = &inputs[0].data[..];
            let pos = self.rope.map(|_| &inputs[1].data[..]);
            (qkv, qkv, qkv, pos, pos, 3 * c, c, 2 * c)
        } else {
            let (qp, kp) = match self.rope {
                Some(_) => (Some(&inputs[3].data[..]), Some(&inputs[4].data[..])),
                None => (None, None),
            };
            (
                &inputs[0].data[..],
                &inputs[1].data[..],
                &inputs[2].data[..],
                qp,
                kp,
                c,
                0,
                0,
            )
        };
        let data = attention_ref(&AttentionRef {
            nq: self.nq,
            nk: self.nk,
            heads: self.heads,
            dh: self.dh,
            scale: self.scale,
            rope: self.rope.map(|b| (qpos.unwrap(), kpos.unwrap(), b)),
            q: (q, 0, stride),
            k: (k, ko, stride),
            v: (v, vo, stride),
        });
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

/// Arguments of [`attention_ref`]: each of q, k, v as (data, column of head 0 channel 0, row
/// stride), so the fused qkv and separate tensors read alike.
pub struct AttentionRef<'a> {
    /// Queries.
    pub nq: usize,
    /// Keys.
    pub nk: usize,
    /// Heads.
    pub heads: usize,
    /// Head dimension.
    pub dh: usize,
    /// Score scale.
    pub scale: f32,
    /// (qpos [Nq, 2], kpos [Nk, 2], base)
    pub rope: Option<(&'a [f32], &'a [f32], f32)>,
    /// Queries: (data, column of head 0 channel 0, row stride).
    pub q: (&'a [f32], usize, usize),
    /// Keys, as `q`.
    pub k: (&'a [f32], usize, usize),
    /// Values, as `q`.
    pub v: (&'a [f32], usize, usize),
}

/// CPU reference, in f64, from the formula: RoPE(q), RoPE(k), then scale, softmax over keys, · v.
pub fn attention_ref(a: &AttentionRef) -> Vec<f32> {
    let (dh, c) = (a.dh, a.heads * a.dh);
    let mut out = vec![0f32; a.nq * c];
    let head_row = |(t, col, stride): (&[f32], usize, usize), row: usize, h: usize| -> Vec<f64> {
        let o = row * stride + col + h * dh;
        t[o..o + dh].iter().map(|&x| x as f64).collect()
    };
    let rotate = |mut t: Vec<f64>, pos: Option<&[f32]>, row: usize| -> Vec<f64> {
        if let (Some(p), Some((_, _, base))) = (pos, a.rope) {
            rope_head_ref(&mut t, p[2 * row] as f64, p[2 * row + 1] as f64, base as f64);
        }
        t
    };
    for h in 0..a.heads {
        let keys: Vec<Vec<f64>> = (0..a.nk)
            .map(|m| rotate(head_row(a.k, m, h), a.rope.map(|r| r.1), m))
            .collect();
        let vals: Vec<Vec<f64>> = (0..a.nk).map(|m| head_row(a.v, m, h)).collect();
        for n in 0..a.nq {
            let q = rotate(head_row(a.q, n, h), a.rope.map(|r| r.0), n);
            let s: Vec<f64> = keys
                .iter()
                .map(|k| a.scale as f64 * q.iter().zip(k).map(|(x, y)| x * y).sum::<f64>())
                .collect();
            let mx = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = s.iter().map(|x| (x - mx).exp()).collect();
            let z: f64 = e.iter().sum();
            for d in 0..dh {
                let o: f64 = e.iter().zip(&vals).map(|(p, v)| p * v[d]).sum();
                out[n * c + h * dh + d] = (o / z) as f32;
            }
        }
    }
    out
}

fn check_tokens(g: &Graph, t: TensorId, what: &str) -> std::result::Result<(usize, usize), String> {
    let m = g.meta(t);
    if m.shape.len() != 2 || m.dtype != DType::F32 {
        return Err(format!(
            "{what} must be f32 [N, C], got {} {:?}",
            m.dtype.name(),
            m.shape
        ));
    }
    Ok((m.shape[0], m.shape[1]))
}

fn check_common(c: usize, heads: usize, scale: f32) -> std::result::Result<usize, String> {
    let dh = check_heads(c, heads)?;
    if dh > MAX_HEAD_DIM {
        return Err(format!(
            "head dim {dh} (= {c} channels / {heads} heads) exceeds the supported {MAX_HEAD_DIM}"
        ));
    }
    if !scale.is_finite() {
        return Err(format!("scale must be finite, got {scale}"));
    }
    Ok(dh)
}

fn check_base(base: f32) -> std::result::Result<(), String> {
    if base.is_finite() && base > 0.0 {
        Ok(())
    } else {
        Err(format!("RoPE base must be a positive number, got {base}"))
    }
}

impl Graph {
    /// Multi-head attention of separate `q [Nq, C]`, `k [Nk, C]`, `v [Nk, C]` with `heads` heads
    /// (channel `h·dh + d`): `softmax(scale · RoPE(q_h) · RoPE(k_h)ᵀ) · v_h`, concatenated over
    /// heads. `rope = Some((qpos [Nq, 2], kpos [Nk, 2], base))` rotates q and k (never v).
    #[allow(clippy::too_many_arguments)]
    pub fn attention(
        &mut self,
        name: &str,
        q: TensorId,
        k: TensorId,
        v: TensorId,
        heads: usize,
        scale: f32,
        rope: Option<(TensorId, TensorId, f32)>,
    ) -> Result<TensorId> {
        self.attention_ext(name, q, k, v, heads, scale, rope, None, true)
    }

    /// [`Graph::attention`] with an optional forced kernel tuning; `allow_texture: false` keeps
    /// the storage-buffer kernel where `attention_texture` would apply.
    #[allow(clippy::too_many_arguments)]
    pub fn attention_ext(
        &mut self,
        name: &str,
        q: TensorId,
        k: TensorId,
        v: TensorId,
        heads: usize,
        scale: f32,
        rope: Option<(TensorId, TensorId, f32)>,
        tuning: Option<Tuning>,
        allow_texture: bool,
    ) -> Result<TensorId> {
        self.metas(&[q, k, v])?;
        if let Some((qp, kp, _)) = rope {
            self.metas(&[qp, kp])?;
        }
        let err = |m: String| Error::shape("attention", name, m);
        let (nq, c) = check_tokens(self, q, "q").map_err(err)?;
        let (nk, ck) = check_tokens(self, k, "k").map_err(err)?;
        let (nv, cv) = check_tokens(self, v, "v").map_err(err)?;
        if ck != c || cv != c || nv != nk {
            return Err(err(format!(
                "q {:?}, k {:?}, v {:?}: k and v must be [Nk, C] with the C of q",
                [nq, c],
                [nk, ck],
                [nv, cv]
            )));
        }
        let dh = check_common(c, heads, scale).map_err(err)?;
        let mut inputs = vec![q, k, v];
        if let Some((qp, kp, base)) = rope {
            check_base(base).map_err(err)?;
            check_pos(self, qp, nq).map_err(|m| err(format!("qpos for q {:?}: {m}", [nq, c])))?;
            check_pos(self, kp, nk).map_err(|m| err(format!("kpos for k {:?}: {m}", [nk, c])))?;
            inputs.extend([qp, kp]);
        }
        let op = Attention {
            nq,
            nk,
            heads,
            dh,
            scale,
            rope: rope.map(|r| r.2),
            fused: false,
            tuning,
            allow_texture,
        };
        self.add_node(name, Arc::new(op), &inputs, &[nq, c])
    }

    /// Self-attention straight from the fused `qkv [N, 3C]` (rows `[q | k | v]`, each head-major,
    /// docs/model.md §5); `rope = Some((pos [N, 2], base))` rotates q and k at the same positions.
    /// Output `[N, C]`.
    pub fn attention_qkv(
        &mut self,
        name: &str,
        qkv: TensorId,
        heads: usize,
        scale: f32,
        rope: Option<(TensorId, f32)>,
    ) -> Result<TensorId> {
        self.attention_qkv_ext(name, qkv, heads, scale, rope, None, true)
    }

    /// [`Graph::attention_qkv`] with an optional forced kernel tuning and texture choice (as
    /// [`Graph::attention_ext`]).
    pub fn attention_qkv_ext(
        &mut self,
        name: &str,
        qkv: TensorId,
        heads: usize,
        scale: f32,
        rope: Option<(TensorId, f32)>,
        tuning: Option<Tuning>,
        allow_texture: bool,
    ) -> Result<TensorId> {
        self.metas(&[qkv])?;
        if let Some((p, _)) = rope {
            self.metas(&[p])?;
        }
        let err = |m: String| Error::shape("attention", name, m);
        let (n, c3) = check_tokens(self, qkv, "qkv").map_err(err)?;
        if c3 % 3 != 0 {
            return Err(err(format!(
                "qkv {:?} must be [N, 3C] = [q | k | v]; {c3} is not a multiple of 3",
                [n, c3]
            )));
        }
        let c = c3 / 3;
        let dh = check_common(c, heads, scale).map_err(|m| err(format!("qkv {:?}: {m}", [n, c3])))?;
        let mut inputs = vec![qkv];
        if let Some((p, base)) = rope {
            check_base(base).map_err(err)?;
            check_pos(self, p, n).map_err(|m| err(format!("pos for qkv {:?}: {m}", [n, c3])))?;
            inputs.push(p);
        }
        let op = Attention {
            nq: n,
            nk: n,
            heads,
            dh,
            scale,
            rope: rope.map(|r| r.1),
            fused: true,
            tuning,
            allow_texture,
        };
        self.add_node(name, Arc::new(op), &inputs, &[n, c])
    }
}

/// Positions for a case: the row-major grid of width `w` (first `n` tokens), as (name, tensor).
fn case_pos(n: usize, w: usize) -> HostTensor {
    let full = super::rope::grid_positions(n.div_ceil(w), w);
    HostTensor {
        shape: vec![n, 2],
        data: full.data[..2 * n].to_vec(),
    }
}

/// One attention case.
#[derive(Clone, Copy, Debug)]
struct Case {
    nq: usize,
    nk: usize,
    heads: usize,
    dh: usize,
    fused: bool,
    rope: bool,
    /// Input values in [−amp, amp] (larger = peakier softmax).
    amp: f32,
    /// Width of the key position grid (queries use width 5, or 7 for fused qkv).
    grid_w: usize,
    scale: f32,
    tuning: Option<Tuning>,
    /// Whether `attention_texture` may run (`false`: the storage kernel, always).
    texture: bool,
}

fn push_case(v: &mut Vec<OpCase>, cs: Case) {
    use super::cases::{rand_input, Tol};
    let Case {
        nq,
        nk,
        heads,
        dh,
        fused,
        rope,
        amp,
        grid_w,
        scale,
        tuning,
        texture,
    } = cs;
    let c = heads * dh;
    // Which lavapipe kernel the case runs (on a device whose texture limit holds its rows);
    // the GPU tuning has one.
    let path = match tuning {
        Some(Tuning::Gpu) => "",
        _ if texture && texture_path_ok(Tuning::Lavapipe, c, dh, nq.max(nk), u32::MAX) => "/texture",
        _ => "/storage",
    };
    let name = format!(
        "attention/{}{path}/{}/q{nq}k{nk}h{heads}d{dh}{}/amp{amp}/scale{scale}/w{grid_w}",
        tuning.map_or("device", |t| t.name()),
        if fused { "qkv" } else { "sep" },
        if rope { "+rope" } else { "" },
    );
    v.push(OpCase::new("attention", name, Tol::F32, move |g, rng| {
        let mut ins = Vec::new();
        let base = super::rope::ROPE_BASE;
        let out = if fused {
            let qkv = rand_input(g, rng, &mut ins, "qkv", &[nq, 3 * c], -amp, amp)?;
            let r = if rope {
                let p = g.input("pos", &[nq, 2])?;
                ins.push(("pos".into(), case_pos(nq, 7)));
                Some((p, base))
            } else {
                None
            };
            g.attention_qkv_ext("attn", qkv, heads, scale, r, tuning, texture)?
        } else {
            let q = rand_input(g, rng, &mut ins, "q", &[nq, c], -amp, amp)?;
            let k = rand_input(g, rng, &mut ins, "k", &[nk, c], -amp, amp)?;
            let vv = rand_input(g, rng, &mut ins, "v", &[nk, c], -1.0, 1.0)?;
            let r = if rope {
                let qp = g.input("qpos", &[nq, 2])?;
                let kp = g.input("kpos", &[nk, 2])?;
                ins.push(("qpos".into(), case_pos(nq, 5)));
                ins.push(("kpos".into(), case_pos(nk, grid_w)));
                Some((qp, kp, base))
            } else {
                None
            };
            g.attention_ext("attn", q, k, vv, heads, scale, r, tuning, texture)?
        };
        Ok((ins, out))
    }));
}

/// Op cases: self (fused and separate) and cross attention, odd token counts (not multiples of
/// 8/16), size-1 edges, head dims 4 to 128, with and without RoPE, both tunings, and on
/// lavapipe both the storage and the texture kernel wherever the texture kernel applies (C a
/// multiple of 64: the contiguous and the quarter layout, fused and separate, ragged query
/// blocks); the network's encoder self-attention (576 tokens × 16 heads × 64, RoPE) and decoder
/// cross-attention (576 × 12 heads × 64) in the perf table.
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::TUNINGS;
    let mut v = Vec::new();
    let case = |nq, nk, heads, dh, fused, rope, amp: f32, tuning| {
        let scale = 1.0 / (dh as f32).sqrt();
        Case {
            nq,
            nk,
            heads,
            dh,
            fused,
            rope,
            amp,
            grid_w: 9,
            scale,
            tuning,
            texture: true,
        }
    };
    // Every lavapipe case whose shape the texture kernel takes also runs on the storage kernel.
    let push = |v: &mut Vec<OpCase>, cs: Case| {
        push_case(v, cs);
        let c = cs.heads * cs.dh;
        if cs.tuning == Some(Tuning::Lavapipe)
            && texture_path_ok(Tuning::Lavapipe, c, cs.dh, cs.nq.max(cs.nk), u32::MAX)
        {
            push_case(v, Case { texture: false, ..cs });
        }
    };
    match mode {
        Mode::Test => {
            for t in TUNINGS {
                let t = Some(t);
                for cs in [
                    case(1, 1, 1, 4, false, false, 1.0, t),
                    case(1, 1, 1, 4, true, true, 1.0, t),
                    case(7, 7, 3, 4, true, false, 1.0, t),
                    case(37, 37, 2, 24, true, true, 2.0, t),
                    case(19, 45, 4, 32, false, true, 2.0, t),
                    case(45, 3, 3, 32, false, true, 1.0, t),
                    case(50, 50, 2, 64, true, true, 2.0, t),
                    case(70, 33, 3, 64, false, true, 1.5, t),
                    case(17, 130, 1, 64, false, false, 3.0, t),
                    case(9, 9, 5, 8, false, true, 1.0, t),
                    case(29, 29, 2, 48, true, true, 1.0, t),
                    case(13, 22, 2, 24, false, false, 1.0, t),
                    // dh 96: the largest of the unrolled lavapipe kernel (G = 6 with RoPE); dh > 96:
                    // the loop kernel. (On lavapipe each of these compiles for ~15–25 s: few cases.)
                    case(11, 19, 1, 96, false, true, 1.0, t),
                    case(11, 19, 1, 128, false, true, 1.0, t),
                ] {
                    push(&mut v, cs);
                }
                // A peaked softmax: large scale.
                let mut cs = case(23, 41, 2, 16, false, true, 2.0, t);
                cs.scale = 2.0;
                push(&mut v, cs);
                // Wide grid: x positions up to 63 (large RoPE angles).
                let mut cs = case(40, 130, 2, 64, false, true, 1.0, t);
                cs.grid_w = 64;
                push(&mut v, cs);
            }
            // Shapes for the texture kernel (C % 64 == 0): the quarter layout (dh 24 and 4 with
            // RoPE), dh 16/32/48 contiguous, fused and separate, no RoPE, more than one query
            // block (97 > 96 queries) with a ragged last block.
            let t = Some(Tuning::Lavapipe);
            for cs in [
                case(37, 37, 8, 24, true, true, 2.0, t),
                case(5, 11, 16, 4, false, true, 1.0, t),
                case(97, 31, 4, 16, false, true, 1.5, t),
                case(33, 33, 2, 32, true, false, 1.0, t),
                case(21, 64, 4, 48, false, true, 1.0, t),
                case(130, 130, 1, 64, true, true, 1.0, t),
            ] {
                push(&mut v, cs);
            }
            // The FFM's heads, 8 × 96 without RoPE, on the texture kernel only: the storage
            // kernel runs the same body at dh 96 above.
            push_case(&mut v, case(29, 41, 8, 96, false, false, 1.5, t));
            push_case(&mut v, case(21, 29, 2, 32, false, true, 1.0, None));
        }
        Mode::Perf => {
            // Encoder self-attention (fused qkv, RoPE), decoder cross-attention (RoPE) and the
            // FFM's cross-attention (8 × 96, no RoPE), on the device's kernel and, on lavapipe, the
            // storage kernel beside it.
            for cs in [
                case(576, 576, 16, 64, true, true, 1.0, None),
                case(576, 576, 12, 64, false, true, 1.0, None),
                case(576, 576, 8, 96, false, false, 1.0, None),
            ] {
                push_case(&mut v, cs);
                push_case(&mut v, Case { texture: false, ..cs });
            }
        }
    }
    v
}
