//! Elementwise ops: GELU / sigmoid / ReLU / copy, and add / mul (with row broadcast). Shader:
//! `shaders/elementwise.wgsl`. The model-specific elementwise kernels (HuPrior3R's gated fusion,
//! DUSt3R's output post-processing) live in the model crate; the references here
//! ([`sigmoid_ref`], [`erf`]) are shared with them.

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
    /// `Params` of `shaders/elementwise.wgsl`.
    pub struct ElementwiseParams {
        /// `n`.
        pub n: u32,
        /// First input.
        pub off0: u32,
        /// Second input (binary b).
        pub off1: u32,
        /// `off_out`.
        pub off_out: u32,
        /// Binary: elements of b (== n, or the last dim when broadcasting).
        pub len_b: u32,
        /// Padding to 16 bytes.
        pub _pad0: u32,
        /// Padding to 16 bytes.
        pub _pad1: u32,
        /// Padding to 16 bytes.
        pub _pad2: u32,
    }
}

/// `shaders/elementwise.wgsl`.
pub static ELEMENTWISE: KernelFamily = KernelFamily {
    name: "elementwise",
    source: crate::wgsl_source!("common", "elementwise"),
    entries: &[
        EntryPoint::new(
            "unary",
            ElementwiseParams::LAYOUT,
            &[Binding::PARAMS, Binding::read(1), Binding::read_write(3)],
            [256, 1, 1],
        ),
        EntryPoint::new(
            "binary",
            ElementwiseParams::LAYOUT,
            &[
                Binding::PARAMS,
                Binding::read(1),
                Binding::read(2),
                Binding::read_write(3),
            ],
            [256, 1, 1],
        ),
    ],
    constants: &[WgslConst { name: "WG", value: 256 }],
};

/// A unary elementwise function (the WGSL `UNARY_OP` values).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unary {
    /// Exact (erf) GELU.
    Gelu = 0,
    /// Logistic sigmoid.
    Sigmoid = 1,
    /// max(x, 0).
    Relu = 2,
    /// Identity (a materialised copy).
    Copy = 3,
}

/// A binary elementwise function (the WGSL `BINARY_OP` values).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    /// a + b.
    Add = 0,
    /// a · b.
    Mul = 1,
}

/// An elementwise op.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Elementwise {
    /// `f(x)`.
    Unary(Unary),
    /// `len_b` = elements of the second operand (all of them, or one row to broadcast).
    Binary {
        /// The function.
        op: Binary,
        /// Elements of `b`.
        len_b: usize,
    },
}

/// Threads per workgroup (one element each).
const WG: usize = ELEMENTWISE.constant("WG") as usize;

/// Every pipeline variant of the family (validated by naga).
pub fn all_kernels() -> Vec<Kernel> {
    let mut v: Vec<Kernel> = [Unary::Gelu, Unary::Sigmoid, Unary::Relu, Unary::Copy]
        .iter()
        .map(|&u| Kernel::new(&ELEMENTWISE, "unary").with("UNARY_OP", u as u32))
        .collect();
    for b in [Binary::Add, Binary::Mul] {
        v.push(Kernel::new(&ELEMENTWISE, "binary").with("BINARY_OP", b as u32));
    }
    v
}

/// Exact GELU in f64, for the references.
pub fn gelu_ref(x: f64) -> f64 {
    0.5 * x * (1.0 + erf(x / std::f64::consts::SQRT_2))
}

