"""Golden case huprior3r_tiny_ffm_refine: HuPrior3R global pass + human-centric refinement (docs/model.md §13).

Run through make_golden.py:  python3 tools/reference/make_golden.py --only refine [--out DIR]
"""
from __future__ import annotations

import json
import os

import cv2
import numpy as np
import torch
from safetensors.torch import save_file as torch_save

import prior_ref
from make_golden import H, W, base_config, init_weights, noise_stats, smooth_image, synthetic_depths
from refine_ref import crop_points, plain_from_ref, ref_model_from_config, scene_tokens

NAME = "huprior3r_tiny_ffm_refine"
SEED = 505
FOCAL = 60.0
# (x0, y0, x1, y1), end-exclusive, network pixels. View 1: 24x18 interior box; view 2: 27x22 box touching the
# right border (x1 = W), a different size and a non-4:3 aspect (anisotropic resize of the crop).
BOXES = {1: (18, 14, 42, 32), 2: (37, 5, 64, 27)}
# small body blobs inside the boxes (centre (u, v), semi-axes (u, v)), network = original resolution
BLOBS = {1: ((30.0, 23.0), (6.0, 8.0)), 2: ((50.0, 16.0), (7.0, 9.0))}


def crop_image(img: torch.Tensor, box):
    """Crop image for the tiny case (original = network resolution here): the 8-bit pixels of the box,
    resized to exactly W x H with cv2 INTER_CUBIC (enlarging; a stand-in for PIL bicubic), normalised."""
    x0, y0, x1, y1 = box
    pix = torch.round((img[0].double() * 0.5 + 0.5) * 255).clamp(0, 255).to(torch.uint8)  # [3,H,W]
    c = np.ascontiguousarray(pix.permute(1, 2, 0).numpy()[y0:y1, x0:x1])
    r = cv2.resize(c, (W, H), interpolation=cv2.INTER_CUBIC)  # uint8, saturating
    t = torch.from_numpy(r.astype(np.float64)).permute(2, 0, 1)[None]
    return ((t / 255 - 0.5) / 0.5).to(torch.float32).contiguous()


def crop_priors(mono, smpl, rep, box):
    """docs/model.md §13 crop priors: full-frame points (docs/model.md §11.3 step 3, full-frame intrinsics) cropped, re-normalised with the
    min/max of the cropped aligned mono map (SMPL zeroed outside the cropped mask), resized to W x H with
    docs/model.md §11.4's rule (cv2 INTER_CUBIC: the box is smaller than the network size, i.e. enlarging)."""
    x0, y0, x1, y1 = box
    aligned = prior_ref.align(mono, rep["S"], rep["B"])
    pm_full = prior_ref.unproject(aligned, FOCAL)
    ps_full = prior_ref.unproject(np.asarray(smpl, np.float32), FOCAL)
    mask = np.asarray(smpl, np.float32) > 0
    pm, ps = prior_ref.normalise(pm_full[y0:y1, x0:x1], ps_full[y0:y1, x0:x1], mask[y0:y1, x0:x1])
    assert max(x1 - x0, y1 - y0) < max(W, H)
    pm = cv2.resize(np.ascontiguousarray(pm), (W, H), interpolation=cv2.INTER_CUBIC)
    ps = cv2.resize(np.ascontiguousarray(ps), (W, H), interpolation=cv2.INTER_CUBIC)
    return torch.from_numpy(np.ascontiguousarray(pm)), torch.from_numpy(np.ascontiguousarray(ps))


def make_inputs(seed):
    g = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    inp = {}
    for V in (1, 2):
        img = smooth_image(g)
        inp[f"view{V}.img"] = img
        inp[f"view{V}.true_shape"] = torch.tensor([[H, W]], dtype=torch.int32)
        centre, axes = BLOBS[V]
        mono, smpl = synthetic_depths(rng, H, W, centre=centre, axes=axes)
        rep, aligned, pm, ps = prior_ref.hybrid_prior(mono, smpl, focal=FOCAL)
        inp[f"view{V}.pts_mono"] = torch.from_numpy(pm)
        inp[f"view{V}.pts_smpl"] = torch.from_numpy(ps)
        box = BOXES[V]
        inp[f"crop.view{V}.img"] = crop_image(img, box)
        cm, cs = crop_priors(mono, smpl, rep, box)
        inp[f"crop.view{V}.pts_mono"], inp[f"crop.view{V}.pts_smpl"] = cm, cs
        inp[f"crop.view{V}.box_net"] = torch.tensor(box, dtype=torch.int32)
    return inp


