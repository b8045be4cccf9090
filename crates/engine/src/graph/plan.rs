//! Planning, the device-free phases of compilation: topological order → liveness → buffer
//! assignment (reuse by liveness) → chunking of ops whose tensors exceed the binding limit.

use std::ops::Range;

use super::{Graph, Source, TensorId};
use crate::error::{Error, Result};
use crate::kernel::{Chunk, InputRows, TensorMeta};

/// What a planned buffer holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BufferRole {
    /// The graph input of this name.
    Input(String),
    /// The constant tensor of this index (its buffer belongs to the constant).
    Constant(usize),
    /// The graph output of this name.
    Output(String),
    /// Pool buffer for intermediates, shared over time when reuse is on.
    Pool,
}

/// One planned device buffer.
#[derive(Clone, Debug)]
pub struct BufferSpec {
    /// What it holds.
    pub role: BufferRole,
    /// Payload bytes (excluding guard bands).
    pub size: u64,
}

/// Where a tensor lives: buffer index; the payload starts after the buffer's leading guard band.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Location {
    /// Index into [`Plan::buffers`].
    pub buffer: usize,
}

/// A byte window of one binding of one chunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Index into [`Plan::buffers`].
    pub buffer: usize,
    /// Offset relative to the payload start (the guard band is added when binding).
    pub offset: u64,
    /// Bytes bound.
    pub size: u64,
}

/// The plan of one (non-view) node.
#[derive(Clone, Debug)]
pub struct StepPlan {
    /// Index of the node in the graph.
    pub node: usize,
    /// Chunks and, per chunk, the windows of its inputs followed by the output's.
    pub chunks: Vec<(Chunk, Vec<Window>)>,
}

/// Where every tensor lives and how every node is dispatched: the device-free part of
/// compilation.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Non-view nodes in execution order.
    pub steps: Vec<StepPlan>,
    /// The buffers to allocate.
    pub buffers: Vec<BufferSpec>,
    /// Per tensor of the graph: its buffer (views share their input's), `None` when unused.
    pub locations: Vec<Option<Location>>,
    /// Peak bytes of pool buffers (what reuse saves is visible against `no-reuse`).
    pub pool_bytes: u64,
}

/// The device facts and options planning obeys.
pub struct PlanLimits {
    /// The largest storage binding, in bytes; larger tensors are split into row chunks.
    pub binding_limit: u64,
    /// Alignment of binding offsets (chunk windows start on it).
    pub storage_alignment: u64,
    /// The largest buffer, in bytes (guard bands already subtracted).
    pub max_buffer_size: u64,
    /// Share pool buffers between intermediates whose lifetimes do not overlap.
    pub reuse: bool,
}

impl Plan {
    /// Device bytes of the buffers this plan allocates for inputs, outputs and intermediates
    /// (constants excluded: they belong to the model and are shared between plans).
    pub fn activation_bytes(&self) -> u64 {
        self.buffers
            .iter()
            .filter(|b| !matches!(b.role, BufferRole::Constant(_)))
            .map(|b| b.size)
            .sum()
    }

    /// Plans `g` under `lim`: fails when a tensor exceeds the buffer size or an unsplittable op
    /// exceeds the binding limit.
    pub fn new(g: &Graph, lim: &PlanLimits) -> Result<Plan> {
        if g.outputs.is_empty() {
            return Err(Error::Graph("the graph has no outputs".into()));
        }
        let order = topo_order(g);
        let live = Liveness::new(g, &order);
        let (buffers, locations) = assign_buffers(g, &order, &live, lim)?;
        let pool_bytes = buffers
            .iter()
            .filter(|b| b.role == BufferRole::Pool)
            .map(|b| b.size)
            .sum();
        let mut steps = Vec::with_capacity(order.len());
        for &n in order.iter().filter(|&&n| !g.nodes[n].op.is_view()) {
            let node = &g.nodes[n];
            let in_meta: Vec<TensorMeta> = node.inputs.iter().map(|&i| g.meta(i).clone()).collect();
            let in_loc: Vec<Location> = node.inputs.iter().map(|&i| locations[i.0].unwrap()).collect();
            let out_meta = g.meta(node.output).clone();
            let out_loc = locations[node.output.0].unwrap();
            let chunks = plan_chunks(g, n, &in_meta, &in_loc, &out_meta, out_loc, lim)?;
            steps.push(StepPlan { node: n, chunks });
        }
        Ok(Plan {
            steps,
            buffers,
            locations,
            pool_bytes,
        })
    }
}

/// Which storage each tensor uses and when each storage is last read.
struct Liveness {
    /// Views (reshapes) share their input's storage: every tensor's owner of storage.
    root: Vec<usize>,
    /// Per storage, the step (index into the order) of its last use.
    last_use: Vec<Option<usize>>,
}

