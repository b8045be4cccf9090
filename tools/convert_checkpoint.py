#!/usr/bin/env python3
"""Convert an official DUSt3R / MonST3R / Align3R ``.pth`` checkpoint to a huprior3r model.

Output (default): a model folder with ``config.json`` and ``model.safetensors``, in the layout of the
published Hugging Face repos (docs/model.md §1). With ``--single-file OUT.safetensors`` instead: one
safetensors file whose metadata holds ``format = pt`` and ``config`` = the config JSON text.

What the conversion does (docs/model.md §1, §16):
  * ``torch.load(path, map_location='cpu', weights_only=False)`` -- the files hold an
    ``argparse.Namespace`` under ``'args'``, which torch >= 2.6 rejects by default. Only convert
    checkpoints you trust: unpickling runs code.
  * the config comes from the constructor string ``ckpt['args'].model`` (for example
    ``AsymmetricCroCo3DStereo(pos_embed='RoPE100', img_size=(512, 512), head_type='dpt', ...)``),
    parsed with ``ast`` (never ``eval``); ``inf``/``-inf``/``nan`` names are understood. Missing
    keyword defaults of ``AsymmetricCroCo3DStereo.__init__`` (e.g. ``freeze='none'``) are filled in. As
    DUSt3R's ``load_model`` does, ``patch_embed_cls`` is forced to ``'PatchEmbedDust3R'`` and
    ``landscape_only`` to ``False``. ``config.json`` is written like huggingface_hub does
    (``json.dumps(sort_keys=True, indent=2)``), so infinities appear as ``Infinity``/``-Infinity``
    (not strict JSON, but what the published files contain).
  * weights come from ``ckpt['model']``; the DPT head's ``scratch.layer_rn.{0..3}`` aliases of
    ``scratch.layer{1..4}_rn`` are dropped (renamed if the ``layer{k}_rn`` twin is missing), a
    ``module.`` prefix left by DataParallel is stripped, tensors are made contiguous and unshared, and
    saved with ``safetensors.torch.save_file(..., metadata={'format': 'pt'})``. ``--dtype f16`` stores
    floating-point tensors as float16.

Needs ``torch`` and ``safetensors`` at run time only; the parsing helpers import nothing heavy, so
``python3 -c 'import convert_checkpoint as c; c.parse_model_string(...)'`` works without torch, and
``cd tools && python3 -c 'import convert_checkpoint as c; c.self_test()'`` checks them.
"""

import argparse
import ast
import json
import os
import re
import sys

FORCED = {"patch_embed_cls": "PatchEmbedDust3R", "landscape_only": False}

# Keyword defaults of DUSt3R's AsymmetricCroCo3DStereo.__init__. huggingface_hub's mixin records
# defaults plus the passed arguments, so the published config.json files carry these too (with
# freeze='none', the 512_dpt config is exactly the published 450 bytes).
INIT_DEFAULTS = {
    "output_mode": "pts3d",
    "head_type": "linear",
    "depth_mode": ["exp", -float("inf"), float("inf")],
    "conf_mode": ["exp", 1, float("inf")],
    "freeze": "none",
}

_ALIAS = re.compile(r"^(.*\bscratch\.)layer_rn\.([0-3])\.(.*)$")


