"""PyTorch CPU reference timing of one pair forward, for side-by-side comparison with `huprior3r bench-pair`.

Builds huprior3r_ref's network for a preset with seeded random weights in float32, runs one pair (both
views, both decoders, both heads, batch 1) under torch.no_grad() with torch's default threads: one warm-up,
then --iters timed pairs. Prints wall and CPU seconds per pair (getrusage, self + children, user + sys),
the pair's GFLOP (torch.utils.flop_counter on a meta-device copy: matmuls, attention products and convs,
no elementwise ops) and GFLOP per CPU-second, torch threads and version, the CPU model and its vector
extensions, and the peak RSS. --json FILE writes the same.

Usage: python3 tools/reference/bench_torch.py --preset dust3r_512_dpt --size 512x288 [--iters 2] [--json F]
       python3 tools/reference/bench_torch.py --preset dust3r_224_linear --size 224x224
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from huprior3r_ref import Model  # noqa: E402

# The presets of crates/model/src/config.rs (docs/model.md §1): ViT-L encoder, two ViT-B decoders.
VIT_L_B = dict(enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, dec_depth=12, dec_num_heads=12)
PRESETS = {
    "dust3r_224_linear": dict(VIT_L_B, head_type="linear"),
    "dust3r_512_linear": dict(VIT_L_B, head_type="linear"),
    "dust3r_512_dpt": dict(VIT_L_B, head_type="dpt"),
    "monst3r_512_dpt": dict(VIT_L_B, head_type="dpt"),
}
VECTOR_FLAGS = ("avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512_bf16", "avx512_vnni", "amx_tile")


def cpu_info():
    model, flags = platform.processor() or "unknown", set()
    try:
        for line in open("/proc/cpuinfo"):
            key, _, val = line.partition(":")
            key = key.strip()
            if key == "model name":
                model = val.strip()
            elif key == "flags":
                flags = set(val.split())
    except OSError:
        pass
    return model, [f for f in VECTOR_FLAGS if f in flags]


def cpu_seconds():
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def count_flops(cfg, H, W):
    """(total, by-op dict, DPT out_conv share) of one pair, counted on the meta device (no compute)."""
    with torch.device("meta"):
        m = Model(**cfg).eval()
        x1, x2 = torch.empty(1, 3, H, W), torch.empty(1, 3, H, W)
    out_conv = []
    hooks = [mod.register_forward_hook(lambda mod, i, o: out_conv.append(2 * o.shape[-2] * o.shape[-1] * mod.weight.numel()))
             for name, mod in m.named_modules() if name.endswith(".out_conv")]
    fc = FlopCounterMode(display=False)
    with torch.device("meta"), torch.no_grad(), fc:  # positions and RoPE tables on meta too
        m(x1, x2)
    for h in hooks:
        h.remove()
    by_op = {str(k).split(".")[-1]: v for k, v in fc.get_flop_counts()["Global"].items()}
    return fc.get_total_flops(), by_op, sum(out_conv)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="dust3r_224_linear", choices=sorted(PRESETS))
    ap.add_argument("--size", default="224x224", help="WxH, multiples of 16")
    ap.add_argument("--iters", type=int, default=2, help="timed pairs after one warm-up")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args()
    try:
        W, H = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size {args.size!r}: expected WxH, e.g. 512x288")
    if W <= 0 or H <= 0 or W % 16 or H % 16:
        ap.error(f"--size {args.size}: W and H must be positive multiples of 16")
    if args.iters < 1:
        ap.error("--iters must be at least 1")
    cfg = PRESETS[args.preset]

    load_before = os.getloadavg()
    flops, by_op, out_conv = count_flops(cfg, H, W)
    torch.manual_seed(args.seed)
    t0 = time.perf_counter()
    model = Model(**cfg).float().eval()
    build_s = time.perf_counter() - t0
    params = sum(p.numel() for p in model.parameters())
    x1 = torch.rand(1, 3, H, W) * 2 - 1
    x2 = torch.rand(1, 3, H, W) * 2 - 1

    def pair():
        out = model(x1, x2)
        return out["view1.pts3d"], out["view2.pts3d_in_other_view"]

    walls, cpus = [], []
    with torch.no_grad():
        t, c = time.perf_counter(), cpu_seconds()
        p1, p2 = pair()
        warm_wall, warm_cpu = time.perf_counter() - t, cpu_seconds() - c
        finite = bool(torch.isfinite(p1).all() and torch.isfinite(p2).all())
        for _ in range(args.iters):
            t, c = time.perf_counter(), cpu_seconds()
            pair()
            walls.append(time.perf_counter() - t)
            cpus.append(cpu_seconds() - c)

    cpu_model, vec = cpu_info()
    wall, cpu = sum(walls) / len(walls), sum(cpus) / len(cpus)
    gflop = flops / 1e9
    res = {
        "preset": args.preset,
        "size": f"{W}x{H}",
        "dtype": "f32",
        "batch": 1,
        "iters": args.iters,
        "wall_s_per_pair": wall,
        "cpu_s_per_pair": cpu,
        "wall_s_runs": walls,
        "cpu_s_runs": cpus,
        "warmup_wall_s": warm_wall,
        "warmup_cpu_s": warm_cpu,
        "gflop_per_pair": gflop,
        "gflop_by_op": {k: v / 1e9 for k, v in sorted(by_op.items())},
        # The engine runs each DPT out_conv (1x1) before its x2 upsample (docs/model.md §7.2), so it
        # counts them at a quarter of torch's cost.
        "gflop_per_pair_engine_order": (flops - 0.75 * out_conv) / 1e9,
        "gflop_per_cpu_s": gflop / cpu,
        "gflops_wall": gflop / wall,
        "parameters": params,
        "build_s": build_s,
        "outputs_finite": finite,
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "torch_version": torch.__version__,
        "cpu_model": cpu_model,
        "cpu_vector_extensions": vec,
        "logical_cpus": os.cpu_count(),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        # Other work on the box shows here: a 1-minute load above torch's thread count means shared cores.
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
    }
    print(f"PyTorch reference pair: {args.preset} at {W}x{H}, f32, batch 1, {params:,} parameters (seed {args.seed})")
    print(f"cpu: {cpu_model} [{' '.join(vec) or 'no listed vector extensions'}], {os.cpu_count()} logical CPUs; "
          f"torch {torch.__version__}, {res['torch_threads']} threads")
    print(f"warm-up: {warm_wall:.2f} s wall, {warm_cpu:.2f} CPU-s")
    print(f"per pair ({args.iters} timed): {wall:.2f} s wall, {cpu:.2f} CPU-s "
          f"(runs: {', '.join(f'{w:.2f}' for w in walls)} s)")
    ops = ", ".join(f"{k} {v / 1e9:.1f}" for k, v in sorted(by_op.items()))
    print(f"GFLOP per pair: {gflop:.1f} ({ops}); {res['gflop_per_pair_engine_order']:.1f} in the engine's op order")
    print(f"GFLOP per CPU-s: {res['gflop_per_cpu_s']:.2f}; GFLOP/s wall: {res['gflops_wall']:.2f}")
    print(f"peak RSS: {res['peak_rss_mb']:.0f} MB; outputs finite: {finite}; load average before "
          f"{load_before[0]:.2f}, after {res['loadavg_after'][0]:.2f} (1 min)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
