"""Generate golden cases for Align3R / HuPrior3R (network) and the hybrid depth prior.

Usage (from the repo root):
    python3 tools/reference/make_golden.py            # everything, into tests/fixtures/
    python3 tools/reference/make_golden.py --only net|prior|refine|bicubic [--out DIR]

    net     = align3r_tiny, huprior3r_tiny_{none,add,ffm} (+ identity asserts)
    refine  = huprior3r_tiny_ffm_refine (global + human-centric refinement, docs/model.md §13; + identity assert)
    bicubic = bicubic_cases.safetensors (PyTorch bicubic a=-0.75, align_corners=False; bicubic_cases.py)

Network cases: seeded random weights, run in float64 (stored, cast to float32) and float32 (the
difference is written to noise_f32_vs_f64.json). Prior cases: prior_ref.py in float64.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.numpy import save_file as np_save
from safetensors.torch import save_file as torch_save

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from huprior3r_ref import Model, model_from_config  # noqa: E402
import prior_ref  # noqa: E402

REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
H, W = 48, 64

torch.set_num_threads(1)  # determinism of float reductions across machines/runs


# ----------------------------------------------------------------------------------------------
# weights
# ----------------------------------------------------------------------------------------------
SHARP = (".attn.qkv.", ".cross_attn.projq.", ".cross_attn.projk.", ".q.", ".k.")
# larger gains inside the FFM so F_cross is not negligible and the gate G is far from constant 0.5
FFM_GAIN = {".v.": 2.5, ".proj.": 2.5, ".gate.0.": 3.0, ".gate.2.": 3.0}


def init_weights(model: nn.Module, seed: int):
    """Deterministic init by sorted key name: W ~ U(+-g/sqrt(fan_in)) (g = 2 for q/k producers so
    attention is not uniform; FFM v/proj 2.5, gate 3), biases N(0, 0.02), LayerNorm weight 1 + N(0, 0.1), bias N(0, 0.05).
    Zero-convs and FFM weights are ordinary non-zero random linears."""
    ln_names = set()
    for mname, mod in model.named_modules():
        if isinstance(mod, nn.LayerNorm):
            ln_names.add(mname + ".weight")
            ln_names.add(mname + ".bias")
    sd = model.state_dict()
    new = {}
    for name in sorted(sd):
        g = torch.Generator().manual_seed(seed * 1000003 + (hash_name(name)))
        p = sd[name]
        if name in ln_names:
            if name.endswith(".weight"):
                v = 1 + 0.1 * torch.randn(p.shape, generator=g, dtype=torch.float64)
            else:
                v = 0.05 * torch.randn(p.shape, generator=g, dtype=torch.float64)
        elif name.endswith(".bias") or name == "mask_token":
            v = 0.02 * torch.randn(p.shape, generator=g, dtype=torch.float64)
        else:
            fan_in = p[0].numel()
            gain = 2.0 if any(s in name for s in SHARP) else 1.0
            if name.startswith("ref.cross.") and (".projq." in name or ".projk." in name):
                gain = 2.0  # refinement cross-attention q/k producers (no existing case has ref.*)
            if name.startswith("ffm"):
                gain = next((gv for s, gv in FFM_GAIN.items() if s in name), gain)
            a = gain / math.sqrt(fan_in)
            v = (torch.rand(p.shape, generator=g, dtype=torch.float64) * 2 - 1) * a
        new[name] = v.to(torch.float32)
    model.load_state_dict(new, strict=True)
    return new


def hash_name(s: str) -> int:
    """Stable (non-randomised) 31-bit string hash: FNV-1a."""
    h = 0x811C9DC5
    for b in s.encode():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h & 0x7FFFFFFF


# ----------------------------------------------------------------------------------------------
# inputs
# ----------------------------------------------------------------------------------------------
def smooth_image(g: torch.Generator):
    """[1,3,H,W] in [-1,1], quantised to (k/255 - 0.5)/0.5 like a real image."""
    low = torch.rand((1, 3, 4, 5), generator=g, dtype=torch.float64) * 2 - 1
    img = F.interpolate(low, size=(H, W), mode="bicubic", align_corners=False)
    img = img + 0.15 * (torch.rand((1, 3, H, W), generator=g, dtype=torch.float64) * 2 - 1)
    pix = torch.round((img.clamp(-1, 1) * 0.5 + 0.5) * 255)
    return ((pix / 255 - 0.5) / 0.5).to(torch.float32)


def synthetic_depths(rng: np.random.Generator, h, w, S=1.7, B=0.3, outlier_frac=0.3, noise=1e-4,
                     centre=None, axes=None):
    """Smooth positive mono depth; SMPL depth = S*mono + B (+noise) on an ellipse 'body' blob,
    with a fraction of outliers; 0 outside the blob."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    a, b, c = rng.uniform(-1, 1, 3)
    mono = 2.0 + 0.6 * np.sin(u / w * 3 + a) * np.cos(v / h * 2 + b) + 0.4 * (u / w) + 0.2 * c
    cu, cv = centre if centre else (w * 0.5, h * 0.55)
    au, av = axes if axes else (w * 0.18, h * 0.38)
    mask = ((u - cu) / au) ** 2 + ((v - cv) / av) ** 2 <= 1.0
    smpl = S * mono + B + noise * rng.standard_normal((h, w))
    out = rng.random((h, w)) < outlier_frac
    smpl = np.where(out, smpl + rng.choice([-1, 1], (h, w)) * rng.uniform(0.05, 0.5, (h, w)), smpl)
    smpl = np.where(mask, smpl, 0.0)
    return mono.astype(np.float32), smpl.astype(np.float32)


