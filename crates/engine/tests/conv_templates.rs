//! The lavapipe conv kernels of `shaders/conv2d.wgsl` and `shaders/conv_transpose2d.wgsl` are
//! generated from one template each (`shaders/*_lavapipe.wgsl.in`, expanded by
//! `tools/gen_conv_lavapipe.py`). This test expands the templates itself and fails when a
//! committed block is not exactly the expansion, so the J = 4 and J = 8 kernels cannot drift
//! apart. The template language is the script's (see its docstring).

use std::path::{Path, PathBuf};

const PIX: i64 = 16;
const END: &str = "// ---- end generated ----\n";

fn shaders() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders")
}

/// Variables in scope: the loop variables and the variant's NAME / J / BAND.
#[derive(Clone)]
struct Env {
    name: String,
    j_count: i64,
    vars: Vec<(char, i64)>,
}

impl Env {
    fn with(&self, v: char, k: i64) -> Env {
        let mut e = self.clone();
        e.vars.push((v, k));
        e
    }
    fn int(&self, v: &str) -> i64 {
        match v {
            "J" => self.j_count,
            "BAND" => 32 * self.j_count,
            _ => {
                let c = v.chars().next().unwrap();
                self.vars
                    .iter()
                    .rev()
                    .find(|(n, _)| *n == c)
                    .unwrap_or_else(|| panic!("`{v}` unbound"))
                    .1
            }
        }
    }
    fn count(&self, v: char) -> i64 {
        if v == 'i' {
            PIX
        } else {
            self.j_count
        }
    }
}

/// `{v}`, `{v*M}`, `{v+A}`, `{v*M+A}`, `{NAME}`.
fn subst(text: &str, env: &Env) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(a) = rest.find('{') {
        let Some(b) = rest[a..].find('}') else { break };
        let inner = &rest[a + 1..a + b];
        let ok = !inner.is_empty() && inner.chars().all(|c| c.is_ascii_alphanumeric() || c == '*' || c == '+');
        out.push_str(&rest[..a]);
        if !ok {
            out.push('{');
            rest = &rest[a + 1..];
            continue;
        }
        if inner == "NAME" {
            out.push_str(&env.name);
        } else {
            let (head, add) = inner
                .split_once('+')
                .map_or((inner, 0), |(h, a)| (h, a.parse().unwrap()));
            let (var, mul) = head.split_once('*').map_or((head, 1), |(v, m)| (v, m.parse().unwrap()));
            out.push_str(&(env.int(var) * mul + add).to_string());
        }
        rest = &rest[a + b + 1..];
    }
    out.push_str(rest);
    out
}

/// `[[v:TEXT@@SEP]]`: TEXT once per value of v, joined by SEP (`\n` = newline).
fn inline(line: &str, env: &Env) -> String {
    let mut out = String::new();
    let mut rest = line;
    while let Some(a) = rest.find("[[") {
        let b = a + rest[a..].find("]]").expect("unclosed [[");
        let inner = &rest[a + 2..b];
        let var = inner.chars().next().unwrap();
        let (body, sep) = inner[2..].split_once("@@").expect("[[v:TEXT@@SEP]]");
        let sep = sep.replace("\\n", "\n");
        let parts: Vec<String> = (0..env.count(var)).map(|k| subst(body, &env.with(var, k))).collect();
        out.push_str(&rest[..a]);
        out.push_str(&parts.join(&sep));
        rest = &rest[b + 2..];
    }
    out.push_str(rest);
    out
}

fn for_var(line: &str) -> Option<char> {
    let t = line.trim();
    t.strip_prefix("{{for ")
        .and_then(|r| r.strip_suffix("}}"))
        .and_then(|v| v.chars().next())
}

fn expand(lines: &[&str], env: &Env, out: &mut Vec<String>) {
    let mut k = 0;
    while k < lines.len() {
        if let Some(var) = for_var(lines[k]) {
            let (mut depth, mut e) = (1, k + 1);
            while depth > 0 {
                if for_var(lines[e]).is_some() {
                    depth += 1;
                } else if lines[e].trim() == "{{end}}" {
                    depth -= 1;
                }
                e += 1;
            }
            for v in 0..env.count(var) {
                expand(&lines[k + 1..e - 1], &env.with(var, v), out);
            }
            k = e;
            continue;
        }
        if !lines[k].trim_start().starts_with("{{#") {
            out.push(subst(&inline(lines[k], env), env));
        }
        k += 1;
    }
}

fn generate(template: &str, variants: &[(String, i64)]) -> String {
    let lines: Vec<&str> = template.strip_suffix('\n').unwrap_or(template).split('\n').collect();
    let blocks: Vec<String> = variants
        .iter()
        .map(|(name, j)| {
            let mut out = Vec::new();
            let env = Env {
                name: name.clone(),
                j_count: *j,
                vars: Vec::new(),
            };
            expand(&lines, &env, &mut out);
            out.join("\n") + "\n"
        })
        .collect();
    blocks.join("\n")
}

/// The generated block of `file`, its template and its expansion.
fn check(file: &str) -> (String, String, usize) {
    let text = std::fs::read_to_string(shaders().join(file)).unwrap();
    let begin = "// ---- begin generated: tools/gen_conv_lavapipe.py ";
    let a = text.find(begin).unwrap_or_else(|| panic!("{file}: no generated block"));
    let line_end = a + text[a..].find('\n').unwrap();
    let spec = text[a + begin.len()..line_end]
        .strip_suffix(" (do not edit by hand) ----")
        .expect("begin line");
    let mut words = spec.split_whitespace();
    let template_file = words.next().unwrap();
    let variants: Vec<(String, i64)> = words
        .map(|w| {
            let (n, j) = w.split_once('=').expect("NAME=J");
            (n.to_string(), j.parse().unwrap())
        })
        .collect();
    assert_eq!(variants.len(), 2, "{file}: expected the J = 4 and J = 8 variants");
    let template = std::fs::read_to_string(shaders().join(template_file)).unwrap();
    let start = line_end + 1;
    let end = start + text[start..].find(END).expect("end marker");
    (
        text[start..end].to_string(),
        generate(&template, &variants),
        template.lines().count(),
    )
}

fn assert_generated(file: &str) {
    let (committed, want, template_lines) = check(file);
    if committed != want {
        let first = committed
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(committed.lines().count().min(want.lines().count()));
        panic!(
            "{file}: the generated block differs from its template at block line {} \
             (run tools/gen_conv_lavapipe.py --write):\n  committed: {:?}\n  template:  {:?}",
            first + 1,
            committed.lines().nth(first),
            want.lines().nth(first)
        );
    }
    println!(
        "{file}: {} generated lines from a {template_lines}-line template",
        want.lines().count()
    );
}

#[test]
fn conv2d_lavapipe_kernels_are_the_templates_expansion() {
    assert_generated("conv2d.wgsl");
}

#[test]
fn conv_transpose2d_lavapipe_kernels_are_the_templates_expansion() {
    assert_generated("conv_transpose2d.wgsl");
}

#[test]
fn the_expander_knows_its_language() {
    let t = "{{# dropped}}\nfn {NAME}() {\n    {{for j}}\n    let w{j} = x[{j*32+1}u];\n    {{end}}\n    [[i:a{i}@@ + ]];\n}\n";
    let g = generate(t, &[("k".into(), 2)]);
    let sum: Vec<String> = (0..16).map(|i| format!("a{i}")).collect();
    assert_eq!(
        g,
        format!(
            "fn k() {{\n    let w0 = x[1u];\n    let w1 = x[33u];\n    {};\n}}\n",
            sum.join(" + ")
        )
    );
}
