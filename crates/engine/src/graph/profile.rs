//! The profile phase: one run timed per node ([`Executable::profile`]), and what a [`Profile`]
//! prints — tables grouped by op and by node, Chrome-trace JSON.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::time::Instant;

use super::exec::Executable;
use super::run::read_mapped;
use crate::error::Result;
use huprior3r_core::HostTensor;

impl Executable {
    /// Runs once with per-node timing: GPU timestamps (one pass per launch) when the adapter has
    /// them, else the wall time of a submit-and-wait per node.
    pub fn profile(&self, inputs: &[(&str, &HostTensor)]) -> Result<Profile> {
        self.write_inputs(inputs)?;
        self.device.wait()?;
        let (source, times) = if self.device.has_timestamps() {
            ("gpu timestamps", self.launch_times_gpu()?)
        } else {
            ("wall clock (no timestamp queries)", self.launch_times_wall()?)
        };
        let mut nodes: Vec<NodeTime> = self
            .nodes
            .iter()
            .map(|n| NodeTime {
                name: n.name.clone(),
                kind: n.kind,
                ns: 0.0,
                start_ns: f64::INFINITY,
                flops: n.flops,
                bytes: n.bytes,
                launches: n.launches,
            })
            .collect();
        for (l, t) in self.launches.iter().zip(&times) {
            let n = &mut nodes[l.node];
            n.ns += t.ns;
            n.start_ns = n.start_ns.min(t.start_ns);
        }
        Ok(Profile { source, nodes })
    }

    /// Per-launch start and duration from timestamp queries around one pass per launch.
    fn launch_times_gpu(&self) -> Result<Vec<LaunchTime>> {
        let dev = self.device.wgpu();
        let mut times = vec![LaunchTime::default(); self.launches.len()];
        let period = self.device.queue().get_timestamp_period() as f64;
        const BATCH: usize = 2048; // two queries per launch; wgpu caps a query set at 4096
        let mut base_ts: Option<u64> = None;
        let mut t_offset = 0.0f64;
        for start in (0..self.launches.len()).step_by(BATCH) {
            let end = (start + BATCH).min(self.launches.len());
            let n = (end - start) as u32;
            let qs = dev.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("profile"),
                ty: wgpu::QueryType::Timestamp,
                count: 2 * n,
            });
            let resolve = dev.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: 16 * n as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let staging = dev.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: 16 * n as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.device.scoped("profiling dispatch", || {
                let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                self.record(start..end, &mut enc, Some(&qs));
                enc.resolve_query_set(&qs, 0..2 * n, &resolve, 0);
                enc.copy_buffer_to_buffer(&resolve, 0, &staging, 0, 16 * n as u64);
                self.device.queue().submit([enc.finish()]);
            })?;
            let words = read_mapped(&self.device, vec![&staging])?.remove(0);
            let ts: &[u64] = bytemuck::cast_slice(&words);
            let b = *base_ts.get_or_insert(ts[0]);
            for j in 0..n as usize {
                let (t0, t1) = (ts[2 * j], ts[2 * j + 1]);
                times[start + j] = LaunchTime {
                    ns: t1.saturating_sub(t0) as f64 * period,
                    start_ns: t0.saturating_sub(b) as f64 * period + t_offset,
                };
            }
            // Batches are separate submissions: keep their trace lanes from overlapping.
            if end < self.launches.len() {
                t_offset = times[end - 1].start_ns + times[end - 1].ns;
                base_ts = None;
            }
        }
        Ok(times)
    }

    /// Per-launch wall time of a submit-and-wait each (adapters without timestamp queries).
    fn launch_times_wall(&self) -> Result<Vec<LaunchTime>> {
        let dev = self.device.wgpu();
        let mut times = vec![LaunchTime::default(); self.launches.len()];
        let t_all = Instant::now();
        for (i, time) in times.iter_mut().enumerate() {
            let t = Instant::now();
            self.device.scoped("profiling dispatch", || {
                let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                self.record(i..i + 1, &mut enc, None);
                self.device.queue().submit([enc.finish()]);
            })?;
            self.device.wait()?;
            time.start_ns = (t.duration_since(t_all)).as_secs_f64() * 1e9;
            time.ns = t.elapsed().as_secs_f64() * 1e9;
        }
        Ok(times)
    }
}

/// When one launch started (relative to the run's first) and how long it took.
#[derive(Clone, Copy, Debug, Default)]
struct LaunchTime {
    ns: f64,
    start_ns: f64,
}

/// The time of one node in a profiled run.
#[derive(Clone, Debug)]
pub struct NodeTime {
    /// The node's name in the graph.
    pub name: String,
    /// The op family.
    pub kind: &'static str,
    /// Nanoseconds, summed over the node's launches.
    pub ns: f64,
    /// Nanoseconds from the run's start to the node's first launch.
    pub start_ns: f64,
    /// Floating-point operations of the node.
    pub flops: u64,
    /// Bytes the node reads and writes.
    pub bytes: u64,
    /// Dispatches of the node.
    pub launches: usize,
}

