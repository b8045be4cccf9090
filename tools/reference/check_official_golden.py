"""Check huprior3r_ref's DUSt3R trunk against the official golden (dust3r_tiny_linear).

Usage: python3 tools/reference/check_official_golden.py [golden_dir]  (default: tests/fixtures/dust3r_tiny_linear,
the official golden case)
"""
import json, math, os, sys

import torch
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from huprior3r_ref import model_from_config  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
d = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "..", "..", "tests", "fixtures", "dust3r_tiny_linear")
cfg = json.load(open(os.path.join(d, "config.json")))
m = model_from_config(cfg, "dust3r").double().eval()
sd = {k: v.double() for k, v in load_file(os.path.join(d, "model.safetensors")).items()}
m.load_state_dict(sd, strict=True)
inp = load_file(os.path.join(d, "inputs.safetensors"))
ref = load_file(os.path.join(d, "outputs.safetensors"))
with torch.no_grad():
    out = m(inp["view1.img"].double(), inp["view2.img"].double())
worst = 0.0
for k, r in sorted(ref.items()):
    if k in out:
        o = out[k][0]
        e = (o - r.double()).abs().max().item() / r.double().abs().max().item()
        worst = max(worst, e)
        print(f"{k:32s} max|d|/max|ref| = {e:.2e}")
print("worst", worst)
assert worst < 1e-5
