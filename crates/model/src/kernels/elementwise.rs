//! The model-specific elementwise ops: HuPrior3R's gated fusion and DUSt3R's output
//! post-processing (docs/model.md §8), one kernel each in `shaders/model_elementwise.wgsl`, with
//! their CPU references (f64) and op cases.

use std::ops::Range;
use std::sync::Arc;

use huprior3r_core::{DType, HostTensor};
use huprior3r_engine::graph::{Graph, TensorId};
use huprior3r_engine::kernel::{
    grid_1d, u32_of, Bind, Binding, EntryPoint, InputRows, Kernel, KernelFamily, KernelParams, Launch, LaunchCtx, Op,
    TensorMeta, WgslConst,
};
use huprior3r_engine::kernel_params;
use huprior3r_engine::ops::cases::{rand_input, Mode, OpCase, Tol};
use huprior3r_engine::ops::elementwise::sigmoid_ref;
use huprior3r_engine::{Error, Result};

kernel_params! {
    /// `Params` of `shaders/model_elementwise.wgsl`.
    pub struct ModelElementwiseParams {
        /// Elements (post-processing: pixels) of this launch.
        pub n: u32,
        /// Element offset of the first input.
        pub off0: u32,
        /// Element offset of the second input (gated fusion: the gate).
        pub off1: u32,
        /// Element offset of the third input (gated fusion: b).
        pub off2: u32,
        /// Element offset of the output.
        pub off_out: u32,
        /// Padding to 16 bytes.
        pub _pad0: u32,
        /// Padding to 16 bytes.
        pub _pad1: u32,
        /// Padding to 16 bytes.
        pub _pad2: u32,
    }
}

/// `shaders/model_elementwise.wgsl`.
pub static MODEL_ELEMENTWISE: KernelFamily = KernelFamily {
    name: "model_elementwise",
    source: huprior3r_engine::wgsl_source!("common", "model_elementwise"),
    entries: &[
        EntryPoint::new(
            "gated_fusion",
            ModelElementwiseParams::LAYOUT,
            &[
                Binding::PARAMS,
                Binding::read(1),
                Binding::read(2),
                Binding::read(3),
                Binding::read_write(4),
            ],
            [256, 1, 1],
        ),
        EntryPoint::new(
            "dust3r_post",
            ModelElementwiseParams::LAYOUT,
            &[Binding::PARAMS, Binding::read(1), Binding::read_write(4)],
            [256, 1, 1],
        ),
    ],
    constants: &[WgslConst { name: "WG", value: 256 }],
};

/// Threads per workgroup (one element, or one pixel, each).
const WG: usize = MODEL_ELEMENTWISE.constant("WG") as usize;

/// A model-specific elementwise op.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelElementwise {
    /// `a + sigmoid(g) ⊙ b`.
    GatedFusion,
    /// DUSt3R post-processing over `[..., 4]` maps (exp depth mode, 1 + exp confidence).
    Dust3rPost,
}

/// Every pipeline variant of the family.
pub(crate) fn all_kernels() -> Vec<Kernel> {
    vec![
        Kernel::new(&MODEL_ELEMENTWISE, "gated_fusion"),
        Kernel::new(&MODEL_ELEMENTWISE, "dust3r_post"),
    ]
}

/// Gated fusion of one element, in f64.
pub fn gated_fusion_ref(a: f64, g: f64, b: f64) -> f64 {
    a + sigmoid_ref(g) * b
}

/// DUSt3R post-processing of one pixel (x, y, z, c), in f64.
pub fn dust3r_post_ref(v: [f64; 4]) -> [f64; 4] {
    let d = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let s = d.exp_m1() / d.max(1e-8);
    [v[0] * s, v[1] * s, v[2] * s, 1.0 + v[3].exp()]
}

