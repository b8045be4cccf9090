//! Softmax over the last dimension, max-subtracted, f32 (docs/model.md §5, §15.2: softmax over keys).
//! Shader: `shaders/softmax.wgsl`.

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
    /// `Params` of `shaders/softmax.wgsl`.
    pub struct SoftmaxParams {
        /// `rows`.
        pub rows: u32,
        /// `c`.
        pub c: u32,
        /// `off_x`.
        pub off_x: u32,
        /// `off_o`.
        pub off_o: u32,
    }
}

/// Bindings shared by entry points of `softmax` (params first).
const SOFTMAX_BINDINGS: [Binding; 3] = [Binding::PARAMS, Binding::read(1), Binding::read_write(2)];

/// `shaders/softmax.wgsl`.
pub static SOFTMAX: KernelFamily = KernelFamily {
    name: "softmax",
    source: crate::wgsl_source!("common", "softmax"),
    entries: &[
        EntryPoint::new("softmax_lavapipe", SoftmaxParams::LAYOUT, &SOFTMAX_BINDINGS, [8, 1, 1]),
        EntryPoint::new("softmax_gpu", SoftmaxParams::LAYOUT, &SOFTMAX_BINDINGS, [64, 1, 1]),
    ],
    constants: &[WgslConst {
        name: "CPU_WG",
        value: 8,
    }],
};

/// Softmax of every row (all leading indices) of a tensor over its last dimension `c`.
#[derive(Debug, Clone)]
pub struct Softmax {
    /// Softmax dimension (the last).
    pub c: usize,
    /// Rank ≥ 2: a chunk of first-dimension rows is a whole number of softmax rows.
    pub split: bool,
    /// Force a tuning (tests of both kernels); `None` = the device's.
    pub tuning: Option<Tuning>,
}

/// Rows per lavapipe workgroup (one per lane).
const CPU_WG: usize = SOFTMAX.constant("CPU_WG") as usize;

fn kernel(tuning: Tuning) -> Kernel {
    match tuning {
        Tuning::Lavapipe => Kernel::new(&SOFTMAX, "softmax_lavapipe"),
        Tuning::Gpu => Kernel::new(&SOFTMAX, "softmax_gpu"),
    }
}

/// Every pipeline variant (both tunings).
pub fn all_kernels() -> Vec<Kernel> {
    vec![kernel(Tuning::Lavapipe), kernel(Tuning::Gpu)]
}

/// CPU reference: f64, max-subtracted.
pub fn softmax_ref(x: &[f32], c: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks(c) {
        let m = row.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v as f64));
        let e: Vec<f64> = row.iter().map(|&v| (v as f64 - m).exp()).collect();
        let s: f64 = e.iter().sum();
        out.extend(e.iter().map(|v| (v / s) as f32));
    }
    out
}

impl Op for Softmax {
    fn kind(&self) -> &'static str {
        "softmax"
    }
    fn flops(&self, _: &[TensorMeta], out: &TensorMeta) -> u64 {
        // max, subtract, exp (counted as one), sum, scale.
        5 * out.numel() as u64
    }
    fn splittable(&self) -> bool {
        self.split
    }
    fn input_rows(&self, _input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        InputRows::Rows(out)
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let tuning = self.tuning.unwrap_or(ctx.tuning);
        let rows = if self.split {
            ctx.chunk.out_rows * ctx.output.row_elems() / self.c
        } else {
            ctx.output.numel() / self.c
        };
        let params = SoftmaxParams {
            rows: u32_of(rows),
            c: u32_of(self.c),
            off_x: ctx.chunk.inputs[0].1,
            off_o: ctx.chunk.out_off,
        };
        let groups = match tuning {
            Tuning::Lavapipe => rows.div_ceil(CPU_WG),
            Tuning::Gpu => rows,
        };
        vec![Launch::new(
            kernel(tuning),
            &params,
            vec![Bind::Input(0), Bind::Output],
            grid_1d(groups),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        HostTensor {
            shape: output.shape.clone(),
            data: softmax_ref(&inputs[0].data, self.c),
        }
    }
}

impl Graph {
    /// Softmax of `x` over its last dimension.
    pub fn softmax(&mut self, name: &str, x: TensorId) -> Result<TensorId> {
        self.softmax_ext(name, x, None)
    }

    /// [`Graph::softmax`] with a forced kernel tuning (`None` = the device's).
    pub fn softmax_ext(&mut self, name: &str, x: TensorId, tuning: Option<Tuning>) -> Result<TensorId> {
        let m = self.metas(&[x])?.remove(0);
        if m.dtype != DType::F32 {
            return Err(Error::shape(
                "softmax",
                name,
                format!("the input {:?} must be f32", m.shape),
            ));
        }
        let op = Softmax {
            c: *m.shape.last().unwrap(),
            split: m.shape.len() >= 2,
            tuning,
        };
        self.add_node(name, Arc::new(op), &[x], &m.shape)
    }
}

/// Op cases: odd row lengths, rows of one element, wide logit ranges (large positive and
/// negative values, where an unshifted exp would overflow), both tunings; the perf table has the
/// attention score shape (16 heads × 576 queries, 576 keys).
pub fn cases(mode: super::cases::Mode) -> Vec<super::cases::OpCase> {
    use super::cases::{rand_input, Mode, OpCase, Tol, TUNINGS};
    let mut v = Vec::new();
    let mut push = |shape: Vec<usize>, lo: f32, hi: f32, tuning: Option<Tuning>| {
        let name = format!(
            "softmax/{}/{}/[{lo},{hi}]",
            tuning.map_or("device", |t| t.name()),
            format!("{shape:?}").replace(' ', "")
        );
        v.push(OpCase::new("softmax", name, Tol::F32, move |g, rng| {
            let mut ins = Vec::new();
            let x = rand_input(g, rng, &mut ins, "x", &shape, lo, hi)?;
            Ok((ins, g.softmax_ext("sm", x, tuning)?))
        }));
    };
    match mode {
        Mode::Test => {
            let shapes: [&[usize]; 6] = [&[1, 1], &[5, 1], &[7, 13], &[3, 4, 37], &[65, 129], &[9, 576]];
            for s in shapes {
                for t in TUNINGS {
                    push(s.to_vec(), -4.0, 4.0, Some(t));
                }
            }
            for t in TUNINGS {
                push(vec![13, 200], 80.0, 120.0, Some(t));
                push(vec![6, 67], -150.0, 30.0, Some(t));
            }
            push(vec![10, 33], -3.0, 3.0, None);
        }
        Mode::Perf => push(vec![16 * 576, 576], -4.0, 4.0, None),
    }
    v
}
