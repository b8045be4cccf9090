"""Score trained models on held-out synth scenes through the engine (docs/training.md §3) and print a
Markdown table beside the prior baselines.

Per scene and model: `huprior3r reconstruct` (frames, --mono-depth, --smpl-depth, --focals; global
alignment), then `huprior3r eval depth` on the [T,H,W] stacks (one median scale per sequence, as video
depth is scored) over the whole frame and inside the ground-truth human mask (the mask-only score
reuses the whole-frame scale: the prediction is multiplied by it and scored with --align none), and
`huprior3r eval pose` (Sim(3) ATE, RTE, RRE; poses paired by index). Baselines, scored by the same eval
calls: the mono depth alone and the hybrid prior alone (the RANSAC-aligned mono depth of
tools/reference/prior_ref.py, the engine's prior), both median-aligned per sequence; they give no poses.

    python3 tools/train/eval_heldout.py --heldout DATA/heldout --model none=runs/none/model \\
        --model ffm=runs/ffm/model --model random=runs/ffm/model_init -o eval_out [--json table.json]

Numbers are means over scenes (each scene's metrics first, then the plain mean).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
import prior_ref  # noqa: E402


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}")
    return r.stdout


def stack_depth_pngs(scene, n):
    return np.stack([np.asarray(Image.open(os.path.join(scene, "depth", f"{k:06d}.png")), np.float32) / 5000.0
                     for k in range(n)])


def save(path, a):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.save(path, a.astype(np.float32))
    return path


def eval_depth(bin_, pred, gt, align, out_json):
    run([bin_, "eval", "depth", "--pred-npy", pred, "--gt-npy", gt, "--align", align, "--json", out_json])
    j = json.load(open(out_json))
    # the JSON holds the metrics at the top level or under a sequence entry
    m = j.get("metrics", j)
    if "abs_rel" not in m:
        m = next(v for v in j.values() if isinstance(v, dict) and "abs_rel" in v)
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heldout", required=True, help="a `huprior3r synth` folder whose seed no training used")
    ap.add_argument("--model", action="append", default=[], help="NAME=MODEL_DIR (repeatable)")
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--bin", default="target/release/huprior3r")
    ap.add_argument("--scenes", type=int, default=None, help="only the first N scenes")
    ap.add_argument("--graph", default="swinstride-3-noncyclic")
    ap.add_argument("--align-iters", type=int, default=300)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--ransac-tau", type=float, default=1e-3,
                    help="RANSAC inlier threshold of the hybrid prior (metres; the engine's default 0.001)")
    ap.add_argument("--json", help="also write the table's numbers here")
    a = ap.parse_args()
    models = [m.split("=", 1) for m in a.model]
    for m in models:
        if len(m) != 2 or not os.path.isdir(m[1]):
            raise SystemExit(f"--model {'='.join(m)}: want NAME=MODEL_DIR with an existing folder")
    scenes = sorted(d for d in os.listdir(a.heldout) if d.startswith("scene_"))[: a.scenes]
    if not scenes:
        raise SystemExit(f"{a.heldout}: no scene_* folder")
    methods = ["mono prior", "hybrid prior"] + [n for n, _ in models]
    res = {m: [] for m in methods}
    timing = {n: 0.0 for n, _ in models}
    for sc in scenes:
        sd = os.path.join(a.heldout, sc)
        meta = json.load(open(os.path.join(sd, "scene.json")))
        n, f = meta["frames"], meta["focal"]
        gt = stack_depth_pngs(sd, n)
        mask = np.stack([np.asarray(Image.open(os.path.join(sd, "mask", f"{k:06d}.png"))) > 127 for k in range(n)])
        g_all = save(os.path.join(a.out, "gt", sc + ".npy"), gt)
        g_hum = save(os.path.join(a.out, "gt_human", sc + ".npy"), np.where(mask, gt, 0))
        mono = np.stack([np.load(os.path.join(sd, "mono", f"{k:06d}.npy")) for k in range(n)])
        hyb = []
        for k in range(n):
            smpl = np.load(os.path.join(sd, "smpl", f"{k:06d}.npy"))
            r = prior_ref.ransac_fit(mono[k], smpl, tau=a.ransac_tau)
            hyb.append(prior_ref.align(mono[k], r["S"], r["B"]))
        preds = {"mono prior": mono, "hybrid prior": np.stack(hyb)}
        poses = {}
        for name, mdir in models:
            rec = os.path.join(a.out, "rec", name, sc)
            t0 = time.time()
            run([a.bin, "reconstruct", "--model", mdir, "--frames", os.path.join(sd, "rgb"), "-o", rec, "--quiet",
                 "--mono-depth", os.path.join(sd, "mono"), "--smpl-depth", os.path.join(sd, "smpl"),
                 "--focals", os.path.join(sd, "focals.json"), "--graph", a.graph,
                 "--align-iters", str(a.align_iters), "--image-size", str(a.image_size),
                 "--ransac-tau", str(a.ransac_tau)])
            timing[name] += time.time() - t0
            preds[name] = np.stack([np.load(os.path.join(rec, f"depth_{k:04d}.npy")) for k in range(n)])
            pj = os.path.join(a.out, "json", name, sc + "_pose.json")
            os.makedirs(os.path.dirname(pj), exist_ok=True)
            run([a.bin, "eval", "pose", "--est", os.path.join(rec, "poses_tum.txt"), "--gt",
                 os.path.join(sd, "groundtruth.txt"), "--no-timestamps", "--json", pj])
            poses[name] = json.load(open(pj))
        for name, p in preds.items():
            if p.shape != gt.shape:
                raise SystemExit(f"{name} {sc}: prediction {p.shape} vs ground truth {gt.shape}")
            pp = save(os.path.join(a.out, "pred", name.replace(" ", "_"), sc + ".npy"), p)
            jd = os.path.join(a.out, "json", name.replace(" ", "_"))
            os.makedirs(jd, exist_ok=True)
            m = eval_depth(a.bin, pp, g_all, "median", os.path.join(jd, sc + "_depth.json"))
            scaled = save(os.path.join(a.out, "pred_scaled", name.replace(" ", "_"), sc + ".npy"), p * m["scale"])
            mh = eval_depth(a.bin, scaled, g_hum, "none", os.path.join(jd, sc + "_depth_human.json"))
            row = dict(scene=sc, abs_rel=m["abs_rel"], delta1=m["delta1"], abs_rel_h=mh["abs_rel"],
                       delta1_h=mh["delta1"])
            if name in poses:
                pz = poses[name]
                row.update(ate=pz["ate"]["rmse"], rte=pz["rte"]["rmse"], rre=pz["rre"]["rmse"])
            res[name].append(row)
        print(f"{sc}: " + ", ".join(f"{k} {res[k][-1]['abs_rel']:.3f}" for k in methods), flush=True)

    def mean(k, rows):
        v = [r[k] for r in rows if k in r]
        return float(np.mean(v)) if v else None

    cols = [("abs_rel", "Abs Rel ↓", 3), ("delta1", "δ<1.25 ↑", 3), ("abs_rel_h", "Abs Rel human ↓", 3),
            ("delta1_h", "δ<1.25 human ↑", 3), ("ate", "ATE ↓", 3), ("rte", "RTE ↓", 3), ("rre", "RRE (°) ↓", 2)]
    lines = ["| method | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---|" * len(cols)]
    table = {}
    for m in methods:
        vals = {k: mean(k, res[m]) for k, _, _ in cols}
        table[m] = vals
        lines.append(f"| {m} | " + " | ".join("–" if vals[k] is None else f"{vals[k]:.{d}f}" for k, _, d in cols) + " |")
    print()
    print(f"{len(scenes)} held-out scenes of {a.heldout}, graph {a.graph}, {a.align_iters} alignment iterations, "
          f"RANSAC tau {a.ransac_tau:g} m; "
          "depth median-aligned per sequence; human = inside the ground-truth mask at the whole-frame scale")
    print("\n".join(lines))
    print("\nreconstruct wall time per model: " + ", ".join(f"{k} {v:.0f} s" for k, v in timing.items()))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(dict(table=table, per_scene=res, scenes=scenes, graph=a.graph), fh, indent=2)


if __name__ == "__main__":
    main()
