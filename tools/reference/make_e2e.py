"""End-to-end golden case: real files (JPEG with EXIF rotation, PNG) at original resolution through the whole
HuPrior3R pair pipeline with priors and refinement, computed with the libraries the official code uses.

- images:  PIL.Image.open -> ImageOps.exif_transpose -> convert('RGB') -> DUSt3R's load_images rule
           (make_resize_cases.load_images_rule: LANCZOS / BICUBIC, centre crop), ToTensor + Normalize(0.5, 0.5)
- priors:  prior_ref.hybrid_prior (RANSAC, unprojection, normalisation; docs/model.md §11) at the original
           resolution, then cv2.resize (INTER_LANCZOS4 shrinking / INTER_CUBIC enlarging) + centre crop
- network: huprior3r_ref / refine_ref (PyTorch, float64) with the tiny refinement checkpoint
           tests/fixtures/huprior3r_tiny_ffm_refine
- refinement geometry (docs/model.md §13), written here from the spec: mask box, trigger, crop box, the
           original-resolution crop resized with Pillow, crop priors with cv2, X_point (PyTorch bicubic),
           network mask + dilation, bilinear paste-back (PyTorch, align_corners=False)

Writes tests/fixtures/e2e_refine/: view1.jpg, view2.png, mono{1,2}.npy, smpl{1,2}.npy, case.json (focals,
sizes, boxes, trigger) and expected.safetensors (the names `huprior3r pair` writes, float32).

Also plain DUSt3R pairs (no priors) with the official tiny checkpoint tests/fixtures/dust3r_tiny_linear, for
the shapes that broke parity before the Pillow-exact path: tests/fixtures/e2e_pairs/<case>/{a,b}.<ext> and
expected.safetensors (a 320x240 JPEG pair shrunk to 64x48, a 200x150 PNG pair, a 48x36 JPEG pair enlarged).

Run:  python3 tools/reference/make_e2e.py   (needs torch, numpy, Pillow, opencv-python-headless, safetensors)
"""
from __future__ import annotations

import json
import math
import os

import cv2
import numpy as np
import PIL
import torch
import torch.nn.functional as F
from PIL import Image, ImageOps
from safetensors.torch import load_file, save_file

import prior_ref
from make_resize_cases import load_images_rule, synth_rgb
from refine_ref import crop_points, ref_model_from_config, scene_tokens

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
MODEL = os.path.join(ROOT, "tests", "fixtures", "huprior3r_tiny_ffm_refine")
OUT = os.path.join(ROOT, "tests", "fixtures", "e2e_refine")
SIZE = 64
FOCALS = (150.0, 170.0)
MARGIN, DILATE = 0.1, 2
# Original (displayed) sizes and the body ellipse (centre, semi-axes) per view: view 1's crop box is
# smaller than the network input (bicubic enlarging), view 2's larger (Lanczos shrinking).
VIEWS = {
    1: dict(size=(192, 144), seed=61, body=((70.0, 80.0), (9.0, 18.0)), file="view1.jpg"),
    2: dict(size=(200, 150), seed=62, body=((120.0, 70.0), (22.0, 40.0)), file="view2.png"),
}


def depths(w, h, body, seed):
    """Mono depth (a smooth field) and SMPL depth = 1.25*mono + 0.2 inside the body ellipse (0 outside)."""
    rng = np.random.default_rng(seed)
    u = np.arange(w, dtype=np.float64)[None, :]
    v = np.arange(h, dtype=np.float64)[:, None]
    mono = 2.0 + 0.004 * u + 0.006 * v + 0.3 * np.sin(u / 17.0) * np.cos(v / 23.0) + rng.uniform(0, 0.01, (h, w))
    (cx, cy), (ax, ay) = body
    inside = ((u - cx) / ax) ** 2 + ((v - cy) / ay) ** 2 < 1.0
    smpl = np.where(inside, 1.25 * mono + 0.2, 0.0)
    return mono.astype(np.float32), smpl.astype(np.float32)


def write_frames():
    os.makedirs(OUT, exist_ok=True)
    for V, d in VIEWS.items():
        w, h = d["size"]
        img = Image.fromarray(synth_rgb(w, h, d["seed"]), "RGB")
        path = os.path.join(OUT, d["file"])
        if path.endswith(".jpg"):
            # Stored rotated; EXIF orientation 6 (rotate 270 on display) brings it back to w x h.
            exif = Image.Exif()
            exif[0x0112] = 6
            img.transpose(Image.Transpose.ROTATE_90).save(path, quality=92, exif=exif.tobytes())
        else:
            img.save(path)
        mono, smpl = depths(w, h, d["body"], d["seed"])
        np.save(os.path.join(OUT, f"mono{V}.npy"), mono)
        np.save(os.path.join(OUT, f"smpl{V}.npy"), smpl)


