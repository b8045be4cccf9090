"""The loss curve of a training run as a PNG (PIL only: matplotlib is not needed). Top panel: the
confidence-aware loss (linear; the y range leaves out the first 5 % of the run, whose values dwarf the
rest). Bottom panel: the regression error alone, all pixels and human pixels, on a log scale."""
from __future__ import annotations

import json
import math
import os

from PIL import Image, ImageDraw


def _panel(d, box, recs, series, log, title):
    L, T, R, B = box
    d.rectangle([L, T, R, B], outline="black")
    d.text((L + 4, T + 2), title, fill="black")
    skip = len(recs) // 20
    vals = [r[k] for r in recs[skip:] for k, _ in series if k in r and math.isfinite(r[k]) and (not log or r[k] > 0)]
    if len(recs) < 2 or not vals:
        return
    f = (lambda v: math.log10(v)) if log else (lambda v: v)
    lo, hi = f(min(vals)), f(max(vals))
    if hi - lo < 1e-9:
        hi = lo + 1
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    x0, x1 = recs[0]["step"], recs[-1]["step"]

    def px(x, y):
        yy = min(max(f(y), lo), hi)
        return L + (R - L) * (x - x0) / max(1, x1 - x0), T + (B - T) * (hi - yy) / (hi - lo)

    for i in range(5):
        y = lo + (hi - lo) * i / 4
        yy = T + (B - T) * (hi - y) / (hi - lo)
        d.line([L - 4, yy, L, yy], fill="black")
        d.text((2, yy - 6), f"{(10 ** y if log else y):.3g}", fill="black")
    for i in range(5):
        x = x0 + (x1 - x0) * i / 4
        d.text((L + (R - L) * i / 4 - 10, B + 4), f"{int(x)}", fill="black")
    for k, col in series:
        pts = [px(r["step"], r[k]) for r in recs if k in r and math.isfinite(r[k]) and (not log or r[k] > 0)]
        if len(pts) > 1:
            d.line(pts, fill=col, width=2)


def plot_loss(log_path: str, png_path: str, title: str = "", size=(800, 560)) -> None:
    recs = [json.loads(l) for l in open(log_path) if l.strip()]
    W, H = size
    img = Image.new("RGB", size, "white")
    d = ImageDraw.Draw(img)
    d.text((60, 6), f"{title}: x = step", fill="black")
    _panel(d, (60, 24, W - 20, H // 2 - 20), recs, (("loss", (200, 40, 40)),), False, "red: loss (conf-weighted)")
    _panel(d, (60, H // 2 + 10, W - 20, H - 24), recs, (("regr", (40, 90, 200)), ("regr_human", (30, 150, 60))),
           True, "blue: regression error, all pixels; green: human pixels (log scale)")
    tmp = png_path + ".partial.png"
    img.save(tmp)
    os.replace(tmp, png_path)