def make_inputs(seed: int, with_smpl: bool):
    g = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    inp = {}
    for V in (1, 2):
        inp[f"view{V}.img"] = smooth_image(g)
        inp[f"view{V}.true_shape"] = torch.tensor([[H, W]], dtype=torch.int32)
        mono, smpl = synthetic_depths(rng, H, W, centre=(W * (0.4 + 0.2 * V / 2), H * 0.55))
        rep, aligned, pm, ps = prior_ref.hybrid_prior(mono, smpl, focal=60.0)
        inp[f"view{V}.pts_mono"] = torch.from_numpy(pm)
        if with_smpl:
            inp[f"view{V}.pts_smpl"] = torch.from_numpy(ps)
    return inp


# ----------------------------------------------------------------------------------------------
# network cases
# ----------------------------------------------------------------------------------------------
def base_config(a):
    return {
        "conf_mode": ["exp", 1, float("inf")],
        "dec_depth": a.dec_depth,
        "dec_embed_dim": a.dec_dim,
        "dec_num_heads": a.dec_heads,
        "depth_mode": ["exp", float("-inf"), float("inf")],
        "enc_depth": a.enc_depth,
        "enc_embed_dim": a.enc_dim,
        "enc_num_heads": a.enc_heads,
        "freeze": "none",
        "head_type": "linear",
        "img_size": [64, 64],
        "landscape_only": False,
        "output_mode": "pts3d",
        "patch_embed_cls": "PatchEmbedDust3R",
        "pos_embed": "RoPE100",
    }


def run(model, inp, dtype, variant):
    m = model.to(dtype)
    args = [inp["view1.img"].to(dtype), inp["view2.img"].to(dtype)]
    if variant != "dust3r":
        args += [inp["view1.pts_mono"][None].to(dtype), inp["view2.pts_mono"][None].to(dtype)]
        if variant in ("add", "ffm"):
            args += [inp["view1.pts_smpl"][None].to(dtype), inp["view2.pts_smpl"][None].to(dtype)]
    with torch.no_grad():
        return m(*args)


def noise_stats(o32, o64):
    res = {}
    for k in sorted(o64):
        r = o64[k].double()
        d = (o32[k].double() - r).abs()
        amax = r.abs().max().item()
        rel = d / r.abs().clamp(min=1e-300)
        big = r.abs() > 1e-3 * amax
        res[k] = {
            "max_abs": d.max().item(),
            "ref_absmax": amax,
            "max_abs_over_ref_absmax": d.max().item() / amax if amax > 0 else 0.0,
            "max_rel": rel.max().item(),
            "max_rel_where_ref_gt_1em3_absmax": rel[big].max().item() if big.any() else 0.0,
        }
    return res


