#!/usr/bin/env python3
"""Generates the lavapipe conv kernels of shaders/conv2d.wgsl and shaders/conv_transpose2d.wgsl
from one template each (shaders/conv2d_lavapipe.wgsl.in, shaders/conv_transpose2d_lavapipe.wgsl.in).

Each file has two lavapipe entry points that are the same code unrolled for J = 4 and J = 8
vec4 accumulators per pixel and lane (128- and 256-channel bands), over 16 pixels; llvmpipe keeps
local arrays in scratch memory, hence named accumulators, hence unrolled text. The template
states that text once. Template language (the engine's test `conv_templates` expands it too and
fails when a committed file differs from its template):
    {{for i}} ... {{end}}    the lines between, once per pixel i = 0..PIX (16)
    {{for j}} ... {{end}}    once per vector j = 0..J
    [[i:TEXT@@SEP]]          TEXT once per i, joined by SEP (\\n in SEP is a newline); [[j:...]] per j
    {i} {j} {j*32} {i+1}     the loop variable, times / plus a constant
    {NAME} {J} {BAND}        the entry point's name, J, and its channel band 32·J
    {{# ...}}                a template comment line (not copied)
The generated block sits between `// ---- begin generated: ...` and `// ---- end generated ----`;
the begin line names the template and the variants (NAME=J). Usage:
    tools/gen_conv_lavapipe.py [--write]    without --write: exit 1 if a committed file differs
"""
import pathlib
import re
import sys

PIX = 16
ROOT = pathlib.Path(__file__).resolve().parent.parent
FILES = ["conv2d", "conv_transpose2d"]
BEGIN = re.compile(r"^// ---- begin generated: tools/gen_conv_lavapipe\.py (\S+) ((?:\S+=\d+ ?)+)\(do not edit by hand\) ----\n", re.M)
END = "// ---- end generated ----\n"


def subst(text: str, env: dict) -> str:
    def one(m: re.Match) -> str:
        name, mul, add = m.group(1), m.group(2), m.group(3)
        v = env[name]
        if isinstance(v, str):
            return v
        return str(v * int(mul or 1) + int(add or 0))
    return re.sub(r"\{([A-Za-z]+)(?:\*(\d+))?(?:\+(\d+))?\}", one, text)


def inline(line: str, env: dict) -> str:
    def one(m: re.Match) -> str:
        var, body, sep = m.group(1), m.group(2), m.group(3).replace("\\n", "\n")
        n = PIX if var == "i" else env["J"]
        return sep.join(subst(body, {**env, var: k}) for k in range(n))
    return re.sub(r"\[\[([ij]):(.*?)@@(.*?)\]\]", one, line)


def expand(lines: list, env: dict) -> list:
    out = []
    k = 0
    while k < len(lines):
        m = re.fullmatch(r"\s*\{\{for ([ij])\}\}\s*", lines[k])
        if m:
            depth, e = 1, k + 1
            while depth:
                if re.fullmatch(r"\s*\{\{for [ij]\}\}\s*", lines[e]):
                    depth += 1
                elif lines[e].strip() == "{{end}}":
                    depth -= 1
                e += 1
            var = m.group(1)
            for v in range(PIX if var == "i" else env["J"]):
                out += expand(lines[k + 1:e - 1], {**env, var: v})
            k = e
            continue
        if not lines[k].lstrip().startswith("{{#"):
            out.append(subst(inline(lines[k], env), env))
        k += 1
    return out


def generate(template: str, variants: list) -> str:
    lines = template.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    blocks = []
    for name, j in variants:
        blocks.append("\n".join(expand(lines, {"NAME": name, "J": j, "BAND": 32 * j})) + "\n")
    return "\n".join(blocks)


def main() -> int:
    ok = True
    for f in FILES:
        path = ROOT / "shaders" / f"{f}.wgsl"
        text = path.read_text()
        m = BEGIN.search(text)
        if not m:
            print(f"{path}: no generated block", file=sys.stderr)
            return 2
        variants = [(v.split("=")[0], int(v.split("=")[1])) for v in m.group(2).split()]
        template = (ROOT / "shaders" / m.group(1)).read_text()
        start = m.end()
        end = text.index(END, start)
        want = generate(template, variants)
        if text[start:end] != want:
            ok = False
            if "--write" in sys.argv:
                path.write_text(text[:start] + want + text[end:])
                print(f"wrote {path}")
            else:
                print(f"{path} differs from {m.group(1)}", file=sys.stderr)
    return 0 if ok or "--write" in sys.argv else 1


if __name__ == "__main__":
    sys.exit(main())
