#!/usr/bin/env python3
"""Golden cases for src/cv_resize.rs, straight from cv2.resize on float32 maps.

Inputs are generated from integer formulas whose float32 values are exact in both Python and Rust
(see `make_input`; tests/cv_resize.rs has the same code). For each case we store the output of the
default cv2.resize (IPP on, as Align3R runs it) and of cv2.resize with IPP off (OpenCV's own code).
Outputs up to 1 MB go in `<id>.safetensors` (tensors `cv2` and, when it differs, `native`); larger ones
as SHA-256 of the little-endian bytes plus a strided sample in cases.json.

Regenerate: python3 tools/reference/make_cv_resize_cases.py  (writes tests/fixtures/cv_resize/)
"""
import hashlib
import json
import os
import sys

import cv2
import numpy as np
from safetensors.numpy import save_file

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "cv_resize")
INTERP = {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC, "lanczos4": cv2.INTER_LANCZOS4}
MAX_STORED = 1 << 17
N_SAMPLE = 256


def hash_u32(y, x, c):
    m = 0xFFFFFFFF
    h = (y * 73856093) ^ (x * 19349663) ^ (c * 83492791) ^ 0x9E3779B9
    h &= m
    h ^= h >> 16
    h = (h * 0x7FEB352D) & m
    h ^= h >> 15
    h = (h * 0x846CA68B) & m
    h ^= h >> 16
    return h


def make_input(pattern, h, w, c):
    """float32 [h, w, c]; every step is one exactly-specified f32 operation."""
    y, x, ch = np.meshgrid(np.arange(h, dtype=np.uint64), np.arange(w, dtype=np.uint64),
                           np.arange(c, dtype=np.uint64), indexing="ij")
    hv = hash_u32(y, x, ch)
    noise = ((hv >> np.uint64(8)).astype(np.int64) - (1 << 23)).astype(np.float32)  # exact, |n| < 2^23
    ramp = (x + 2 * y + 3 * ch).astype(np.float32)  # exact integers
    f = np.float32
    if pattern == "noise":  # [-8, 8)
        v = noise * f(2.0**-20)
    elif pattern == "depth":  # smooth positive depth with a little noise
        v = (ramp * f(2.0**-9) + noise * f(2.0**-30)) + f(2.0)
    elif pattern == "unit":  # a normalised point map: smooth, in (0, 1)
        v = (ramp * f(2.0**-8) + noise * f(2.0**-36)) + f(2.0**-6)
    elif pattern == "big":  # large magnitudes of both signs
        v = (noise * f(2.0**-3) + ramp * f(16.0)) - f(2.0**19)
    elif pattern == "nonfinite":  # depth with NaN / +inf / -inf pixels
        v = (ramp * f(2.0**-9) + noise * f(2.0**-30)) + f(2.0)
        k = (y * 7 + x * 3 + ch) % 97
        v = np.where(k == 0, f(np.nan), v)
        v = np.where(k == 50, f(np.inf), v)
        v = np.where(k == 77, f(-np.inf), v)
    else:
        raise ValueError(pattern)
    return np.ascontiguousarray(v.astype(np.float32))


