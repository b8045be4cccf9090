"""The refinement branch's effect, pair by pair, through the engine: `huprior3r pair --refine off` and
`--refine auto` on frame pairs of held-out synth scenes whose people trigger it, scored on view 1's
depth (the z of view1.pts3d, resp. view1.pts3d_pasted) against the ground truth after one median
scale over the frame, over the whole frame and inside the true human mask. (`reconstruct` does not
run the refinement pass yet, so the video table cannot show it.)

    python3 tools/train/eval_refine_pairs.py --heldout DATA/heldout --model runs/ffm_ref/model [--pairs 16]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from PIL import Image
from safetensors.numpy import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from refine import triggers  # noqa: E402


def scores(z, gt, mask):
    s = np.median(gt) / np.median(z)
    zs = z * s
    rel = np.abs(zs - gt) / gt
    d1 = np.maximum(zs / gt, gt / zs) < 1.25
    return rel.mean(), d1.mean(), rel[mask].mean(), d1[mask].mean()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heldout", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--pairs", type=int, default=16)
    ap.add_argument("--gap", type=int, default=2)
    ap.add_argument("--bin", default="target/release/huprior3r")
    ap.add_argument("--json")
    a = ap.parse_args()
    cfg = dict(area_frac=0.25, min_pixels=64)
    cands = []
    for sc in sorted(d for d in os.listdir(a.heldout) if d.startswith("scene_")):
        sd = os.path.join(a.heldout, sc)
        n = json.load(open(os.path.join(sd, "scene.json")))["frames"]
        trig = [k for k in range(n) if triggers(np.load(os.path.join(sd, "smpl", f"{k:06d}.npy")) > 0, cfg)]
        cands += [(sd, k, k + a.gap) for k in trig if k + a.gap in trig]
    # spread the pairs over the scenes: every len/pairs-th candidate
    step = max(1, len(cands) // a.pairs)
    pairs = cands[::step][: a.pairs]
    rows = {"off": [], "auto": []}
    for sd, i, j in pairs:
        f = json.load(open(os.path.join(sd, "scene.json")))["focal"]
        gt = np.asarray(Image.open(os.path.join(sd, "depth", f"{i:06d}.png")), np.float64) / 5000.0
        mask = np.asarray(Image.open(os.path.join(sd, "mask", f"{i:06d}.png"))) > 127
        for mode in ("off", "auto"):
            with tempfile.TemporaryDirectory() as td:
                cmd = [a.bin, "pair", "--model", a.model, os.path.join(sd, "rgb", f"{i:06d}.png"),
                       os.path.join(sd, "rgb", f"{j:06d}.png"), "-o", td, "--refine", mode,
                       "--mono-depth", os.path.join(sd, "mono", f"{i:06d}.npy"), os.path.join(sd, "mono", f"{j:06d}.npy"),
                       "--smpl-depth", os.path.join(sd, "smpl", f"{i:06d}.npy"), os.path.join(sd, "smpl", f"{j:06d}.npy"),
                       "--focal", str(f), str(f)]
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"{' '.join(cmd)}\n{r.stderr}")
                t = load_file(os.path.join(td, "pair.safetensors"))
                key = "view1.pts3d_pasted" if (mode == "auto" and "view1.pts3d_pasted" in t) else "view1.pts3d"
                if mode == "auto" and key == "view1.pts3d":
                    print(f"{sd} {i}-{j}: refinement did not run", flush=True)
                z = t[key].astype(np.float64).reshape(gt.shape + (3,))[..., 2]
                rows[mode].append(scores(np.maximum(z, 1e-6), gt, mask))
        print(f"{os.path.basename(sd)} {i}-{j}: off human Abs Rel {rows['off'][-1][2]:.3f}, "
              f"refined {rows['auto'][-1][2]:.3f}", flush=True)
    print(f"\n{len(pairs)} pairs (frames {a.gap} apart, both views triggering) of {a.heldout}; view 1 depth, "
          "one median scale per frame")
    print("| pass | Abs Rel ↓ | δ<1.25 ↑ | Abs Rel human ↓ | δ<1.25 human ↑ |\n|---|---|---|---|---|")
    out = {}
    for mode, name in (("off", "global (--refine off)"), ("auto", "refined (--refine auto)")):
        m = np.mean(np.array(rows[mode]), axis=0)
        out[mode] = m.tolist()
        print(f"| {name} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} | {m[3]:.3f} |")
    if a.json:
        json.dump(dict(pairs=[(os.path.basename(s), i, j) for s, i, j in pairs], mean=out, rows=rows), open(a.json, "w"),
                  indent=2)


if __name__ == "__main__":
    main()
