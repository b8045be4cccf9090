"""Golden cases for the Pillow-exact resampler (src/pil_resize.rs) and DUSt3R's image preprocessing.

Pillow itself is the reference: each case builds a synthetic RGB8 image (the same integer formula as
`synth_rgb` in tests/pil_resize.rs, so no input file is committed), runs it through Pillow and stores the
result as a PNG (lossless) in tests/fixtures/pil_resize/, with cases.json listing what was run.

Kinds of case:
- resize:       Image.resize((dw, dh), filter) of the whole image
- load_images:  DUSt3R's load_images rule (dust3r/utils/image.py: _resize_pil_image, then the centre
                crop; docs/model.md §2.1) for size 512 / 224 / other, written out as its own code below
- crop_resize:  Image.crop(box).resize((dw, dh), LANCZOS if the long side shrinks else BICUBIC), the
                refinement crop input (docs/model.md §13)

Run:  python3 tools/reference/make_resize_cases.py [--out tests/fixtures/pil_resize]
Needs: Pillow, numpy.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np
import PIL
from PIL import Image

M32 = 0xFFFFFFFF


def synth_rgb(w: int, h: int, seed: int) -> np.ndarray:
    """[h, w, 3] uint8: regions of smooth ramps, hash noise, hard black/white edges and flat grey with
    faint noise, so every filter lobe, the clipping and the rounding are exercised."""
    y, x, c = np.meshgrid(np.arange(h, dtype=np.uint64), np.arange(w, dtype=np.uint64),
                          np.arange(3, dtype=np.uint64), indexing="ij")
    hsh = ((x * 0x9E3779B1) ^ (y * 0x85EBCA77) ^ (c * 0xC2B2AE3D) ^ np.uint64(seed * 0x27D4EB2F)) & M32
    hsh ^= hsh >> np.uint64(15)
    hsh = (hsh * 0x2C1B3C6D) & M32
    hsh ^= hsh >> np.uint64(12)
    hsh = (hsh * 0x297A2D39) & M32
    hsh ^= hsh >> np.uint64(15)
    region = ((x // 37) + (y // 23)) % 6
    wm, hm = max(w - 1, 1), max(h - 1, 1)
    smooth = np.where(c == 0, x * 255 // wm, np.where(c == 1, y * 255 // hm, (x + y) * 255 // (wm + hm)))
    noise = hsh >> np.uint64(24)
    edges = ((x // 3 + y // 2 + c) % 2) * 255
    flat = 100 + (hsh >> np.uint64(28)) + c * 40
    out = np.select([region == 1, region == 2, region == 3], [noise, edges, flat], smooth)
    return out.astype(np.uint8)


FILTERS = {"lanczos": Image.LANCZOS, "bicubic": Image.BICUBIC}


def load_images_rule(img: Image.Image, size: int) -> Image.Image:
    """dust3r/utils/image.py load_images for one image after exif_transpose/convert (square_ok=False)."""
    W1, H1 = img.size
    if size == 224:
        long_edge = round(size * max(W1 / H1, H1 / W1))
    else:
        long_edge = size
    S = max(img.size)
    interp = Image.LANCZOS if S > long_edge else Image.BICUBIC
    new_size = tuple(int(round(v * long_edge / S)) for v in img.size)
    img = img.resize(new_size, interp)
    W, H = img.size
    cx, cy = W // 2, H // 2
    if size == 224:
        half = min(cx, cy)
        img = img.crop((cx - half, cy - half, cx + half, cy + half))
    else:
        halfw, halfh = ((2 * cx) // 16) * 8, ((2 * cy) // 16) * 8
        if W == H:
            halfh = 3 * halfw / 4
        img = img.crop((cx - halfw, cy - halfh, cx + halfw, cy + halfh))
    return img


# (name, (w, h), seed, dst (w, h), filter)
RESIZE = [
    ("r_1920x1080_to_512x288_lanczos", (1920, 1080), 1, (512, 288), "lanczos"),
    ("r_1280x720_to_512x288_lanczos", (1280, 720), 2, (512, 288), "lanczos"),
    ("r_640x480_to_512x384_lanczos", (640, 480), 3, (512, 384), "lanczos"),
    ("r_3024x4032_to_384x512_lanczos", (3024, 4032), 4, (384, 512), "lanczos"),
    ("r_320x240_to_512x384_bicubic", (320, 240), 5, (512, 384), "bicubic"),
    ("r_192x144_to_64x48_lanczos", (192, 144), 6, (64, 48), "lanczos"),
    ("r_48x36_to_64x48_bicubic", (48, 36), 7, (64, 48), "bicubic"),
    ("r_333x197_to_64x38_lanczos", (333, 197), 8, (64, 38), "lanczos"),
    ("r_97x61_to_512x322_bicubic", (97, 61), 9, (512, 322), "bicubic"),
    ("r_1x300_to_1x64_lanczos", (1, 300), 10, (1, 64), "lanczos"),
    ("r_300x1_to_64x1_lanczos", (300, 1), 11, (64, 1), "lanczos"),
    ("r_1x17_to_3x90_bicubic", (1, 17), 12, (3, 90), "bicubic"),
    ("r_2000x20_to_512x5_lanczos", (2000, 20), 13, (512, 5), "lanczos"),
    ("r_7x1000_to_3x512_lanczos", (7, 1000), 14, (3, 512), "lanczos"),
    ("r_640x480_to_640x200_lanczos", (640, 480), 15, (640, 200), "lanczos"),  # vertical pass only
    ("r_640x480_to_300x480_bicubic", (640, 480), 16, (300, 480), "bicubic"),  # horizontal pass only
    ("r_200x150_to_512x384_lanczos", (200, 150), 17, (512, 384), "lanczos"),  # Lanczos enlarging
    ("r_700x500_to_64x48_bicubic", (700, 500), 18, (64, 48), "bicubic"),  # bicubic shrinking
    ("r_64x48_to_64x48_lanczos", (64, 48), 19, (64, 48), "lanczos"),  # unchanged: a copy
]

# (name, (w, h), seed, size)
LOAD_IMAGES = [
    ("l_1920x1080_512", (1920, 1080), 21, 512),
    ("l_1280x720_512", (1280, 720), 22, 512),
    ("l_640x480_512", (640, 480), 23, 512),
    ("l_4032x3024_512", (4032, 3024), 24, 512),
    ("l_1080x1920_512", (1080, 1920), 25, 512),
    ("l_6000x4000_512", (6000, 4000), 26, 512),
    ("l_1024x1024_512", (1024, 1024), 27, 512),
    ("l_320x240_512", (320, 240), 28, 512),
    ("l_640x480_224", (640, 480), 29, 224),
    ("l_1920x1080_224", (1920, 1080), 30, 224),
    ("l_200x150_224", (200, 150), 31, 224),
    ("l_192x144_64", (192, 144), 32, 64),
    ("l_200x150_64", (200, 150), 33, 64),
    ("l_48x36_64", (48, 36), 34, 64),
    ("l_333x197_64", (333, 197), 35, 64),
    ("l_300x2000_512", (300, 2000), 36, 512),  # Pillow 13 runs the vertical pass first here
]

# (name, (w, h), seed, box (x0, y0, x1, y1), dst (w, h))
CROP_RESIZE = [
    ("c_192x144_box_to_64x48", (192, 144), 41, (51, 30, 123, 84), (64, 48)),  # shrink
    ("c_192x144_small_box_to_64x48", (192, 144), 42, (70, 40, 100, 63), (64, 48)),  # enlarge
    ("c_1920x1080_box_to_512x288", (1920, 1080), 43, (800, 300, 1280, 570), (512, 288)),  # 480x270 → enlarge
    ("c_1920x1080_big_box_to_512x288", (1920, 1080), 44, (0, 100, 1300, 831), (512, 288)),  # shrink, anisotropic
]


def random_resize_cases(n=40, seed=2026):
    """Seeded random sizes 1..100 both ways, both filters: odd ratios, strips, and both pass orders."""
    import random
    rnd = random.Random(seed)
    out = []
    for i in range(n):
        w, h, dw, dh = (rnd.randint(1, 100) for _ in range(4))
        f = rnd.choice(["lanczos", "bicubic"])
        out.append((f"rand_{i:02d}_{w}x{h}_to_{dw}x{dh}_{f}", (w, h), 100 + i, (dw, dh), f))
    return out


# Real files from tests/fixtures/decode through the whole load_images path: Pillow's decode,
# exif_transpose, convert('RGB'), resize and crop. (file, size)
FILES = [
    ("phone_4032x3024_exif6.jpg", 512),  # portrait after the EXIF rotation: 384x512
    ("phone_4032x3024_exif6.jpg", 224),
    ("pil_1920x1080.jpg", 512),
    ("pil_1280x720.jpg", 512),
    ("pil_1280x720.jpg", 224),
    ("ffmpeg_yuvj422p.jpg", 512),
    ("pil_progressive_333x197.jpg", 64),
    ("pil_grey_333x197.jpg", 64),
    ("exif_le_5.jpg", 64),
]


def save(img: Image.Image, out: str, name: str):
    img.save(os.path.join(out, name + ".png"), optimize=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "pil_resize"))
    args = ap.parse_args()
    out = os.path.normpath(args.out)
    os.makedirs(out, exist_ok=True)
    cases = []
    for name, (w, h), seed, (dw, dh), f in RESIZE + random_resize_cases():
        img = Image.fromarray(synth_rgb(w, h, seed), "RGB")
        save(img.resize((dw, dh), FILTERS[f]), out, name)
        cases.append(dict(kind="resize", name=name, src=[w, h], seed=seed, dst=[dw, dh], filter=f))
    for name, (w, h), seed, size in LOAD_IMAGES:
        img = load_images_rule(Image.fromarray(synth_rgb(w, h, seed), "RGB"), size)
        save(img, out, name)
        cases.append(dict(kind="load_images", name=name, src=[w, h], seed=seed, size=size, dst=list(img.size)))
    for name, (w, h), seed, box, (dw, dh) in CROP_RESIZE:
        crop = Image.fromarray(synth_rgb(w, h, seed), "RGB").crop(box)
        f = Image.LANCZOS if max(crop.size) > max(dw, dh) else Image.BICUBIC
        save(crop.resize((dw, dh), f), out, name)
        cases.append(dict(kind="crop_resize", name=name, src=[w, h], seed=seed, box=list(box), dst=[dw, dh],
                          filter="lanczos" if f == Image.LANCZOS else "bicubic"))
    from PIL import ImageOps
    decode_dir = os.path.join(out, "..", "decode")
    for fname, size in FILES:
        name = f"f_{os.path.splitext(fname)[0]}_{size}"
        img = load_images_rule(ImageOps.exif_transpose(Image.open(os.path.join(decode_dir, fname))).convert("RGB"), size)
        save(img, out, name)
        cases.append(dict(kind="load_file", name=name, file=fname, size=size, dst=list(img.size)))
    # A checksum of one synthetic input, so the Rust generator is checked on its own.
    probe = synth_rgb(333, 197, 8)
    meta = dict(pillow=PIL.__version__, numpy=np.__version__,
                synth_probe=dict(w=333, h=197, seed=8, sum=int(probe.astype(np.uint64).sum()),
                                 first=[int(v) for v in probe.reshape(-1)[:12]]),
                cases=cases)
    with open(os.path.join(out, "cases.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
    print(f"wrote {len(cases)} cases to {out} (Pillow {PIL.__version__})")


if __name__ == "__main__":
    main()