def run_all(model, inp, dtype):
    """Global pass, scene tokens, X_point, refinement. Returns a flat dict without batch dims."""
    m = model.to(dtype)
    t = lambda k: inp[k].to(dtype)  # noqa: E731
    with torch.no_grad():
        glob = m(t("view1.img"), t("view2.img"), t("view1.pts_mono")[None], t("view2.pts_mono")[None],
                 t("view1.pts_smpl")[None], t("view2.pts_smpl")[None])
        s1, s2 = scene_tokens(glob, m.n_pc)
        xp1 = crop_points(glob["view1.pts3d"][0], inp["crop.view1.box_net"].tolist(), (H, W))
        xp2 = crop_points(glob["view2.pts3d_in_other_view"][0], inp["crop.view2.box_net"].tolist(), (H, W))
        ref = m.refine(t("crop.view1.img"), t("crop.view2.img"), t("crop.view1.pts_mono")[None],
                       t("crop.view2.pts_mono")[None], t("crop.view1.pts_smpl")[None],
                       t("crop.view2.pts_smpl")[None], xp1[None], xp2[None], s1, s2)
    out = {k: v[0] for k, v in glob.items()}
    for V, s in ((1, s1), (2, s2)):
        for i, e in enumerate(s):
            out[f"view{V}.scene.{i}"] = e[0]
    out["crop.view1.pts_point"], out["crop.view2.pts_point"] = xp1, xp2
    for k, v in ref.items():
        out["refine." + k] = v[0]
    return out


KEEP_REFINE = ("enc.out", "pm_mono", "pm_smpl", "ffm.cross", "ffm.gate", "ffm.fused", "points_embed",
               "dec.embed", "dec.inject0", "cross.", "pc.block", "dec.block", "dec.out", "head.raw",
               "pts3d_crop", "conf_crop", "pts3d_in_other_view_crop")

DESCR = {
    "pts3d": "view 1's points in view 1's frame (expm1 depth mode)",
    "pts3d_in_other_view": "view 2's points in view 1's frame",
    "conf": "confidence 1 + exp(c)",
    "pos": "(y, x) patch position of each token, int64",
    "enc.out": "encoder output after enc_norm (E_v; hook 0)",
    "pm_mono": "F_mono = pm_mono(X_aligned) after its blocks",
    "pm_smpl": "F_smpl = pm_smpl(X_smpl)",
    "ffm.cross": "F_cross (after ffm_v.proj)",
    "ffm.gate": "G (after sigmoid)",
    "ffm.fused": "P0 = F_mono + G * F_cross",
    "dec.embed": "decoder_embed(E_v) before any injection",
    "dec.inject0": "decoder_embed(E_v) + Z0(P0): what block 0 sees",
    "dec.block": "stream after decoder block l, including injection l+1 when l < n_pc",
    "dec.out": "dec_norm of the last block's output",
    "pc.block": "P after dec_blocks_pc[l] (this view's half)",
    "head.proj": "linear head projection before pixel shuffle",
    "head.raw": "after pixel shuffle, before post-processing (x, y, z, conf)",
    "scene.": "E_scene_v^(i): = viewV.dec.inject0 (i=0) / viewV.dec.block{i-1} (i>=1) of the global pass",
}
RDESCR = {
    "enc.out": "E^c_v: encoder(crop image) after enc_norm (hook 0 of the refinement heads)",
    "pm_mono": "pm_mono(crop pts_mono)",
    "pm_smpl": "pm_smpl(crop pts_smpl)",
    "ffm.cross": "ffm_v F_cross on the crop",
    "ffm.gate": "ffm_v G on the crop",
    "ffm.fused": "P0^c_v = the global ffm_v on the crop",
    "points_embed": "Fp_v = ref.patch_embed_points(X_point_v)",
    "dec.embed": "ref.decoder_embed(E^c_v)",
    "dec.inject0": "f_v = (ref.decoder_embed(E^c_v) + ref.zero_convs.0(P0^c_v)) + ref.zero_conv_points(Fp_v)",
    "pc.block": "P^c after the GLOBAL dec_blocks_pc[l] (this view's half)",
    "cross.": "C_v = ref.cross.{l}(query P^c_v after dec_blocks_pc[l], kv E_scene_v^(l+1))",
    "dec.block": "after ref.dec_blocks(2)[l], including + ref.zero_convs.{l+1}(C_v) when l < n_pc",
    "dec.out": "ref.dec_norm of the last block",
    "head.raw": "ref.downstream_head{v} after pixel shuffle",
    "pts3d_crop": "refined crop points, view 1's crop camera frame",
    "pts3d_in_other_view_crop": "refined crop points of view 2, view 1's crop frame",
    "conf_crop": "refined crop confidence 1 + exp(c)",
}


