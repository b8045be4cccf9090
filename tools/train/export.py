"""Export a training checkpoint (tools/train/train.py) as an engine model folder: config.json (the
constructor arguments in the published Hugging Face layout, `Infinity` tokens and all) beside
model.safetensors (the reference modules' state-dict names = the checkpoint key names).

    python3 tools/train/export.py RUN_DIR/ckpt.pt -o MODEL_DIR [--dtype f16]
"""
from __future__ import annotations

import argparse
import json
import os

import torch
from safetensors.torch import save_file


def hf_config(model_cfg: dict) -> dict:
    """The published config.json keys (as tests/fixtures/huprior3r_tiny_* hold them)."""
    c = dict(
        conf_mode=["exp", 1, float("inf")],
        depth_mode=["exp", float("-inf"), float("inf")],
        enc_embed_dim=model_cfg["enc_embed_dim"],
        enc_depth=model_cfg["enc_depth"],
        enc_num_heads=model_cfg["enc_num_heads"],
        dec_embed_dim=model_cfg["dec_embed_dim"],
        dec_depth=model_cfg["dec_depth"],
        dec_num_heads=model_cfg["dec_num_heads"],
        freeze="none",
        head_type="linear",
        img_size=[model_cfg["img_size"], model_cfg["img_size"]],
        landscape_only=False,
        output_mode="pts3d",
        patch_embed_cls="PatchEmbedDust3R",
        pos_embed="RoPE100",
    )
    if model_cfg["variant"] in ("none", "add", "ffm"):
        c["fusion"] = model_cfg["variant"]
        c["pm_depth"] = model_cfg["pm_depth"]
    return dict(sorted(c.items()))


def export_state(state: dict, model_cfg: dict, out_dir: str, dtype: str = "f32") -> None:
    os.makedirs(out_dir, exist_ok=True)
    dt = {"f32": torch.float32, "f16": torch.float16}[dtype]
    tensors = {k: v.detach().to("cpu", dt).contiguous() for k, v in state.items()}
    tmp = os.path.join(out_dir, ".model.safetensors.partial")
    save_file(tensors, tmp, metadata={"format": "pt"})
    os.replace(tmp, os.path.join(out_dir, "model.safetensors"))
    tmp = os.path.join(out_dir, ".config.json.partial")
    # json.dumps writes inf as Infinity, as the published configs do
    with open(tmp, "w") as f:
        f.write(json.dumps(hf_config(model_cfg), indent=2) + "\n")
    os.replace(tmp, os.path.join(out_dir, "config.json"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ckpt")
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--dtype", default="f32", choices=["f32", "f16"])
    a = ap.parse_args()
    ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
    export_state(ck["model"], ck["config"]["model"], a.out, a.dtype)
    print(f"{a.out}: step {ck['step']}, {len(ck['model'])} tensors, {a.dtype}")


if __name__ == "__main__":
    main()
