"""PyTorch bicubic golden cases (a = -0.75, align_corners = False, no antialias; taps clamped at the border),
for the engine's bicubic kernel (X_point of docs/model.md §13).

    python3 tools/reference/bicubic_cases.py [OUT]     (or make_golden.py --only bicubic)

Writes tests/fixtures/bicubic_cases.safetensors: caseK.in [H,W,C], caseK.out [Ho,Wo,C] (channels-last,
float32). Computed in float64 from the float32 inputs, stored as float32.
"""
from __future__ import annotations

import os
import sys

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

# (H, W, C) -> (Ho, Wo)
CASES = [
    ((5, 7, 3), (11, 9)),   # up both axes (non-integer factors)
    ((12, 10, 2), (5, 4)),  # down both axes
    ((3, 3, 1), (7, 7)),    # tiny up (every tap near a border)
    ((18, 24, 3), (48, 64)),  # the X_point shape of a 24x18 box -> 64x48
    ((22, 27, 3), (48, 64)),  # anisotropic up
    ((9, 6, 2), (4, 13)),   # down in y, up in x
    ((1, 5, 1), (3, 8)),    # single row (all y taps clamp)
    ((6, 8, 3), (6, 8)),    # same size (identity within rounding)
]


def bicubic_hwc(x: torch.Tensor, size) -> torch.Tensor:
    """[H,W,C] -> [Ho,Wo,C] through NCHW."""
    y = F.interpolate(x.permute(2, 0, 1)[None], size=size, mode="bicubic", align_corners=False)
    return y[0].permute(1, 2, 0).contiguous()


def write(path):
    g = torch.Generator().manual_seed(20240611)
    t = {}
    for k, ((h, w, c), size) in enumerate(CASES):
        x = (torch.rand((h, w, c), generator=g, dtype=torch.float64) * 4 - 2).to(torch.float32)
        t[f"case{k}.in"] = x.contiguous()
        t[f"case{k}.out"] = bicubic_hwc(x.double(), size).to(torch.float32)
        # the float32 PyTorch kernel agrees to rounding
        d = (bicubic_hwc(x, size) - t[f"case{k}.out"]).abs().max().item()
        assert d < 1e-5, (k, d)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_file(t, path)
    print(f"bicubic cases: {len(CASES)} -> {path}")


if __name__ == "__main__":
    here = os.path.dirname(os.path.abspath(__file__))
    write(sys.argv[1] if len(sys.argv) > 1 else
          os.path.join(here, "..", "..", "tests", "fixtures", "bicubic_cases.safetensors"))