/// Sigmoid in f64, for the references.
pub fn sigmoid_ref(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// erf in f64 (W. J. Cody's rational approximations, ~1e-16 relative), for the references.
pub fn erf(x: f64) -> f64 {
    let ax = x.abs();
    let r = if ax < 0.5 {
        let t = x * x;
        let p = [
            3.209_377_589_138_469_5e3,
            3.774_852_376_853_02e2,
            1.138_641_541_510_501_6e2,
            3.161_123_743_870_565_6,
            1.857_777_061_846_031_5e-1,
        ];
        let q = [
            2.844_236_833_439_171e3,
            1.282_616_526_077_372_3e3,
            2.440_246_379_344_441_7e2,
            2.360_129_095_234_412_1e1,
            1.0,
        ];
        let num = (((p[4] * t + p[3]) * t + p[2]) * t + p[1]) * t + p[0];
        let den = (((q[4] * t + q[3]) * t + q[2]) * t + q[1]) * t + q[0];
        return x * num / den;
    } else if ax < 4.0 {
        let p = [
            1.230_339_354_797_997_2e3,
            2.051_078_377_826_071_5e3,
            1.712_047_612_634_070_6e3,
            8.819_522_212_417_69e2,
            2.986_351_381_974_001e2,
            6.611_919_063_714_163e1,
            8.883_149_794_388_376,
            5.641_884_969_886_701e-1,
            2.153_115_354_744_038_5e-8,
        ];
        let q = [
            1.230_339_354_803_749_5e3,
            3.439_367_674_143_721_6e3,
            4.362_619_090_143_247e3,
            3.290_799_235_733_459_7e3,
            1.621_389_574_566_690_3e3,
            5.371_811_018_620_099e2,
            1.176_939_508_913_125e2,
            1.574_492_611_070_983_4e1,
            1.0,
        ];
        let mut num = p[8];
        let mut den = q[8];
        for i in (0..8).rev() {
            num = num * ax + p[i];
            den = den * ax + q[i];
        }
        1.0 - (-ax * ax).exp() * num / den
    } else {
        let t = 1.0 / (ax * ax);
        let p = [
            -6.587_491_615_298_378e-4,
            -1.608_378_514_874_227_5e-2,
            -1.257_817_261_112_292_6e-1,
            -3.603_448_999_498_044_5e-1,
            -3.053_266_349_612_323_4e-1,
            -1.631_538_713_730_709_6e-2,
        ];
        let q = [
            2.335_204_976_268_691_8e-3,
            6.051_834_131_244_132e-2,
            5.279_051_029_514_284e-1,
            1.872_952_849_923_460_4,
            2.568_520_192_289_822,
            1.0,
        ];
        let mut num = p[5];
        let mut den = q[5];
        for i in (0..5).rev() {
            num = num * t + p[i];
            den = den * t + q[i];
        }
        let v = (1.0 / std::f64::consts::PI.sqrt() + t * num / den) / ax;
        1.0 - (-ax * ax).exp() * v
    };
    if x < 0.0 {
        -r
    } else {
        r
    }
}

impl Op for Elementwise {
    fn kind(&self) -> &'static str {
        match self {
            Elementwise::Unary(Unary::Gelu) => "gelu",
            Elementwise::Unary(Unary::Sigmoid) => "sigmoid",
            Elementwise::Unary(Unary::Relu) => "relu",
            Elementwise::Unary(Unary::Copy) => "copy",
            Elementwise::Binary { op: Binary::Add, .. } => "add",
            Elementwise::Binary { op: Binary::Mul, .. } => "mul",
        }
    }
    fn flops(&self, _: &[TensorMeta], out: &TensorMeta) -> u64 {
        let n = out.numel() as u64;
        match self {
            Elementwise::Unary(Unary::Gelu) => 20 * n,
            Elementwise::Unary(_) | Elementwise::Binary { .. } => n,
        }
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, input: usize, out: Range<usize>, inputs: &[TensorMeta]) -> InputRows {
        match self {
            Elementwise::Binary { len_b, .. } if input == 1 && *len_b != inputs[0].numel() => InputRows::Whole,
            _ => InputRows::Rows(out),
        }
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let c = &ctx.chunk;
        let n = c.out_rows * ctx.output.row_elems();
        let off = |i: usize| c.inputs.get(i).map_or(0, |x| x.1);
        let (kernel, bindings, len_b) = match self {
            Elementwise::Unary(u) => (
                Kernel::new(&ELEMENTWISE, "unary").with("UNARY_OP", *u as u32),
                vec![Bind::Input(0), Bind::Input(0), Bind::Output],
                0,
            ),
            Elementwise::Binary { op, len_b } => {
                // A split broadcast operand restarts at element 0 of each row block; the row
                // length divides the chunk's start, so the modulo stays aligned.
                (
                    Kernel::new(&ELEMENTWISE, "binary").with("BINARY_OP", *op as u32),
                    vec![Bind::Input(0), Bind::Input(1), Bind::Output],
                    if *len_b == ctx.inputs[0].numel() { n } else { *len_b },
                )
            }
        };
        let params = ElementwiseParams {
            n: u32_of(n),
            off0: off(0),
            off1: off(1),
            off_out: c.out_off,
            len_b: u32_of(len_b),
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        vec![Launch::new(kernel, &params, bindings, grid_1d(n.div_ceil(WG)))]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let x = &inputs[0].data;
        let data: Vec<f32> = match self {
            Elementwise::Unary(u) => x
                .iter()
                .map(|&v| {
                    let v = v as f64;
                    (match u {
                        Unary::Gelu => gelu_ref(v),
                        Unary::Sigmoid => sigmoid_ref(v),
                        Unary::Relu => v.max(0.0),
                        Unary::Copy => v,
                    }) as f32
                })
                .collect(),
            Elementwise::Binary { op, len_b } => {
                let b = &inputs[1].data;
                x.iter()
                    .enumerate()
                    .map(|(i, &a)| match op {
                        Binary::Add => a + b[i % len_b],
                        Binary::Mul => a * b[i % len_b],
                    })
                    .collect()
            }
        };
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

impl Graph {
    fn check_f32(&self, op: &'static str, name: &str, ts: &[TensorId]) -> Result<()> {
        for &t in ts {
            if self.meta(t).dtype != DType::F32 {
                return Err(Error::shape(op, name, "inputs must be f32"));
            }
        }
        Ok(())
    }

    /// `op(x)` elementwise.
    pub fn unary(&mut self, name: &str, op: Unary, x: TensorId) -> Result<TensorId> {
        self.check_f32("unary", name, &[x])?;
        let shape = self.shape(x).to_vec();
        self.add_node(name, Arc::new(Elementwise::Unary(op)), &[x], &shape)
    }
    /// Exact GELU of `x`.
    pub fn gelu(&mut self, name: &str, x: TensorId) -> Result<TensorId> {
        self.unary(name, Unary::Gelu, x)
    }
    /// Sigmoid of `x`.
    pub fn sigmoid(&mut self, name: &str, x: TensorId) -> Result<TensorId> {
        self.unary(name, Unary::Sigmoid, x)
    }
    /// ReLU of `x`.
    pub fn relu(&mut self, name: &str, x: TensorId) -> Result<TensorId> {
        self.unary(name, Unary::Relu, x)
    }

    /// `a op b` where `b` has `a`'s shape, or is a vector of `a`'s last dimension (broadcast over rows).
    pub fn binary(&mut self, name: &str, op: Binary, a: TensorId, b: TensorId) -> Result<TensorId> {
        let kind = if op == Binary::Add { "add" } else { "mul" };
        self.check_f32(kind, name, &[a, b])?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        let row = sb.len() == 1 && sb[0] == *sa.last().unwrap();
        if sa != sb && !row {
            return Err(Error::shape(
                kind,
                name,
                format!(
                    "shapes {sa:?} and {sb:?} differ (b may also be [{}])",
                    sa.last().unwrap()
                ),
            ));
        }
        let len_b = sb.iter().product();
        self.add_node(name, Arc::new(Elementwise::Binary { op, len_b }), &[a, b], &sa)
    }
    /// `a + b` (see [`Graph::binary`] for the broadcast).
    pub fn add(&mut self, name: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.binary(name, Binary::Add, a, b)
    }
    /// `a · b` (see [`Graph::binary`] for the broadcast).
    pub fn mul(&mut self, name: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.binary(name, Binary::Mul, a, b)
    }
}

/// Op cases (see `ops::cases`).
pub fn cases(mode: Mode) -> Vec<OpCase> {
    use super::cases::{rand_input, Tol};
    let shapes: Vec<Vec<usize>> = match mode {
        Mode::Test => vec![vec![1], vec![7, 13], vec![3, 5, 37], vec![257, 3]],
        Mode::Perf => vec![vec![576, 4096]],
    };
    let mut v = Vec::new();
    for s in shapes {
        let tag = format!("{s:?}").replace(' ', "");
        for u in [Unary::Gelu, Unary::Sigmoid, Unary::Relu, Unary::Copy] {
            let s = s.clone();
            let kind = Elementwise::Unary(u).kind();
            v.push(OpCase::new(
                "elementwise",
                format!("{kind}/{tag}"),
                Tol::F32,
                move |g, rng| {
                    let mut ins = Vec::new();
                    let x = rand_input(g, rng, &mut ins, "x", &s, -6.0, 6.0)?;
                    Ok((ins, g.unary("op", u, x)?))
                },
            ));
        }
        for op in [Binary::Add, Binary::Mul] {
            for bcast in [false, true] {
                let s = s.clone();
                let kind = if op == Binary::Add { "add" } else { "mul" };
                let name = format!("{kind}{}/{tag}", if bcast { "_row" } else { "" });
                v.push(OpCase::new("elementwise", name, Tol::F32, move |g, rng| {
                    let mut ins = Vec::new();
                    let a = rand_input(g, rng, &mut ins, "a", &s, -2.0, 2.0)?;
                    let bs = if bcast { vec![*s.last().unwrap()] } else { s.clone() };
                    let b = rand_input(g, rng, &mut ins, "b", &bs, -2.0, 2.0)?;
                    Ok((ins, g.binary("op", op, a, b)?))
                }));
            }
        }
    }
    v
}
