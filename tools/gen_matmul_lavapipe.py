#!/usr/bin/env python3
"""Generates the `matmul_lavapipe` entry point of shaders/matmul_lavapipe.wgsl (the lavapipe tuning).

The kernel is written out with named accumulators because llvmpipe keeps function-local arrays
in scratch memory; generating it keeps the accumulator lines consistent. Usage:
    tools/gen_matmul_lavapipe.py ROWS VECS UNROLL [--inter] [--subgroup] [--write]
ROWS rows per workgroup, VECS vec4 per lane (lane-dependent W loads; band = 32 * VECS columns;
lane l holds the 4*VECS consecutive columns band + l*4*VECS.., or with --inter the columns
band + j*32 + l*4), UNROLL (1 or 4) k-steps per loop iteration (4: one vec4 load of A per row).
--subgroup (UNROLL 4, ROWS % 8 == 0): lane l loads the vec4 of row 8g + l and subgroupBroadcast
hands it to the others, so each per-lane load fetches 8 different rows instead of 8 copies of one. --write replaces the block between the markers in
shaders/matmul_lavapipe.wgsl and the declared CPU_ROWS / CPU_BAND constants of
crates/engine/src/ops/matmul.rs; without it the
snippet goes to stdout.
"""
import pathlib
import re
import sys

SUBGROUP = "--subgroup" in sys.argv


