"""Stage 2: train the human-centric refinement branch (`ref.*`, docs/model.md §13) of a trained ffm
model on crops around small people, the global network frozen (docs/training.md §2).

    python3 tools/train/refine.py --init runs/ffm/ckpt.pt --data DATA/train --out runs/ffm_ref --minutes 12

Only pairs whose two views both trigger (mask box under 25 % of the frame, >= 64 mask pixels; the mask
is SMPL depth > 0, as in the engine) are used. Per view the crop box follows docs/model.md §13.2 (margin 0.1, grown to
the network aspect, shifted into the frame; the frames are written at the network resolution, so the
network box is the frame box snapped outward); the crop inputs follow docs/model.md §13.3 (image and priors resized
with bicubic; the priors re-normalised with the crop's own min/max — a per-channel affine map, so it
can be applied to the already normalised maps; the point guide from the global pass). `ref.*` starts
as a copy of the global decoder and heads, its zero convs at zero, so step 0 is "the global network on
the crop". The crop's outputs are pasted as predicted (no alignment), so the loss scales the crop
prediction and its ground truth by the full pair's normalisers (the global prediction's and the
ground truth's 'avg_dis'), then DUSt3R's confidence-aware loss as in train.py.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
sys.path.insert(0, HERE)
import refine_ref  # noqa: E402
import checkpoint  # noqa: E402
from data import load_set  # noqa: E402
from export import export_state  # noqa: E402
from plot import plot_loss  # noqa: E402
from train import lr_at  # noqa: E402

DEFAULTS = dict(init=None, data=None, seed=0, steps=100000, minutes=12.0, batch=4, lr=3e-4, min_lr=2e-5,
                warmup=50, weight_decay=0.05, grad_clip=1.0, alpha=0.2, max_gap=4, log_every=10, ckpt_every=100,
                threads=1, device="auto", ransac_tau=1e-3, ransac_iters=1000, area_frac=0.25, min_pixels=64,
                margin=0.1)


def mask_box(m):
    ys, xs = np.nonzero(m)
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]


def triggers(m, cfg):
    if m.sum() < cfg["min_pixels"]:
        return False
    x0, y0, x1, y1 = mask_box(m)
    return (x1 - x0) * (y1 - y0) / m.size < cfg["area_frac"]


def crop_box(m, W, H, margin):
    """docs/model.md §13.2 at network resolution = frame resolution."""
    x0, y0, x1, y1 = mask_box(m)
    bw, bh = x1 - x0, y1 - y0
    x0, x1 = x0 - margin * bw, x1 + margin * bw
    y0, y1 = y0 - margin * bh, y1 + margin * bh
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    bw, bh = x1 - x0, y1 - y0
    if bw / bh < W / H:
        bw = bh * W / H
    else:
        bh = bw * H / W
    x0, x1, y0, y1 = cx - bw / 2, cx + bw / 2, cy - bh / 2, cy + bh / 2
    for lo, hi, n in ((0, 1, W), (2, 3, H)):
        b = [x0, x1, y0, y1]
        if b[lo] < 0:
            b[hi] -= b[lo]
            b[lo] = 0
        elif b[hi] > n:
            b[lo] -= b[hi] - n
            b[hi] = n
        x0, x1, y0, y1 = b
    x0, y0 = max(0, math.floor(x0)), max(0, math.floor(y0))
    x1, y1 = min(W, math.ceil(x1)), min(H, math.ceil(y1))
    return x0, y0, x1, y1


def bicubic(x_hwc, box, H, W):
    """[B?,h,w,C] channels-last crop -> [H,W,C], PyTorch bicubic (a = -0.75, align_corners False)."""
    x0, y0, x1, y1 = box
    c = x_hwc[y0:y1, x0:x1].permute(2, 0, 1)[None]
    return F.interpolate(c, size=(H, W), mode="bicubic", align_corners=False)[0].permute(1, 2, 0)


def renorm(pm, ps, sm):
    """docs/model.md §11.3 step 4 on the crop: per-channel min/max of the cropped mono map, the same map on SMPL,
    SMPL zeroed outside the cropped mask."""
    mn = pm.reshape(-1, 3).min(0).values
    mx = pm.reshape(-1, 3).max(0).values
    den = torch.where(mx - mn < 1e-12, torch.ones_like(mx), mx - mn)
    return (pm - mn) / den, torch.where(sm[..., None], (ps - mn) / den, torch.zeros_like(ps))


def avg_dis(p1, p2):
    return (p1.norm(dim=-1).sum() + p2.norm(dim=-1).sum()) / (p1[..., 0].numel() + p2[..., 0].numel())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--resume", action="store_true")
    for k, v in DEFAULTS.items():
        ty = str if k in ("init", "data", "device") else float if isinstance(v, float) else int
        ap.add_argument(f"--{k.replace('_', '-')}", type=ty, default=None)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    cfg_path, ckpt_path, log_path = (os.path.join(a.out, n) for n in ("config.json", "ckpt.pt", "log.jsonl"))
    if a.resume:
        cfg = json.load(open(cfg_path))
    else:
        if os.path.exists(ckpt_path):
            raise SystemExit(f"{ckpt_path} exists: pass --resume, or another --out")
        cfg = dict(DEFAULTS)
    for k in DEFAULTS:
        if getattr(a, k) is not None:
            cfg[k] = getattr(a, k)
    if not cfg["init"] or not cfg["data"]:
        raise SystemExit("--init (a trained ffm ckpt.pt) and --data are required")
    g = torch.load(cfg["init"], map_location="cpu", weights_only=False)
    mcfg = dict(g["config"]["model"])
    if mcfg["variant"] != "ffm":
        raise SystemExit(f"--init: the refinement exists for fusion ffm only, got {mcfg['variant']}")
    cfg["model"] = mcfg
    cfg["init_step"] = g["step"]
    checkpoint.write_json(cfg_path, cfg)

    torch.set_num_threads(cfg["threads"])
    dev = checkpoint.pick_device(cfg["device"])
    torch.manual_seed(cfg["seed"])
    m = refine_ref.ref_model_from_config(mcfg)
    missing, unexpected = m.load_state_dict(g["model"], strict=False)
    assert not unexpected and all(k.startswith("ref.") for k in missing), (missing, unexpected)
    sd = m.state_dict()
    with torch.no_grad():
        for k in missing:  # ref.* = the global decoder / heads; ref zero convs and cross at init
            src = k[len("ref."):]
            if src in sd and sd[src].shape == sd[k].shape and not src.startswith("zero_convs"):
                sd[k].copy_(sd[src])
        for zc in list(m.ref.zero_convs) + [m.ref.zero_conv_points]:
            torch.nn.init.zeros_(zc[0].weight)
            torch.nn.init.zeros_(zc[0].bias)
    m = m.to(dev)
    for n_, p in m.named_parameters():
        p.requires_grad_(n_.startswith("ref."))
    params = [p for p in m.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg["lr"], weight_decay=cfg["weight_decay"], betas=(0.9, 0.95))
    step, elapsed = 0, 0.0
    rng = np.random.default_rng(cfg["seed"])
    if a.resume and os.path.exists(ckpt_path):
        step, elapsed = checkpoint.resume(ckpt_path, m, opt, rng)
    else:
        open(log_path, "w").close()
    print(f"ref: {sum(p.numel() for p in params) / 1e6:.2f} M trainable parameters on {dev}", flush=True)
    scenes = load_set(cfg["data"], cfg["ransac_tau"], cfg["ransac_iters"], log=lambda s: print(s, flush=True))
    # the small-people frames of each scene (both views of a pair must trigger)
    pool = []
    for s in scenes:
        sm = s["smask"]
        trig = [k for k in range(s["n"]) if triggers(sm[k], cfg)]
        if len(trig) >= 2:
            pool.append((s, trig))
    print(f"{len(pool)} scenes with small people, {sum(len(t) for _, t in pool)} triggering frames", flush=True)
    if not pool:
        raise SystemExit("no scene has two triggering frames")

    def sample():
        s, trig = pool[rng.integers(len(pool))]
        a_ = int(trig[rng.integers(len(trig))])
        near = [k for k in trig if k != a_ and abs(k - a_) <= cfg["max_gap"]] or [k for k in trig if k != a_]
        b_ = int(near[rng.integers(len(near))])
        return s, a_, b_

    def save(final=False):
        checkpoint.save(ckpt_path, m, opt, step, elapsed, rng, cfg)
        if final:
            export_state(m.state_dict(), mcfg, os.path.join(a.out, "model"))
        plot_loss(log_path, os.path.join(a.out, "loss.png"), title=f"ffm + refinement ({os.path.basename(a.out)})")

    H, W = scenes[0]["H"], scenes[0]["W"]
    budget = cfg["minutes"] * 60
    t_start = time.time() - elapsed
    acc, acc_n = {}, 0
    m.train()
    while step < cfg["steps"] and elapsed < budget:
        if step >= 20:
            total = min(cfg["steps"], max(step + 1, int(step * budget / max(elapsed, 1e-6))))
        else:
            total = cfg["steps"]
        for gr in opt.param_groups:
            gr["lr"] = lr_at(step, cfg, total)
        loss = 0.0
        regr = 0.0
        for _ in range(cfg["batch"]):
            s, ia, ib = sample()
            T = np.linalg.inv(s["poses"][ia]) @ s["poses"][ib]
            gt = [torch.from_numpy(s["pts"][ia]).to(dev),
                  torch.from_numpy((s["pts"][ib].astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)).to(dev)]
            t = lambda x: torch.from_numpy(x).to(dev)[None]  # noqa: E731
            img = [t(s["img"][ia]), t(s["img"][ib])]
            pm = [t(s["pm"][ia]), t(s["pm"][ib])]
            ps = [t(s["ps"][ia]), t(s["ps"][ib])]
            with torch.no_grad():
                glob = m(img[0], img[1], pm[0], pm[1], ps[0], ps[1])
                s1, s2 = refine_ref.scene_tokens(glob, m.n_pc)
            gp = [glob["view1.pts3d"][0], glob["view2.pts3d_in_other_view"][0]]
            z_pred, z_gt = avg_dis(*gp), avg_dis(*gt)
            cin = {}
            for v, k in enumerate((ia, ib)):
                smk = s["smask"][k]
                box = crop_box(smk, W, H, cfg["margin"])
                cin[v] = dict(
                    img=F.interpolate(img[v][:, :, box[1]:box[3], box[0]:box[2]], size=(H, W), mode="bicubic",
                                      align_corners=False),
                    pts=renorm(pm[v][0, box[1]:box[3], box[0]:box[2]], ps[v][0, box[1]:box[3], box[0]:box[2]],
                               torch.from_numpy(smk[box[1]:box[3], box[0]:box[2]]).to(dev)),
                    guide=bicubic(gp[v], box, H, W), gt=bicubic(gt[v], box, H, W))
            pmc = [bicubic(cin[v]["pts"][0], (0, 0, cin[v]["pts"][0].shape[1], cin[v]["pts"][0].shape[0]), H, W)
                   for v in (0, 1)]
            psc = [bicubic(cin[v]["pts"][1], (0, 0, cin[v]["pts"][1].shape[1], cin[v]["pts"][1].shape[0]), H, W)
                   for v in (0, 1)]
            out = m.refine(cin[0]["img"], cin[1]["img"], pmc[0][None], pmc[1][None], psc[0][None], psc[1][None],
                           cin[0]["guide"][None], cin[1]["guide"][None], s1, s2)
            for v, (pk, ck) in enumerate((("view1.pts3d_crop", "view1.conf_crop"),
                                          ("view2.pts3d_in_other_view_crop", "view2.conf_crop"))):
                l = (out[pk][0] / z_pred - cin[v]["gt"] / z_gt).norm(dim=-1)
                c = out[ck][0]
                loss = loss + (c * l - cfg["alpha"] * c.log()).mean() / cfg["batch"]
                regr += float(l.mean()) / (2 * cfg["batch"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(params, cfg["grad_clip"])
        opt.step()
        step += 1
        elapsed = time.time() - t_start
        for k, v in dict(loss=float(loss.detach()), regr=regr, grad_norm=float(gn)).items():
            acc[k] = acc.get(k, 0.0) + v
        acc_n += 1
        if step % cfg["log_every"] == 0:
            rec = {k: v / acc_n for k, v in acc.items()}
            rec.update(step=step, minutes=elapsed / 60, lr=opt.param_groups[0]["lr"])
            with open(log_path, "a") as f:
                f.write(json.dumps(rec) + "\n")
            print(f"step {step} {elapsed / 60:.1f} min loss {rec['loss']:.4f} regr(crop) {rec['regr']:.4f}", flush=True)
            acc, acc_n = {}, 0
        if step % cfg["ckpt_every"] == 0:
            save()
    save(final=True)
    print(f"done: step {step}, {elapsed / 60:.1f} min; model in {os.path.join(a.out, 'model')}", flush=True)


if __name__ == "__main__":
    main()
