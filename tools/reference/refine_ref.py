"""Independent PyTorch reference for the HuPrior3R human-centric refinement pass (docs/model.md §13, §14.2 `ref.*`).

Written from the spec alone, on top of huprior3r_ref.py (the global pass). Inference forward only, linear
head only, dtype-agnostic.

    model = RefModel(...)                      # a fusion='ffm' Model plus the `ref.` sub-module
    glob  = model(img1, img2, mono1, mono2, smpl1, smpl2)           # the global pass (docs/model.md §12)
    s1, s2 = scene_tokens(glob, model.n_pc)                         # E_scene_v^(i), i = 0..n_pc
    xp1 = crop_points(glob['view1.pts3d'][0], box1, (H, W))         # X_point_v
    xp2 = crop_points(glob['view2.pts3d_in_other_view'][0], box2, (H, W))
    ref = model.refine(cimg1, cimg2, cmono1, cmono2, csmpl1, csmpl2, xp1[None], xp2[None], s1, s2)

State-dict keys added under `ref.` (docs/model.md §14.2):
  ref.patch_embed_points.proj.*  Conv2d(3 -> Cd, 16, s16)
  ref.zero_conv_points.0.*       Conv1d [Cd, Cd, 1]
  ref.zero_convs.{i}.0.*         Conv1d [Cd, Cp, 1], i <= n_pc
  ref.decoder_embed.*, ref.dec_blocks.{l}.*, ref.dec_blocks2.{l}.*, ref.dec_norm.*, ref.downstream_head{1,2}.*
  ref.cross.{l}.{norm_q [Cp], norm_kv [Cd], projq [Cd,Cp], projk/projv/proj [Cd,Cd]}, l < n_pc
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from huprior3r_ref import (PATCH, DecoderBlock, LinearHead, Model, PatchEmbed, apply_zero_conv, attention,
                           layer_norm, merge_heads, positions, postprocess, split_heads, zero_conv)


class RefCross(nn.Module):
    """ref.cross.{l}: q = projq(norm_q(P)), k = projk(norm_kv(E)), v = projv(norm_kv(E)); nh heads,
    channel-major split, scale dh^-1/2, softmax over keys, no RoPE, no mask; then proj."""

    def __init__(self, cp, cd, nh):
        super().__init__()
        self.nh = nh
        self.norm_q = layer_norm(cp)
        self.norm_kv = layer_norm(cd)
        self.projq = nn.Linear(cp, cd)
        self.projk = nn.Linear(cd, cd)
        self.projv = nn.Linear(cd, cd)
        self.proj = nn.Linear(cd, cd)

    def forward(self, p, e):  # p [B,N,Cp] (query), e [B,Nk,Cd] (scene tokens) -> [B,N,Cd]
        q = split_heads(self.projq(self.norm_q(p)), self.nh)
        ekv = self.norm_kv(e)  # one norm shared by k and v
        k = split_heads(self.projk(ekv), self.nh)
        v = split_heads(self.projv(ekv), self.nh)
        return self.proj(merge_heads(attention(q, k, v)))


class RefBranch(nn.Module):
    """The `ref.` weights."""

    def __init__(self, ce, cd, cp, dec_depth, nh, n_pc):
        super().__init__()
        self.patch_embed_points = PatchEmbed(3, cd)
        self.zero_conv_points = zero_conv(cd, cd)
        self.zero_convs = nn.ModuleList([zero_conv(cp, cd) for _ in range(n_pc + 1)])
        self.decoder_embed = nn.Linear(ce, cd)
        self.dec_blocks = nn.ModuleList([DecoderBlock(cd, nh) for _ in range(dec_depth)])
        self.dec_blocks2 = nn.ModuleList([DecoderBlock(cd, nh) for _ in range(dec_depth)])
        self.dec_norm = layer_norm(cd)
        self.downstream_head1 = LinearHead(cd)
        self.downstream_head2 = LinearHead(cd)
        self.cross = nn.ModuleList([RefCross(cp, cd, nh) for _ in range(n_pc)])


def scene_tokens(glob: dict, n_pc: int):
    """E_scene_v^(i), i = 0..n_pc, from a global-pass output dict: i = 0 -> viewV.dec.inject0,
    i >= 1 -> viewV.dec.block{i-1} (which already includes injection point i)."""
    res = []
    for V in (1, 2):
        res.append([glob[f"view{V}.dec.inject0"]] + [glob[f"view{V}.dec.block{i - 1}"] for i in range(1, n_pc + 1)])
    return res[0], res[1]


def crop_points(X: torch.Tensor, box, size):
    """X_point = bicubic(X[y0:y1, x0:x1], size) — X [H,W,3] channels-last, box (x0,y0,x1,y1) end-exclusive
    at network resolution; PyTorch bicubic (a = -0.75, align_corners=False). Returns [Ho,Wo,3]."""
    x0, y0, x1, y1 = [int(b) for b in box]
    c = X[y0:y1, x0:x1].permute(2, 0, 1)[None]
    out = F.interpolate(c, size=size, mode="bicubic", align_corners=False)
    return out[0].permute(1, 2, 0).contiguous()


class RefModel(Model):
    """fusion='ffm' HuPrior3R model (global pass = Model.forward) with the refinement branch `ref`."""

    def __init__(self, enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, dec_depth=12,
                 dec_num_heads=12, pm_depth=0, ffm_heads=8):
        super().__init__(enc_embed_dim, enc_depth, enc_num_heads, dec_embed_dim, dec_depth, dec_num_heads,
                         variant="ffm", pm_depth=pm_depth, ffm_heads=ffm_heads)
        self.ref = RefBranch(enc_embed_dim, dec_embed_dim, dec_embed_dim, dec_depth, dec_num_heads, self.n_pc)

    def refine(self, img1, img2, pts_mono1, pts_mono2, pts_smpl1, pts_smpl2, xpt1, xpt2, scene1, scene2):
        """Crop inputs: img [B,3,H,W]; pts_* [B,H,W,3] channels-last; xpt = X_point_v [B,H,W,3];
        scene_v = list of n_pc+1 tensors [B,N_global,Cd]. Returns a dict (keys without 'refine.')."""
        B, _, H, W = img1.shape
        assert img2.shape[-2:] == (H, W)
        pos = positions(H // PATCH, W // PATCH)
        r = self.ref
        out = {}
        # E^c_v, P0^c_v: docs/model.md §12 on the crop inputs, the global encoder / pm_mono / pm_smpl / ffm_v
        e = [self.encode(img1, pos), self.encode(img2, pos)]
        p0 = []
        for i, (ffm, pm, ps) in enumerate(((self.ffm1, pts_mono1, pts_smpl1), (self.ffm2, pts_mono2, pts_smpl2))):
            V = i + 1
            fm = self.point_tokens(pm, pos, "pm_mono")
            fs = self.point_tokens(ps, pos, "pm_smpl")
            cross, gate, fused = ffm(e[i], fm, fs)
            out[f"view{V}.enc.out"] = e[i]
            out[f"view{V}.pm_mono"], out[f"view{V}.pm_smpl"] = fm, fs
            out[f"view{V}.ffm.cross"], out[f"view{V}.ffm.gate"], out[f"view{V}.ffm.fused"] = cross, gate, fused
            p0.append(fused)
        f = []
        for i, xpt in enumerate((xpt1, xpt2)):
            V = i + 1
            fp = r.patch_embed_points(xpt.permute(0, 3, 1, 2))  # Fp_v [B,N,Cd]
            out[f"view{V}.points_embed"] = fp
            d = r.decoder_embed(e[i])
            out[f"view{V}.dec.embed"] = d
            fv = (d + apply_zero_conv(r.zero_convs[0], p0[i])) + apply_zero_conv(r.zero_conv_points, fp)
            out[f"view{V}.dec.inject0"] = fv
            f.append(fv)
        f1, f2 = f
        P = torch.cat(p0, dim=0)
        scenes = (scene1, scene2)
        for l in range(self.dec_depth):
            g1 = r.dec_blocks[l](f1, f2, pos, pos)
            g2 = r.dec_blocks2[l](f2, f1, pos, pos)
            if l < self.n_pc:
                P = self.dec_blocks_pc[l](P, pos)  # the GLOBAL dec_blocks_pc
                g = [g1, g2]
                for i in range(2):
                    V = i + 1
                    Pv = P[i * B:(i + 1) * B]
                    out[f"view{V}.pc.block{l}"] = Pv
                    C = r.cross[l](Pv, scenes[i][l + 1])
                    out[f"view{V}.cross.{l}"] = C
                    g[i] = g[i] + apply_zero_conv(r.zero_convs[l + 1], C)
                g1, g2 = g
            f1, f2 = g1, g2
            out[f"view1.dec.block{l}"], out[f"view2.dec.block{l}"] = f1, f2
        o1, o2 = r.dec_norm(f1), r.dec_norm(f2)
        out["view1.dec.out"], out["view2.dec.out"] = o1, o2
        _, raw1 = r.downstream_head1(o1, H, W)
        _, raw2 = r.downstream_head2(o2, H, W)
        out["view1.head.raw"], out["view2.head.raw"] = raw1, raw2
        pts1, conf1 = postprocess(raw1)
        pts2, conf2 = postprocess(raw2)
        out["view1.pts3d_crop"], out["view1.conf_crop"] = pts1, conf1
        out["view2.pts3d_in_other_view_crop"], out["view2.conf_crop"] = pts2, conf2
        return out


def ref_model_from_config(cfg: dict) -> RefModel:
    assert cfg.get("head_type", "linear") == "linear", "only the linear head is implemented"
    assert cfg.get("fusion", "ffm") == "ffm", "refinement exists for fusion = ffm only"
    return RefModel(cfg["enc_embed_dim"], cfg["enc_depth"], cfg["enc_num_heads"], cfg["dec_embed_dim"],
                    cfg["dec_depth"], cfg["dec_num_heads"], pm_depth=cfg.get("pm_depth", 0))


def plain_from_ref(model: RefModel) -> Model:
    """A plain DUSt3R trunk holding the global encoder and the ref.* decoder / heads (for the identity:
    all ref zero convs zero -> refinement == a plain pass of ref.* on the crop's encoder output)."""
    m = model
    plain = Model(m.patch_embed.proj.out_channels, len(m.enc_blocks), m.enc_blocks[0].attn.nh,
                  m.ref.decoder_embed.out_features, m.dec_depth, m.ref.dec_blocks[0].attn.nh, variant="dust3r")
    sd = {}
    for k, v in m.state_dict().items():
        if k.startswith(("patch_embed.", "enc_blocks.", "enc_norm.", "mask_token")):
            sd[k] = v
        elif k.startswith(("ref.decoder_embed.", "ref.dec_blocks.", "ref.dec_blocks2.", "ref.dec_norm.",
                           "ref.downstream_head")):
            sd[k[len("ref."):]] = v
    plain.load_state_dict(sd, strict=True)
    return plain.to(next(m.parameters()).dtype).eval()