def describe(name):
    if name.startswith("refine."):
        key, table = name.split(".", 2)[2], RDESCR
    elif name.startswith("crop."):
        return "X_point_v = bicubic(X_v[:, y0:y1, x0:x1], (48, 64)), X_1 = view1.pts3d, X_2 = view2.pts3d_in_other_view"
    else:
        key, table = name.split(".", 1)[1], DESCR
    for k in sorted(table, key=len, reverse=True):
        if key.startswith(k):
            return table[k]
    return ""


def identity_check(cfg, weights, inp):
    """ref.zero_convs.* and ref.zero_conv_points zero -> refined crop == plain pass of ref.* (decoder_embed,
    dec_blocks*, dec_norm, heads) on the crop's encoder output, bit for bit; both dtypes."""
    w = {k: (torch.zeros_like(v) if k.startswith(("ref.zero_convs.", "ref.zero_conv_points.")) else v)
         for k, v in weights.items()}
    for dtype in (torch.float64, torch.float32):
        m = ref_model_from_config(cfg).eval()
        m.load_state_dict(w, strict=True)
        o = run_all(m, inp, dtype)
        plain = plain_from_ref(m.to(dtype))
        with torch.no_grad():
            p = plain(inp["crop.view1.img"].to(dtype), inp["crop.view2.img"].to(dtype))
        pairs = (("refine.view1.pts3d_crop", "view1.pts3d"), ("refine.view1.conf_crop", "view1.conf"),
                 ("refine.view2.pts3d_in_other_view_crop", "view2.pts3d_in_other_view"),
                 ("refine.view2.conf_crop", "view2.conf"), ("refine.view1.dec.out", "view1.dec.out"),
                 ("refine.view2.dec.out", "view2.dec.out"))
        for a, b in pairs:
            assert torch.equal(o[a], p[b][0]), ("ref zero convs = 0 != plain ref.* pass", dtype, a)
    print("refine identity passed (ref.zero_convs = ref.zero_conv_points = 0 == plain ref.* pass on the "
          "crop encoder output, bit for bit), f64 and f32")


