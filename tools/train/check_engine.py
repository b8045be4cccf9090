"""Check that an exported model runs the same in the engine as in PyTorch: `huprior3r pair` on two frames
of a synth scene (with their mono / SMPL depths and focal) against tools/reference/huprior3r_ref.py's
forward in float64 on the same inputs (the priors from tools/reference/prior_ref.py).

    python3 tools/train/check_engine.py MODEL_DIR SCENE_DIR [--frames 0 3] [--bin target/release/huprior3r]

Prints each output's largest difference relative to the tensor's largest magnitude; exits 1 above --tol.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import torch
from PIL import Image
from safetensors.numpy import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
import huprior3r_ref as ref  # noqa: E402
import prior_ref  # noqa: E402


def load_global(model_dir):
    """The global network of a model folder (a refinement branch's ref.* tensors are left out: the
    engine runs with --refine off here)."""
    from safetensors.torch import load_file as load_t

    cfg = json.load(open(os.path.join(model_dir, "config.json")))
    sd = {k: v for k, v in load_t(os.path.join(model_dir, "model.safetensors")).items() if not k.startswith("ref.")}
    variant, pm_depth = ref.detect_variant(sd)
    m = ref.model_from_config(dict(cfg, pm_depth=pm_depth), variant)
    m.load_state_dict({k: v.to(torch.float32) for k, v in sd.items()}, strict=True)
    return m.to(torch.float64).eval()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("scene")
    ap.add_argument("--frames", type=int, nargs=2, default=[0, 3])
    ap.add_argument("--bin", default="target/release/huprior3r")
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--dtype", default="f32")
    a = ap.parse_args()
    meta = json.load(open(os.path.join(a.scene, "scene.json")))
    f = meta["focal"]
    names = [f"{k:06d}" for k in a.frames]
    rgb = [os.path.join(a.scene, "rgb", n + ".png") for n in names]
    mono = [os.path.join(a.scene, "mono", n + ".npy") for n in names]
    smpl = [os.path.join(a.scene, "smpl", n + ".npy") for n in names]
    with tempfile.TemporaryDirectory() as td:
        cmd = [a.bin, "pair", "--model", a.model, *rgb, "-o", td, "--dtype", a.dtype, "--mono-depth", *mono,
               "--smpl-depth", *smpl, "--focal", str(f), str(f), "--refine", "off"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)}\n{r.stderr}")
        eng = load_file(os.path.join(td, "pair.safetensors"))
    m = load_global(a.model)
    img = [torch.from_numpy(((np.asarray(Image.open(p).convert("RGB"), np.float64) / 255 - 0.5) / 0.5)
                            .transpose(2, 0, 1).copy())[None] for p in rgb]
    pri = [prior_ref.hybrid_prior(np.load(mo), np.load(sm), f) for mo, sm in zip(mono, smpl)]
    pm = [torch.from_numpy(p[2].astype(np.float64))[None] for p in pri]
    ps = [torch.from_numpy(p[3].astype(np.float64))[None] for p in pri]
    with torch.no_grad():
        out = m(img[0], img[1], pm[0], pm[1], ps[0], ps[1])
    worst = 0.0
    for k in ("view1.pts3d", "view1.conf", "view2.pts3d_in_other_view", "view2.conf"):
        want = out[k][0].numpy()
        got = eng[k].astype(np.float64).reshape(want.shape)
        rel = float(np.abs(got - want).max() / max(np.abs(want).max(), 1e-30))
        worst = max(worst, rel)
        print(f"{k}: shape {list(want.shape)}, max |engine - torch| / max |torch| = {rel:.2e}")
    print(f"worst {worst:.2e} (tolerance {a.tol:g})")
    sys.exit(0 if worst <= a.tol else 1)


if __name__ == "__main__":
    main()