DESCR = {
    "pts3d": "view 1's points in view 1's frame (expm1 depth mode)",
    "pts3d_in_other_view": "view 2's points in view 1's frame",
    "conf": "confidence 1 + exp(c)",
    "pos": "(y, x) patch position of each token, int64",
    "enc.out": "encoder output after enc_norm (E_v; hook 0)",
    "pm_mono": "F_mono = pm_mono(X_aligned) after its blocks (Align3R: patch_embed_point_cloud output)",
    "pm_smpl": "F_smpl = pm_smpl(X_smpl)",
    "ffm.cross": "F_cross (after ffm_v.proj)",
    "ffm.gate": "G (after sigmoid)",
    "ffm.fused": "P0 = F_mono + G * F_cross",
    "dec.embed": "decoder_embed(E_v) before any injection",
    "dec.inject0": "decoder_embed(E_v) + Z0(P0) (+ Zs0(Ps0) for add): what block 0 sees",
    "dec.block": "stream after decoder block l, including injection l+1 when l < n_pc",
    "dec.out": "dec_norm of the last block's output",
    "pc.block": "P after dec_blocks_pc[l] (this view's half)",
    "pcs.block": "Ps after dec_blocks_pc_smpl[l] (fusion=add)",
    "head.proj": "linear head projection before pixel shuffle",
    "head.raw": "after pixel shuffle, before post-processing (x, y, z, conf)",
}


def describe(name):
    key = name.split(".", 1)[1]
    for k in sorted(DESCR, key=len, reverse=True):
        if key.startswith(k):
            return DESCR[k]
    return ""


