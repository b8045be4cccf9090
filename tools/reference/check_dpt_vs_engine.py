"""Check huprior3r_ref's DPT head (docs/model.md §7.2) against the Rust engine, where no official DPT
golden case exists: a tiny DUSt3R-DPT checkpoint with seeded random weights is written from the reference's
own state dict (so its key names are the ones the engine loads), the `huprior3r pair` CLI runs it on two
synthetic images (a landscape and a portrait view, odd token grids, so refinenet4's crop runs), and the
engine's outputs are compared with the reference forward in float64.

Usage: python3 tools/reference/check_dpt_vs_engine.py [--bin target/release/huprior3r] [--keep DIR]
Prints max|d|/max|ref| per output; exits non-zero above --tol (default 1e-4; f32 noise is ~1e-6).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
import torch
from PIL import Image
from safetensors.torch import load_file, save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from huprior3r_ref import model_from_config  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")

CONFIG = {
    "conf_mode": ["exp", 1, math.inf],
    "dec_depth": 4,  # hooks [0, 2, 3, 4]: every hook a different entry
    "dec_embed_dim": 48,
    "dec_num_heads": 2,
    "depth_mode": ["exp", -math.inf, math.inf],
    "enc_depth": 2,
    "enc_embed_dim": 64,
    "enc_num_heads": 2,
    "head_type": "dpt",
    "img_size": [80, 80],
    "landscape_only": False,
    "output_mode": "pts3d",
    "patch_embed_cls": "PatchEmbedDust3R",
    "pos_embed": "RoPE100",
}


def seeded_weights(model, seed):
    """Variance-keeping uniform weights (so the signal neither dies nor explodes through the ReLU chains),
    small random biases, LayerNorm near identity; head.4 scaled so the raw map's norm stays O(1)."""
    g = torch.Generator().manual_seed(seed)
    sd = {}
    for name, p in model.state_dict().items():
        if ".norm" in name or name.startswith(("enc_norm", "dec_norm")):
            v = (1 + 0.1 * torch.randn(p.shape, generator=g)) if name.endswith("weight") else 0.05 * torch.randn(
                p.shape, generator=g)
        elif name.endswith(".bias") or name == "mask_token":
            v = 0.05 * torch.randn(p.shape, generator=g)
        else:
            fan_in = p[0].numel()
            if ".act_postprocess." in name and name.endswith(".1.weight") and p.dim() == 4 and p.shape[2] in (2, 4):
                fan_in = p.shape[0]  # ConvTranspose2d [Cin, Cout, k, k]: each output sees Cin inputs
            a = math.sqrt(3.0 / fan_in)
            if ".dpt.head.4." in name:
                a *= 0.3
            v = (torch.rand(p.shape, generator=g) * 2 - 1) * a
        sd[name] = v.float().contiguous()
    return sd


def image(g, h, w):
    low = torch.rand((1, 3, 3, 4), generator=g, dtype=torch.float64)
    img = torch.nn.functional.interpolate(low, size=(h, w), mode="bicubic", align_corners=False)
    img = img + 0.2 * torch.rand((1, 3, h, w), generator=g, dtype=torch.float64)
    return torch.round(img.clamp(0, 1) * 255).to(torch.uint8)[0].permute(1, 2, 0).numpy()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "huprior3r"))
    ap.add_argument("--keep", help="write the case here instead of a temporary folder")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--tol", type=float, default=1e-4)
    args = ap.parse_args()

    work = args.keep or tempfile.mkdtemp(prefix="dpt_check_")
    os.makedirs(work, exist_ok=True)
    model_dir = os.path.join(work, "model")
    os.makedirs(model_dir, exist_ok=True)
    m = model_from_config(CONFIG, "dust3r")
    sd = seeded_weights(m, args.seed)
    save_file(sd, os.path.join(model_dir, "model.safetensors"))
    json.dump(CONFIG, open(os.path.join(model_dir, "config.json"), "w"), indent=2)  # writes Infinity

    g = torch.Generator().manual_seed(args.seed + 1)
    # W x H = 80x48 and 48x80: with img_size 80 neither is resized nor cropped (docs/model.md §2.1).
    imgs = [image(g, 48, 80), image(g, 80, 48)]
    paths = []
    for i, a in enumerate(imgs):
        paths.append(os.path.join(work, f"img{i + 1}.png"))
        Image.fromarray(a).save(paths[-1])
    out_dir = os.path.join(work, "out")
    cmd = [args.bin, "pair", "--model", model_dir, "--out", out_dir, "--image-size", "80", "--dtype", "f32",
           "--dump-intermediates", "--log-level", "warn", *paths]
    print("$", " ".join(cmd))
    subprocess.run(cmd, check=True)
    eng = load_file(os.path.join(out_dir, "pair.safetensors"))

    m.load_state_dict({k: v.double() for k, v in sd.items()}, strict=True)
    m = m.double().eval()
    x = [torch.from_numpy(a).permute(2, 0, 1)[None].double() / 255 * 2 - 1 for a in imgs]
    with torch.no_grad():
        ref = m(x[0], x[1])
    worst = 0.0
    compared = 0
    for k in sorted(eng):
        if k not in ref:
            continue
        r = ref[k][0].double()
        e = eng[k].double()
        if e.shape != r.shape:
            print(f"{k}: engine {tuple(e.shape)} vs reference {tuple(r.shape)}")
            sys.exit(1)
        err = (e - r).abs().max().item() / r.abs().max().item()
        worst = max(worst, err)
        compared += 1
        print(f"{k:32s} {str(tuple(r.shape)):18s} max|ref| {r.abs().max().item():9.3e}  max|d|/max|ref| {err:.2e}")
    print(f"compared {compared} tensors; worst {worst:.2e} (tol {args.tol:g})")
    if compared < 4 or not worst < args.tol:
        sys.exit(1)


if __name__ == "__main__":
    main()
