"""Train a tiny HuPrior3R (fusion none / add / ffm) on `huprior3r synth` scenes (docs/training.md §2).

The network is tools/reference/huprior3r_ref.py's Model, so the state dict's names are the checkpoint
keys the engine loads. Loss: DUSt3R's confidence-aware regression (ConfLoss over Regr3D, L2 distance,
'avg_dis' normalisation): both views' predicted points (view 2 in view 1's frame) and the ground truth
are each divided by their mean distance to the origin over both views; per pixel
l = ||X̂/ẑ − X/z||, loss = Σ_views mean(c·l − α·log c), α = 0.2.

    python3 tools/train/train.py --data DATA/train --out runs/ffm --variant ffm --minutes 15
    python3 tools/train/train.py --out runs/ffm --resume          # continue where it stopped

Every hyper-parameter goes to OUT/config.json (a resumed run reads it back); OUT/log.jsonl has the
loss every --log-every steps, OUT/loss.png the curve, OUT/ckpt.pt the resumable state (model,
optimiser, step, RNG), OUT/model/ the engine folder (config.json + model.safetensors). Runs on CUDA
when present (--device auto), else on the CPU with --threads threads.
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
sys.path.insert(0, HERE)
import huprior3r_ref as ref  # noqa: E402
import checkpoint  # noqa: E402
from data import load_set, make_batch  # noqa: E402
from export import export_state  # noqa: E402
from plot import plot_loss  # noqa: E402

DEFAULTS = dict(
    data=None, variant="ffm", seed=0, steps=100000, minutes=18.0, batch=8, lr=8e-4, min_lr=4e-5,
    warmup=100, weight_decay=0.05, grad_clip=1.0, alpha=0.2, max_gap=4, log_every=10, ckpt_every=200,
    threads=1, device="auto", ransac_tau=1e-3, ransac_iters=1000, scenes=None, init=None,
    model=dict(enc_embed_dim=96, enc_depth=4, enc_num_heads=4, dec_embed_dim=64, dec_depth=6, dec_num_heads=4,
               pm_depth=1, img_size=128),
)


def build(model_cfg, variant):
    m = ref.Model(model_cfg["enc_embed_dim"], model_cfg["enc_depth"], model_cfg["enc_num_heads"],
                  model_cfg["dec_embed_dim"], model_cfg["dec_depth"], model_cfg["dec_num_heads"], variant=variant,
                  pm_depth=model_cfg["pm_depth"], head_type="linear")
    # ViT-style init: truncated-normal linears, zero biases, unit LayerNorms
    for mod in m.modules():
        if isinstance(mod, torch.nn.Linear):
            torch.nn.init.trunc_normal_(mod.weight, std=0.02)
            torch.nn.init.zeros_(mod.bias)
        elif isinstance(mod, torch.nn.LayerNorm):
            torch.nn.init.ones_(mod.weight)
            torch.nn.init.zeros_(mod.bias)
    # the injections start at zero (ControlNet-style, docs/model.md §12.3)
    for name in ("zero_convs", "zero_convs_smpl"):
        for zc in getattr(m, name, []):
            torch.nn.init.zeros_(zc[0].weight)
            torch.nn.init.zeros_(zc[0].bias)
    return m


def normalise_pair(p1, p2, eps=1e-8):
    """DUSt3R 'avg_dis': divide both views by the mean point norm over all pixels of both."""
    n1 = p1.norm(dim=-1).flatten(1)
    n2 = p2.norm(dim=-1).flatten(1)
    z = (n1.sum(1) + n2.sum(1)) / (n1.shape[1] + n2.shape[1])
    z = z.clamp(min=eps)[:, None, None, None]
    return p1 / z, p2 / z


def conf_loss(out, b, alpha):
    p1, p2 = normalise_pair(out["view1.pts3d"], out["view2.pts3d_in_other_view"])
    g1, g2 = normalise_pair(b["gt1"], b["gt2"])
    l1 = (p1 - g1).norm(dim=-1)
    l2 = (p2 - g2).norm(dim=-1)
    c1, c2 = out["view1.conf"], out["view2.conf"]
    loss = (c1 * l1 - alpha * c1.log()).mean() + (c2 * l2 - alpha * c2.log()).mean()
    with torch.no_grad():
        m1, m2 = b["mask1"], b["mask2"]
        hum = torch.cat([l1[m1], l2[m2]]).mean() if (m1.any() or m2.any()) else torch.tensor(float("nan"))
        stats = dict(regr=float(0.5 * (l1.mean() + l2.mean())), regr_human=float(hum),
                     conf=float(0.5 * (c1.mean() + c2.mean())))
    return loss, stats


def lr_at(step, cfg, total):
    if step < cfg["warmup"]:
        return cfg["lr"] * (step + 1) / cfg["warmup"]
    t = min(1.0, (step - cfg["warmup"]) / max(1, total - cfg["warmup"]))
    return cfg["min_lr"] + 0.5 * (cfg["lr"] - cfg["min_lr"]) * (1 + math.cos(math.pi * t))


def to_torch(b, dev):
    return {k: torch.from_numpy(v).to(dev) for k, v in b.items()}


def forward(m, b):
    return m(b["img1"], b["img2"], b["pm1"], b["pm2"], b["ps1"], b["ps2"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="run folder (config.json, log.jsonl, ckpt.pt, loss.png, model/)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out with its config.json")
    ap.add_argument("--config", help="a JSON file of hyper-parameters (overridden by the flags given)")
    types = dict(data=str, variant=str, device=str, init=str)
    for k, v in DEFAULTS.items():
        if k == "model":
            for mk, mv in v.items():
                ap.add_argument(f"--{mk.replace('_', '-')}", type=int, default=None)
        else:
            ty = types.get(k, float if isinstance(v, float) else int)
            ap.add_argument(f"--{k.replace('_', '-')}", type=ty, default=None)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    cfg_path = os.path.join(a.out, "config.json")
    ckpt_path = os.path.join(a.out, "ckpt.pt")
    if a.resume:
        if not os.path.exists(cfg_path):
            raise SystemExit(f"--resume: {cfg_path} does not exist")
        cfg = json.load(open(cfg_path))
    else:
        if os.path.exists(ckpt_path):
            raise SystemExit(f"{ckpt_path} exists: pass --resume to continue it, or another --out")
        cfg = json.loads(json.dumps(DEFAULTS))
        if a.config:
            user = json.load(open(a.config))
            cfg["model"].update(user.pop("model", {}))
            cfg.update(user)
    # flags given on the command line win (a resumed run may extend --minutes / --steps)
    for k in DEFAULTS:
        if k == "model":
            for mk in DEFAULTS["model"]:
                v = getattr(a, mk)
                if v is not None:
                    if a.resume and v != cfg["model"][mk]:
                        raise SystemExit(f"--{mk}: a resumed run keeps its model ({cfg['model'][mk]})")
                    cfg["model"][mk] = v
        else:
            v = getattr(a, k)
            if v is not None:
                cfg[k] = v
    if not cfg["data"]:
        raise SystemExit("--data: the synth training set folder is required")
    cfg["model"]["variant"] = cfg["variant"]
    checkpoint.write_json(cfg_path, cfg)

    torch.set_num_threads(cfg["threads"])
    dev = checkpoint.pick_device(cfg["device"])
    log_path = os.path.join(a.out, "log.jsonl")

    def say(msg):
        print(msg, flush=True)

    torch.manual_seed(cfg["seed"])
    model = build(cfg["model"], cfg["variant"]).to(dev)
    if cfg.get("init") and not a.resume:
        sd = torch.load(cfg["init"], map_location="cpu", weights_only=False)["model"]
        missing, unexpected = model.load_state_dict(sd, strict=False)
        say(f"init from {cfg['init']}: {len(missing)} new tensors, {len(unexpected)} dropped")
    opt = torch.optim.AdamW(model.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"], betas=(0.9, 0.95))
    step, elapsed = 0, 0.0
    rng = np.random.default_rng(cfg["seed"])
    if a.resume and os.path.exists(ckpt_path):
        step, elapsed = checkpoint.resume(ckpt_path, model, opt, rng)
        say(f"resumed at step {step} ({elapsed / 60:.1f} min trained)")
    elif not a.resume:
        open(log_path, "w").close()
        # the untrained weights, for the random-weights baseline
        export_state(model.state_dict(), cfg["model"], os.path.join(a.out, "model_init"))

    n_par = sum(p.numel() for p in model.parameters())
    say(f"{cfg['variant']}: {n_par / 1e6:.2f} M parameters on {dev}, {cfg['threads']} thread(s)")
    t0 = time.time()
    scenes = load_set(cfg["data"], cfg["ransac_tau"], cfg["ransac_iters"], cfg["scenes"], log=say)
    say(f"{len(scenes)} scenes, {sum(s['n'] for s in scenes)} frames loaded in {time.time() - t0:.0f} s")

    def save(final=False):
        checkpoint.save(ckpt_path, model, opt, step, elapsed, rng, cfg)
        if final:
            export_state(model.state_dict(), cfg["model"], os.path.join(a.out, "model"))
        plot_loss(log_path, os.path.join(a.out, "loss.png"), title=f"{cfg['variant']} ({os.path.basename(a.out)})")

    budget = cfg["minutes"] * 60.0
    model.train()
    acc, acc_n = {}, 0
    t_start = time.time() - elapsed
    while step < cfg["steps"] and elapsed < budget:
        b = to_torch(make_batch(scenes, rng, cfg["batch"], cfg["max_gap"]), dev)
        # cosine over the steps the wall budget allows at the pace so far
        if step >= 20 and elapsed > 0:
            total = min(cfg["steps"], max(step + 1, int(step * budget / elapsed)))
        else:
            total = cfg["steps"]
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg, total)
        out = forward(model, b)
        loss, st = conf_loss(out, b, cfg["alpha"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg["grad_clip"])
        opt.step()
        step += 1
        elapsed = time.time() - t_start
        st["loss"] = float(loss.detach())
        st["grad_norm"] = float(gn)
        for k, v in st.items():
            if not math.isnan(v):
                acc[k] = acc.get(k, 0.0) + v
        acc_n += 1
        if step % cfg["log_every"] == 0:
            rec = {k: v / acc_n for k, v in acc.items()}
            rec.update(step=step, minutes=elapsed / 60, lr=opt.param_groups[0]["lr"])
            with open(log_path, "a") as f:
                f.write(json.dumps(rec) + "\n")
            if step % (cfg["log_every"] * 10) == 0:
                say(f"step {step} {elapsed / 60:.1f} min loss {rec['loss']:.4f} regr {rec['regr']:.4f} "
                    f"human {rec.get('regr_human', float('nan')):.4f} lr {rec['lr']:.2e}")
            acc, acc_n = {}, 0
        if step % cfg["ckpt_every"] == 0:
            save()
    save(final=True)
    say(f"done: step {step}, {elapsed / 60:.1f} min; model in {os.path.join(a.out, 'model')}")


if __name__ == "__main__":
    main()
