//! The layering the workspace promises, checked from the sources: which crates each layer may
//! depend on, that only the top crate uses the CLI libraries, and that no two modules of a crate
//! import each other, directly or around a loop.
//!
//! Cargo already refuses a dependency cycle between crates; these tests pin the rest: that the
//! engine depends on nothing but its GPU libraries, that geometry builds without any GPU crate,
//! and that files inside a crate form a one-way graph.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The dependency names of `[dependencies]` in a Cargo.toml (not dev- or build-dependencies).
fn dependencies(manifest: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(manifest).unwrap();
    let mut deps = BTreeSet::new();
    let mut in_deps = false;
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if in_deps && !line.starts_with('#') {
            if let Some((name, _)) = line.split_once('=') {
                deps.insert(name.trim().to_string());
            }
        }
    }
    deps
}

const LAYERS: [(&str, &str); 5] = [
    ("huprior3r-core", "crates/core"),
    ("huprior3r-engine", "crates/engine"),
    ("huprior3r-geometry", "crates/geometry"),
    ("huprior3r-model", "crates/model"),
    ("huprior3r", "."),
];

#[test]
fn each_layer_depends_only_on_what_it_may() {
    let allowed: BTreeMap<&str, &[&str]> = BTreeMap::from([
        ("huprior3r-core", &["bytemuck", "half"][..]),
        (
            "huprior3r-engine",
            &[
                "huprior3r-core",
                "wgpu",
                "naga",
                "bytemuck",
                "half",
                "pollster",
                "futures",
            ][..],
        ),
        (
            "huprior3r-geometry",
            &["huprior3r-core", "half", "nalgebra", "thiserror"][..],
        ),
        (
            "huprior3r-model",
            &[
                "huprior3r-core",
                "huprior3r-engine",
                "bytemuck",
                "half",
                "memmap2",
                "safetensors",
                "serde_json",
                "thiserror",
            ][..],
        ),
    ]);
    for (name, dir) in LAYERS {
        let deps = dependencies(&repo().join(dir).join("Cargo.toml"));
        assert!(!deps.is_empty(), "{name}: no [dependencies] found in {dir}/Cargo.toml");
        if let Some(ok) = allowed.get(name) {
            let extra: Vec<_> = deps.iter().filter(|d| !ok.contains(&d.as_str())).collect();
            assert!(
                extra.is_empty(),
                "{name} ({dir}/Cargo.toml) depends on {extra:?}, outside its layer's list {ok:?}"
            );
        }
    }
    // The CLI libraries belong to the top crate alone.
    let root = dependencies(&repo().join("Cargo.toml"));
    for cli in ["clap", "indicatif", "env_logger"] {
        assert!(root.contains(cli), "the root crate should be the user of {cli}");
    }
}

/// Every `.rs` file of a crate's `src/`, keyed by module path (`graph::plan`; "" = the crate root).
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    fn walk(dir: &Path, src: &Path, out: &mut BTreeMap<String, PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, src, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p.strip_prefix(src).unwrap().with_extension("");
                let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
                if matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    parts.pop();
                }
                out.insert(parts.join("::"), p);
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, src, &mut out);
    out
}

/// The code of a file without comments and without its `#[cfg(test)]` tail (unit tests may
/// reach anywhere).
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = match text.find("#[cfg(test)]") {
        Some(i) => &text[..i],
        None => &text[..],
    };
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The module paths that follow `prefix` (`crate::`, `super::`) in `code`, including each name of
/// a `prefix{a, b::c}` group.
fn paths_after(code: &str, prefix: &str) -> Vec<String> {
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == ':';
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find(prefix) {
        let before_ok = i == 0 || !rest[..i].ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_' || c == '$');
        rest = &rest[i + prefix.len()..];
        if !before_ok {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let item: String = item.trim().chars().take_while(|&c| ident(c)).collect();
                out.push(item.trim_end_matches(':').to_string());
            }
            out.push(String::new());
        } else {
            let p: String = rest.chars().take_while(|&c| ident(c)).collect();
            out.push(p.trim_end_matches(':').to_string());
        }
    }
    out
}

