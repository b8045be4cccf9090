#!/usr/bin/env python3
"""Generates the entry points of shaders/matmul_texture.wgsl (the lavapipe texture matmul).

One entry point per variant `matmul_texture_r{ROWS}v{VECS}`: a workgroup of 8 lanes owns ROWS
rows x 32*VECS columns; lane l holds ROWS x VECS vec4 accumulators at texels band + 8j + l of W.
The tuner (crates/engine/src/tune.rs) times the variants on the device and keeps the fastest.
Accumulators are named variables (llvmpipe keeps function-local arrays in scratch memory).
Usage: tools/gen_matmul_texture.py [--write]   (without --write the block goes to stdout)
The variant list is VARIANTS below; the Rust side (`MATMUL_TEXTURE_VARIANTS` in
crates/engine/src/ops/matmul.rs) must list the same ones (the engine's kernel_contract test checks
every declared entry point against the WGSL).
"""
import pathlib
import re
import sys

VARIANTS = [(16, 2), (24, 2), (32, 1), (32, 2), (48, 1), (16, 4)]


def gen(rows: int, vecs: int) -> str:
    band_texels = 8 * vecs
    name = f"matmul_texture_r{rows}v{vecs}"
    L = []
    L.append(f"@compute @workgroup_size(8)")
    L.append(f"fn {name}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,")
    L.append(f"        @builtin(local_invocation_index) lane: u32) {{")
    L.append(f"    let row_blocks = (p.m + {rows}u - 1u) / {rows}u;")
    L.append(f"    let bands = (p.n / 4u + {band_texels}u - 1u) / {band_texels}u;")
    L.append(f"    let flat = flat_workgroup(wid, nwg);")
    L.append(f"    if (flat >= row_blocks * bands) {{")
    L.append(f"        return;")
    L.append(f"    }}")
    L.append(f"    let r0 = (flat % row_blocks) * {rows}u;")
    L.append(f"    let t0 = (flat / row_blocks) * {band_texels}u + lane;")
    for i in range(rows):
        L.append("    " + " ".join(f"var acc{i}_{j} = vec4<f32>(0.0);" for j in range(vecs)))
    for g in range(rows // 8):
        L.append(f"    let ar{g} = i32(min(r0 + {8 * g}u + lane, p.m - 1u));")
    for j in range(vecs):
        L.append(f"    let wc{j} = i32(t0 + {8 * j}u);")
    L.append(f"    for (var k = 0u; k < p.k; k += 4u) {{")
    L.append(f"        let kt = i32(k / 4u);")
    for u in range(4):
        for j in range(vecs):
            L.append(f"        let b{u}_{j} = textureLoad(w_tex, vec2<i32>(wc{j}, i32(k) + {u}), 0);")
    for g in range(rows // 8):
        L.append(f"        let al{g} = textureLoad(a_tex, vec2<i32>(kt, ar{g}), 0);")
    for i in range(rows):
        L.append(f"        let av{i} = subgroupBroadcast(al{i // 8}, {i % 8}u);")
        for u in range(4):
            L.append(f"        let a{i}_{u} = vec4<f32>(av{i}.{'xyzw'[u]}); "
                     + " ".join(f"acc{i}_{j} = fma(a{i}_{u}, b{u}_{j}, acc{i}_{j});" for j in range(vecs)))
    L.append(f"    }}")
    L.append(f"    var tile: array<vec4<f32>, {rows * vecs}>;")
    for i in range(rows):
        L.append("    " + " ".join(f"tile[{i * vecs + j}u] = acc{i}_{j};" for j in range(vecs)))
    L.append(f"    store_tile_r{rows}v{vecs}(r0, t0, &tile);")
    L.append(f"}}")
    L.append(f"")
    L.append(f"// One epilogue loop with a data-dependent trip count, so the driver emits it once.")
    L.append(f"fn store_tile_r{rows}v{vecs}(r0: u32, t0: u32, tile: ptr<function, array<vec4<f32>, {rows * vecs}>>) {{")
    L.append(f"    let rows = min({rows}u, p.m - r0);")
    L.append(f"    for (var t = 0u; t < rows * {vecs * 4}u; t++) {{")
    L.append(f"        let i = t / {vecs * 4}u;")
    L.append(f"        let j = (t / 4u) % {vecs}u;")
    L.append(f"        let c = (t0 + j * 8u) * 4u + t % 4u;")
    L.append(f"        if (c < p.n) {{")
    L.append(f"            epilogue(r0 + i, c, (*tile)[i * {vecs}u + j][t % 4u]);")
    L.append(f"        }}")
    L.append(f"    }}")
    L.append(f"}}")
    return "\n".join(L) + "\n"


def block() -> str:
    body = "\n".join(gen(r, v) for r, v in VARIANTS)
    return ("// ---- begin generated: tools/gen_matmul_texture.py (do not edit by hand) ----\n"
            + body + "// ---- end generated ----\n")


if __name__ == "__main__":
    b = block()
    if "--write" in sys.argv[1:]:
        wgsl = pathlib.Path(__file__).resolve().parent.parent / "shaders" / "matmul_texture.wgsl"
        text = wgsl.read_text()
        text = re.sub(r"// ---- begin generated.*?// ---- end generated ----\n", lambda _: b, text, flags=re.S)
        wgsl.write_text(text)
    else:
        print(b, end="")
