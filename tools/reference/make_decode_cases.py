#!/usr/bin/env python3
"""Golden decode fixtures: what DUSt3R's `load_images` gets from Pillow for each file.

Writes tests/fixtures/decode/: the input files (JPEGs from Pillow and ffmpeg, PNGs in every
colour type and bit depth, EXIF orientations, refused inputs) and, for every decodable file,
Pillow's `exif_transpose(Image.open(p)).convert('RGB')` as a lossless `<name>.rgb.png` (small
images) or as the SHA-256 of the RGB8 bytes in cases.json (large ones). tests/decode.rs checks
the engine against these. Content is seeded, so reruns give the same inputs for the same
Pillow/ffmpeg versions.

Usage: python3 tools/reference/make_decode_cases.py [out_dir]
Needs Pillow, numpy, ffmpeg and cjpeg (Debian: apt-get install ffmpeg libjpeg-turbo-progs).
"""

import hashlib
import io
import json
import os
import struct
import subprocess
import sys
import tempfile
import zlib

import numpy as np
import PIL
from PIL import Image, ImageOps, features

OUT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(__file__), "..", "..", "tests", "fixtures", "decode")
RNG = np.random.default_rng(20240612)
# Above this many pixels the reference is a hash, not a PNG, to keep the folder small.
HASH_ABOVE = 1 << 18

cases = []