def write_case(outdir, name, cfg, variant, seed, a):
    d = os.path.join(outdir, name)
    os.makedirs(d, exist_ok=True)
    model = model_from_config(cfg, variant).eval()
    weights = init_weights(model, seed)
    inp = make_inputs(seed + 17, variant in ("add", "ffm"))
    o64 = run(model, inp, torch.float64, variant)
    o32 = run(model, inp, torch.float32, variant)
    outs = {k: v[0] for k, v in o64.items()}
    outs32 = {k: v[0] for k, v in o32.items()}
    store = {k: v.to(torch.float32).contiguous() for k, v in outs.items()}
    for V in (1, 2):
        hh, ww = H // 16, W // 16
        ys, xs = torch.meshgrid(torch.arange(hh), torch.arange(ww), indexing="ij")
        store[f"view{V}.pos"] = torch.stack([ys.reshape(-1), xs.reshape(-1)], -1).to(torch.int64)

    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump(cfg, f, indent=2, sort_keys=True)  # allow_nan: writes Infinity / -Infinity
        f.write("\n")
    torch_save({k: v.contiguous() for k, v in weights.items()}, os.path.join(d, "model.safetensors"))
    inputs = {k: v.contiguous() for k, v in inp.items()}
    torch_save(inputs, os.path.join(d, "inputs.safetensors"))
    torch_save(store, os.path.join(d, "outputs.safetensors"))
    noise = noise_stats(outs32, outs)
    with open(os.path.join(d, "noise_f32_vs_f64.json"), "w") as f:
        json.dump(noise, f, indent=1, sort_keys=True)
        f.write("\n")

    worst = max(v["max_abs_over_ref_absmax"] for v in noise.values())
    lines = [
        f"# {name}",
        "",
        f"Generated by `tools/reference/make_golden.py` (independent reference `huprior3r_ref.py`, written",
        f"from docs/model.md). Variant: **{variant}**"
        + (f", pm_depth {cfg.get('pm_depth', 0)}" if variant != "align3r" else " (Align3R, key `patch_embed_point_cloud.*`)")
        + f". Seeded random weights (seed {seed}), {len(weights)} tensors, float32.",
        f"enc {a.enc_dim}/{a.enc_depth}/{a.enc_heads} heads, dec {a.dec_dim}/{a.dec_depth}/{a.dec_heads} heads, "
        f"n_pc = {model.n_pc}, linear head; images 64 wide x 48 high (3 x 4 tokens, n = y*4 + x).",
        "",
        "`outputs.safetensors` holds the **float64** run cast to float32; `noise_f32_vs_f64.json` is the",
        f"max difference of a float32 run of the same weights (worst {worst:.2e} of a tensor's max|ref|).",
        "Batch dim dropped in outputs.",
        "",
        "| file / tensor | shape | meaning |",
        "|---|---|---|",
    ]
    for k, v in sorted(inputs.items()):
        mean = {"img": "image, (pixel/255-0.5)/0.5, RGB, NCHW", "true_shape": "[[H, W]]",
                "pts_mono": "normalised aligned mono point map, channels-last, network resolution",
                "pts_smpl": "normalised SMPL point map, (0,0,0) outside the body mask"}[k.split(".")[1]]
        lines.append(f"| inputs `{k}` | {list(v.shape)} | {mean} |")
    for k, v in sorted(store.items()):
        lines.append(f"| outputs `{k}` | {list(v.shape)} | {describe(k)} |")
    with open(os.path.join(d, "README.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return model, weights, inp, outs, noise


def identity_checks(cfg_base, a, seed):
    """ffm with every ffm_v.proj zero == none (same pm_mono, bit for bit); all zero_convs(_smpl) zero
    == plain DUSt3R trunk (bit for bit). Both dtypes."""
    inp = make_inputs(seed, True)
    for dtype in (torch.float64, torch.float32):
        cfg = dict(cfg_base, fusion="ffm", pm_depth=1)
        ffm = model_from_config(cfg, "ffm").eval()
        w = init_weights(ffm, seed)
        for V in (1, 2):
            for s in ("weight", "bias"):
                w[f"ffm{V}.proj.{s}"] = torch.zeros_like(w[f"ffm{V}.proj.{s}"])
        ffm.load_state_dict(w)
        none = model_from_config(dict(cfg, fusion="none"), "none").eval()
        none.load_state_dict({k: v for k, v in w.items() if k in none.state_dict()}, strict=True)
        o_f, o_n = run(ffm, inp, dtype, "ffm"), run(none, inp, dtype, "none")
        for k in ("view1.pts3d", "view2.pts3d_in_other_view", "view1.conf", "view2.conf", "view1.dec.out"):
            assert torch.equal(o_f[k], o_n[k]), ("ffm(proj=0) != none", k)

        plain = model_from_config(cfg_base, "dust3r").eval()
        for variant, pm_depth in (("align3r", 0), ("none", 1), ("add", 1), ("ffm", 1)):
            m = model_from_config(dict(cfg_base, fusion=variant, pm_depth=pm_depth), variant).eval()
            w = init_weights(m, seed + 1)
            w = {k: (torch.zeros_like(v) if k.startswith(("zero_convs.", "zero_convs_smpl.")) else v)
                 for k, v in w.items()}
            m.load_state_dict(w)
            plain.load_state_dict({k: v for k, v in w.items() if k in plain.state_dict()}, strict=True)
            o_m, o_p = run(m, inp, dtype, variant), run(plain, inp, dtype, "dust3r")
            for k in ("view1.pts3d", "view2.pts3d_in_other_view", "view1.conf", "view2.conf"):
                assert torch.equal(o_m[k], o_p[k]), ("zero_convs=0 != dust3r", variant, k)
    print("identity checks passed (ffm proj=0 == none; zero_convs=0 == DUSt3R), f64 and f32")


def net_cases(a, outdir):
    base = base_config(a)
    cases = [
        ("align3r_tiny", dict(base), "align3r", 101),
        ("huprior3r_tiny_none", dict(base, fusion="none", pm_depth=1), "none", 202),
        ("huprior3r_tiny_add", dict(base, fusion="add", pm_depth=1), "add", 303),
        ("huprior3r_tiny_ffm", dict(base, fusion="ffm", pm_depth=1), "ffm", 404),
    ]
    for name, cfg, variant, seed in cases:
        _, w, _, outs, noise = write_case(outdir, name, cfg, variant, seed, a)
        worst = max(noise.items(), key=lambda kv: kv[1]["max_abs_over_ref_absmax"])
        pts = noise["view1.pts3d"]
        print(f"{name}: {len(w)} tensors; worst f32-vs-f64 {worst[1]['max_abs_over_ref_absmax']:.2e} "
              f"({worst[0]}); view1.pts3d max_abs {pts['max_abs']:.2e} at |ref|max {pts['ref_absmax']:.3g}; "
              f"conf max {outs['view1.conf'].max().item():.3g}")
    identity_checks(base, a, 555)


# ----------------------------------------------------------------------------------------------
# prior cases
# ----------------------------------------------------------------------------------------------
def prior_cases(outdir):
    os.makedirs(outdir, exist_ok=True)
    rng = np.random.default_rng(7)
    cases = {}

    def add(name, mono, smpl, focal, iters=1000, tau=1e-3, seed=0, net_size=None, extra=None):
        rep, aligned, pm, ps = prior_ref.hybrid_prior(mono, smpl, focal, iters, tau, seed)
        t = {"d_mono": np.asarray(mono, np.float32), "d_smpl": np.asarray(smpl, np.float32),
             "aligned": aligned, "pts_mono": pm, "pts_smpl": ps}
        if net_size is not None:
            t["pts_mono_net"] = np.ascontiguousarray(prior_ref.resize_to_network(pm, net_size))
            t["pts_smpl_net"] = np.ascontiguousarray(prior_ref.resize_to_network(ps, net_size))
        np_save({k: np.ascontiguousarray(v) for k, v in t.items()}, os.path.join(outdir, name + ".safetensors"))
        H0, W0 = t["d_mono"].shape
        c = {"H0": H0, "W0": W0, "focal": focal, "iters": iters, "tau": tau, "seed": seed,
             "S": rep["S"], "B": rep["B"], "inlier_ratio": rep["inlier_ratio"], "fallback": rep["fallback"],
             "n_valid": rep["n_valid"], "n_inliers": rep["n_inliers"], "best_iter": rep["best_iter"],
             "nonfinite_pts_mono": int((~np.isfinite(pm)).sum())}
        if net_size is not None:
            import cv2
            c["net_size"] = net_size
            c["net_interp"] = "INTER_LANCZOS4" if max(H0, W0) > net_size else "INTER_CUBIC"
            c["cv2_version"] = cv2.__version__
        if extra:
            c.update(extra)
        cases[name] = c

    # 1. known S, B with 30 % outliers and small noise
    mono, smpl = synthetic_depths(rng, 30, 40, S=1.7, B=0.3, outlier_frac=0.3, noise=1e-4)
    add("synthetic_40x30", mono, smpl, 50.0, extra={"true_S": 1.7, "true_B": 0.3})
    # 2. NaN / inf / negative depths mixed in (both maps, inside and outside the mask)
    mono2, smpl2 = synthetic_depths(rng, 30, 40, S=0.8, B=-0.2, outlier_frac=0.2, noise=1e-4)
    idx = rng.choice(30 * 40, 60, replace=False)
    bad = np.array([np.nan, np.inf, -np.inf, -1.5, 0.0], np.float32)
    mono2.reshape(-1)[idx[:30]] = bad[np.arange(30) % 5]
    smpl2.reshape(-1)[idx[30:]] = bad[np.arange(30) % 5]
    add("nonfinite_40x30", mono2, smpl2, 50.0, extra={"true_S": 0.8, "true_B": -0.2})
    # 3. empty mask
    mono3, _ = synthetic_depths(rng, 30, 40)
    add("empty_mask", mono3, np.zeros_like(mono3), 50.0)
    # 4. one-pixel mask
    smpl4 = np.zeros_like(mono3)
    smpl4[12, 17] = 3.1
    add("one_pixel", mono3, smpl4, 50.0)
    # 5. constant mono depth: every sample degenerate -> median fallback
    mono5 = np.full((30, 40), 2.5, np.float32)
    _, smpl5 = synthetic_depths(rng, 30, 40)
    add("constant_mono", mono5, smpl5, 50.0)
    # 6. decreasing relation: fitted S <= 0 -> median fallback
    mono6, _ = synthetic_depths(rng, 30, 40)
    m6 = smpl5 > 0
    smpl6 = np.where(m6, -0.5 * mono6.astype(np.float64) + 5.0, 0).astype(np.float32)
    add("negative_slope", mono6, smpl6, 50.0)
    # 7. short run with a non-zero seed (sampler-dependent winner, exact inliers)
    mono7, smpl7 = synthetic_depths(rng, 30, 40, S=2.2, B=0.05, outlier_frac=0.5, noise=0.0)
    add("seed_12345_iters_25", mono7, smpl7, 40.0, iters=25, seed=12345,
        extra={"true_S": 2.2, "true_B": 0.05})
    # 8. step 5: 96x72 original -> 64x48 network (long side shrinks: Lanczos4), no crop
    mono8, smpl8 = synthetic_depths(rng, 72, 96, S=1.3, B=0.4, outlier_frac=0.3, noise=1e-4)
    add("resize_96x72_to_64", mono8, smpl8, 90.0, net_size=64, extra={"true_S": 1.3, "true_B": 0.4})
    # 9. step 5: 48x36 original -> 64x48 (enlarging: cubic), no crop
    mono9, smpl9 = synthetic_depths(rng, 36, 48, S=1.1, B=0.1, outlier_frac=0.3, noise=1e-4)
    add("resize_48x36_to_64", mono9, smpl9, 45.0, net_size=64, extra={"true_S": 1.1, "true_B": 0.1})

    with open(os.path.join(outdir, "cases.json"), "w") as f:
        json.dump(cases, f, indent=1, sort_keys=True)
        f.write("\n")
    sm = {}
    for s in (0, 1, 12345):
        g = prior_ref.splitmix64(s)
        sm[str(s)] = [next(g) for _ in range(8)]
    with open(os.path.join(outdir, "splitmix64.json"), "w") as f:
        json.dump(sm, f, indent=1)
        f.write("\n")
    with open(os.path.join(outdir, "README.md"), "w") as f:
        f.write(PRIOR_README)
    for k, c in cases.items():
        print(f"prior {k}: S={c['S']:.12g} B={c['B']:.6g} inl={c['inlier_ratio']:.3f} "
              f"fallback={c['fallback']} n={c['n_valid']}")


PRIOR_README = """# prior_cases

Hybrid depth prior (docs/model.md §11) golden cases from `tools/reference/prior_ref.py` (numpy, f64),
generated by `tools/reference/make_golden.py --only prior`.

`<name>.safetensors` (all float32): `d_mono` [H0,W0], `d_smpl` [H0,W0] (inputs; 0 = no body),
`aligned` [H0,W0] = S*d_mono + B (f64 maths), `pts_mono` [H0,W0,3] normalised aligned mono points,
`pts_smpl` [H0,W0,3] normalised (same min/max) SMPL points, (0,0,0) outside d_smpl > 0. Resize cases also
have `pts_mono_net` / `pts_smpl_net` [48,64,3] (step 5, cv2.resize: INTER_LANCZOS4 when the long side
shrinks, INTER_CUBIC otherwise; no crop needed at 64x48).

`cases.json`: per case focal, iters, tau, seed, S, B (refit, compare at rel 1e-9), inlier_ratio (under the
final model, fallbacks included; 0 when n_valid = 0), fallback (none | no_prior | median), n_valid,
n_inliers, best_iter (winning sample iteration, -1 if none), true_S/true_B where synthetic.
`splitmix64.json`: the first 8 outputs R(0..7) for seeds 0, 1, 12345.

Choices where the spec is silent: the sample model is S = (y_j - y_i)/(x_j - x_i), B = y_i - S*x_i;
OLS refit uses the centred formula; normalisation min/max are over finite values only (non-finite
pixels propagate NaN/inf into pts_mono/pts_smpl — see `nonfinite_pts_mono`).
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["net", "prior", "refine", "bicubic"])
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "fixtures"))
    ap.add_argument("--enc-dim", dest="enc_dim", type=int, default=64)
    ap.add_argument("--enc-depth", dest="enc_depth", type=int, default=2)
    ap.add_argument("--enc-heads", dest="enc_heads", type=int, default=4)
    ap.add_argument("--dec-dim", dest="dec_dim", type=int, default=32)
    ap.add_argument("--dec-depth", dest="dec_depth", type=int, default=8)
    ap.add_argument("--dec-heads", dest="dec_heads", type=int, default=4)
    a = ap.parse_args()
    if a.only in (None, "net"):
        net_cases(a, a.out)
    if a.only in (None, "prior"):
        prior_cases(os.path.join(a.out, "prior_cases"))
    if a.only in (None, "refine"):
        import make_refine
        make_refine.refine_case(a, a.out)
    if a.only in (None, "bicubic"):
        import bicubic_cases
        bicubic_cases.write(os.path.join(a.out, "bicubic_cases.safetensors"))


if __name__ == "__main__":
    main()
