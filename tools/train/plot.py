"""The loss curve of a training run as a PNG (PIL only: matplotlib is not needed)."""
from __future__ import annotations

import json
import math

from PIL import Image, ImageDraw

SERIES = (("loss", (200, 40, 40)), ("regr", (40, 90, 200)), ("regr_human", (30, 150, 60)))


def plot_loss(log_path: str, png_path: str, title: str = "", size=(800, 450)) -> None:
    recs = [json.loads(l) for l in open(log_path) if l.strip()]
    W, H = size
    img = Image.new("RGB", size, "white")
    d = ImageDraw.Draw(img)
    L, R, T, B = 70, 20, 30, 40
    d.text((L, 8), title + "   red: loss  blue: regr (all px)  green: regr (human px); x: step", fill="black")
    if len(recs) < 2:
        img.save(png_path)
        return
    xs = [r["step"] for r in recs]
    vals = [r[k] for r in recs for k, _ in SERIES if k in r and math.isfinite(r[k])]
    lo, hi = min(vals), max(vals)
    if hi - lo < 1e-9:
        hi = lo + 1
    x0, x1 = xs[0], xs[-1]

    def px(x, y):
        return (L + (W - L - R) * (x - x0) / max(1, x1 - x0), T + (H - T - B) * (hi - y) / (hi - lo))

    d.rectangle([L, T, W - R, H - B], outline="black")
    for i in range(5):
        y = lo + (hi - lo) * i / 4
        _, yy = px(x0, y)
        d.line([L - 4, yy, L, yy], fill="black")
        d.text((4, yy - 6), f"{y:.3f}", fill="black")
    for i in range(5):
        x = x0 + (x1 - x0) * i / 4
        xx, _ = px(x, lo)
        d.text((xx - 10, H - B + 6), f"{int(x)}", fill="black")
    for k, col in SERIES:
        pts = [px(r["step"], r[k]) for r in recs if k in r and math.isfinite(r[k])]
        if len(pts) > 1:
            d.line(pts, fill=col, width=2)
    tmp = png_path + ".partial.png"
    img.save(tmp)
    import os

    os.replace(tmp, png_path)
