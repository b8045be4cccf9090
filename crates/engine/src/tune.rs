//! Kernel variants chosen by measurement on the device they run on.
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

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::device::{Device, Tuning};
use crate::error::{Error, Result};
use crate::graph::{Constant, ExecOptions, Executable, Graph, Source};
use crate::kernel::{Chunk, LaunchCtx};
use huprior3r_core::{HostTensor, Rng};

/// First line of a tuning-cache file.
const MAGIC: &str = "huprior3r-tuning 1";

/// What an op offers the tuner: its key and the names of its candidate variants.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tunable {
    /// Names the op and every shape the variants' speed depends on, e.g.
    /// `matmul_texture/f16/m1152k1024n3072`.
    pub key: String,
    /// Candidate variant names (the default first).
    pub candidates: Vec<&'static str>,
}

/// One measured choice: the variant kept, and every candidate's time.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The fastest candidate.
    pub variant: String,
    /// (candidate, best wall milliseconds of one run).
    pub times: Vec<(String, f64)>,
}

/// The choices of one device, by [`Tunable::key`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Choices {
    /// The [`device_key`] these were measured on.
    pub device: String,
    /// Choices by key.
    pub map: BTreeMap<String, Choice>,
}

/// What a tuning cache is keyed by: adapter, driver, backend, the CPU model and its vector
/// extensions (lavapipe's speed follows the CPU), the kernel tuning and the engine version.
pub fn device_key(info: &wgpu::AdapterInfo, tuning: Tuning) -> String {
    format!(
        "adapter={}; driver={} {}; backend={:?}; cpu={}; tuning={}; engine={}",
        info.name,
        info.driver,
        info.driver_info,
        info.backend,
        huprior3r_core::cpu::description(),
        tuning.name(),
        env!("CARGO_PKG_VERSION")
    )
}

/// FNV-1a, for the cache file name (stable across builds, unlike `DefaultHasher`).
fn fnv64(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Choices {
    /// No choices yet, for device `device`.
    pub fn new(device: &str) -> Choices {
        Choices {
            device: device.to_string(),
            map: BTreeMap::new(),
        }
    }

    /// The variant chosen for `key`, if any.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.map.get(key).map(|c| c.variant.as_str())
    }

    /// The cache file of device `device` in `dir`.
    pub fn path(dir: &Path, device: &str) -> PathBuf {
        dir.join(format!("tuning-{:016x}.txt", fnv64(device)))
    }

    /// The choices cached in `dir` for `device` (none when there is no file yet). A file that
    /// does not parse is an error naming it: it is never silently ignored or overwritten.
    pub fn load(dir: &Path, device: &str) -> Result<Choices> {
        let path = Choices::path(dir, device);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Choices::new(device)),
            Err(e) => {
                return Err(Error::input(
                    path.display().to_string(),
                    format!("tuning cache unreadable: {e}"),
                ))
            }
        };
        let bad = |line: usize, m: &str| {
            Error::input(
                path.display().to_string(),
                format!("tuning cache line {line}: {m} (delete the file to re-measure)"),
            )
        };
        let mut lines = text.lines();
        if lines.next() != Some(MAGIC) {
            return Err(bad(1, &format!("expected `{MAGIC}`")));
        }
        let stored = lines
            .next()
            .and_then(|l| l.strip_prefix("device\t"))
            .ok_or_else(|| bad(2, "expected `device<TAB>KEY`"))?;
        let mut c = Choices::new(device);
        if stored != device {
            // Same file name, another device (a 64-bit hash collision): start afresh; `save`
            // replaces the file.
            return Ok(c);
        }
        for (i, line) in lines.enumerate() {
            let f: Vec<&str> = line.split('\t').collect();
            let [kind, key, variant, times] = f[..] else {
                return Err(bad(i + 3, "expected `choice<TAB>KEY<TAB>VARIANT<TAB>NAME=MS,...`"));
            };
            if kind != "choice" {
                return Err(bad(i + 3, &format!("unknown record `{kind}`")));
            }
            let mut t = Vec::new();
            for item in times.split(',').filter(|s| !s.is_empty()) {
                let (n, ms) = item
                    .split_once('=')
                    .ok_or_else(|| bad(i + 3, "a time is not NAME=MS"))?;
                let ms: f64 = ms.parse().map_err(|_| bad(i + 3, &format!("`{ms}` is not a number")))?;
                t.push((n.to_string(), ms));
            }
            c.map.insert(
                key.to_string(),
                Choice {
                    variant: variant.to_string(),
                    times: t,
                },
            );
        }
        Ok(c)
    }

    /// Writes the choices to their cache file in `dir`: a temporary file renamed over the old one,
    /// so a reader never sees half a file.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let path = Choices::path(dir, &self.device);
        let io = |e: std::io::Error| Error::input(path.display().to_string(), format!("writing the tuning cache: {e}"));
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut s = format!("{MAGIC}\ndevice\t{}\n", self.device);
        for (k, c) in &self.map {
            let times: Vec<String> = c.times.iter().map(|(n, ms)| format!("{n}={ms:.3}")).collect();
            let _ = writeln!(s, "choice\t{k}\t{}\t{}", c.variant, times.join(","));
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, s).map_err(io)?;
        std::fs::rename(&tmp, &path).map_err(io)
    }
}

/// What the tuner asks an op: the launch context of the whole (unsplit) node.
fn whole_ctx(device: &Device, g: &Graph, node: &crate::graph::Node) -> LaunchCtx {
    let inputs: Vec<_> = node.inputs.iter().map(|&t| g.meta(t).clone()).collect();
    let output = g.meta(node.output).clone();
    LaunchCtx {
        tuning: device.tuning(),
        subgroups: device.features().contains(wgpu::Features::SUBGROUP),
        chunk: Chunk::whole(output.rows(), inputs.len()),
        inputs,
        output,
        max_texture_dim: device.max_texture_dim(),
        constant_inputs: node
            .inputs
            .iter()
            .map(|&t| matches!(g.tensors[t.0].source, Source::Constant(_)))
            .collect(),
        variants: Arc::new(Choices::default()),
    }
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

/// Times each candidate of `t` on a one-node graph with `node`'s shapes (random inputs, random
/// constants of the same storage type) and returns the fastest.
fn measure(device: &Device, g: &Graph, node: &crate::graph::Node, t: &Tunable) -> Result<Choice> {
    let mut rng = Rng::new(0x7475_6e65);
    let mut times = Vec::new();
    for &cand in &t.candidates {
        let op = node.op.with_variant(cand).ok_or_else(|| {
            Error::Graph(format!(
                "node `{}`: its op offers variant `{cand}` but cannot launch it",
                node.name
            ))
        })?;
        let mut mini = Graph::new();
        let mut feeds: Vec<(String, HostTensor)> = Vec::new();
        let mut ins = Vec::new();
        for (i, &tid) in node.inputs.iter().enumerate() {
            let meta = g.meta(tid).clone();
            let data = rng.tensor(&meta.shape, -1.0, 1.0);
            let id = match &g.tensors[tid.0].source {
                Source::Constant(_) => mini.constant(Constant::new(&format!("c{i}"), &data, meta.dtype))?,
                _ => {
                    let name = format!("in{i}");
                    let id = mini.input(&name, &meta.shape)?;
                    feeds.push((name, data));
                    id
                }
            };
            ins.push(id);
        }
        let out_shape = g.meta(node.output).shape.clone();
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