def _literal(node, key):
    """Evaluate a constructor-argument AST node made only of literals (and inf/nan)."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.Tuple, ast.List)):
        return [_literal(e, key) for e in node.elts]
    if isinstance(node, ast.Dict):
        return {_literal(k, key): _literal(v, key) for k, v in zip(node.keys, node.values)}
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _literal(node.operand, key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.Name) and node.id in ("inf", "nan"):
        return float(node.id)
    if isinstance(node, ast.Attribute) and node.attr in ("inf", "nan"):  # np.inf, math.inf, torch.inf
        return float(node.attr)
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "float"
        and len(node.args) == 1
        and not node.keywords
        and isinstance(node.args[0], ast.Constant)
        and isinstance(node.args[0].value, (str, int, float))
    ):
        return float(node.args[0].value)  # float('inf')
    raise ValueError(f"argument `{key}`: unsupported expression `{ast.unparse(node)}` (only literals are allowed)")


def parse_model_string(s):
    """Parse ``ClassName(key=value, ...)`` into ``(class_name, {key: value})``.

    Values may be numbers, strings, booleans, None, tuples/lists (returned as lists), dicts and the
    names ``inf``/``nan`` (optionally negated). Positional arguments and any other expression are
    errors. Raises ValueError with a message naming the problem.
    """
    try:
        tree = ast.parse(s.strip(), mode="eval")
    except SyntaxError as e:
        raise ValueError(f"model string is not a Python call expression: {e.msg}: {s!r}") from None
    call = tree.body
    if not isinstance(call, ast.Call):
        raise ValueError(f"model string is not a constructor call: {s!r}")
    if isinstance(call.func, ast.Name):
        name = call.func.id
    elif isinstance(call.func, ast.Attribute):
        name = call.func.attr
    else:
        raise ValueError(f"model string has an unexpected callee: {s!r}")
    if call.args:
        raise ValueError(f"model string has positional arguments; only key=value is supported: {s!r}")
    kwargs = {}
    for kw in call.keywords:
        if kw.arg is None:
            raise ValueError(f"model string uses **kwargs: {s!r}")
        if kw.arg in kwargs:
            raise ValueError(f"model string repeats argument `{kw.arg}`")
        kwargs[kw.arg] = _literal(kw.value, kw.arg)
    return name, kwargs


def build_config(model_string):
    """The config dict for a constructor string, with the inference-time overrides applied."""
    name, kwargs = parse_model_string(model_string)
    if name != "AsymmetricCroCo3DStereo":
        print(f"warning: model class is {name}, not AsymmetricCroCo3DStereo", file=sys.stderr)
    for k, v in INIT_DEFAULTS.items():
        kwargs.setdefault(k, v)
    kwargs.update(FORCED)
    return kwargs


def config_json(config):
    """JSON text in the published style (sorted keys, indent 2, Infinity for inf)."""
    return json.dumps(config, sort_keys=True, indent=2, allow_nan=True)


def plan_keys(keys):
    """Map output names to state-dict names: strip a common ``module.`` prefix and drop (or, when
    the twin is missing, rename) the ``scratch.layer_rn.{i}`` aliases of ``scratch.layer{i+1}_rn``.
    Returns ``(plan, dropped)``: ``plan`` is a list of ``(out_name, in_name)``, ``dropped`` the
    alias names left out."""
    keys = list(keys)
    strip = bool(keys) and all(k.startswith("module.") for k in keys)
    names = {(k[len("module."):] if strip else k): k for k in keys}
    plan, dropped = [], []
    for out in sorted(names):
        src = names[out]
        m = _ALIAS.match(out)
        if m:
            twin = f"{m.group(1)}layer{int(m.group(2)) + 1}_rn.{m.group(3)}"
            if twin in names:
                dropped.append(src)
                continue
            out = twin
        plan.append((out, src))
    plan.sort()
    return plan, dropped


def _storage_ptr(t):
    try:
        return t.untyped_storage().data_ptr()
    except AttributeError:  # torch < 2.0
        return t.storage().data_ptr()


def _model_string(args):
    if args is None:
        return None
    if isinstance(args, dict):
        return args.get("model")
    return getattr(args, "model", None)


def _atomic_save(tensors, metadata, path):
    from safetensors.torch import save_file

    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        save_file(tensors, tmp, metadata=metadata)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _atomic_write_text(text, path):
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)  # no trailing newline, like huggingface_hub
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


# The constructor strings of docs/model.md §1 (224 linear, 512 dpt, MonST3R's training default).
EXAMPLE_STRINGS = {
    "224_linear": "AsymmetricCroCo3DStereo(pos_embed='RoPE100', img_size=(224, 224), head_type='linear', "
    "output_mode='pts3d', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), enc_embed_dim=1024, "
    "enc_depth=24, enc_num_heads=16, dec_embed_dim=768, dec_depth=12, dec_num_heads=12)",
    "512_dpt": "AsymmetricCroCo3DStereo(pos_embed='RoPE100', patch_embed_cls='ManyAR_PatchEmbed', "
    "img_size=(512, 512), head_type='dpt', output_mode='pts3d', depth_mode=('exp', -inf, inf), "
    "conf_mode=('exp', 1, inf), enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, "
    "dec_depth=12, dec_num_heads=12)",
    "monst3r": "AsymmetricCroCo3DStereo(pos_embed='RoPE100', patch_embed_cls='ManyAR_PatchEmbed', "
    "img_size=(512, 512), head_type='dpt', output_mode='pts3d', depth_mode=('exp', -inf, inf), "
    "conf_mode=('exp', 1, inf), enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, "
    "dec_depth=12, dec_num_heads=12, freeze='encoder')",
}


def self_test():
    """Checks of the torch-free helpers; raises AssertionError on failure."""
    inf = float("inf")
    common = {
        "pos_embed": "RoPE100",
        "output_mode": "pts3d",
        "depth_mode": ["exp", -inf, inf],
        "conf_mode": ["exp", 1, inf],
        "enc_embed_dim": 1024,
        "enc_depth": 24,
        "enc_num_heads": 16,
        "dec_embed_dim": 768,
        "dec_depth": 12,
        "dec_num_heads": 12,
    }
    name, kw = parse_model_string(EXAMPLE_STRINGS["224_linear"])
    assert name == "AsymmetricCroCo3DStereo"
    assert kw == dict(common, img_size=[224, 224], head_type="linear"), kw
    cfg = build_config(EXAMPLE_STRINGS["512_dpt"])
    assert cfg == dict(common, img_size=[512, 512], head_type="dpt", freeze="none", **FORCED), cfg
    assert isinstance(cfg["conf_mode"][1], int) and cfg["depth_mode"][1] == -inf
    cfg = build_config(EXAMPLE_STRINGS["monst3r"])
    assert cfg["freeze"] == "encoder" and cfg["patch_embed_cls"] == "PatchEmbedDust3R"
    assert cfg["landscape_only"] is False
    text = config_json(build_config(EXAMPLE_STRINGS["512_dpt"]))
    assert '"depth_mode": [\n    "exp",\n    -Infinity,\n    Infinity\n  ]' in text, text
    assert len(text.encode()) == 450, len(text.encode())  # the published 512_dpt config.json size
    assert '"landscape_only": false' in text and '"patch_embed_cls": "PatchEmbedDust3R"' in text
    assert json.loads(text) == build_config(EXAMPLE_STRINGS["512_dpt"])  # round-trips, infinities included
    # Other spellings of infinity, and rejected expressions.
    assert parse_model_string("M(a=float('-inf'), b=np.inf, c=+2, d={'x': (1,)})")[1] == {
        "a": -inf,
        "b": inf,
        "c": 2,
        "d": {"x": [1]},
    }
    for bad in ["M(1)", "M(a=__import__('os'))", "M(a=b)", "M(**k)", "x + 1", "M(a=1, a=2)", "M(a=-'s')", "M("]:
        try:
            parse_model_string(bad)
        except ValueError:
            continue
        raise AssertionError(f"accepted {bad!r}")
    # Alias keys of the DPT head.
    keys = [
        "downstream_head1.dpt.scratch.layer1_rn.weight",
        "downstream_head1.dpt.scratch.layer_rn.0.weight",
        "downstream_head1.dpt.scratch.layer_rn.3.weight",
        "downstream_head1.dpt.scratch.layer4_rn.weight",
        "downstream_head2.dpt.scratch.layer_rn.1.weight",  # twin missing: renamed
        "enc_norm.weight",
    ]
    plan, dropped = plan_keys(keys)
    assert dropped == [keys[1], keys[2]], dropped
    assert plan == sorted(
        [
            (keys[0], keys[0]),
            (keys[3], keys[3]),
            ("downstream_head2.dpt.scratch.layer2_rn.weight", keys[4]),
            ("enc_norm.weight", "enc_norm.weight"),
        ]
    ), plan
    plan, _ = plan_keys(["module." + k for k in keys[:1]])
    assert plan == [(keys[0], "module." + keys[0])]
    print("convert_checkpoint self-test: ok")


def main(argv=None):
    p = argparse.ArgumentParser(
        description="Convert an official DUSt3R/MonST3R/Align3R .pth checkpoint to a huprior3r model "
        "(a folder with config.json + model.safetensors, or one .safetensors with the config in its metadata).",
        epilog="example: convert_checkpoint.py DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth -o models/dust3r_512_dpt "
        "--dtype f16. The .pth is unpickled with weights_only=False: only convert files you trust.",
    )
    p.add_argument("checkpoint", help="the .pth file (a dict with 'model' and 'args')")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("-o", "--out", metavar="DIR", help="model folder to write (config.json + model.safetensors)")
    out.add_argument(
        "--single-file",
        metavar="OUT.safetensors",
        help="write one safetensors file; the config JSON goes under the metadata key 'config'",
    )
    p.add_argument("--dtype", choices=["f32", "f16"], default="f32", help="storage type of float tensors (default f32)")
    p.add_argument(
        "--model-string",
        help="constructor string to use instead of ckpt['args'].model (for checkpoints without args)",
    )
    p.add_argument("--print-config", action="store_true", help="print the config JSON to stdout")
    a = p.parse_args(argv)

    import torch  # heavy; only needed here

    try:
        ckpt = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    except TypeError:  # torch < 1.13 has no weights_only
        ckpt = torch.load(a.checkpoint, map_location="cpu")
    if not isinstance(ckpt, dict):
        p.error(f"{a.checkpoint}: expected a dict checkpoint, got {type(ckpt).__name__}")
    if "model" in ckpt and isinstance(ckpt["model"], dict):
        sd = ckpt["model"]
    elif all(torch.is_tensor(v) for v in ckpt.values()):
        sd = ckpt  # a bare state_dict
    else:
        p.error(f"{a.checkpoint}: no 'model' state_dict (keys: {sorted(map(str, ckpt))})")
    ms = a.model_string or _model_string(ckpt.get("args"))
    if not ms:
        p.error(f"{a.checkpoint}: no ckpt['args'].model constructor string; pass --model-string")
    try:
        config = build_config(ms)
    except ValueError as e:
        p.error(str(e))
    cfg_text = config_json(config)

    plan, dropped = plan_keys(sd.keys())
    dtype = torch.float16 if a.dtype == "f16" else torch.float32
    tensors, seen, n_params = {}, set(), 0
    for out_name, in_name in plan:
        t = sd[in_name]
        if not torch.is_tensor(t):
            print(f"warning: skipping non-tensor entry {in_name}", file=sys.stderr)
            continue
        t = t.detach()
        if t.is_floating_point():
            t = t.to(dtype)
        t = t.contiguous()
        if t.numel() and _storage_ptr(t) in seen:
            t = t.clone()  # storage shared with an earlier tensor: save_file refuses that
        if t.numel():
            seen.add(_storage_ptr(t))
        tensors[out_name] = t
        n_params += t.numel()
    for need in ("patch_embed.proj.weight", "enc_norm.weight", "dec_blocks2.0.norm1.weight"):
        if need not in tensors:
            print(f"warning: expected tensor `{need}` is missing", file=sys.stderr)

    if a.single_file:
        path = a.single_file
        d = os.path.dirname(os.path.abspath(path))
        os.makedirs(d, exist_ok=True)
        _atomic_save(tensors, {"format": "pt", "config": cfg_text}, path)
        written = [path]
    else:
        os.makedirs(a.out, exist_ok=True)
        st_path = os.path.join(a.out, "model.safetensors")
        cfg_path = os.path.join(a.out, "config.json")
        _atomic_save(tensors, {"format": "pt"}, st_path)
        _atomic_write_text(cfg_text, cfg_path)
        written = [cfg_path, st_path]
    if a.print_config:
        print(cfg_text)
    print(
        f"{len(tensors)} tensors ({n_params:,} parameters, {a.dtype}); dropped {len(dropped)} alias keys; "
        f"wrote {', '.join(written)}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
