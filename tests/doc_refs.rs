//! Every `§` reference points at a section that exists: a cited `docs/<file>.md` must exist and so
//! must each section number after it (`docs/model.md §5, §15.3`, `§3–§9`), as a numbered heading of
//! that file (`## 5. …`, `### 15.3 …`); the bare `§n` references inside a design document must be
//! its own headings; and nothing may cite the design documents by a name outside `docs/` (the
//! names they had before they were in the repository). Scans the sources, shaders, tools, tests,
//! benches, examples, the README and the documents themselves. No GPU needed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The folders scanned below the repository root (and `README.md` beside them).
const DIRS: [&str; 8] = [
    "src", "crates", "shaders", "tools", "tests", "benches", "examples", "docs",
];
/// The file types that carry references.
const EXTS: [&str; 5] = ["rs", "wgsl", "py", "md", "sh"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<_> = entries.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with('.') || name == "target" {
            continue;
        }
        if p.is_dir() {
            walk(&p, out);
        } else if p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| EXTS.contains(&e))
        {
            out.push(p);
        }
    }
}

fn scanned_files() -> Vec<PathBuf> {
    let r = root();
    let mut files = vec![r.join("README.md")];
    for d in DIRS {
        walk(&r.join(d), &mut files);
    }
    files
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap_or(p).display().to_string()
}

/// The section numbers of a document: `## 3. Title` → "3", `### 3.2 Title` → "3.2".
fn headings(text: &str) -> BTreeSet<String> {
    let mut s = BTreeSet::new();
    for line in text.lines() {
        let t = line.trim_start_matches('#');
        if t.len() == line.len() || !t.starts_with(' ') {
            continue;
        }
        let num: String = t
            .trim_start()
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        let num = num.trim_end_matches('.');
        if !num.is_empty() && num.split('.').all(|p| !p.is_empty()) {
            s.insert(num.to_string());
        }
    }
    s
}

/// Byte offset → 1-based line number.
fn line_of(text: &str, at: usize) -> usize {
    text[..at].bytes().filter(|&b| b == b'\n').count() + 1
}

/// Skips spaces, line breaks and the comment markers that start a continued comment line.
fn skip_gap(b: &[u8], mut i: usize) -> usize {
    loop {
        let start = i;
        while i < b.len() && (b[i] == b' ' || b[i] == b'\t' || b[i] == b'\n' || b[i] == b'\r') {
            i += 1;
        }
        if b[start..i].contains(&b'\n') {
            for marker in ["//!", "///", "//", "#", "*"] {
                if b[i..].starts_with(marker.as_bytes()) {
                    i += marker.len();
                    break;
                }
            }
        }
        if i == start {
            return i;
        }
    }
}

/// A section number `n(.m)*` at `i`, and the index after it.
fn number(b: &[u8], i: usize) -> Option<(String, usize)> {
    let mut j = i;
    while j < b.len() && (b[j].is_ascii_digit() || (b[j] == b'.' && j + 1 < b.len() && b[j + 1].is_ascii_digit())) {
        j += 1;
    }
    (j > i && b[i].is_ascii_digit()).then(|| (String::from_utf8_lossy(&b[i..j]).into_owned(), j))
}

const SECTION: &str = "§";

/// The chain of section numbers that starts at `i` (just after a document name, or at a `§`): `§a`,
/// then more `§b` after `,` `;` `/` `–` `-` `and` `or` separators.
fn chain(b: &[u8], mut i: usize) -> (Vec<(String, usize)>, usize) {
    let sec = SECTION.as_bytes();
    let mut found = Vec::new();
    loop {
        let j = skip_gap(b, i);
        if !b[j..].starts_with(sec) {
            return (found, i);
        }
        let Some((n, after)) = number(b, j + sec.len()) else {
            return (found, i);
        };
        found.push((n, j));
        i = after;
        // A separator followed by another `§` continues the chain.
        let mut k = i;
        while k < b.len() && b[k] == b' ' {
            k += 1;
        }
        let seps: [&[u8]; 8] = [b",", b";", b"/", "–".as_bytes(), b"-", b"and ", b"or ", b"&"];
        match seps.iter().find(|s| b[k..].starts_with(s)) {
            Some(s) => {
                let next = skip_gap(b, k + s.len());
                if !b[next..].starts_with(sec) {
                    return (found, i);
                }
                i = k + s.len();
            }
            None => return (found, i),
        }
    }
}

