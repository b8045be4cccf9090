#!/usr/bin/env python3
"""Generates the entry points of shaders/conv2d_texture.wgsl (the lavapipe texture conv2d).

An implicit GEMM on the register tiles of tools/gen_matmul_texture.py: rows are output pixels
(flat q = oy*Wo + ox), the inner dimension runs over taps (ky, kx) and input channels in that
order, the same order as conv2d_lavapipe, so both give the same bits. One entry point per variant
`conv2d_texture_r{ROWS}v{VECS}`; the tuner (crates/engine/src/tune.rs) keeps the fastest.
Usage: tools/gen_conv_texture.py [--write]. The Rust side (`CONV2D_TEXTURE_VARIANTS` in
crates/engine/src/ops/conv2d.rs) lists the same variants; the kernel_contract test checks them.
"""
import pathlib
import re
import sys

VARIANTS = [(32, 1), (16, 2), (32, 2)]


def gen(rows: int, vecs: int) -> str:
    band_texels = 8 * vecs
    groups = rows // 8
    L = []
    L.append("@compute @workgroup_size(8)")
    L.append(f"fn conv2d_texture_r{rows}v{vecs}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,")
    L.append("        @builtin(local_invocation_index) lane: u32) {")
    L.append(f"    let blocks = (p.npix + {rows}u - 1u) / {rows}u;")
    L.append(f"    let bands = (p.cout / 4u + {band_texels}u - 1u) / {band_texels}u;")
    L.append("    let flat = flat_workgroup(wid, nwg);")
    L.append("    if (flat >= blocks * bands) {")
    L.append("        return;")
    L.append("    }")
    L.append(f"    let q0 = (flat % blocks) * {rows}u;")
    L.append(f"    let t0 = (flat / blocks) * {band_texels}u + lane;")
    L.append("    let h = i32(p.h);")
    L.append("    let wi = i32(p.w);")
    L.append("    let cin4 = i32(p.cin / 4u);")
    for i in range(rows):
        L.append("    " + " ".join(f"var acc{i}_{j} = vec4<f32>(0.0);" for j in range(vecs)))
    # lane l of group g holds pixel q0 + 8g + l (the last block repeats its last pixel)
    for g in range(groups):
        L.append(f"    let qp{g} = p.pix0 + min(q0 + {8 * g}u + lane, p.npix - 1u);")
        L.append(f"    let iy0_{g} = i32((qp{g} / p.wo) * p.stride) - i32(p.pad);")
        L.append(f"    let ix0_{g} = i32((qp{g} % p.wo) * p.stride) - i32(p.pad);")
    for j in range(vecs):
        L.append(f"    let wc{j} = i32(t0 + {8 * j}u);")
    L.append("    for (var ky = 0u; ky < p.k; ky++) {")
    L.append("        for (var kx = 0u; kx < p.k; kx++) {")
    for g in range(groups):
        L.append(f"            let iy{g} = iy0_{g} + i32(ky);")
        L.append(f"            let ix{g} = ix0_{g} + i32(kx);")
        L.append(f"            let ok{g} = iy{g} >= 0 && iy{g} < h && ix{g} >= 0 && ix{g} < wi;")
        L.append(f"            let ty{g} = select(0, iy{g} - i32(p.in_row0), ok{g});")
        L.append(f"            let tx{g} = select(0, ix{g} * cin4, ok{g});")
    L.append("            let wrow = i32((ky * p.k + kx) * p.cin);")
    L.append("            for (var c = 0; c < cin4; c++) {")
    for u in range(4):
        for j in range(vecs):
            L.append(f"                let b{u}_{j} = textureLoad(w_tex, vec2<i32>(wc{j}, wrow + 4 * c + {u}), 0);")
    for g in range(groups):
        L.append(f"                let al{g} = select(vec4<f32>(0.0), textureLoad(x_tex, vec2<i32>(tx{g} + c, ty{g}), 0), ok{g});")
    for i in range(rows):
        L.append(f"                let av{i} = subgroupBroadcast(al{i // 8}, {i % 8}u);")
        for u in range(4):
            L.append(f"                let a{i}_{u} = vec4<f32>(av{i}.{'xyzw'[u]}); "
                     + " ".join(f"acc{i}_{j} = fma(a{i}_{u}, b{u}_{j}, acc{i}_{j});" for j in range(vecs)))
    L.append("            }")
    L.append("        }")
    L.append("    }")
    L.append(f"    var tile: array<vec4<f32>, {rows * vecs}>;")
    for i in range(rows):
        L.append("    " + " ".join(f"tile[{i * vecs + j}u] = acc{i}_{j};" for j in range(vecs)))
    L.append(f"    let n = min({rows}u, p.npix - q0);")
    L.append(f"    for (var t = 0u; t < n * {vecs * 4}u; t++) {{")
    L.append(f"        let i = t / {vecs * 4}u;")
    L.append(f"        let j = (t / 4u) % {vecs}u;")
    L.append("        let co = (t0 + j * 8u) * 4u + t % 4u;")
    L.append("        if (co < p.cout) {")
    L.append(f"            store(q0 + i, co, tile[i * {vecs}u + j][t % 4u]);")
    L.append("        }")
    L.append("    }")
    L.append("}")
    return "\n".join(L) + "\n"


def block() -> str:
    body = "\n".join(gen(r, v) for r, v in VARIANTS)
    return ("// ---- begin generated: tools/gen_conv_texture.py (do not edit by hand) ----\n"
            + body + "// ---- end generated ----\n")


if __name__ == "__main__":
    b = block()
    if "--write" in sys.argv[1:]:
        wgsl = pathlib.Path(__file__).resolve().parent.parent / "shaders" / "conv2d_texture.wgsl"
        text = wgsl.read_text()
        text = re.sub(r"// ---- begin generated.*?// ---- end generated ----\n", lambda _: b, text, flags=re.S)
        wgsl.write_text(text)
    else:
        print(b, end="")
