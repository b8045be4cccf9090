//! A small end-to-end graph run on the device and checked against the CPU references of its ops:
//! the engine's smoke test and the main job until the network lands (`huprior3r selftest`).

use std::fmt::Write;
use std::time::Instant;

use crate::device::Device;
use crate::error::Result;
use crate::graph::profile::Profile;
use crate::graph::{ExecOptions, Executable, Graph, TensorId};
use crate::ops::cases::{compare, Tol};
use crate::tensor::{DType, HostTensor, Rng};

pub struct Report {
    pub summary: String,
    pub profile: Profile,
    /// `Some(reason)` when an output is outside tolerance.
    pub failure: Option<String>,
}

/// Tokens, width and MLP width of the test block (odd token count on purpose).
const N: usize = 45;
const C: usize = 64;
const HIDDEN: usize = 256;

fn build(rng: &mut Rng) -> Result<(Graph, Vec<(String, HostTensor)>)> {
    let mut g = Graph::new();
    let x = g.input("tokens", &[N, C])?;
    let mut h: TensorId = x;
    for l in 0..2 {
        let p = |s: &str| format!("blocks.{l}.{s}");
        let s = 1.0 / (C as f32).sqrt();
        let w1 = g.weight(&p("mlp.fc1.weight"), &rng.tensor(&[C, HIDDEN], -s, s), DType::F32)?;
        let b1 = g.weight(&p("mlp.fc1.bias"), &rng.tensor(&[HIDDEN], -0.1, 0.1), DType::F32)?;
        let s2 = 1.0 / (HIDDEN as f32).sqrt();
        let w2 = g.weight(&p("mlp.fc2.weight"), &rng.tensor(&[HIDDEN, C], -s2, s2), DType::F16)?;
        let b2 = g.weight(&p("mlp.fc2.bias"), &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
        let a = g.linear_gelu(&p("mlp.fc1"), h, w1, Some(b1))?;
        h = g.linear_residual(&p("mlp.fc2"), a, w2, Some(b2), h)?;
        let gate = g.weight(&p("gate"), &rng.tensor(&[N, C], -2.0, 2.0), DType::F32)?;
        let proj = g.weight(&p("prior.weight"), &rng.tensor(&[C, C], -s, s), DType::F32)?;
        let f = g.linear(&p("prior"), h, proj, None)?;
        h = g.gated_fusion(&p("fuse"), h, gate, f)?;
    }
    let wh = g.weight("head.proj.weight", &rng.tensor(&[C, 4], -0.2, 0.2), DType::F32)?;
    let raw = g.linear("head.proj", h, wh, None)?;
    let out = g.dust3r_post("head.post", raw)?;
    g.output("pts_conf", out)?;
    let inputs = vec![("tokens".to_string(), rng.tensor(&[N, C], -1.0, 1.0))];
    Ok((g, inputs))
}

pub fn run(device: &Device) -> Result<Report> {
    let mut rng = Rng::new(2026);
    let (g, inputs) = build(&mut rng)?;
    let t = Instant::now();
    let exe = Executable::compile(device, &g, &ExecOptions::default())?;
    let compile_ms = t.elapsed().as_secs_f64() * 1e3;
    let ins: Vec<(&str, &HostTensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let t = Instant::now();
    let got = exe.run(&ins)?;
    let first_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    exe.dispatch_all()?;
    let steady_ms = t.elapsed().as_secs_f64() * 1e3;
    let want = g.run_reference(&ins)?;
    let mut summary = String::new();
    let mut failure = None;
    let ct = &exe.compile_times;
    let _ = writeln!(
        summary,
        "graph: {} nodes, {} launches, {} pipelines; compile {compile_ms:.1} ms (plan {:.1}, upload {:.1}, pipelines {:.1}, bind groups {:.1}); first run {first_ms:.2} ms; steady-state run {steady_ms:.2} ms",
        g.nodes().len(),
        exe.launch_count(),
        ct.pipelines,
        ct.plan_ms,
        ct.upload_ms,
        ct.pipeline_ms,
        ct.bind_ms
    );
    for (name, w) in &want {
        let r = compare(name, got.get(name)?, w);
        let _ = writeln!(
            summary,
            "output {name}: max |gpu − cpu| = {:.3e} ({:.2e} × max|ref|), nmse {:.2e}",
            r.max_abs,
            r.max_rel(),
            r.nmse
        );
        if let Err(e) = r.check(Tol::F32) {
            failure = Some(e);
        }
    }
    let profile = exe.profile(&ins)?;
    Ok(Report {
        summary,
        profile,
        failure,
    })
}