#[test]
fn every_section_reference_resolves() {
    let docs_dir = root().join("docs");
    let mut docs: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    if let Ok(entries) = std::fs::read_dir(&docs_dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().and_then(|x| x.to_str()) == Some("md") {
                let name = p.file_name().unwrap().to_str().unwrap().to_string();
                docs.insert(name, headings(&std::fs::read_to_string(&p).unwrap()));
            }
        }
    }
    // A document is cited as `docs/<name>.md`: the documents' own names and the names they had
    // before they were in the repository (spelled at run time so this file does not cite them).
    let mut bare_names: Vec<String> = ["network", "huprior3r", "pipeline", "engine"]
        .iter()
        .map(|n| format!("{n}.md"))
        .collect();
    bare_names.extend(docs.keys().filter(|n| *n != "README.md").cloned());
    bare_names.sort();
    bare_names.dedup();

    let mut failures = Vec::new();
    let mut checked = 0usize;
    for path in scanned_files() {
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let file = rel(&path);
        let b = text.as_bytes();
        let mut claimed = BTreeSet::new(); // offsets of `§` already read as part of a cited chain

        // `docs/<name>.md` followed by its section chain.
        let prefix = "docs/";
        let mut from = 0;
        while let Some(k) = text[from..].find(prefix) {
            let start = from + k;
            from = start + prefix.len();
            let name_end = text[from..]
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.'))
                .map_or(text.len(), |e| from + e);
            let name = text[from..name_end].trim_end_matches('.');
            if !name.ends_with(".md") || name.contains('<') {
                continue;
            }
            let after_name = from + name.len();
            let (sections, _) = chain(b, after_name);
            let at = line_of(&text, start);
            let Some(heads) = docs.get(name) else {
                failures.push(format!("{file}:{at}: cites docs/{name}, which does not exist"));
                continue;
            };
            for (n, pos) in sections {
                claimed.insert(pos);
                checked += 1;
                if !heads.contains(&n) {
                    failures.push(format!(
                        "{file}:{}: docs/{name} has no section {SECTION}{n}",
                        line_of(&text, pos)
                    ));
                }
            }
        }

        // Inside a design document, a bare `§n` is one of its own sections.
        let own = path.parent() == Some(docs_dir.as_path()) && path.file_name().is_some_and(|n| n != "README.md");
        if own {
            let heads = &docs[path.file_name().unwrap().to_str().unwrap()];
            let mut i = 0;
            while let Some(k) = text[i..].find(SECTION) {
                let pos = i + k;
                i = pos + SECTION.len();
                if claimed.contains(&pos) {
                    continue;
                }
                let (sections, end) = chain(b, pos);
                for (n, p) in sections {
                    claimed.insert(p);
                    checked += 1;
                    if !heads.contains(&n) {
                        failures.push(format!(
                            "{file}:{}: no section {SECTION}{n} in this document",
                            line_of(&text, p)
                        ));
                    }
                }
                i = i.max(end);
            }
        }

        // A document name without its folder: an old name, or a reference this test cannot check.
        for old in &bare_names {
            let mut j = 0;
            while let Some(k) = text[j..].find(old.as_str()) {
                let pos = j + k;
                j = pos + old.len();
                let before = text[..pos].chars().next_back();
                if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
                    continue; // part of a longer name
                }
                if text[..pos].ends_with(prefix) {
                    continue;
                }
                failures.push(format!(
                    "{file}:{}: `{old}` without `docs/`; cite docs/<file>.md {SECTION}<n>",
                    line_of(&text, pos)
                ));
            }
        }
    }
    assert!(
        docs.len() >= 3,
        "docs/ must hold the design documents (found {:?})",
        docs.keys()
    );
    assert!(
        checked > 0,
        "no section reference found at all: is the scan looking in the right place?"
    );
    assert!(
        failures.is_empty(),
        "{} bad references:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn headings_and_chains_parse_as_documented() {
    let h = headings("# Title\n## 3. Patch embedding\n### 3.2 Batches\n#### 3.2.1 Deeper\n## Not numbered\n");
    assert_eq!(h, ["3", "3.2", "3.2.1"].iter().map(|s| s.to_string()).collect());
    let text = format!("x {s}5, {s}15.3 and {s}2 step 4; {s}3–{s}9. {s}1", s = SECTION);
    let (found, _) = chain(text.as_bytes(), 1);
    let nums: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(nums, ["5", "15.3", "2"]);
    let wrapped = format!(" (\n/// {}4 text", SECTION);
    let (found, _) = chain(wrapped.as_bytes(), 0);
    assert!(found.is_empty(), "a `(` ends the chain");
    let wrapped = format!("\n/// {}4 text", SECTION);
    let (found, _) = chain(wrapped.as_bytes(), 0);
    assert_eq!(
        found.len(),
        1,
        "a reference wrapped onto the next comment line still counts"
    );
}
