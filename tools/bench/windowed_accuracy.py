"""Windowed vs global alignment on `huprior3r synth` scenes with ground truth (docs/pipeline.md §10.3):
per scene one `reconstruct --window off` and, on the same cached pairs, one windowed run per
`--plan WINDOW:OVERLAP`; each scored by the engine's own `eval depth` (one median scale per sequence)
and `eval pose` (Sim(3) ATE, RTE, RRE, by index). Prints a Markdown table of the means over scenes
with the alignment seconds and peak RSS each run reported in its summary.json.

    python3 tools/bench/windowed_accuracy.py --model MODEL_DIR --scenes 2 --frames 120 --seed 3000 \\
        --plan 40:10 --plan 24:8 -o OUT
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess

import numpy as np
from PIL import Image


def run(cmd):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}")
    return r.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="a HuPrior3R model folder (priors are given)")
    ap.add_argument("--bin", default="target/release/huprior3r")
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", default="128x96")
    ap.add_argument("--seed", type=int, default=3000)
    ap.add_argument("--graph", default="swinstride-3-noncyclic")
    ap.add_argument("--align-iters", type=int, default=300)
    ap.add_argument("--plan", action="append", default=[], help="WINDOW:OVERLAP (repeatable)")
    ap.add_argument("-o", "--out", required=True)
    a = ap.parse_args()
    plans = a.plan or ["40:10"]
    data = os.path.join(a.out, "scenes")
    if not os.path.isdir(data):
        run([a.bin, "synth", "-o", data, "--scenes", a.scenes, "--frames", a.frames, "--size", a.size,
             "--seed", a.seed])
    methods = ["global"] + [f"window {p}" for p in plans]
    rows = {m: [] for m in methods}
    for sc in sorted(d for d in os.listdir(data) if d.startswith("scene_")):
        sd = os.path.join(data, sc)
        n = json.load(open(os.path.join(sd, "scene.json")))["frames"]
        gt = np.stack([np.asarray(Image.open(os.path.join(sd, "depth", f"{k:06d}.png")), np.float32) / 5000.0
                       for k in range(n)])
        gt_npy = os.path.join(a.out, "gt", sc + ".npy")
        os.makedirs(os.path.dirname(gt_npy), exist_ok=True)
        np.save(gt_npy, gt)
        base = ["reconstruct", "--model", a.model, "--frames", os.path.join(sd, "rgb"), "--quiet",
                "--mono-depth", os.path.join(sd, "mono"), "--smpl-depth", os.path.join(sd, "smpl"),
                "--focals", os.path.join(sd, "focals.json"), "--graph", a.graph, "--align-iters", a.align_iters]
        for m in methods:
            rec = os.path.join(a.out, "rec", m.replace(" ", "_").replace(":", "-"), sc)
            if m == "global":
                extra = ["--window", "off"]
            else:
                w, k = m.split()[1].split(":")
                extra = ["--window", w, "--overlap", k]
                # the windows' pairs are among the global run's: reuse its prediction cache
                os.makedirs(os.path.join(rec, "cache"), exist_ok=True)
                for f in glob.glob(os.path.join(a.out, "rec", "global", sc, "cache", "pair_*.safetensors")):
                    dst = os.path.join(rec, "cache", os.path.basename(f))
                    if not os.path.exists(dst):
                        shutil.copy(f, dst)
            run([a.bin] + base + ["-o", rec] + extra)
            s = json.load(open(os.path.join(rec, "summary.json")))
            pred = np.stack([np.load(os.path.join(rec, f"depth_{k:04d}.npy")) for k in range(n)])
            pn = os.path.join(a.out, "pred", m.replace(" ", "_").replace(":", "-"), sc + ".npy")
            os.makedirs(os.path.dirname(pn), exist_ok=True)
            np.save(pn, pred.astype(np.float32))
            dj, pj = pn.replace(".npy", "_depth.json"), pn.replace(".npy", "_pose.json")
            run([a.bin, "eval", "depth", "--pred-npy", pn, "--gt-npy", gt_npy, "--align", "median", "--json", dj])
            run([a.bin, "eval", "pose", "--est", os.path.join(rec, "poses_tum.txt"), "--gt",
                 os.path.join(sd, "groundtruth.txt"), "--no-timestamps", "--json", pj])
            d = json.load(open(dj))
            d = d.get("metrics", d)
            if "abs_rel" not in d:
                d = next(v for v in d.values() if isinstance(v, dict) and "abs_rel" in v)
            p = json.load(open(pj))
            rows[m].append(dict(abs_rel=d["abs_rel"], delta1=d["delta1"], ate=p["ate"]["rmse"], rte=p["rte"]["rmse"],
                                rre=p["rre"]["rmse"], align_s=s["timings_s"]["alignment"],
                                rss_mb=s["peak_rss_mb"]))
            print(f"{sc} {m}: " + json.dumps(rows[m][-1]), flush=True)
    cols = [("abs_rel", "Abs Rel", 4), ("delta1", "δ<1.25", 4), ("ate", "ATE", 4), ("rte", "RTE", 4),
            ("rre", "RRE (°)", 3), ("align_s", "alignment s", 2), ("rss_mb", "peak RSS MB", 0)]
    print(f"\n{len(rows['global'])} scenes of {a.frames} frames at {a.size} (synth seed {a.seed}), graph {a.graph}, "
          f"{a.align_iters} iterations, model {a.model}")
    print("| alignment | " + " | ".join(c[1] for c in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for m in methods:
        print(f"| {m} | " + " | ".join(f"{np.mean([r[k] for r in rows[m]]):.{d}f}" for k, _, d in cols) + " |")


if __name__ == "__main__":
    main()