def gen(rows: int, vecs: int, unroll: int, inter: bool) -> str:
    band = 32 * vecs
    args = f"{rows} {vecs} {unroll}" + (" --inter" if inter else "") + (" --subgroup" if SUBGROUP else "")
    vstride = 32 if inter else 4
    lstride = "4u" if inter else "(4u * CPU_VECS)"
    decl = "\n".join("    " + " ".join(f"var acc{i}_{j} = vec4<f32>(0.0);" for j in range(vecs)) for i in range(rows))
    rowoff = "\n".join(f"    let ra{i} = p.off_a + min(r0 + {i}u, p.m - 1u) * p.k;" for i in range(rows))
    if SUBGROUP:
        rowoff += "\n" + "\n".join(f"    let ral{g} = p.off_a + min(r0 + {8 * g}u + lane, p.m - 1u) * p.k;" for g in range(rows // 8))
    cols = "\n".join(f"    let cw{j} = clamp_col(c0 + {vstride * j}u);" for j in range(vecs))

    def body(u_count: int, indent: str) -> str:
        lines = []
        for u in range(u_count):
            ku = "k" if u == 0 else f"k + {u}u"
            lines.append(f"let wrow{u} = ({ku}) * p.n;")
            for j in range(vecs):
                lines.append(f"let b{u}_{j} = load_w_cols(wrow{u}, cw{j});")
        if u_count == 4 and SUBGROUP:
            for g in range(rows // 8):
                lines.append(f"let avl{g} = load_a4(ral{g} + k);")
        for i in range(rows):
            if u_count == 4 and SUBGROUP:
                lines.append(f"let av{i} = subgroupBroadcast(avl{i // 8}, {i % 8}u);")
            elif u_count == 4:
                lines.append(f"let av{i} = load_a4(ra{i} + k);")
            for u in range(u_count):
                ku = "k" if u == 0 else f"k + {u}u"
                src = f"av{i}.{'xyzw'[u]}" if u_count == 4 else f"a[ra{i} + {ku}]"
                lines.append(
                    f"let a{i}_{u} = vec4<f32>({src}); "
                    + " ".join(f"acc{i}_{j} = fma(a{i}_{u}, b{u}_{j}, acc{i}_{j});" for j in range(vecs))
                )
        return "\n".join(indent + l for l in lines)

    if unroll > 1:
        loops = f"""    let k_main = p.k - p.k % {unroll}u;
    var k = 0u;
    for (; k < k_main; k += {unroll}u) {{
{body(unroll, "        ")}
    }}
    for (; k < p.k; k++) {{
{body(1, "        ")}
    }}"""
    else:
        loops = f"""    for (var k = 0u; k < p.k; k++) {{
{body(1, "        ")}
    }}"""
    tile = "\n".join(f"    tile[{i * vecs + j}u] = acc{i}_{j};" for i in range(rows) for j in range(vecs))
    return f"""// ---- begin generated: tools/gen_matmul_lavapipe.py {args} (do not edit by hand) ----
const CPU_ROWS: u32 = {rows}u;
const CPU_VECS: u32 = {vecs}u;
const CPU_BAND: u32 = {band}u;

@compute @workgroup_size(8)
fn matmul_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lane: u32) {{
    let row_blocks = (p.m + CPU_ROWS - 1u) / CPU_ROWS;
    let bands = (p.n + CPU_BAND - 1u) / CPU_BAND;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= row_blocks * bands) {{
        return;
    }}
    let r0 = (flat % row_blocks) * CPU_ROWS;
    let c0 = (flat / row_blocks) * CPU_BAND + lane * {lstride};
{decl}
{rowoff}
    // Columns of the ragged last band are clamped into the matrix: they compute garbage that
    // the epilogue never writes, and the loop stays free of per-lane guards.
{cols}
    // The k loop is unrolled {unroll}x: llvmpipe writes a loop-carried variable back through the
    // execution mask once per iteration, so each accumulator takes {unroll} FMAs per write-back.
{loops}
    // One epilogue loop with a data-dependent trip count, so the driver emits the epilogue once
    // instead of unrolling it for every accumulator (which made pipeline creation take seconds).
    var tile: array<vec4<f32>, {rows * vecs}>;
{tile}
    let rows = min(CPU_ROWS, p.m - r0);
    for (var t = 0u; t < rows * CPU_VECS * 4u; t++) {{
        let i = t / (CPU_VECS * 4u);
        let j = (t / 4u) % CPU_VECS;
        let c = c0 + j * {vstride}u + (t % 4u);
        if (c < p.n) {{
            epilogue(r0 + i, c, tile[i * CPU_VECS + j][t % 4u]);
        }}
    }}
}}

// With W_VEC (N % 4 == 0) a lane's 4 columns are all in range or all past the end; the latter
// are clamped to the row's last 4 columns. Otherwise columns are clamped one by one.
fn clamp_col(c: u32) -> u32 {{
    return select(c, min(c, p.n - 4u), W_VEC);
}}

fn load_w_cols(row: u32, c: u32) -> vec4<f32> {{
    if (W_VEC) {{
        return load_w4(row + c);
    }}
    let last = p.n - 1u;
    return vec4<f32>(load_w(row + min(c, last)), load_w(row + min(c + 1u, last)),
                     load_w(row + min(c + 2u, last)), load_w(row + min(c + 3u, last)));
}}

// ---- end generated ----
"""


def write(snippet: str, rows: int, vecs: int) -> None:
    root = pathlib.Path(__file__).resolve().parent.parent
    wgsl = root / "shaders" / "matmul_lavapipe.wgsl"
    text = wgsl.read_text()
    text = re.sub(r"// ---- begin generated.*?// ---- end generated ----\n", lambda _: snippet, text, flags=re.S)
    wgsl.write_text(text)
    # The Rust side reads these from MATMUL_LAVAPIPE's declared constants, which the engine's
    # kernel_contract test checks against the shader.
    rs = root / "crates" / "engine" / "src" / "ops" / "matmul.rs"
    text = rs.read_text()
    text = re.sub(r'WgslConst \{ name: "CPU_ROWS", value: \d+ \}', f'WgslConst {{ name: "CPU_ROWS", value: {rows} }}', text)
    text = re.sub(r'WgslConst \{ name: "CPU_BAND", value: \d+ \}', f'WgslConst {{ name: "CPU_BAND", value: {32 * vecs} }}', text)
    rs.write_text(text)


if __name__ == "__main__":
    r, v, u = (int(x) for x in sys.argv[1:4])
    assert u in (1, 4), "UNROLL is 1 or 4 (4: one vec4 load of A per row)"
    assert not SUBGROUP or (u == 4 and r % 8 == 0), "--subgroup needs UNROLL 4 and ROWS % 8 == 0"
    s = gen(r, v, u, "--inter" in sys.argv[4:])
    if "--write" in sys.argv[4:]:
        write(s, r, v)
    else:
        print(s, end="")
