//! Kernel variants chosen by measurement on the device they run on (re-exported as `crate::tune`).
//!
//! A kernel family may offer several variants of one op (tile shape, rows and vectors per lane);
//! which is fastest depends on the device — on lavapipe, on the CPU under it (16 vector registers
//! on AVX2, 32 on AVX-512 change which register tile spills). An op that has variants says so
//! with [`Op::tunable`](crate::kernel::Op::tunable): a key naming the op and its shapes, and the
//! candidate names. The first time a graph needs a key the device's [`Choices`] lack, [`ensure`]
//! times every candidate on exactly that op (random data of the node's shapes, one warm-up run,
//! the best of a few timed runs), keeps the fastest, and the device writes the choices to its
//! tuning cache, a text file named after [`device_key`] (adapter, driver, CPU, engine version).
//! A choice, once made, is fixed for that device, so runs are bit-for-bit repeatable; the
//! variants of one op are also written to give identical bits (the same accumulation order),
//! which the op-case tests check.

use std::sync::Arc;
use std::time::Instant;

use super::{Constant, ExecOptions, Executable, Graph, Source};
use crate::choices::{Choice, Choices, Tunable};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::kernel::{Chunk, LaunchCtx};
use huprior3r_core::{HostTensor, Rng};

/// What the tuner asks an op: the launch context of the whole (unsplit) node.
fn whole_ctx(device: &Device, g: &Graph, node: &crate::graph::Node) -> LaunchCtx {
    let chunk = Chunk::whole(g.meta(node.output).rows(), node.inputs.len());
    super::launch_ctx(device, g, node, chunk, Arc::new(Choices::default()))
}

/// Measures every tunable key of `g` the device has no choice for, and records the choices on
/// the device (and in its cache). `force`: re-measure keys that already have a choice. Returns the
/// keys measured now, with their choices.
pub fn tune_graph(device: &Device, g: &Graph, force: bool) -> Result<Vec<(String, Choice)>> {
    let mut choices = (*device.choices()).clone();
    let mut measured = Vec::new();
    for node in &g.nodes {
        let Some(t) = node.op.tunable(&whole_ctx(device, g, node)) else {
            continue;
        };
        if t.candidates.len() < 2 || (!force && choices.map.contains_key(&t.key)) {
            continue;
        }
        if measured.iter().any(|(k, _): &(String, Choice)| *k == t.key) {
            continue;
        }
        let choice = measure(device, g, node, &t)?;
        choices.map.insert(t.key.clone(), choice.clone());
        measured.push((t.key, choice));
    }
    if !measured.is_empty() {
        device.set_choices(choices)?;
    }
    Ok(measured)
}

/// [`tune_graph`] without forcing: what `Executable::compile` runs when the device autotunes.
pub fn ensure(device: &Device, g: &Graph) -> Result<()> {
    tune_graph(device, g, false).map(|_| ())
}

/// Runs in a timed run of one candidate.
const TIMED_RUNS: usize = 2;

/// Times each candidate of `t` on a one-node graph with `node`'s shapes — or those of the op's
/// [`tuning_proxy`](crate::kernel::Op::tuning_proxy), fewer rows of the same work — (random
/// inputs, random constants of the same storage type, generated once for all candidates) and
/// returns the fastest.
fn measure(device: &Device, g: &Graph, node: &crate::graph::Node, t: &Tunable) -> Result<Choice> {
    let mut rng = Rng::new(0x7475_6e65);
    let in_meta: Vec<_> = node.inputs.iter().map(|&i| g.meta(i).clone()).collect();
    let proxy = node.op.tuning_proxy(&in_meta, g.meta(node.output));
    let (base, in_shapes, out_shape) = match proxy {
        Some(p) => (p.op, p.inputs, p.output),
        None => (
            node.op.clone(),
            in_meta.iter().map(|m| m.shape.clone()).collect(),
            g.meta(node.output).shape.clone(),
        ),
    };
    let data: Vec<HostTensor> = in_shapes.iter().map(|s| rng.tensor(s, -1.0, 1.0)).collect();
    let mut times = Vec::new();
    for &cand in &t.candidates {
        let op = base.with_variant(cand).ok_or_else(|| {
            Error::Graph(format!(
                "node `{}`: its op offers variant `{cand}` but cannot launch it",
                node.name
            ))
        })?;
        let mut mini = Graph::new();
        let mut feeds: Vec<(String, HostTensor)> = Vec::new();
        let mut ins = Vec::new();
        for (i, &tid) in node.inputs.iter().enumerate() {
            let id = match &g.tensors[tid.0].source {
                Source::Constant(_) => mini.constant(Constant::new(&format!("c{i}"), &data[i], in_meta[i].dtype))?,
                _ => {
                    let name = format!("in{i}");
                    let id = mini.input(&name, &in_shapes[i])?;
                    feeds.push((name, data[i].clone()));
                    id
                }
            };
            ins.push(id);
        }
        let y = mini.add_node(&node.name, op, &ins, &out_shape)?;
        mini.output("y", y)?;
        let exe = Executable::compile(device, &mini, &ExecOptions::default())?;
        let refs: Vec<(&str, &HostTensor)> = feeds.iter().map(|(n, t)| (n.as_str(), t)).collect();
        exe.run(&refs)?; // warm-up: first-run JIT and page faults
        let mut best = f64::INFINITY;
        for _ in 0..TIMED_RUNS {
            let t0 = Instant::now();
            exe.dispatch_all()?;
            best = best.min(t0.elapsed().as_secs_f64() * 1e3);
        }
        times.push((cand.to_string(), best));
    }
    let variant = times
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(n, _)| n.clone())
        .expect("at least two candidates");
    Ok(Choice { variant, times })
}