def refine_case(a, outdir):
    cfg = dict(base_config(a), fusion="ffm", pm_depth=1)
    d = os.path.join(outdir, NAME)
    os.makedirs(d, exist_ok=True)
    model = ref_model_from_config(cfg).eval()
    weights = init_weights(model, SEED)
    inp = make_inputs(SEED + 17)
    o64 = run_all(model, inp, torch.float64)
    o32 = run_all(model, inp, torch.float32)

    def keep(k):
        if k.startswith("refine."):
            return k.split(".", 2)[2].startswith(KEEP_REFINE)
        return True

    outs = {k: v for k, v in o64.items() if keep(k)}
    outs32 = {k: o32[k] for k in outs}
    store = {k: v.to(torch.float32).contiguous() for k, v in outs.items()}
    for V in (1, 2):
        hh, ww = H // 16, W // 16
        ys, xs = torch.meshgrid(torch.arange(hh), torch.arange(ww), indexing="ij")
        store[f"view{V}.pos"] = torch.stack([ys.reshape(-1), xs.reshape(-1)], -1).to(torch.int64)

    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump(cfg, f, indent=2, sort_keys=True)
        f.write("\n")
    torch_save({k: v.contiguous() for k, v in weights.items()}, os.path.join(d, "model.safetensors"))
    inputs = {k: v.contiguous() for k, v in inp.items()}
    torch_save(inputs, os.path.join(d, "inputs.safetensors"))
    torch_save(store, os.path.join(d, "outputs.safetensors"))
    noise = noise_stats(outs32, outs)
    with open(os.path.join(d, "noise_f32_vs_f64.json"), "w") as f:
        json.dump(noise, f, indent=1, sort_keys=True)
        f.write("\n")

    # how much the refinement injections matter (vs the plain ref.* pass), for the README
    plain = plain_from_ref(model.to(torch.float64))
    with torch.no_grad():
        p = plain(inp["crop.view1.img"].double(), inp["crop.view2.img"].double())
    dpl = {k: (o64[f"refine.{k}_crop"] - p[k][0]).abs().max().item() / p[k][0].abs().max().item()
           for k in ("view1.pts3d", "view2.pts3d_in_other_view")}

    worst = max(noise.items(), key=lambda kv: kv[1]["max_abs_over_ref_absmax"])
    n_ref = sum(1 for k in weights if k.startswith("ref."))
    lines = [
        f"# {NAME}",
        "",
        "Generated by `tools/reference/make_golden.py --only refine` (`make_refine.py`; independent references",
        "`huprior3r_ref.py` + `refine_ref.py`, written from docs/model.md §12–§14). Variant **ffm**,",
        f"pm_depth 1, with the refinement branch `ref.*` ({n_ref} of {len(weights)} tensors). Seeded random",
        f"weights (seed {SEED}), float32; every zero conv (global and ref.*) is a non-zero random linear.",
        f"enc {a.enc_dim}/{a.enc_depth}/{a.enc_heads} heads, dec {a.dec_dim}/{a.dec_depth}/{a.dec_heads} heads, "
        f"n_pc = {model.n_pc}, linear heads; images 64 wide x 48 high (3 x 4 tokens, n = y*4 + x).",
        "",
        "Flow: global pass on `view{1,2}.*` (as huprior3r_tiny_ffm) -> scene tokens `viewV.scene.{i}` ->",
        "`crop.viewV.pts_point` = PyTorch bicubic (a = -0.75, align_corners = False) of the global points in",
        "`crop.viewV.box_net` -> refinement pass on `crop.view{1,2}.*` -> `refine.*`.",
        f"Boxes (x0, y0, x1, y1, end exclusive, network px): view 1 {BOXES[1]} (24x18), view 2 {BOXES[2]}",
        "(27x22, touches the right border). They are chosen, not derived with the trigger / crop-box rule.",
        "Crop inputs: image = the box's 8-bit pixels resized to 64x48 with cv2 INTER_CUBIC; priors = the",
        "full-frame unprojected points (focal 60) cropped, re-normalised with the crop's mono min/max (SMPL",
        "zeroed outside the cropped mask), cv2 INTER_CUBIC to 64x48. The network case consumes them as given.",
        "",
        "`outputs.safetensors` holds the **float64** run cast to float32 (whole chain: global pass, X_point,",
        "refinement); `noise_f32_vs_f64.json` is the max difference of a float32 run of the whole chain",
        f"(worst {worst[1]['max_abs_over_ref_absmax']:.2e} of a tensor's max|ref|, {worst[0]}). Batch dim dropped.",
        f"Refinement vs a plain ref.* pass (ref zero convs zeroed): max|diff|/max|ref| of pts "
        f"{dpl['view1.pts3d']:.2f} (view 1), {dpl['view2.pts3d_in_other_view']:.2f} (view 2).",
        "",
        "| file / tensor | shape | meaning |",
        "|---|---|---|",
    ]
    imean = {"img": "image, (pixel/255-0.5)/0.5, RGB, NCHW", "true_shape": "[[H, W]]",
             "pts_mono": "normalised aligned mono point map, channels-last, network resolution",
             "pts_smpl": "normalised SMPL point map, (0,0,0) outside the body mask",
             "box_net": "int32 [x0, y0, x1, y1], end exclusive, network pixels"}
    for k, v in sorted(inputs.items()):
        pre = "crop image / priors: " if k.startswith("crop.") and not k.endswith("box_net") else ""
        lines.append(f"| inputs `{k}` | {list(v.shape)} | {pre}{imean[k.split('.')[-1]]} |")
    for k, v in sorted(store.items()):
        lines.append(f"| outputs `{k}` | {list(v.shape)} | {describe(k)} |")
    with open(os.path.join(d, "README.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    pts = noise["refine.view1.pts3d_crop"]
    print(f"{NAME}: {len(weights)} tensors ({n_ref} ref.*); worst f32-vs-f64 "
          f"{worst[1]['max_abs_over_ref_absmax']:.2e} ({worst[0]}); refine.view1.pts3d_crop max_abs "
          f"{pts['max_abs']:.2e} at |ref|max {pts['ref_absmax']:.3g}; refine vs plain {dpl}")
    identity_check(cfg, weights, inp)
