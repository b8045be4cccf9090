//! A custom graph with the engine alone: input → linear → GELU → layer norm → linear, compiled
//! for the first adapter, run, checked against the ops' CPU references, and profiled.
//!
//! `cargo run -p huprior3r-engine --example custom_graph`

use huprior3r_engine::{DType, Device, DeviceOptions, ExecOptions, Executable, Graph, HostTensor, Result, Rng};

const TOKENS: usize = 64;
const WIDTH: usize = 48;
const HIDDEN: usize = 192;

/// Builds the graph; the weights come from a seeded generator, stored as `dtype`.
fn build(rng: &mut Rng, dtype: DType) -> Result<Graph> {
    let mut g = Graph::new();
    let x = g.input("x", &[TOKENS, WIDTH])?;
    let w1 = g.weight("fc1.w", &rng.tensor(&[WIDTH, HIDDEN], -0.15, 0.15), dtype)?;
    let b1 = g.weight("fc1.b", &rng.tensor(&[HIDDEN], -0.1, 0.1), DType::F32)?;
    let gamma = g.weight("ln.w", &rng.tensor(&[HIDDEN], 0.8, 1.2), DType::F32)?;
    let beta = g.weight("ln.b", &rng.tensor(&[HIDDEN], -0.1, 0.1), DType::F32)?;
    let w2 = g.weight("fc2.w", &rng.tensor(&[HIDDEN, WIDTH], -0.1, 0.1), dtype)?;

    let h = g.linear("fc1", x, w1, Some(b1))?;
    let h = g.gelu("gelu", h)?;
    let h = g.layer_norm("ln", h, gamma, beta, 1e-5)?;
    let y = g.linear("fc2", h, w2, None)?;
    g.output("y", y)?;
    Ok(g)
}

fn max_abs_diff(a: &HostTensor, b: &HostTensor) -> f32 {
    a.data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn main() -> Result<()> {
    let device = Device::new(&DeviceOptions::default())?;
    println!("adapter: {} (tuning {})", device.info().name, device.tuning().name());
    let mut rng = Rng::new(2024);
    let x = rng.tensor(&[TOKENS, WIDTH], -1.0, 1.0);
    let mut worst = 0.0f32;
    for dtype in [DType::F32, DType::F16] {
        let g = build(&mut rng, dtype)?;
        let exe = Executable::compile(&device, &g, &ExecOptions::default())?;
        let got = exe.run(&[("x", &x)])?;
        // The reference sees the f16-rounded weights, as the GPU does.
        let want = g.run_reference(&[("x", &x)])?;
        let err = max_abs_diff(got.get("y")?, &want[0].1);
        let scale = want[0].1.data.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        println!(
            "{} weights: {} nodes, {} launches, {:.1} KB of activations; max |gpu - cpu| = {err:.3e} (outputs up to {scale:.3})",
            dtype.name(),
            g.nodes().len(),
            exe.launch_count(),
            exe.plan().activation_bytes() as f64 / 1e3
        );
        worst = worst.max(err / scale.max(1e-6));
        if dtype == DType::F32 {
            print!("{}", exe.profile(&[("x", &x)])?.table_by_op());
        }
    }
    if worst > 1e-3 {
        eprintln!("the GPU disagrees with the CPU reference: {worst:.3e} of the output scale");
        std::process::exit(1);
    }
    println!("ok: within {worst:.2e} of the output scale");
    Ok(())
}