def cases():
    out = []

    def add(h, w, dh, dw, interp, pattern="depth", chans=(1, 3)):
        for c in chans:
            out.append(dict(id=f"{pattern}_{w}x{h}x{c}_to_{dw}x{dh}_{interp}", h=h, w=w, c=c, dh=dh, dw=dw,
                            interp=interp, pattern=pattern))

    # Full frames <-> network sizes.
    add(1080, 1920, 288, 512, "lanczos4")
    add(1080, 1920, 288, 512, "linear")
    add(294, 518, 1080, 1920, "cubic", chans=(1,))
    add(294, 518, 1080, 1920, "linear", chans=(1,))
    add(1080, 1920, 294, 518, "lanczos4", "noise", chans=(1,))
    add(294, 518, 288, 512, "lanczos4")
    add(291, 512, 294, 518, "cubic")
    add(480, 640, 384, 512, "lanczos4")
    add(480, 640, 384, 512, "linear")
    add(720, 1280, 288, 512, "lanczos4")
    # The prior fixtures' sizes (48x36 -> 64x48 enlarges, 96x72 -> 64x48 shrinks).
    add(36, 48, 48, 64, "cubic")
    # The refinement crops (3-channel normalised point maps enlarged to 64x48 with INTER_CUBIC).
    add(45, 57, 48, 64, "cubic", "unit", chans=(1, 3, 4))
    add(54, 45, 48, 64, "cubic", "unit", chans=(1, 3, 4))
    add(72, 96, 48, 64, "lanczos4")
    add(36, 48, 48, 64, "linear")
    add(72, 96, 48, 64, "linear")
    # Exact 2x shrink with INTER_LINEAR (the INTER_AREA switch), channels 1-4.
    add(100, 200, 50, 100, "linear", "noise", chans=(1, 2, 3, 4))
    add(7, 10, 3, 5, "linear", "noise", chans=(1, 3))  # odd height: not an exact 2x
    add(6, 10, 3, 5, "linear", "noise", chans=(1, 3, 4))
    # Odd sizes, every interpolation, 1-4 channels.
    for interp in ("linear", "cubic", "lanczos4"):
        add(197, 333, 37, 64, interp, "noise", chans=(1, 2, 3, 4))
        add(37, 64, 197, 333, interp, "noise", chans=(1, 3))
        add(13, 11, 17, 19, interp, "noise", chans=(1, 2, 3, 4))
        # Strips and tiny sources (IPP refuses them; OpenCV's own code runs).
        add(1, 57, 1, 91, interp, "noise")
        add(57, 1, 91, 1, interp, "noise")
        add(1, 91, 3, 57, interp, "noise")
        add(2, 50, 5, 70, interp, "noise")
        add(3, 50, 5, 70, interp, "noise")
        add(4, 50, 5, 70, interp, "noise")
        add(1, 1, 3, 4, interp, "noise")
        add(37, 23, 1, 1, interp, "noise")
        # Extreme aspect ratios.
        add(4, 1500, 9, 256, interp, "noise", chans=(1,))
        add(1500, 5, 256, 9, interp, "noise", chans=(1,))
        # Large magnitudes, negative values; non-finite pixels.
        add(61, 83, 40, 50, interp, "big")
        add(40, 50, 61, 83, interp, "big")
        add(40, 50, 61, 83, interp, "nonfinite")
        add(61, 83, 40, 50, interp, "nonfinite")
    return out


def sample(a):
    flat = a.reshape(-1)
    idx = np.linspace(0, flat.size - 1, N_SAMPLE).astype(np.int64)
    return [[int(i), int(flat[i].view(np.uint32))] for i in idx]


def main():
    os.makedirs(OUT, exist_ok=True)
    for f in os.listdir(OUT):
        if f.endswith(".safetensors"):
            os.remove(os.path.join(OUT, f))
    meta = []
    for cs in cases():
        a = make_input(cs["pattern"], cs["h"], cs["w"], cs["c"])
        it = INTERP[cs["interp"]]
        cv2.ipp.setUseIPP(True)
        r = cv2.resize(a, (cs["dw"], cs["dh"]), interpolation=it).reshape(cs["dh"], cs["dw"], cs["c"])
        cv2.ipp.setUseIPP(False)
        n = cv2.resize(a, (cs["dw"], cs["dh"]), interpolation=it).reshape(cs["dh"], cs["dw"], cs["c"])
        cv2.ipp.setUseIPP(True)
        r = np.ascontiguousarray(r, dtype="<f4")
        n = np.ascontiguousarray(n, dtype="<f4")
        same = r.tobytes() == n.tobytes()
        entry = dict(cs, native_equals_cv2=same)
        if r.nbytes <= MAX_STORED:
            tensors = {"cv2": r} if same else {"cv2": r, "native": n}
            save_file(tensors, os.path.join(OUT, cs["id"] + ".safetensors"))
            entry["file"] = cs["id"] + ".safetensors"
        else:
            entry["sha256"] = hashlib.sha256(r.tobytes()).hexdigest()
            entry["sample"] = sample(r)
            if not same:
                entry["native_sha256"] = hashlib.sha256(n.tobytes()).hexdigest()
                entry["native_sample"] = sample(n)
        meta.append(entry)
    info = dict(opencv=cv2.__version__, numpy=np.__version__, python=sys.version.split()[0],
                ipp=cv2.ipp.getIppVersion() if hasattr(cv2.ipp, "getIppVersion") else None, cases=meta)
    with open(os.path.join(OUT, "cases.json"), "w") as f:
        json.dump(info, f, indent=1)
    print(f"{len(meta)} cases -> {os.path.normpath(OUT)}")


if __name__ == "__main__":
    main()