def content(w, h, noise=24.0, smooth=False):
    """Gradients + sharp edges + noise (IDCT and chroma upsampling both get exercised)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    u, v = x / max(w - 1, 1), y / max(h - 1, 1)
    r = 255 * u
    g = 255 * v
    b = 127.5 + 127.5 * np.sin(6.28 * (u * 1.7 + v * 0.9))
    img = np.stack([r, g, b], -1)
    if not smooth:
        # Checker blocks and a diagonal edge with saturated colours.
        cb = ((x // 7 + y // 5) % 2 == 0) & (u > 0.55)
        img[cb] = [250, 20, 40]
        img[(x - y * w / max(h, 1)) > w * 0.6] = [10, 30, 240]
        img += RNG.normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def rgb_of(path):
    with Image.open(path) as im:
        return np.asarray(ImageOps.exif_transpose(im).convert("RGB"))


def record(name, note=""):
    """Decode `name` with Pillow exactly as load_images does and store the reference."""
    rgb = rgb_of(os.path.join(OUT, name))
    h, w, _ = rgb.shape
    case = {"file": name, "width": w, "height": h, "note": note,
            "sha256": hashlib.sha256(np.ascontiguousarray(rgb).tobytes()).hexdigest()}
    if w * h <= HASH_ABOVE:
        ref = name + ".rgb.png"
        Image.fromarray(rgb, "RGB").save(os.path.join(OUT, ref))
        case["reference"] = ref
    cases.append(case)


def refused(name, reason, note=""):
    """A file the engine must refuse; `reason` is a substring its error message must contain."""
    try:
        rgb = rgb_of(os.path.join(OUT, name))
        pillow = f"decodes to {rgb.shape[1]}×{rgb.shape[0]}"
    except Exception as e:  # noqa: BLE001 - any Pillow failure is what we record
        pillow = f"raises {type(e).__name__}: {e}"
    cases.append({"file": name, "error": reason, "note": note, "pillow": pillow})


def save_jpeg(name, arr, note="", mode=None, **kw):
    im = Image.fromarray(arr) if mode is None else Image.fromarray(arr).convert(mode)
    im.save(os.path.join(OUT, name), "JPEG", **kw)
    record(name, note)


def exif_bytes(orientation, big_endian=False):
    if not big_endian:
        ex = Image.Exif()
        ex[0x0112] = orientation
        return ex.tobytes()
    # Pillow writes little-endian EXIF only; this is a minimal big-endian IFD0 with one SHORT.
    ifd = struct.pack(">2sHI", b"MM", 42, 8) + struct.pack(">H", 1)
    ifd += struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    return b"Exif\0\0" + ifd


# ---------------------------------------------------------------- PNG writer (any colour type)
def chunk(tag, data):
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def pack_rows(a, bits):
    """a: [h, w*channels] integer samples → packed scanlines without filter bytes."""
    h = a.shape[0]
    if bits == 16:
        return [a[y].astype(">u2").tobytes() for y in range(h)]
    if bits == 8:
        return [a[y].astype(np.uint8).tobytes() for y in range(h)]
    per = 8 // bits
    rows = []
    for y in range(h):
        s = a[y].astype(np.uint8)
        pad = (-len(s)) % per
        s = np.concatenate([s, np.zeros(pad, np.uint8)]).reshape(-1, per)
        shifts = np.array([8 - bits * (i + 1) for i in range(per)], np.uint8)
        rows.append(np.bitwise_or.reduce(s << shifts, axis=1).astype(np.uint8).tobytes())
    return rows


ADAM7 = [(0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2)]


def write_png(name, a, bits, ctype, plte=None, trns=None, interlace=False, exif=None,
              exif_after_idat=False):
    """a: [h, w, channels] samples at `bits` depth."""
    h, w, c = a.shape
    raw = b""
    passes = ADAM7 if interlace else [(0, 0, 1, 1)]
    for x0, y0, dx, dy in passes:
        sub = a[y0::dy, x0::dx]
        if sub.size == 0:
            continue
        for row in pack_rows(sub.reshape(sub.shape[0], -1), bits):
            raw += b"\0" + row
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, ctype, 0, 0, int(interlace)))
    if plte is not None:
        png += chunk(b"PLTE", bytes(np.asarray(plte, np.uint8).ravel()))
    if trns is not None:
        png += chunk(b"tRNS", trns)
    if exif is not None and not exif_after_idat:
        png += chunk(b"eXIf", exif)
    png += chunk(b"IDAT", zlib.compress(raw, 9))
    if exif is not None and exif_after_idat:
        png += chunk(b"eXIf", exif)
    png += chunk(b"IEND", b"")
    with open(os.path.join(OUT, name), "wb") as f:
        f.write(png)


def main():
    os.makedirs(OUT, exist_ok=True)
    for f in os.listdir(OUT):
        if f != "README.md":
            os.remove(os.path.join(OUT, f))

    # ------------------------------------------------------------------ JPEG from Pillow
    a = content(333, 197)
    save_jpeg("pil_420_333x197.jpg", a, "Pillow 4:2:0 q90, odd size", quality=90, subsampling=2)
    save_jpeg("pil_422_333x197.jpg", a, "Pillow 4:2:2 q90", quality=90, subsampling=1)
    save_jpeg("pil_444_333x197.jpg", a, "Pillow 4:4:4 q95", quality=95, subsampling=0)
    save_jpeg("pil_progressive_333x197.jpg", a, "Pillow progressive 4:2:0", quality=85, progressive=True)
    save_jpeg("pil_progressive_444.jpg", a, "Pillow progressive 4:4:4", quality=85, progressive=True, subsampling=0)
    save_jpeg("pil_optimize_q50.jpg", a, "optimised Huffman, q50", quality=50, optimize=True)
    save_jpeg("pil_restart.jpg", a, "restart interval every 3 MCUs", quality=90, restart_marker_blocks=3)
    save_jpeg("pil_restart_rows.jpg", a, "restart interval every MCU row", quality=90, restart_marker_rows=1)
    save_jpeg("pil_grey_333x197.jpg", a, "greyscale (mode L)", mode="L", quality=90)
    save_jpeg("pil_rgb_adobe.jpg", a, "3-component RGB, Adobe transform 0 (keep_rgb)", quality=90, keep_rgb=True)
    save_jpeg("pil_strip_1x64.jpg", content(1, 64), "1×64 strip", quality=90)
    save_jpeg("pil_strip_97x1.jpg", content(97, 1), "97×1 strip", quality=90)
    save_jpeg("pil_tiny_17x9.jpg", content(17, 9), "17×9, partial MCUs", quality=75)
    save_jpeg("pil_1920x1080.jpg", content(1920, 1080, noise=10), "1080p frame", quality=90)
    save_jpeg("pil_1280x720.jpg", content(1280, 720, noise=10), "720p frame", quality=90)
    save_jpeg("pil_cmyk.jpg", a, "CMYK (Adobe inverted), Pillow mode CMYK", mode="CMYK", quality=90)

    # EXIF orientations 1-8 on a non-square image, so transposes change the shape.
    e = content(48, 32)
    for o in range(1, 9):
        save_jpeg(f"exif_le_{o}.jpg", e, f"EXIF orientation {o}, little-endian", quality=92, exif=exif_bytes(o))
    for o in (3, 6, 8):
        save_jpeg(f"exif_be_{o}.jpg", e, f"EXIF orientation {o}, big-endian", quality=92, exif=exif_bytes(o, True))
    save_jpeg("exif_9.jpg", e, "orientation 9: not a valid value, no transform", quality=92, exif=exif_bytes(9))
    save_jpeg("exif_damaged.jpg", e, "damaged EXIF (IFD cut short): no transform", quality=92,
              exif=b"Exif\0\0MM\0*\0\0\0\x08\0\x05\0\x01")
    save_jpeg("exif_garbage.jpg", e, "EXIF that is not TIFF: no transform", quality=92, exif=b"Exif\0\0garbage!!")
    save_jpeg("xmp_orientation_6.jpg", e, "no EXIF, XMP tiff:Orientation=\"6\" (Pillow reads it)", quality=92,
              xmp=b'<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF><rdf:Description tiff:Orientation="6"/></rdf:RDF></x:xmpmeta>')
    save_jpeg("exif_over_xmp.jpg", e, "EXIF 3 wins over XMP 6", quality=92, exif=exif_bytes(3),
              xmp=b'<rdf:Description><tiff:Orientation>6</tiff:Orientation></rdf:Description>')

    # A phone-camera-sized frame stored landscape with orientation 6 (portrait after transpose).
    big = content(4032, 3024, smooth=True)
    save_jpeg("phone_4032x3024_exif6.jpg", big, "4032×3024, EXIF 6 → 3024×4032", quality=85, exif=exif_bytes(6))
    with Image.open(os.path.join(OUT, "phone_4032x3024_exif6.jpg")) as im:
        crop = np.asarray(ImageOps.exif_transpose(im).convert("RGB"))[2000:2064, 1500:1564]
    Image.fromarray(crop).save(os.path.join(OUT, "phone_4032x3024_exif6.crop_1500_2000.rgb.png"))

    # ------------------------------------------------------------------ JPEG from ffmpeg
    src = os.path.join(tempfile.mkdtemp(), "src.png")
    Image.fromarray(content(320, 240)).save(src)
    for pf in ("yuvj420p", "yuvj422p", "yuvj444p"):
        name = f"ffmpeg_{pf}.jpg"
        subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", src, "-pix_fmt", pf, "-q:v", "3",
                        os.path.join(OUT, name)], check=True)
        record(name, f"ffmpeg mjpeg {pf} from a PNG")
    name = "ffmpeg_testsrc2_420.jpg"
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=352x288:rate=1",
                    "-frames:v", "1", "-pix_fmt", "yuvj420p", "-q:v", "2", os.path.join(OUT, name)], check=True)
    record(name, "ffmpeg testsrc2 4:2:0")

    # ------------------------------------------------------------------ refused JPEGs
    whole = open(os.path.join(OUT, "pil_420_333x197.jpg"), "rb").read()
    open(os.path.join(OUT, "truncated.jpg"), "wb").write(whole[: len(whole) // 2])
    refused("truncated.jpg", "truncated", "first half of pil_420_333x197.jpg; Pillow: image file is truncated")
    prog = open(os.path.join(OUT, "pil_progressive_333x197.jpg"), "rb").read()
    open(os.path.join(OUT, "truncated_progressive.jpg"), "wb").write(prog[: len(prog) * 2 // 3])
    refused("truncated_progressive.jpg", "truncated", "two thirds of a progressive JPEG")
    # Damaged Huffman table: libjpeg (and so Pillow) stops with an error.
    dht = whole.index(b"\xff\xc4")
    bad = bytearray(whole)
    bad[dht + 4 + 1: dht + 4 + 17] = b"\xff" * 16
    open(os.path.join(OUT, "corrupt_huffman.jpg"), "wb").write(bytes(bad))
    refused("corrupt_huffman.jpg", "JPEG", "DHT code counts overwritten with 0xFF")
    # Entropy data overwritten: Pillow decodes it (libjpeg only warns); the engine refuses.
    sos = whole.index(b"\xff\xda")
    bad = bytearray(whole)
    bad[sos + 400: sos + 420] = b"\xff\xd3" * 10
    open(os.path.join(OUT, "corrupt_entropy.jpg"), "wb").write(bytes(bad))
    refused("corrupt_entropy.jpg", "JPEG", "bogus restart markers in the scan; Pillow decodes it with a libjpeg warning")
    # SOF0 declaring 60000×60000 (3.6 Gpx) on an otherwise valid file.
    sof = whole.index(b"\xff\xc0")
    bad = bytearray(whole)
    bad[sof + 5: sof + 9] = struct.pack(">HH", 60000, 60000)
    open(os.path.join(OUT, "huge_header.jpg"), "wb").write(bytes(bad))
    refused("huge_header.jpg", "60000×60000", "SOF says 60000×60000; refused before allocating")

    # ------------------------------------------------------------------ PNG modes
    p = content(41, 23)
    Image.fromarray(p).save(os.path.join(OUT, "png_rgb8.png"))
    record("png_rgb8.png", "8-bit RGB (Pillow writer)")
    alpha = RNG.integers(0, 256, (23, 41, 1), dtype=np.uint8)
    write_png("png_rgba8.png", np.concatenate([p, alpha], -1), 8, 6)
    record("png_rgba8.png", "8-bit RGBA: alpha dropped, not composited")
    g = p[..., 1:2]
    write_png("png_grey8.png", g, 8, 0)
    record("png_grey8.png", "8-bit grey: replicated")
    write_png("png_grey8_trns.png", g, 8, 0, trns=struct.pack(">H", int(g[0, 0, 0])))
    record("png_grey8_trns.png", "8-bit grey with tRNS: transparency ignored")
    write_png("png_greyalpha8.png", np.concatenate([g, alpha], -1), 8, 4)
    record("png_greyalpha8.png", "8-bit grey+alpha: alpha dropped")
    write_png("png_rgb8_trns.png", p, 8, 2, trns=struct.pack(">HHH", *map(int, p[0, 0])))
    record("png_rgb8_trns.png", "8-bit RGB with tRNS: ignored")
    write_png("png_rgb8_interlaced.png", p, 8, 2, interlace=True)
    record("png_rgb8_interlaced.png", "Adam7 interlaced RGB")
    for bits in (1, 2, 4):
        levels = (1 << bits) - 1
        gl = (p[..., 0:1].astype(np.int32) * levels // 255).astype(np.uint8)
        write_png(f"png_grey{bits}.png", gl, bits, 0)
        record(f"png_grey{bits}.png", f"{bits}-bit grey: Pillow scales to 0..255")
        n = 1 << bits
        pal = RNG.integers(0, 256, (n, 3), dtype=np.uint8)
        idx = RNG.integers(0, n, (23, 41, 1), dtype=np.uint8)
        write_png(f"png_palette{bits}.png", idx, bits, 3, plte=pal)
        record(f"png_palette{bits}.png", f"{bits}-bit palette")
    pal = RNG.integers(0, 256, (256, 3), dtype=np.uint8)
    idx = RNG.integers(0, 256, (23, 41, 1), dtype=np.uint8)
    write_png("png_palette8.png", idx, 8, 3, plte=pal)
    record("png_palette8.png", "8-bit palette")
    write_png("png_palette8_trns.png", idx, 8, 3, plte=pal, trns=bytes(RNG.integers(0, 256, 100, dtype=np.uint8)))
    record("png_palette8_trns.png", "8-bit palette with tRNS: alpha ignored")
    w16 = RNG.integers(0, 65536, (23, 41, 4), dtype=np.uint16)
    w16[0, :8, 0] = [0, 1, 255, 256, 257, 1000, 65280, 65535]
    write_png("png_rgb16.png", w16[..., :3], 16, 2)
    record("png_rgb16.png", "16-bit RGB: Pillow keeps the high byte")
    write_png("png_rgba16.png", w16, 16, 6)
    record("png_rgba16.png", "16-bit RGBA: high byte, alpha dropped")
    write_png("png_grey16.png", w16[..., :1], 16, 0)
    record("png_grey16.png", "16-bit grey: Pillow I;16 → RGB clips each value to 255")
    small = RNG.integers(0, 300, (23, 41, 1), dtype=np.uint16)
    write_png("png_grey16_small.png", small, 16, 0)
    record("png_grey16_small.png", "16-bit grey with values 0..299 (the clip matters here)")
    write_png("png_greyalpha16.png", w16[..., :2], 16, 4)
    record("png_greyalpha16.png", "16-bit grey+alpha: Pillow LA keeps the high byte")
    pe = content(48, 32)
    for o in (6, 3):
        write_png(f"png_exif_{o}.png", pe, 8, 2, exif=exif_bytes(o)[6:])
        record(f"png_exif_{o}.png", f"eXIf orientation {o} before IDAT")
    write_png("png_exif_be_8.png", pe, 8, 2, exif=exif_bytes(8, True)[6:])
    record("png_exif_be_8.png", "eXIf big-endian orientation 8")
    # A 69-byte PNG declaring 100000×100000: refused from the header, before any allocation.
    write_png("huge_header.png", np.zeros((1, 1, 3), np.uint8), 8, 2)
    data = bytearray(open(os.path.join(OUT, "huge_header.png"), "rb").read())
    data[16:24] = struct.pack(">II", 100000, 100000)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    open(os.path.join(OUT, "huge_header.png"), "wb").write(bytes(data))
    refused("huge_header.png", "100000×100000", f"{len(data)}-byte PNG whose IHDR says 100000×100000")
    png = open(os.path.join(OUT, "png_rgb8.png"), "rb").read()
    open(os.path.join(OUT, "truncated.png"), "wb").write(png[: len(png) // 2])
    refused("truncated.png", "PNG", "first half of png_rgb8.png")

    # ------------------------------------------------------------------ added later (kept last,
    # so that the cases above keep their seeded content)
    small16 = RNG.integers(0, 300, (23, 41, 1), dtype=np.uint16)
    w16b = RNG.integers(0, 65536, (23, 41, 4), dtype=np.uint16)
    write_png("png_grey16_trns.png", small16, 16, 0, trns=struct.pack(">H", int(small16[0, 0, 0])))
    record("png_grey16_trns.png", "16-bit grey with tRNS: still I;16, clipped")
    write_png("png_rgb16_trns.png", w16b[..., :3], 16, 2, trns=struct.pack(">HHH", *map(int, w16b[0, 0, :3])))
    record("png_rgb16_trns.png", "16-bit RGB with tRNS: high byte")
    short = RNG.integers(0, 256, (5, 3), dtype=np.uint8)
    write_png("png_palette4_short.png", RNG.integers(0, 5, (23, 41, 1), dtype=np.uint8), 4, 3, plte=short)
    record("png_palette4_short.png", "4-bit palette with a 5-entry PLTE (indices in range)")
    # ------------------------------------------------------------------ JPEG from cjpeg
    # Samplings and codings Pillow cannot write but decodes (through libjpeg-turbo) all the same.
    ppm = os.path.join(os.path.dirname(src), "src.ppm")
    Image.fromarray(content(203, 117)).save(ppm)
    for name, args, note in [
        ("cjpeg_440.jpg", ["-sample", "1x2"], "4:4:0 (chroma halved vertically)"),
        ("cjpeg_411.jpg", ["-sample", "4x1"], "4:1:1"),
        ("cjpeg_arithmetic.jpg", ["-arithmetic"], "arithmetic coding, 4:2:0"),
        ("cjpeg_restart_progressive.jpg", ["-progressive", "-restart", "1"], "progressive with a restart every MCU row"),
    ]:
        subprocess.run(["cjpeg", "-quality", "90", *args, "-outfile", os.path.join(OUT, name), ppm], check=True)
        record(name, "cjpeg " + note)

    write_png("png_exif_after_idat_6.png", content(48, 32), 8, 2, exif=exif_bytes(6)[6:], exif_after_idat=True)
    record("png_exif_after_idat_6.png", "eXIf orientation 6 after IDAT (Pillow reads it on load)")

    ff = subprocess.run(["ffmpeg", "-version"], capture_output=True, text=True).stdout.split("\n")[0]
    meta = {
        "pillow": PIL.__version__,
        "libjpeg_turbo": features.version("libjpeg_turbo"),
        "zlib": features.version("zlib"),
        "numpy": np.__version__,
        "ffmpeg": ff,
        "cjpeg": subprocess.run(["cjpeg", "-version"], capture_output=True, text=True).stderr.strip(),
        "rule": "PIL.ImageOps.exif_transpose(PIL.Image.open(path)).convert('RGB')",
    }
    with open(os.path.join(OUT, "cases.json"), "w") as f:
        json.dump({"meta": meta, "cases": cases}, f, indent=1)
        f.write("\n")
    print(json.dumps(meta, indent=1))
    total = sum(os.path.getsize(os.path.join(OUT, f)) for f in os.listdir(OUT))
    print(f"{len(cases)} cases, {total / 1e6:.2f} MB in {OUT}")


if __name__ == "__main__":
    main()