impl Op for ModelElementwise {
    fn kind(&self) -> &'static str {
        match self {
            ModelElementwise::GatedFusion => "gated_fusion",
            ModelElementwise::Dust3rPost => "dust3r_post",
        }
    }
    fn flops(&self, _: &[TensorMeta], out: &TensorMeta) -> u64 {
        let n = out.numel() as u64;
        match self {
            ModelElementwise::GatedFusion => 4 * n,
            ModelElementwise::Dust3rPost => 5 * n,
        }
    }
    fn splittable(&self) -> bool {
        true
    }
    fn input_rows(&self, _input: usize, out: Range<usize>, _inputs: &[TensorMeta]) -> InputRows {
        InputRows::Rows(out)
    }
    fn launches(&self, ctx: &LaunchCtx) -> Vec<Launch> {
        let c = &ctx.chunk;
        let mut n = c.out_rows * ctx.output.row_elems();
        let off = |i: usize| c.inputs.get(i).map_or(0, |x| x.1);
        let (entry, bindings) = match self {
            ModelElementwise::GatedFusion => (
                "gated_fusion",
                vec![Bind::Input(0), Bind::Input(1), Bind::Input(2), Bind::Output],
            ),
            ModelElementwise::Dust3rPost => {
                n /= 4;
                (
                    "dust3r_post",
                    vec![Bind::Input(0), Bind::Input(0), Bind::Input(0), Bind::Output],
                )
            }
        };
        let params = ModelElementwiseParams {
            n: u32_of(n),
            off0: off(0),
            off1: off(1),
            off2: off(2),
            off_out: c.out_off,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        vec![Launch::new(
            Kernel::new(&MODEL_ELEMENTWISE, entry),
            &params,
            bindings,
            grid_1d(n.div_ceil(WG)),
        )]
    }
    fn reference(&self, inputs: &[&HostTensor], output: &TensorMeta) -> HostTensor {
        let x = &inputs[0].data;
        let data: Vec<f32> = match self {
            ModelElementwise::GatedFusion => {
                let (g, b) = (&inputs[1].data, &inputs[2].data);
                (0..x.len())
                    .map(|i| gated_fusion_ref(x[i] as f64, g[i] as f64, b[i] as f64) as f32)
                    .collect()
            }
            ModelElementwise::Dust3rPost => x
                .chunks(4)
                .flat_map(|p| dust3r_post_ref([p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64]).map(|v| v as f32))
                .collect(),
        };
        HostTensor {
            shape: output.shape.clone(),
            data,
        }
    }
}

fn check_f32(g: &Graph, op: &'static str, name: &str, ts: &[TensorId]) -> Result<()> {
    for &t in ts {
        if g.meta(t).dtype != DType::F32 {
            return Err(Error::shape(op, name, "inputs must be f32"));
        }
    }
    Ok(())
}

/// [`ModelKernels::gated_fusion`](super::ModelKernels::gated_fusion).
pub(crate) fn gated_fusion(g: &mut Graph, name: &str, a: TensorId, gate: TensorId, b: TensorId) -> Result<TensorId> {
    check_f32(g, "gated_fusion", name, &[a, gate, b])?;
    let s = g.shape(a).to_vec();
    for (what, t) in [("gate", gate), ("b", b)] {
        if g.shape(t) != s.as_slice() {
            return Err(Error::shape(
                "gated_fusion",
                name,
                format!("{what} {:?} differs from a {s:?}", g.shape(t)),
            ));
        }
    }
    g.add_node(name, Arc::new(ModelElementwise::GatedFusion), &[a, gate, b], &s)
}

/// [`ModelKernels::dust3r_post`](super::ModelKernels::dust3r_post).
pub(crate) fn dust3r_post(g: &mut Graph, name: &str, x: TensorId) -> Result<TensorId> {
    check_f32(g, "dust3r_post", name, &[x])?;
    let s = g.shape(x).to_vec();
    if *s.last().unwrap() != 4 {
        return Err(Error::shape(
            "dust3r_post",
            name,
            format!("last dim must be 4 (x, y, z, conf), got {s:?}"),
        ));
    }
    g.add_node(name, Arc::new(ModelElementwise::Dust3rPost), &[x], &s)
}

/// Op cases: the shapes the engine's elementwise family used for these ops before they moved.
pub(crate) fn cases(mode: Mode) -> Vec<OpCase> {
    use super::ModelKernels;
    const FAMILY: &str = "model_elementwise";
    let shapes: Vec<Vec<usize>> = match mode {
        Mode::Test => vec![vec![1], vec![7, 13], vec![3, 5, 37], vec![257, 3]],
        Mode::Perf => vec![vec![576, 4096]],
    };
    let mut v = Vec::new();
    for s in shapes {
        let tag = format!("{s:?}").replace(' ', "");
        v.push(OpCase::new(
            FAMILY,
            format!("gated_fusion/{tag}"),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                let a = rand_input(g, rng, &mut ins, "a", &s, -2.0, 2.0)?;
                let gt = rand_input(g, rng, &mut ins, "g", &s, -8.0, 8.0)?;
                let b = rand_input(g, rng, &mut ins, "b", &s, -2.0, 2.0)?;
                Ok((ins, g.gated_fusion("op", a, gt, b)?))
            },
        ));
    }
    let post_shapes: Vec<Vec<usize>> = match mode {
        Mode::Test => vec![vec![3, 5, 4], vec![48, 64, 4]],
        Mode::Perf => vec![vec![288, 512, 4]],
    };
    for s in post_shapes {
        let tag = format!("{s:?}").replace(' ', "");
        v.push(OpCase::new(
            FAMILY,
            format!("dust3r_post/{tag}"),
            Tol::F32,
            move |g, rng| {
                let mut ins = Vec::new();
                // Norms from ~0 (the expm1 cancellation region) up to ~5 (points ~150 away).
                let x = rand_input(g, rng, &mut ins, "x", &s, -3.0, 3.0)?;
                Ok((ins, g.dust3r_post("op", x)?))
            },
        ));
    }
    v
}