impl Liveness {
    fn new(g: &Graph, order: &[usize]) -> Liveness {
        let mut root: Vec<usize> = (0..g.tensors.len()).collect();
        for &n in order {
            let node = &g.nodes[n];
            if node.op.is_view() {
                root[node.output.0] = root[node.inputs[0].0];
            }
        }
        let mut last_use = vec![None::<usize>; g.tensors.len()];
        for (s, &n) in order.iter().enumerate() {
            for &i in &g.nodes[n].inputs {
                last_use[root[i.0]] = Some(s);
            }
        }
        Liveness { root, last_use }
    }

    /// The graph output stored in storage `r`, if any.
    fn output_of(&self, g: &Graph, r: usize) -> Option<String> {
        g.outputs
            .iter()
            .find(|(_, o)| self.root[o.0] == r)
            .map(|(name, _)| name.clone())
    }

    fn is_output(&self, g: &Graph, t: TensorId) -> bool {
        self.output_of(g, self.root[t.0]).is_some()
    }
}

/// Buffers for the inputs and constants the live graph reads (or outputs), one per graph output,
/// and pool buffers for intermediates: best fit among the free ones when `lim.reuse`, a storage
/// freed after its last use. Views get their input's location.
fn assign_buffers(
    g: &Graph,
    order: &[usize],
    live: &Liveness,
    lim: &PlanLimits,
) -> Result<(Vec<BufferSpec>, Vec<Option<Location>>)> {
    let mut buffers: Vec<BufferSpec> = Vec::new();
    let mut locations: Vec<Option<Location>> = vec![None; g.tensors.len()];
    let new_buffer = |buffers: &mut Vec<BufferSpec>, role: BufferRole, size: u64, what: &str| {
        if size > lim.max_buffer_size {
            return Err(Error::DeviceLimit(format!(
                "{what} needs a {size}-byte buffer; the device allows at most {} bytes",
                lim.max_buffer_size
            )));
        }
        buffers.push(BufferSpec { role, size });
        Ok(buffers.len() - 1)
    };
    for (i, t) in g.tensors.iter().enumerate() {
        let needed = live.last_use[i].is_some() || live.is_output(g, TensorId(i));
        if !needed {
            continue;
        }
        // Constants are padded to 16 bytes so kernels may also view them as vec4 arrays.
        let (role, size) = match &t.source {
            Source::Input(n) => (BufferRole::Input(n.clone()), round4(t.meta.bytes())),
            Source::Constant(_) => (BufferRole::Constant(i), round16(t.meta.bytes())),
            Source::Node(_) => continue,
        };
        let b = new_buffer(&mut buffers, role, size, &describe(g, TensorId(i)))?;
        locations[i] = Some(Location { buffer: b });
    }
    let mut free: Vec<usize> = Vec::new();
    for (s, &n) in order.iter().enumerate() {
        let node = &g.nodes[n];
        let t = node.output;
        let size = round4(g.meta(t).bytes());
        let what = describe(g, t);
        let b = if node.op.is_view() {
            None
        } else if let Some(name) = live.output_of(g, t.0) {
            Some(new_buffer(&mut buffers, BufferRole::Output(name), size, &what)?)
        } else if lim.reuse {
            let fit = free
                .iter()
                .enumerate()
                .filter(|(_, &b)| buffers[b].size >= size)
                .min_by_key(|(_, &b)| buffers[b].size)
                .map(|(k, _)| k);
            Some(match fit {
                Some(k) => free.swap_remove(k),
                None => new_buffer(&mut buffers, BufferRole::Pool, size, &what)?,
            })
        } else {
            Some(new_buffer(&mut buffers, BufferRole::Pool, size, &what)?)
        };
        if let Some(b) = b {
            locations[t.0] = Some(Location { buffer: b });
        }
        // Release each storage whose last use is this step (once, even if read twice).
        let mut seen: Vec<usize> = Vec::new();
        for &i in &node.inputs {
            let r = live.root[i.0];
            if seen.contains(&r) {
                continue;
            }
            seen.push(r);
            let intermediate = matches!(g.tensors[r].source, Source::Node(_)) && !live.is_output(g, i);
            if lim.reuse && intermediate && live.last_use[r] == Some(s) {
                free.push(locations[r].unwrap().buffer);
            }
        }
    }
    for t in 0..g.tensors.len() {
        locations[t] = locations[live.root[t]];
    }
    Ok((buffers, locations))
}

fn round4(b: u64) -> u64 {
    b.div_ceil(4) * 4
}

fn round16(b: u64) -> u64 {
    b.div_ceil(16) * 16
}

fn describe(g: &Graph, t: TensorId) -> String {
    let m = g.meta(t);
    match &g.tensors[t.0].source {
        Source::Input(n) => format!("input `{n}` {:?}", m.shape),
        Source::Constant(c) => format!("constant `{}` {:?}", c.name, m.shape),
        Source::Node(k) => format!(
            "output of node `{}` ({}) {:?}",
            g.nodes[*k].name,
            g.nodes[*k].op.kind(),
            m.shape
        ),
    }
}