/// Per-node times of one run, in execution order.
#[derive(Clone, Debug)]
pub struct Profile {
    /// Where the times come from (GPU timestamps or wall clock).
    pub source: &'static str,
    /// One entry per node, in execution order.
    pub nodes: Vec<NodeTime>,
}

fn rate(x: u64, ns: f64) -> f64 {
    if ns > 0.0 {
        x as f64 / ns
    } else {
        0.0
    }
}

impl Profile {
    /// Sum of all node times.
    pub fn total_ns(&self) -> f64 {
        self.nodes.iter().map(|n| n.ns).sum()
    }

    /// Sum of node times for nodes of op kind `kind`.
    pub fn kind_ns(&self, kind: &str) -> f64 {
        self.nodes.iter().filter(|n| n.kind == kind).map(|n| n.ns).sum()
    }

    /// Table grouped by op kind: count, total/avg µs, % of the forward, GFLOP/s, GB/s.
    pub fn table_by_op(&self) -> String {
        let mut g: BTreeMap<&str, (usize, f64, u64, u64)> = BTreeMap::new();
        for n in &self.nodes {
            let e = g.entry(n.kind).or_default();
            e.0 += 1;
            e.1 += n.ns;
            e.2 += n.flops;
            e.3 += n.bytes;
        }
        let total = self.total_ns();
        let mut rows: Vec<_> = g.into_iter().collect();
        rows.sort_by(|a, b| b.1 .1.total_cmp(&a.1 .1));
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<18} {:>6} {:>12} {:>10} {:>7} {:>9} {:>8}",
            "op", "count", "total µs", "avg µs", "%", "GFLOP/s", "GB/s"
        );
        for (k, (c, ns, f, b)) in rows {
            let _ = writeln!(
                s,
                "{:<18} {:>6} {:>12.1} {:>10.1} {:>6.1}% {:>9.2} {:>8.2}",
                k,
                c,
                ns / 1e3,
                ns / 1e3 / c as f64,
                100.0 * ns / total.max(1e-9),
                rate(f, ns),
                rate(b, ns)
            );
        }
        let _ = writeln!(s, "total {:.1} µs ({})", total / 1e3, self.source);
        s
    }

    /// Table of every node in execution order.
    pub fn table_by_node(&self) -> String {
        self.node_table(self.nodes.iter())
    }

    /// The `n` slowest nodes, slowest first.
    pub fn table_top_nodes(&self, n: usize) -> String {
        let mut v: Vec<&NodeTime> = self.nodes.iter().collect();
        v.sort_by(|a, b| b.ns.total_cmp(&a.ns));
        self.node_table(v.into_iter().take(n))
    }

    fn node_table<'a>(&self, nodes: impl Iterator<Item = &'a NodeTime>) -> String {
        let total = self.total_ns();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<40} {:<16} {:>8} {:>12} {:>7} {:>9} {:>8}",
            "node", "op", "launches", "µs", "%", "GFLOP/s", "GB/s"
        );
        for n in nodes {
            let _ = writeln!(
                s,
                "{:<40} {:<16} {:>8} {:>12.1} {:>6.1}% {:>9.2} {:>8.2}",
                n.name,
                n.kind,
                n.launches,
                n.ns / 1e3,
                100.0 * n.ns / total.max(1e-9),
                rate(n.flops, n.ns),
                rate(n.bytes, n.ns)
            );
        }
        s
    }

    /// Chrome trace-event JSON (open in Perfetto or chrome://tracing).
    pub fn chrome_trace(&self) -> String {
        // Written by hand: the engine depends on no JSON library for one flat event list.
        let events: Vec<String> = self
            .nodes
            .iter()
            .map(|n| {
                format!(
                    "{{\"name\":{},\"cat\":{},\"ph\":\"X\",\"pid\":0,\"tid\":0,\"ts\":{},\"dur\":{},\"args\":{{\"flops\":{},\"bytes\":{},\"launches\":{}}}}}",
                    json_string(&n.name),
                    json_string(n.kind),
                    json_number(if n.start_ns.is_finite() { n.start_ns / 1e3 } else { 0.0 }),
                    json_number(n.ns / 1e3),
                    n.flops,
                    n.bytes,
                    n.launches
                )
            })
            .collect();
        format!(
            "{{\"traceEvents\":[{}],\"displayTimeUnit\":\"ms\",\"otherData\":{{\"source\":{}}}}}",
            events.join(","),
            json_string(self.source)
        )
    }
}

/// A JSON string literal (quotes, backslashes and control characters escaped).
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A JSON number; JSON has no NaN or infinity, so those become 0.
fn json_number(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        "0".to_string()
    }
}