/// Module → the modules of the same crate it imports.
fn import_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules(src);
    let resolve = |path: &str| -> String {
        let parts: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
        (1..=parts.len())
            .rev()
            .map(|k| parts[..k].join("::"))
            .find(|m| mods.contains_key(m))
            .unwrap_or_default()
    };
    let mut graph = BTreeMap::new();
    for (m, file) in &mods {
        let c = code(file);
        let parent = m.rsplit_once("::").map_or("", |(p, _)| p);
        let mut targets = BTreeSet::new();
        for p in paths_after(&c, "crate::") {
            targets.insert(resolve(&p));
        }
        for p in paths_after(&c, "super::") {
            let full = if parent.is_empty() { p } else { format!("{parent}::{p}") };
            targets.insert(resolve(&full));
        }
        targets.remove(m);
        // The crate root declares the modules; a module naming `crate::Item` re-exported there
        // reaches the item's own module, which the root does not import back.
        targets.remove("");
        graph.insert(m.clone(), targets);
    }
    graph
}

/// A cycle of `graph`, if it has one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // 0 = unvisited, 1 = on the current path, 2 = done.
    fn visit(
        v: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        path.push(v.to_string());
        for w in graph.get(v).into_iter().flatten() {
            match state.get(w).copied().unwrap_or(0) {
                1 => {
                    let i = path.iter().position(|p| p == w).unwrap();
                    let mut cycle = path[i..].to_vec();
                    cycle.push(w.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(w, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in graph.keys() {
        if state.get(v).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(v, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn no_module_imports_form_a_cycle() {
    for (name, dir) in LAYERS {
        let src = repo().join(dir).join("src");
        let graph = import_graph(&src);
        assert!(
            graph.len() >= 3,
            "{name}: found only {} modules in {}",
            graph.len(),
            src.display()
        );
        if let Some(c) = find_cycle(&graph) {
            panic!("{name}: modules import each other in a loop: {}", c.join(" → "));
        }
    }
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let g = |edges: &[(&str, &str)]| {
        let mut m: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            m.entry(a.to_string()).or_default().insert(b.to_string());
            m.entry(b.to_string()).or_default();
        }
        m
    };
    assert_eq!(find_cycle(&g(&[("a", "b"), ("b", "c")])), None);
    let c = find_cycle(&g(&[("a", "b"), ("b", "c"), ("c", "a")])).unwrap();
    assert_eq!(c.first(), c.last());
    assert_eq!(c.len(), 4);
    // `use super::{x, y}` and `crate::a::b::Item` resolve to modules.
    assert_eq!(
        paths_after("use super::{plan, exec::Run};", "super::"),
        vec!["plan", "exec::Run", ""]
    );
    assert_eq!(
        paths_after("x = crate::graph::plan::Plan::new()", "crate::"),
        vec!["graph::plan::Plan::new"]
    );
    assert!(paths_after("$crate::kernel::X", "crate::").is_empty());
}

#[test]
fn lower_layers_never_name_a_higher_one() {
    // Cargo forbids the dependency; this second check reads the code itself (comments aside).
    let higher: [(&str, &[&str]); 4] = [
        (
            "crates/core/src",
            &[
                "huprior3r_engine",
                "huprior3r_geometry",
                "huprior3r_model",
                "huprior3r::",
            ],
        ),
        (
            "crates/engine/src",
            &["huprior3r_geometry", "huprior3r_model", "huprior3r::"],
        ),
        (
            "crates/geometry/src",
            &["huprior3r_engine", "huprior3r_model", "huprior3r::", "wgpu"],
        ),
        ("crates/model/src", &["huprior3r_geometry", "huprior3r::"]),
    ];
    for (dir, banned) in higher {
        for file in modules(&repo().join(dir)).values() {
            let c = code(file);
            for b in banned {
                assert!(!c.contains(b), "{} names `{b}`, a layer above it", file.display());
            }
        }
    }
}