/// Nodes the outputs depend on, each after all of its producers (depth-first from the outputs;
/// ties keep construction order, which is already topological).
fn topo_order(g: &Graph) -> Vec<usize> {
    let mut state = vec![0u8; g.nodes.len()]; // 0 new, 1 visiting, 2 done
    let mut order = Vec::new();
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let mut roots: Vec<usize> = g
        .outputs
        .iter()
        .filter_map(|(_, t)| match g.tensors[t.0].source {
            Source::Node(n) => Some(n),
            _ => None,
        })
        .collect();
    roots.sort();
    for r in roots {
        if state[r] != 0 {
            continue;
        }
        stack.push((r, 0));
        state[r] = 1;
        while let Some(&mut (n, ref mut k)) = stack.last_mut() {
            let inputs = &g.nodes[n].inputs;
            if *k < inputs.len() {
                let i = inputs[*k];
                *k += 1;
                if let Source::Node(p) = g.tensors[i.0].source {
                    // Producers are always earlier nodes, so there is no cycle to meet.
                    if state[p] == 0 {
                        state[p] = 1;
                        stack.push((p, 0));
                    }
                }
            } else {
                state[n] = 2;
                order.push(n);
                stack.pop();
            }
        }
    }
    order
}

fn window(loc: Location, meta: &TensorMeta, rows: Range<usize>, align: u64) -> (Window, u32) {
    let row_bytes = meta.dtype.buffer_bytes(meta.row_elems());
    let start = rows.start as u64 * row_bytes;
    let end = round4(rows.end as u64 * row_bytes);
    let aligned = start / align * align;
    let elem_off = ((start - aligned) / 4) as u32;
    (
        Window {
            buffer: loc.buffer,
            offset: aligned,
            size: end - aligned,
        },
        elem_off,
    )
}

fn whole(g: &Graph, t: TensorId, loc: Location) -> Window {
    let bytes = g.meta(t).bytes();
    let size = if matches!(g.tensors[t.0].source, Source::Constant(_)) {
        round16(bytes)
    } else {
        round4(bytes)
    };
    Window {
        buffer: loc.buffer,
        offset: 0,
        size,
    }
}

fn plan_chunks(
    g: &Graph,
    n: usize,
    in_meta: &[TensorMeta],
    in_loc: &[Location],
    out_meta: &TensorMeta,
    out_loc: Location,
    lim: &PlanLimits,
) -> Result<Vec<(Chunk, Vec<Window>)>> {
    let node = &g.nodes[n];
    let op = &node.op;
    let fits = |w: &Window| w.size <= lim.binding_limit;
    let mut windows: Vec<Window> = node.inputs.iter().zip(in_loc).map(|(&t, &l)| whole(g, t, l)).collect();
    windows.push(whole(g, node.output, out_loc));
    if windows.iter().all(fits) {
        return Ok(vec![(Chunk::whole(out_meta.rows(), in_meta.len()), windows)]);
    }
    let too_big = |w: &[Window]| -> String {
        let names: Vec<String> = w
            .iter()
            .enumerate()
            .filter(|(_, w)| !fits(w))
            .map(|(k, w)| {
                let t = if k < in_meta.len() { node.inputs[k] } else { node.output };
                format!("{} ({} bytes)", describe(g, t), w.size)
            })
            .collect();
        names.join(", ")
    };
    if !op.splittable() {
        return Err(Error::DeviceLimit(format!(
            "node `{}` ({}): {} exceed the {}-byte storage binding limit and this op cannot be split",
            node.name,
            op.kind(),
            too_big(&windows),
            lim.binding_limit
        )));
    }
    let rows = out_meta.rows();
    let mut n_chunks = 2usize;
    loop {
        let per = rows.div_ceil(n_chunks.min(rows));
        let mut chunks = Vec::new();
        let mut ok = true;
        let mut r0 = 0;
        while r0 < rows {
            let r1 = (r0 + per).min(rows);
            let mut ws = Vec::with_capacity(in_meta.len() + 1);
            let mut ins = Vec::with_capacity(in_meta.len());
            for (k, m) in in_meta.iter().enumerate() {
                match op.input_rows(k, r0..r1, in_meta) {
                    InputRows::Whole => {
                        ws.push(whole(g, node.inputs[k], in_loc[k]));
                        ins.push((0, 0));
                    }
                    InputRows::Rows(r) => {
                        let (w, off) = window(in_loc[k], m, r.clone(), lim.storage_alignment);
                        ws.push(w);
                        ins.push((r.start, off));
                    }
                }
            }
            let (w, out_off) = window(out_loc, out_meta, r0..r1, lim.storage_alignment);
            ws.push(w);
            if !ws.iter().all(fits) {
                ok = false;
                if per == 1 {
                    return Err(Error::DeviceLimit(format!(
                        "node `{}` ({}): even one output row needs {} over the {}-byte storage binding limit",
                        node.name,
                        op.kind(),
                        too_big(&ws),
                        lim.binding_limit
                    )));
                }
                break;
            }
            chunks.push((
                Chunk {
                    out_row0: r0,
                    out_rows: r1 - r0,
                    out_off,
                    inputs: ins,
                },
                ws,
            ));
            r0 = r1;
        }
        if ok {
            return Ok(chunks);
        }
        n_chunks = (n_chunks * 2).min(rows);
    }
}
