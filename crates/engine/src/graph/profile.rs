//! Profiles of one forward: per-node time, tables grouped by op and by node, Chrome-trace JSON.

use std::collections::BTreeMap;
use std::fmt::Write;

#[derive(Clone, Debug)]
pub struct NodeTime {
    pub name: String,
    pub kind: &'static str,
    /// Summed over the node's launches.
    pub ns: f64,
    pub start_ns: f64,
    pub flops: u64,
    pub bytes: u64,
    pub launches: usize,
}

#[derive(Clone, Debug)]
pub struct Profile {
    /// Where the times come from (GPU timestamps or wall clock).
    pub source: &'static str,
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
            json_string(&self.source)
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
