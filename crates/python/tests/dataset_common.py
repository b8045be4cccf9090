"""What the dataset tests share: a small synthetic dataset (`huprior3r synth`, 64×48, 4 frames per
video) with one broken video, its reference outputs from plain in-process `huprior3r.reconstruct`
calls, and the comparison of two runs' output folders."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

import huprior3r

from conftest import FIXTURES

MODEL = FIXTURES / "huprior3r_tiny_ffm"
# The demo's reconstruction settings, fewer Adam iterations (as test_reconstruct.py).
OPTIONS = dict(graph="swinstride-3-noncyclic", ransac_tau=0.01, align_iters=20)
CLI_FLAGS = ["--graph", OPTIONS["graph"], "--ransac-tau", str(OPTIONS["ransac_tau"]),
             "--align-iters", str(OPTIONS["align_iters"])]
BROKEN = "broken"
BROKEN_FILE = "000002.npy"


def make_dataset(cli, root: Path, scenes: int, seed: int) -> list:
    """`scenes` synthetic videos plus `broken`, a copy of the first without one mono depth file;
    returns the good videos' names."""
    cli("synth", "-o", root, "--scenes", scenes, "--frames", 4, "--size", "64x48", "--seed", seed)
    (root / "synth.json").unlink()
    names = sorted(p.name for p in root.iterdir())
    shutil.copytree(root / names[0], root / BROKEN)
    (root / BROKEN / "mono" / BROKEN_FILE).unlink()
    return names


def reference(model: huprior3r.Model, root: Path, names, out: Path) -> Path:
    """Each video as one plain `huprior3r.reconstruct` call in this process writes it."""
    for name in names:
        v = root / name
        huprior3r.reconstruct(v / "rgb", out / name, model=model, mono_depth=v / "mono",
                              smpl_depth=v / "smpl", focals=v / "focals.json", **OPTIONS)
    return out


def files_of(folder: Path) -> dict:
    """Every output file but summary.json (its timings differ run to run) → its SHA-256, read
    here with hashlib; the pair cache and the lock are not outputs."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.is_file() and p.name not in ("summary.json", ".lock")}


def assert_same_outputs(got: Path, want: Path) -> None:
    g, w = files_of(got), files_of(want)
    assert sorted(g) == sorted(w), f"{got.name}: files differ: {sorted(set(g) ^ set(w))}"
    differ = [n for n in w if g[n] != w[n]]
    assert not differ, f"{got.name}: these files differ from the single-process run: {differ}"
    # the engine's own manifest in summary.json agrees with what is on disk
    manifest = json.loads((got / "summary.json").read_text())["files"]
    assert {n: d for n, d in manifest.items() if n != "summary.json"} == g
    depth = sorted(n for n in w if n.startswith("depth_") and n.endswith(".npy"))
    assert len(depth) == 4
    for n in depth:
        a, b = np.load(got / n), np.load(want / n)
        assert a.shape == (48, 64) and np.isfinite(a).all() and np.array_equal(a, b)
