//! A small end-to-end graph run on the device and checked against the CPU references of its ops:
//! the engine's smoke test and the main job until the network lands (`huprior3r selftest`).

use std::fmt::Write;
use std::time::Instant;

use crate::error::Result;
use huprior3r_core::{DType, HostTensor, Rng};
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::profile::Profile;
use huprior3r_engine::graph::{ExecOptions, Executable, Graph, TensorId};
use huprior3r_engine::ops::cases::{compare, Tol};
use huprior3r_model::kernels::ModelKernels;

pub struct Report {
    pub summary: String,
    pub profile: Profile,
    /// `Some(reason)` when an output is outside tolerance.
    pub failure: Option<String>,
}

/// Image size, patch, width, heads and MLP width of the test network (a 3 × 4 token grid).
const H: usize = 48;
const W: usize = 64;
const P: usize = 16;
const C: usize = 64;
const HEADS: usize = 4;
const HIDDEN: usize = 256;

fn weight(g: &mut Graph, rng: &mut Rng, name: &str, shape: &[usize], fan_in: usize, dt: DType) -> Result<TensorId> {
    let s = 1.0 / (fan_in as f32).sqrt();
    Ok(g.weight(name, &rng.tensor(shape, -s, s), dt)?)
}

fn ln(g: &mut Graph, rng: &mut Rng, name: &str, x: TensorId) -> Result<TensorId> {
    let w = g.weight(&format!("{name}.weight"), &rng.tensor(&[C], 0.8, 1.2), DType::F32)?;
    let b = g.weight(&format!("{name}.bias"), &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
    Ok(g.layer_norm(name, x, w, b, 1e-6)?)
}

/// A miniature of the network: patch embeddings of an image and a point-map prior, pre-norm
/// transformer blocks (fused-qkv self-attention with RoPE2D, exact-GELU MLP), a gated fusion of the prior, a linear head with pixel shuffle and the DUSt3R
/// post-processing, and a small DPT-like convolutional head with ×2 upsampling.
fn build(rng: &mut Rng) -> Result<(Graph, Vec<(String, HostTensor)>)> {
    let mut g = Graph::new();
    let img = g.input("img", &[H, W, 3])?;
    let prior = g.input("prior_pts", &[H, W, 3])?;
    let (h, w) = (H / P, W / P);
    let pe_w = weight(
        &mut g,
        rng,
        "patch_embed.proj.weight",
        &[P * P * 3, C],
        P * P * 3,
        DType::F32,
    )?;
    let pe_b = g.weight("patch_embed.proj.bias", &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
    let mut x = g.patch_embed("patch_embed", img, pe_w, pe_b, P)?;
    let pp_w = weight(
        &mut g,
        rng,
        "patch_embed_prior.proj.weight",
        &[P * P * 3, C],
        P * P * 3,
        DType::F16,
    )?;
    let pp_b = g.weight("patch_embed_prior.proj.bias", &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
    let pr = g.patch_embed("patch_embed_prior", prior, pp_w, pp_b, P)?;
    let pos = g.weight("pos", &huprior3r_engine::ops::rope::grid_positions(h, w), DType::F32)?;
    for l in 0..2 {
        let p = |s: &str| format!("blocks.{l}.{s}");
        let n = ln(&mut g, rng, &p("norm1"), x)?;
        let qkv_w = weight(&mut g, rng, &p("attn.qkv.weight"), &[C, 3 * C], C, DType::F32)?;
        let qkv_b = g.weight(&p("attn.qkv.bias"), &rng.tensor(&[3 * C], -0.1, 0.1), DType::F32)?;
        let qkv = g.linear(&p("attn.qkv"), n, qkv_w, Some(qkv_b))?;
        let scale = 1.0 / ((C / HEADS) as f32).sqrt();
        let att = g.attention_qkv(
            &p("attn"),
            qkv,
            HEADS,
            scale,
            Some((pos, huprior3r_engine::ops::rope::ROPE_BASE)),
        )?;
        let pw = weight(&mut g, rng, &p("attn.proj.weight"), &[C, C], C, DType::F16)?;
        let pb = g.weight(&p("attn.proj.bias"), &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
        x = g.linear_residual(&p("attn.proj"), att, pw, Some(pb), x)?;
        let n = ln(&mut g, rng, &p("norm2"), x)?;
        let w1 = weight(&mut g, rng, &p("mlp.fc1.weight"), &[C, HIDDEN], C, DType::F32)?;
        let b1 = g.weight(&p("mlp.fc1.bias"), &rng.tensor(&[HIDDEN], -0.1, 0.1), DType::F32)?;
        let w2 = weight(&mut g, rng, &p("mlp.fc2.weight"), &[HIDDEN, C], HIDDEN, DType::F16)?;
        let b2 = g.weight(&p("mlp.fc2.bias"), &rng.tensor(&[C], -0.1, 0.1), DType::F32)?;
        let a = g.linear_gelu(&p("mlp.fc1"), n, w1, Some(b1))?;
        x = g.linear_residual(&p("mlp.fc2"), a, w2, Some(b2), x)?;
        let gw = weight(&mut g, rng, &p("gate.weight"), &[C, C], C, DType::F32)?;
        let gate = g.linear(&p("gate"), pr, gw, None)?;
        x = g.gated_fusion(&p("fuse"), x, gate, pr)?;
    }
    let x = ln(&mut g, rng, "enc_norm", x)?;
    // Linear head: per-token 4·16² outputs, pixel-shuffled to the image, post-processed.
    let hw = weight(&mut g, rng, "head.proj.weight", &[C, 4 * P * P], C, DType::F32)?;
    let hb = g.weight("head.proj.bias", &rng.tensor(&[4 * P * P], -0.2, 0.2), DType::F32)?;
    let proj = g.linear("head.proj", x, hw, Some(hb))?;
    let raw = g.pixel_shuffle("head.pixel_shuffle", proj, (h, w), P)?;
    let out = g.dust3r_post("head.post", raw)?;
    g.output("pts_conf", out)?;
    // DPT-like head: tokens as a map, 3×3 conv, ×2 bilinear (align_corners), ReLU, 1×1 conv.
    let map = g.reshape("dpt.tokens_to_map", x, &[h, w, C])?;
    let c1w = g.weight("dpt.conv1.weight", &rng.tensor(&[9 * C, 32], -0.05, 0.05), DType::F32)?;
    let c1b = g.weight("dpt.conv1.bias", &rng.tensor(&[32], -0.1, 0.1), DType::F32)?;
    let c1 = g.conv2d(
        "dpt.conv1",
        map,
        c1w,
        Some(c1b),
        huprior3r_engine::ops::conv2d::Conv2dParams::new(3, 1, 1),
    )?;
    let up = g.upsample2x_bilinear("dpt.up", c1, true)?;
    let r = g.relu("dpt.relu", up)?;
    let c2w = g.weight("dpt.conv2.weight", &rng.tensor(&[32, 4], -0.2, 0.2), DType::F32)?;
    let c2 = g.conv2d(
        "dpt.conv2",
        r,
        c2w,
        None,
        huprior3r_engine::ops::conv2d::Conv2dParams::new(1, 1, 0),
    )?;
    let full = g.resize_bicubic("dpt.resize", c2, (H, W))?;
    g.output("dpt_out", full)?;
    let inputs = vec![
        ("img".to_string(), rng.tensor(&[H, W, 3], -1.0, 1.0)),
        ("prior_pts".to_string(), rng.tensor(&[H, W, 3], 0.0, 1.0)),
    ];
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
