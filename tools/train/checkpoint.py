"""What train.py and refine.py share about a run folder: the device choice, the config written
atomically, and the resumable checkpoint (model, optimiser, step, time trained, numpy and torch
RNG states, config) written to a temp name and renamed, so a killed run never leaves half a file."""

from __future__ import annotations

import json
import os

import torch


def pick_device(name: str) -> torch.device:
    """`auto` is CUDA when present, else the CPU; anything else is taken as torch's device name."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def write_json(path: str, obj) -> None:
    tmp = path + ".partial"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2)
    os.replace(tmp, path)


def save(path: str, model, opt, step: int, elapsed: float, rng, cfg: dict) -> None:
    ck = dict(model=model.state_dict(), opt=opt.state_dict(), step=step, elapsed=elapsed,
              rng=rng.bit_generator.state, torch_rng=torch.get_rng_state(), config=cfg)
    torch.save(ck, path + ".partial")
    os.replace(path + ".partial", path)


def resume(path: str, model, opt, rng) -> tuple[int, float]:
    """Loads `path` into model, optimiser and RNGs; returns (step, seconds trained)."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["opt"])
    rng.bit_generator.state = ck["rng"]
    if "torch_rng" in ck:
        torch.set_rng_state(ck["torch_rng"])
    return ck["step"], ck["elapsed"]
