"""Training pairs from `huprior3r synth` scene folders (docs/training.md §2).

Per frame: the network image ((x/255 - 0.5)/0.5, RGB), the ground-truth depth (16-bit PNG / 5000), the
camera-to-world pose (groundtruth.txt), and the two prior point maps exactly as the engine computes them
(tools/reference/prior_ref.py: RANSAC fit of the mono depth to the SMPL depth, unprojection with the
SMPL focal, the shared min-max normalisation). The frames are written at the network resolution, so the
engine's resize + crop of the priors is the identity (resize to the same size, no crop) and is skipped.

A pair is two frames of one scene 1..max_gap apart, in either order; its targets are both views'
ground-truth points in view 1's camera frame (DUSt3R's convention).
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
import prior_ref  # noqa: E402


def quat_to_rot(qx, qy, qz, qw):
    x, y, z, w = qx, qy, qz, qw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def read_tum(path):
    poses = []
    for line in open(path):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        v = [float(x) for x in line.split()]
        T = np.eye(4)
        T[:3, :3] = quat_to_rot(*v[4:8])
        T[:3, 3] = v[1:4]
        poses.append(T)
    return poses


def unproject(z, f, cx, cy):
    """Camera-frame points [H,W,3] of a depth map, integer pixel indices (the synth's convention)."""
    H, W = z.shape
    u = np.arange(W, dtype=np.float64)[None, :]
    v = np.arange(H, dtype=np.float64)[:, None]
    return np.stack([(u - cx) * z / f, (v - cy) * z / f, z], axis=-1)


def load_scene(scene_dir, ransac_tau=1e-3, ransac_iters=1000):
    """All frames of one scene as float32 arrays; the priors are cached beside the scene."""
    meta = json.load(open(os.path.join(scene_dir, "scene.json")))
    n, H, W = meta["frames"], meta["height"], meta["width"]
    f = float(meta["focal"])
    cx, cy = meta["principal_point"]
    poses = read_tum(os.path.join(scene_dir, "groundtruth.txt"))
    cache = os.path.join(scene_dir, f".train_priors_tau{ransac_tau:g}_it{ransac_iters}.npz")
    if os.path.exists(cache):
        c = np.load(cache)
        pm, ps = c["pm"], c["ps"]
    else:
        pm = np.zeros((n, H, W, 3), np.float32)
        ps = np.zeros((n, H, W, 3), np.float32)
        for k in range(n):
            mono = np.load(os.path.join(scene_dir, "mono", f"{k:06d}.npy"))
            smpl = np.load(os.path.join(scene_dir, "smpl", f"{k:06d}.npy"))
            _, _, pm[k], ps[k] = prior_ref.hybrid_prior(mono, smpl, f, iters=ransac_iters, tau=ransac_tau, seed=0)
        tmp = cache + ".partial.npz"
        np.savez(tmp, pm=pm, ps=ps)
        os.replace(tmp, cache)
    img = np.zeros((n, 3, H, W), np.float32)
    pts = np.zeros((n, H, W, 3), np.float32)  # camera-frame GT points
    mask = np.zeros((n, H, W), np.bool_)
    smask = np.zeros((n, H, W), np.bool_)  # the engine's human mask: SMPL depth > 0
    for k in range(n):
        rgb = np.asarray(Image.open(os.path.join(scene_dir, "rgb", f"{k:06d}.png")).convert("RGB"), np.float32)
        img[k] = ((rgb / 255.0 - 0.5) / 0.5).transpose(2, 0, 1)
        d = np.asarray(Image.open(os.path.join(scene_dir, "depth", f"{k:06d}.png")), np.float64) / 5000.0
        pts[k] = unproject(d, f, cx, cy)
        mask[k] = np.asarray(Image.open(os.path.join(scene_dir, "mask", f"{k:06d}.png"))) > 127
        smask[k] = np.load(os.path.join(scene_dir, "smpl", f"{k:06d}.npy")) > 0
    return dict(img=img, pts=pts, pm=pm, ps=ps, mask=mask, smask=smask, poses=np.stack(poses), n=n, H=H, W=W, focal=f,
                name=os.path.basename(scene_dir))


def load_set(root, ransac_tau=1e-3, ransac_iters=1000, limit=None, log=print):
    names = sorted(d for d in os.listdir(root) if d.startswith("scene_") and os.path.isdir(os.path.join(root, d)))
    if limit:
        names = names[:limit]
    if not names:
        raise SystemExit(f"{root}: no scene_* folder (generate them with `huprior3r synth -o {root} ...`)")
    scenes = []
    for i, n in enumerate(names):
        scenes.append(load_scene(os.path.join(root, n), ransac_tau, ransac_iters))
        if (i + 1) % 10 == 0:
            log(f"loaded {i + 1}/{len(names)} scenes")
    return scenes


def make_batch(scenes, rng, batch, max_gap):
    """A batch of pairs as numpy arrays: img1/2 [B,3,H,W], pm1/2, ps1/2 [B,H,W,3], gt1/2 (in view 1's
    frame) [B,H,W,3], mask1/2 [B,H,W]."""
    out = {k: [] for k in ("img1", "img2", "pm1", "pm2", "ps1", "ps2", "gt1", "gt2", "mask1", "mask2")}
    for _ in range(batch):
        s = scenes[rng.integers(len(scenes))]
        gap = int(rng.integers(1, max_gap + 1))
        a = int(rng.integers(0, s["n"] - gap))
        b = a + gap
        if rng.random() < 0.5:
            a, b = b, a
        w2c_a = np.linalg.inv(s["poses"][a])
        rel = w2c_a @ s["poses"][b]  # camera b -> camera a
        pb = s["pts"][b].astype(np.float64) @ rel[:3, :3].T + rel[:3, 3]
        out["img1"].append(s["img"][a])
        out["img2"].append(s["img"][b])
        out["pm1"].append(s["pm"][a])
        out["pm2"].append(s["pm"][b])
        out["ps1"].append(s["ps"][a])
        out["ps2"].append(s["ps"][b])
        out["gt1"].append(s["pts"][a])
        out["gt2"].append(pb.astype(np.float32))
        out["mask1"].append(s["mask"][a])
        out["mask2"].append(s["mask"][b])
    return {k: np.stack(v) for k, v in out.items()}