def to_tensor(img: Image.Image) -> torch.Tensor:
    """ToTensor + Normalize(0.5, 0.5) in float32, [1, 3, H, W]."""
    t = torch.from_numpy(np.asarray(img, dtype=np.uint8).copy()).permute(2, 0, 1).float().div(255)
    return ((t - 0.5) / 0.5)[None]


def geometry(w0, h0, size):
    """Resized size and crop offset of the load_images rule (size != 224)."""
    s = max(w0, h0)
    wr, hr = int(round(w0 * size / s)), int(round(h0 * size / s))
    cx, cy = wr // 2, hr // 2
    halfw, halfh = ((2 * cx) // 16) * 8, ((2 * cy) // 16) * 8
    if wr == hr:
        halfh = 3 * halfw / 4
    return (wr, hr), (int(round(cx - halfw)), int(round(cy - halfh))), (int(2 * halfw), int(round(2 * halfh)))


def mask_box(mask):
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def triggers(mask, area_frac=0.25, min_pixels=64):
    x0, y0, x1, y1 = mask_box(mask)
    return (x1 - x0) * (y1 - y0) / mask.size < area_frac and int(mask.sum()) >= min_pixels


def crop_box(mb, w0, h0, size, net):
    """docs/model.md §13.2. Returns (box_net, box_orig), [x0, y0, x1, y1] end exclusive."""
    (wr, hr), (ox, oy), _ = geometry(w0, h0, size)
    W, H = net
    x0, y0, x1, y1 = (float(v) for v in mb)
    w, h = (x1 - x0) * (1 + 2 * MARGIN), (y1 - y0) * (1 + 2 * MARGIN)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    if w / h < W / H:
        w = h * W / H
    elif w / h > W / H:
        h = w * H / W

    def fit(c, length, frame):
        lo, hi = c - length / 2, c + length / 2
        if lo < 0:
            hi, lo = hi - lo, 0.0
        if hi > frame:
            lo, hi = lo - (hi - frame), float(frame)
        return max(lo, 0.0), min(hi, float(frame))

    fx0, fx1 = fit(cx, w, w0)
    fy0, fy1 = fit(cy, h, h0)
    net_box = [min(max(math.floor(fx0 * wr / w0 - ox), 0), W), min(max(math.floor(fy0 * hr / h0 - oy), 0), H),
               min(max(math.ceil(fx1 * wr / w0 - ox), 0), W), min(max(math.ceil(fy1 * hr / h0 - oy), 0), H)]
    orig = [min(max(round((net_box[0] + ox) * w0 / wr), 0), w0), min(max(round((net_box[1] + oy) * h0 / hr), 0), h0),
            min(max(round((net_box[2] + ox) * w0 / wr), 0), w0), min(max(round((net_box[3] + oy) * h0 / hr), 0), h0)]
    return net_box, orig


def network_mask(mask, size, net):
    """Network pixel (i, j) is set when a mask pixel's centre maps into it; then a (2r+1)^2 dilation."""
    h0, w0 = mask.shape
    (wr, hr), (ox, oy), _ = geometry(w0, h0, size)
    W, H = net
    base = np.zeros((H, W), bool)
    for v, u in zip(*np.nonzero(mask)):
        xn, yn = (u + 0.5) * wr / w0 - ox, (v + 0.5) * hr / h0 - oy
        if 0 <= xn < W and 0 <= yn < H:
            base[int(math.floor(yn)), int(math.floor(xn))] = True
    out = np.zeros_like(base)
    for j in range(H):
        for i in range(W):
            out[j, i] = base[max(j - DILATE, 0):j + DILATE + 1, max(i - DILATE, 0):i + DILATE + 1].any()
    return out


def crop_priors(mono, smpl, rep, focal, box, net):
    """docs/model.md §13 crop priors: full-frame points cropped, re-normalised with the crop's mono min/max, cv2 resize."""
    x0, y0, x1, y1 = box
    W, H = net
    aligned = prior_ref.align(mono, rep["S"], rep["B"])
    pm = prior_ref.unproject(aligned, focal)[y0:y1, x0:x1]
    ps = prior_ref.unproject(np.asarray(smpl, np.float32), focal)[y0:y1, x0:x1]
    pm, ps = prior_ref.normalise(pm, ps, smpl[y0:y1, x0:x1] > 0)
    interp = cv2.INTER_LANCZOS4 if max(x1 - x0, y1 - y0) > max(W, H) else cv2.INTER_CUBIC
    rs = lambda p: torch.from_numpy(cv2.resize(np.ascontiguousarray(p), (W, H), interpolation=interp))  # noqa: E731
    return rs(pm), rs(ps)


def paste(pts, conf, box, crop_pts, crop_conf, mask_net):
    """Bilinear (align_corners=False) resize of the refined crop to the box, written on box ∩ mask."""
    x0, y0, x1, y1 = box
    bh, bw = y1 - y0, x1 - x0
    rp = F.interpolate(crop_pts.permute(2, 0, 1)[None], size=(bh, bw), mode="bilinear", align_corners=False)[0]
    rc = F.interpolate(crop_conf[None, None], size=(bh, bw), mode="bilinear", align_corners=False)[0, 0]
    pts, conf = pts.clone(), conf.clone()
    m = torch.from_numpy(mask_net[y0:y1, x0:x1])
    pts[y0:y1, x0:x1][m] = rp.permute(1, 2, 0)[m]
    conf[y0:y1, x0:x1][m] = rc[m]
    return pts, conf


def main():
    write_frames()
    cfg = json.load(open(os.path.join(MODEL, "config.json")))
    model = ref_model_from_config(cfg).eval()
    model.load_state_dict(load_file(os.path.join(MODEL, "model.safetensors")), strict=True)
    model = model.double()
    dt = torch.float64
    views = {}
    for V, d in VIEWS.items():
        pil = ImageOps.exif_transpose(Image.open(os.path.join(OUT, d["file"]))).convert("RGB")
        assert pil.size == d["size"], (pil.size, d["size"])
        net_img = load_images_rule(pil, SIZE)
        mono = np.load(os.path.join(OUT, f"mono{V}.npy"))
        smpl = np.load(os.path.join(OUT, f"smpl{V}.npy"))
        rep, aligned, pm, ps = prior_ref.hybrid_prior(mono, smpl, focal=FOCALS[V - 1])
        views[V] = dict(pil=pil, img=to_tensor(net_img), net=net_img.size, mono=mono, smpl=smpl, rep=rep,
                        pm=torch.from_numpy(np.ascontiguousarray(prior_ref.resize_to_network(pm, SIZE))),
                        ps=torch.from_numpy(np.ascontiguousarray(prior_ref.resize_to_network(ps, SIZE))))
    net = views[1]["net"]
    assert views[2]["net"] == net
    W, H = net
    v1, v2 = views[1], views[2]
    with torch.no_grad():
        glob = model(v1["img"].to(dt), v2["img"].to(dt), v1["pm"][None].to(dt), v2["pm"][None].to(dt),
                     v1["ps"][None].to(dt), v2["ps"][None].to(dt))
    s1, s2 = scene_tokens(glob, model.n_pc)
    out = {"view1.pts3d": glob["view1.pts3d"][0], "view1.conf": glob["view1.conf"][0],
           "view2.pts3d_in_other_view": glob["view2.pts3d_in_other_view"][0], "view2.conf": glob["view2.conf"][0]}
    crops, meta = {}, {}
    for V, key in ((1, "view1.pts3d"), (2, "view2.pts3d_in_other_view")):
        d = views[V]
        mask = d["smpl"] > 0
        w0, h0 = d["pil"].size
        box_net, box_orig = crop_box(mask_box(mask), w0, h0, SIZE, net)
        crop = d["pil"].crop(tuple(box_orig))
        flt = Image.LANCZOS if max(crop.size) > max(W, H) else Image.BICUBIC
        cm, cs = crop_priors(d["mono"], d["smpl"], d["rep"], FOCALS[V - 1], box_orig, net)
        crops[V] = dict(img=to_tensor(crop.resize((W, H), flt)), pm=cm, ps=cs,
                        xp=crop_points(out[key], box_net, (H, W)), box_net=box_net, box_orig=box_orig, mask=mask)
        meta[f"view{V}"] = dict(original=[w0, h0], box_net=box_net, box_orig=box_orig, triggers=bool(triggers(mask)),
                                S=d["rep"]["S"], B=d["rep"]["B"], crop_filter="lanczos" if flt == Image.LANCZOS else "bicubic")
    c1, c2 = crops[1], crops[2]
    with torch.no_grad():
        ref = model.refine(c1["img"].to(dt), c2["img"].to(dt), c1["pm"][None].to(dt), c2["pm"][None].to(dt),
                           c1["ps"][None].to(dt), c2["ps"][None].to(dt), c1["xp"][None], c2["xp"][None], s1, s2)
    out["refine.view1.pts3d_crop"] = ref["view1.pts3d_crop"][0]
    out["refine.view1.conf_crop"] = ref["view1.conf_crop"][0]
    out["refine.view2.pts3d_in_other_view_crop"] = ref["view2.pts3d_in_other_view_crop"][0]
    out["refine.view2.conf_crop"] = ref["view2.conf_crop"][0]
    for V, key, ckey in ((1, "view1.pts3d", "refine.view1.pts3d_crop"),
                         (2, "view2.pts3d_in_other_view", "refine.view2.pts3d_in_other_view_crop")):
        mask_net = network_mask(crops[V]["mask"], SIZE, net)
        p, c = paste(out[key], out[f"view{V}.conf"], crops[V]["box_net"], out[ckey],
                     out[f"refine.view{V}.conf_crop"], mask_net)
        out[f"{key}_pasted"], out[f"view{V}.conf_pasted"] = p, c
    store = {k: v.to(torch.float32).contiguous() for k, v in out.items()}
    for V in (1, 2):
        store[f"inputs.view{V}.img"] = views[V]["img"][0].permute(1, 2, 0).contiguous()
        store[f"inputs.view{V}.pts_mono"] = views[V]["pm"].contiguous()
        store[f"inputs.view{V}.pts_smpl"] = views[V]["ps"].contiguous()
        store[f"inputs.crop.view{V}.img"] = crops[V]["img"][0].permute(1, 2, 0).contiguous()
        store[f"inputs.crop.view{V}.pts_mono"] = crops[V]["pm"].contiguous()
        store[f"inputs.crop.view{V}.pts_smpl"] = crops[V]["ps"].contiguous()
    save_file(store, os.path.join(OUT, "expected.safetensors"))
    meta.update(size=SIZE, focals=list(FOCALS), network=[W, H], pillow=PIL.__version__, opencv=cv2.__version__,
                torch=torch.__version__, numpy=np.__version__)
    with open(os.path.join(OUT, "case.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
    print(json.dumps(meta, indent=1))


PAIRS = {
    "jpeg_320x240": ((320, 240), "jpg", 71),
    "png_200x150": ((200, 150), "png", 72),
    "jpeg_48x36": ((48, 36), "jpg", 73),
}


def pairs():
    """Plain DUSt3R pairs: files -> Pillow load_images -> the reference network (float64)."""
    from huprior3r_ref import load_case

    model = load_case(os.path.join(ROOT, "tests", "fixtures", "dust3r_tiny_linear"), torch.float64)
    for name, ((w, h), ext, seed) in PAIRS.items():
        d = os.path.join(ROOT, "tests", "fixtures", "e2e_pairs", name)
        os.makedirs(d, exist_ok=True)
        imgs = []
        for i, tag in enumerate("ab"):
            path = os.path.join(d, f"{tag}.{ext}")
            img = Image.fromarray(synth_rgb(w, h, seed + 10 * i), "RGB")
            img.save(path, **({"quality": 90} if ext == "jpg" else {}))
            pil = ImageOps.exif_transpose(Image.open(path)).convert("RGB")
            imgs.append(to_tensor(load_images_rule(pil, SIZE)))
        with torch.no_grad():
            o = model(imgs[0].double(), imgs[1].double())
        store = {k: o[k][0].to(torch.float32).contiguous()
                 for k in ("view1.pts3d", "view1.conf", "view2.pts3d_in_other_view", "view2.conf")}
        store["inputs.a.img"] = imgs[0][0].permute(1, 2, 0).contiguous()
        store["inputs.b.img"] = imgs[1][0].permute(1, 2, 0).contiguous()
        save_file(store, os.path.join(d, "expected.safetensors"))
        print(name, {k: list(v.shape) for k, v in store.items()})


if __name__ == "__main__":
    main()
    pairs()
