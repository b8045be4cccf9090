"""Reference for the HuPrior3R hybrid depth prior (docs/model.md §11, steps 1–5), numpy / float64.

Written from the spec only. Choices where the spec is silent are marked "CHOICE".
"""
from __future__ import annotations

import numpy as np

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def splitmix64(seed: int):
    """Generator of SplitMix64 outputs R(0), R(1), ... (R(0) is the first output)."""
    state = seed & MASK64
    while True:
        state = (state + GOLDEN) & MASK64
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        yield z ^ (z >> 31)


def median(a: np.ndarray) -> float:
    """Median; even count = mean of the two middle values."""
    s = np.sort(np.asarray(a, dtype=np.float64))
    n = s.size
    if n % 2 == 1:
        return float(s[n // 2])
    return float((s[n // 2 - 1] + s[n // 2]) / 2.0)


def valid_pixels(d_mono: np.ndarray, d_smpl: np.ndarray):
    """Row-major x = d_mono, y = d_smpl (f64) over M & both finite & both > 0."""
    m = np.asarray(d_mono, dtype=np.float64)
    s = np.asarray(d_smpl, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = (s > 0) & np.isfinite(m) & np.isfinite(s) & (m > 0)
    # boolean indexing of a C-contiguous 2-D array enumerates row-major (row v, then column u)
    return m[valid], s[valid], valid


def ransac_fit(d_mono, d_smpl, iters=1000, tau=1e-3, seed=0):
    """docs/model.md §11.2. Returns dict(S, B, inlier_ratio, fallback, n_valid, n_inliers, best_iter)."""
    x, y, _ = valid_pixels(d_mono, d_smpl)
    n = int(x.size)
    rep = dict(n_valid=n, best_iter=-1)

    def finish(S, B, fallback):
        if n > 0:
            r = np.abs(y - S * x - B)
            k = int(np.count_nonzero(r <= tau))
        else:
            k = 0
        # CHOICE: inlier_ratio is measured under the final (S, B), fallbacks included; 0 when n = 0.
        rep.update(S=float(S), B=float(B), fallback=fallback, n_inliers=k,
                   inlier_ratio=(k / n) if n > 0 else 0.0)
        return rep

    def median_fallback():
        return finish(median(y) / median(x), 0.0, "median")

    if n == 0:
        return finish(1.0, 0.0, "no_prior")
    if n < 2:
        return median_fallback()

    rng = splitmix64(seed)
    best = None  # (count, sumres, t, S, B, inlier mask)
    for t in range(iters):
        i = next(rng) % n
        j = next(rng) % n
        if i == j or x[i] == x[j]:
            continue  # degenerate: skipped, still counts as an iteration
        # CHOICE: the two-point model is S = (y_j - y_i)/(x_j - x_i), B = y_i - S*x_i.
        S = (y[j] - y[i]) / (x[j] - x[i])
        B = y[i] - S * x[i]
        r = np.abs(y - S * x - B)
        inl = r <= tau
        cnt = int(np.count_nonzero(inl))
        sres = float(np.sum(r[inl]))
        if best is None or cnt > best[0] or (cnt == best[0] and sres < best[1]):
            best = (cnt, sres, t, S, B, inl)
    if best is None:
        return median_fallback()
    cnt, _, t, S, B, inl = best
    rep["best_iter"] = t
    xi, yi = x[inl], y[inl]
    # Refit: OLS of y on x over the winner's inliers (centred formula); all-equal x -> keep sample.
    if xi.size >= 1 and not np.all(xi == xi[0]):
        mx, my = xi.mean(), yi.mean()
        dx = xi - mx
        S = float(np.sum(dx * (yi - my)) / np.sum(dx * dx))
        B = float(my - S * mx)
    if not S > 0:
        return median_fallback()
    return finish(S, B, "none")


def align(d_mono, S, B):
    """docs/model.md §11.3 step 2: S*D_mono + B in f64 on every pixel, stored as f32."""
    with np.errstate(invalid="ignore", over="ignore"):
        return (S * np.asarray(d_mono, dtype=np.float64) + B).astype(np.float32)


def unproject(z32: np.ndarray, f: float) -> np.ndarray:
    """docs/model.md §11.3 step 3: X=(u-cx)*Z/f, Y=(v-cy)*Z/f, Z; cx=W0/2, cy=H0/2; f64 maths, f32 result [H,W,3]."""
    H, W = z32.shape
    z = z32.astype(np.float64)
    u = np.arange(W, dtype=np.float64)[None, :]
    v = np.arange(H, dtype=np.float64)[:, None]
    with np.errstate(invalid="ignore", over="ignore"):
        X = (u - W / 2.0) * z / f
        Y = (v - H / 2.0) * z / f
    return np.stack([X, Y, z], axis=-1).astype(np.float32)


def normalise(p_mono: np.ndarray, p_smpl: np.ndarray, mask: np.ndarray):
    """docs/model.md §11.3 step 4 (f32): per-channel min/max of the mono map; the same affine map on the SMPL map;
    SMPL zeroed outside the mask. CHOICE: min/max over the finite values only (non-finite pixels
    propagate as they are)."""
    pm = p_mono.astype(np.float32)
    ps = p_smpl.astype(np.float32)
    out_m = np.empty_like(pm)
    out_s = np.empty_like(ps)
    for c in range(3):
        ch = pm[..., c]
        fin = ch[np.isfinite(ch)]
        mn = np.float32(fin.min()) if fin.size else np.float32(0)
        mx = np.float32(fin.max()) if fin.size else np.float32(1)
        den = np.float32(mx - mn)
        if not den >= 1e-12:
            den = np.float32(1)
        with np.errstate(invalid="ignore", over="ignore"):
            out_m[..., c] = (ch - mn) / den
            out_s[..., c] = (ps[..., c] - mn) / den
    out_s[~mask] = 0
    return out_m, out_s


def hybrid_prior(d_mono, d_smpl, focal, iters=1000, tau=1e-3, seed=0):
    """Steps 1-4 at the original resolution. Returns (report, aligned f32, pts_mono f32, pts_smpl f32)."""
    d_mono = np.asarray(d_mono, dtype=np.float32)
    d_smpl = np.asarray(d_smpl, dtype=np.float32)
    rep = ransac_fit(d_mono, d_smpl, iters, tau, seed)
    aligned = align(d_mono, rep["S"], rep["B"])
    with np.errstate(invalid="ignore"):
        mask = d_smpl > 0
    pm, ps = normalise(unproject(aligned, focal), unproject(d_smpl, focal), mask)
    return rep, aligned, pm, ps


def resize_to_network(p: np.ndarray, size: int):
    """docs/model.md §11.4 / docs/model.md §10.1 step 4 for the long-side path (size != 224):
    new = (round(W*size/S), round(H*size/S)), S = max(W,H); cv2 INTER_LANCZOS4 if S > size else
    INTER_CUBIC; then the centre crop of docs/model.md §2.1 step 3 (integer-rounded box)."""
    import cv2

    H, W = p.shape[:2]
    S = max(W, H)
    nw, nh = int(round(W * size / S)), int(round(H * size / S))
    interp = cv2.INTER_LANCZOS4 if S > size else cv2.INTER_CUBIC
    r = cv2.resize(p.astype(np.float32), (nw, nh), interpolation=interp)
    cx, cy = nw // 2, nh // 2
    halfw = ((2 * cx) // 16) * 16 / 2
    halfh = ((2 * cy) // 16) * 16 / 2
    if nw == nh:
        halfh = 3 * halfw / 4
    x0, y0, x1, y1 = (int(round(cx - halfw)), int(round(cy - halfh)),
                      int(round(cx + halfw)), int(round(cy + halfh)))
    return r[y0:y1, x0:x1]
