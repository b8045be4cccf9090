"""Independent PyTorch reference for DUSt3R / Align3R / HuPrior3R (inference forward only).

Written from the DUSt3R / Align3R network specification and the HuPrior3R contract alone (not from the
official code); the golden case tests/fixtures/dust3r_tiny_linear checks it (check_official_golden.py).
Plain, readable, dtype-agnostic (run it in float64 for ground truth, float32 for noise studies).

State-dict key names equal the checkpoint keys:
  DUSt3R trunk: patch_embed.proj.*, enc_blocks.E.*, enc_norm.*, decoder_embed.*, dec_blocks.L.*,
                dec_blocks2.L.*, dec_norm.*, downstream_head{1,2}.proj.*, mask_token (unused)
  Align3R:      patch_embed_point_cloud.proj.*, dec_blocks_pc.l.*, zero_convs.i.0.*
  HuPrior3R:    pm_mono.proj.*, pm_mono.blocks.i.*, pm_smpl.*, ffm{1,2}.{q,k,v,proj,gate.0,gate.2}.*,
                dec_blocks_pc.*, zero_convs.*, (fusion=add) dec_blocks_pc_smpl.*, zero_convs_smpl.*

Heads: linear (`LinearPts3d`, docs/model.md §7.1) or DPT (`DPTOutputAdapter_fix`, §7.2) under
  downstream_head{1,2}.dpt.{act_postprocess,scratch,head}.* (the scratch.layer_rn.{k} alias keys of a
  .pth map to scratch.layer{k+1}_rn: canonical_keys()).
"""
from __future__ import annotations

import math
import re

import torch
import torch.nn as nn
import torch.nn.functional as F

LN_EPS = 1e-6
PATCH = 16


def layer_norm(dim):
    return nn.LayerNorm(dim, eps=LN_EPS)


# ----------------------------------------------------------------------------------------------
# RoPE2D, base 100 (docs/model.md §4)
# ----------------------------------------------------------------------------------------------
def rope2d(t: torch.Tensor, pos: torch.Tensor, base: float = 100.0) -> torch.Tensor:
    """t: [B, nh, N, dh]; pos: [N, 2] integer (y, x). dh % 4 == 0.

    Dims [0, D) are rotated by y, [D, 2D) by x (D = dh/2). Within each half, j pairs with j + D/2,
    theta_j = base^(-2j/D). Angles are computed in t's dtype.
    """
    dh = t.shape[-1]
    assert dh % 4 == 0, dh
    D = dh // 2
    half = D // 2
    inv_freq = 1.0 / (base ** (torch.arange(0, D, 2, dtype=t.dtype) / D))  # [half]

    def rot(u, p):
        ang = p.to(t.dtype)[:, None] * inv_freq[None, :]  # [N, half]
        cos = torch.cat([ang.cos(), ang.cos()], dim=-1)  # [N, D]
        sin = torch.cat([ang.sin(), ang.sin()], dim=-1)
        rotated = torch.cat([-u[..., half:], u[..., :half]], dim=-1)
        return u * cos + rotated * sin

    y_part, x_part = t[..., :D], t[..., D:]
    return torch.cat([rot(y_part, pos[:, 0]), rot(x_part, pos[:, 1])], dim=-1)


def attention(q, k, v):
    """q [B,nh,Nq,dh], k/v [B,nh,Nk,dh] -> [B,nh,Nq,dh]; softmax over keys, scale dh^-0.5."""
    scale = q.shape[-1] ** -0.5
    scores = (q @ k.transpose(-1, -2)) * scale
    return scores.softmax(dim=-1) @ v


def split_heads(x, nh):  # [B,N,C] -> [B,nh,N,dh], channel = head*dh + d
    B, N, C = x.shape
    return x.reshape(B, N, nh, C // nh).permute(0, 2, 1, 3)


def merge_heads(x):  # [B,nh,N,dh] -> [B,N,C]
    B, nh, N, dh = x.shape
    return x.permute(0, 2, 1, 3).reshape(B, N, nh * dh)


# ----------------------------------------------------------------------------------------------
# Building blocks (docs/model.md §3, §5, §6)
# ----------------------------------------------------------------------------------------------
class PatchEmbed(nn.Module):
    """Conv2d(cin -> C, 16x16, stride 16, bias); tokens row-major n = y*w + x. Key: <name>.proj.*"""

    def __init__(self, cin, dim):
        super().__init__()
        self.proj = nn.Conv2d(cin, dim, kernel_size=PATCH, stride=PATCH, bias=True)

    def forward(self, x):  # [B,cin,H,W] -> [B,N,C]
        assert x.shape[-2] % PATCH == 0 and x.shape[-1] % PATCH == 0
        return self.proj(x).flatten(2).transpose(1, 2)


def positions(h, w):
    """int64 [N, 2] = (y, x), n = y*w + x."""
    ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    return torch.stack([ys.reshape(-1), xs.reshape(-1)], dim=-1)


class Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()  # exact erf
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class SelfAttention(nn.Module):
    """Fused qkv [q | k | v], head-major inside each; RoPE on q, k only."""

    def __init__(self, dim, nh):
        super().__init__()
        self.nh = nh
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, pos):
        B, N, C = x.shape
        qkv = self.qkv(x).reshape(B, N, 3, self.nh, C // self.nh).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        q, k = rope2d(q, pos), rope2d(k, pos)
        return self.proj(merge_heads(attention(q, k, v)))


class CrossAttention(nn.Module):
    def __init__(self, dim, nh):
        super().__init__()
        self.nh = nh
        self.projq = nn.Linear(dim, dim)
        self.projk = nn.Linear(dim, dim)
        self.projv = nn.Linear(dim, dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, y, xpos, ypos):
        q = rope2d(split_heads(self.projq(x), self.nh), xpos)
        k = rope2d(split_heads(self.projk(y), self.nh), ypos)
        v = split_heads(self.projv(y), self.nh)
        return self.proj(merge_heads(attention(q, k, v)))


class Block(nn.Module):
    """Encoder-style pre-norm block (also dec_blocks_pc and pm_*.blocks)."""

    def __init__(self, dim, nh, mlp_ratio=4):
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = SelfAttention(dim, nh)
        self.norm2 = layer_norm(dim)
        self.mlp = Mlp(dim, dim * mlp_ratio)

    def forward(self, x, pos):
        x = x + self.attn(self.norm1(x), pos)
        x = x + self.mlp(self.norm2(x))
        return x


class DecoderBlock(nn.Module):
    def __init__(self, dim, nh, mlp_ratio=4):
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = SelfAttention(dim, nh)
        self.cross_attn = CrossAttention(dim, nh)
        self.norm2 = layer_norm(dim)
        self.norm3 = layer_norm(dim)
        self.norm_y = layer_norm(dim)
        self.mlp = Mlp(dim, dim * mlp_ratio)

    def forward(self, x, y, xpos, ypos):
        x = x + self.attn(self.norm1(x), xpos)
        y_ = self.norm_y(y)
        x = x + self.cross_attn(self.norm2(x), y_, xpos, ypos)
        x = x + self.mlp(self.norm3(x))
        return x


class LinearHead(nn.Module):
    """proj = Linear(Cd, 4*16*16); pixel shuffle: out[c, 16y+i, 16x+j] = proj[y*w+x, c*256+i*16+j]."""

    def __init__(self, dim):
        super().__init__()
        self.proj = nn.Linear(dim, 4 * PATCH * PATCH)

    def forward(self, tok, H, W):
        B, N, _ = tok.shape
        h, w = H // PATCH, W // PATCH
        feat = self.proj(tok)
        raw = F.pixel_shuffle(feat.transpose(-1, -2).reshape(B, -1, h, w), PATCH)
        return feat, raw  # [B,N,1024], [B,4,H,W]


# ----------------------------------------------------------------------------------------------
# DPT head (docs/model.md §7.2)
# ----------------------------------------------------------------------------------------------
DPT_LAYER_DIMS = (96, 192, 384, 768)
DPT_FEATURES = 256
DPT_LAST = 128


def dpt_hooks(dec_depth):
    """Indices into the L + 1 head inputs [enc_norm(enc), block 0, ..., dec_norm(block L-1)]."""
    return [0, dec_depth * 2 // 4, dec_depth * 3 // 4, dec_depth]


def up2(x):
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


class ResidualConvUnit(nn.Module):
    """conv2(relu(conv1(relu(x)))) + x; 3x3 convs with bias; the skip adds the pre-ReLU input."""

    def __init__(self, f):
        super().__init__()
        self.conv1 = nn.Conv2d(f, f, 3, padding=1, bias=True)
        self.conv2 = nn.Conv2d(f, f, 3, padding=1, bias=True)

    def forward(self, x):
        return self.conv2(F.relu(self.conv1(F.relu(x)))) + x


class FeatureFusionBlock(nn.Module):
    """out_conv(up2(RCU2(a [+ RCU1(b)]))). refinenet4 carries resConfUnit1 weights it never runs."""

    def __init__(self, f):
        super().__init__()
        self.resConfUnit1 = ResidualConvUnit(f)
        self.resConfUnit2 = ResidualConvUnit(f)
        self.out_conv = nn.Conv2d(f, f, 1, bias=True)

    def forward(self, a, b=None):
        x = a if b is None else a + self.resConfUnit1(b)
        return self.out_conv(up2(self.resConfUnit2(x)))


class DPTScratch(nn.Module):
    def __init__(self):
        super().__init__()
        for k, c in enumerate(DPT_LAYER_DIMS):
            # The only bias-free convs of the head.
            setattr(self, f"layer{k + 1}_rn", nn.Conv2d(c, DPT_FEATURES, 3, padding=1, bias=False))
        for k in range(1, 5):
            setattr(self, f"refinenet{k}", FeatureFusionBlock(DPT_FEATURES))


class DPT(nn.Module):
    """DPTOutputAdapter_fix: hooks -> act_postprocess -> scratch.layer{k}_rn -> refinenet4..1 -> head."""

    def __init__(self, enc_dim, dec_dim, dec_depth):
        super().__init__()
        self.hooks = dpt_hooks(dec_depth)
        d0, d1, d2, d3 = DPT_LAYER_DIMS
        # Transposed-conv weights are [Cin, Cout, k, k]; kernel = stride, so no overlap.
        self.act_postprocess = nn.ModuleList([
            nn.Sequential(nn.Conv2d(enc_dim, d0, 1), nn.ConvTranspose2d(d0, d0, 4, stride=4)),
            nn.Sequential(nn.Conv2d(dec_dim, d1, 1), nn.ConvTranspose2d(d1, d1, 2, stride=2)),
            nn.Sequential(nn.Conv2d(dec_dim, d2, 1)),
            nn.Sequential(nn.Conv2d(dec_dim, d3, 1), nn.Conv2d(d3, d3, 3, stride=2, padding=1)),
        ])
        self.scratch = DPTScratch()
        f, last = DPT_FEATURES, DPT_LAST
        # head.1 is the align-corners x2 upsample, head.3 a ReLU (no parameters).
        self.head = nn.Sequential(nn.Conv2d(f, f // 2, 3, padding=1), Up2(), nn.Conv2d(f // 2, last, 3, padding=1),
                                  nn.ReLU(), nn.Conv2d(last, 4, 1))

    def forward(self, entries, H, W):
        """entries: the L + 1 head inputs, each [B, N, C] on the (H/16) x (W/16) grid -> raw [B, 4, H, W]."""
        h, w = H // PATCH, W // PATCH
        layers = []
        for k, hook in enumerate(self.hooks):
            t = entries[hook]
            x = t.transpose(1, 2).reshape(t.shape[0], t.shape[2], h, w)
            x = self.act_postprocess[k](x)
            layers.append(getattr(self.scratch, f"layer{k + 1}_rn")(x))
        s = self.scratch
        # refinenet4 upsamples first, then crops to L3's grid (odd h or w).
        p4 = s.refinenet4(layers[3])[:, :, : layers[2].shape[2], : layers[2].shape[3]]
        p3 = s.refinenet3(p4, layers[2])
        p2 = s.refinenet2(p3, layers[1])
        p1 = s.refinenet1(p2, layers[0])
        return self.head(p1)


class Up2(nn.Module):
    def forward(self, x):
        return up2(x)


class DPTHead(nn.Module):
    """downstream_head{V} of a DPT model: its tensors under .dpt (the official wrapper has none)."""

    def __init__(self, enc_dim, dec_dim, dec_depth):
        super().__init__()
        self.dpt = DPT(enc_dim, dec_dim, dec_depth)

    def forward(self, entries, H, W):
        return self.dpt(entries, H, W)


def canonical_keys(sd):
    """A .pth state dict registers scratch.layer_rn.{k} as an alias of scratch.layer{k+1}_rn (shared
    storage); keep the layer{k}_rn name only, as Hugging Face safetensors do (docs/model.md §1, §16)."""
    out = {}
    for k, v in sd.items():
        m = re.search(r"\.dpt\.scratch\.layer_rn\.(\d)\.", k)
        if m:
            k = k.replace(f".dpt.scratch.layer_rn.{m.group(1)}.", f".dpt.scratch.layer{int(m.group(1)) + 1}_rn.")
            if k in out or k in sd:
                if k in sd and not torch.equal(sd[k], v):
                    raise ValueError(f"{k}: the layer_rn alias differs from the tensor it aliases")
                continue
        out[k] = v
    return out


def postprocess(raw):
    """depth_mode ('exp',-inf,inf), conf_mode ('exp',1,inf). raw [B,4,H,W] -> pts [B,H,W,3], conf [B,H,W]."""
    fmap = raw.permute(0, 2, 3, 1)
    v = fmap[..., 0:3]
    d = v.norm(dim=-1, keepdim=True)
    pts = v / d.clamp(min=1e-8) * torch.expm1(d)
    conf = 1 + torch.exp(fmap[..., 3])
    return pts, conf


def zero_conv(cp, cd):
    """Sequential(Conv1d(cp -> cd, k=1)) — key <name>.0.weight [cd, cp, 1]."""
    return nn.Sequential(nn.Conv1d(cp, cd, kernel_size=1, bias=True))


def apply_zero_conv(zc, x):  # [B,N,Cp] -> [B,N,Cd]
    return zc(x.transpose(1, 2)).transpose(1, 2)


# ----------------------------------------------------------------------------------------------
# HuPrior3R modules (docs/model.md §12)
# ----------------------------------------------------------------------------------------------
class PointMapViT(nn.Module):
    """pm_mono / pm_smpl: proj (Conv2d 3->Cp, 16x16 s16) + pm_depth x Block(Cp), no final norm."""

    def __init__(self, cp, nh, depth):
        super().__init__()
        self.proj = nn.Conv2d(3, cp, kernel_size=PATCH, stride=PATCH, bias=True)
        self.blocks = nn.ModuleList([Block(cp, nh) for _ in range(depth)])

    def forward(self, x, pos):  # x [B,3,H,W]
        t = self.proj(x).flatten(2).transpose(1, 2)
        for blk in self.blocks:
            t = blk(t, pos)
        return t


class FFM(nn.Module):
    """Feature fusion module: 8-head MHA (no RoPE, no norm) + sigmoid gate MLP."""

    def __init__(self, ce, cp, nh=8):
        super().__init__()
        self.nh = nh
        self.q = nn.Linear(ce + cp, cp)
        self.k = nn.Linear(cp, cp)
        self.v = nn.Linear(cp, cp)
        self.proj = nn.Linear(cp, cp)
        self.gate = nn.Sequential(nn.Linear(3 * cp, cp), nn.GELU(), nn.Linear(cp, cp))

    def forward(self, E, F_mono, F_smpl):
        q = split_heads(self.q(torch.cat([E, F_mono], dim=-1)), self.nh)
        k = split_heads(self.k(F_smpl), self.nh)
        v = split_heads(self.v(F_smpl), self.nh)
        F_cross = self.proj(merge_heads(attention(q, k, v)))
        G = torch.sigmoid(self.gate(torch.cat([F_cross, F_mono, F_smpl], dim=-1)))
        fused = F_mono + G * F_cross
        return F_cross, G, fused


# ----------------------------------------------------------------------------------------------
# Whole model
# ----------------------------------------------------------------------------------------------
class Model(nn.Module):
    """variant: 'dust3r' (plain trunk), 'align3r' (patch_embed_point_cloud), or HuPrior3R with
    fusion 'none' | 'add' | 'ffm' (pm_mono/pm_smpl with pm_depth blocks)."""

    def __init__(self, enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768,
                 dec_depth=12, dec_num_heads=12, variant="dust3r", pm_depth=0, ffm_heads=8, head_type="linear"):
        super().__init__()
        assert variant in ("dust3r", "align3r", "none", "add", "ffm")
        assert head_type in ("linear", "dpt"), head_type
        self.variant = variant
        self.head_type = head_type
        ce, cd = enc_embed_dim, dec_embed_dim
        cp = cd
        self.dec_depth = dec_depth
        self.mask_token = nn.Parameter(torch.zeros(1, 1, cd))  # unused at inference
        self.patch_embed = PatchEmbed(3, ce)
        self.enc_blocks = nn.ModuleList([Block(ce, enc_num_heads) for _ in range(enc_depth)])
        self.enc_norm = layer_norm(ce)
        self.decoder_embed = nn.Linear(ce, cd)
        self.dec_blocks = nn.ModuleList([DecoderBlock(cd, dec_num_heads) for _ in range(dec_depth)])
        self.dec_blocks2 = nn.ModuleList([DecoderBlock(cd, dec_num_heads) for _ in range(dec_depth)])
        self.dec_norm = layer_norm(cd)
        if head_type == "linear":
            self.downstream_head1 = LinearHead(cd)
            self.downstream_head2 = LinearHead(cd)
        else:
            self.downstream_head1 = DPTHead(ce, cd, dec_depth)
            self.downstream_head2 = DPTHead(ce, cd, dec_depth)

        self.n_pc = 0
        if variant == "dust3r":
            return
        self.n_pc = dec_depth // 2 - 2
        if variant == "align3r":
            assert pm_depth == 0
            self.patch_embed_point_cloud = PatchEmbed(3, cp)
        else:
            self.pm_mono = PointMapViT(cp, dec_num_heads, pm_depth)
            if variant in ("add", "ffm"):
                self.pm_smpl = PointMapViT(cp, dec_num_heads, pm_depth)
        if variant == "ffm":
            self.ffm1 = FFM(ce, cp, ffm_heads)
            self.ffm2 = FFM(ce, cp, ffm_heads)
        self.dec_blocks_pc = nn.ModuleList([Block(cp, dec_num_heads) for _ in range(self.n_pc)])
        self.zero_convs = nn.ModuleList([zero_conv(cp, cd) for _ in range(self.n_pc + 1)])
        if variant == "add":
            self.dec_blocks_pc_smpl = nn.ModuleList([Block(cp, dec_num_heads) for _ in range(self.n_pc)])
            self.zero_convs_smpl = nn.ModuleList([zero_conv(cp, cd) for _ in range(self.n_pc + 1)])

    # ---- pieces -------------------------------------------------------------------------------
    def encode(self, img, pos):
        x = self.patch_embed(img)
        for blk in self.enc_blocks:
            x = blk(x, pos)
        return self.enc_norm(x)

    def point_tokens(self, pts, pos, which):
        """pts [B,H,W,3] channels-last -> permute to [B,3,H,W] (docs/model.md §10.1 step 5)."""
        x = pts.permute(0, 3, 1, 2)
        if self.variant == "align3r":
            return self.patch_embed_point_cloud(x)
        return getattr(self, which)(x, pos)

    # ---- forward ------------------------------------------------------------------------------
    def forward(self, img1, img2, pts_mono1=None, pts_mono2=None, pts_smpl1=None, pts_smpl2=None):
        """Returns a dict of outputs and intermediates (with batch dim)."""
        B, _, H1, W1 = img1.shape
        _, _, H2, W2 = img2.shape
        pos1 = positions(H1 // PATCH, W1 // PATCH)
        pos2 = positions(H2 // PATCH, W2 // PATCH)
        out = {}
        e1, e2 = self.encode(img1, pos1), self.encode(img2, pos2)
        out["view1.enc.out"], out["view2.enc.out"] = e1, e2

        d1, d2 = self.decoder_embed(e1), self.decoder_embed(e2)
        out["view1.dec.embed"], out["view2.dec.embed"] = d1, d2
        f1, f2 = d1, d2

        v = self.variant
        P = Ps = None  # point chains, one batch [2B, N, Cp] (views must share a grid here)
        if v != "dust3r":
            assert pos1.shape == pos2.shape and torch.equal(pos1, pos2)
            pos_pc = pos1
            fm1 = self.point_tokens(pts_mono1, pos1, "pm_mono")
            fm2 = self.point_tokens(pts_mono2, pos2, "pm_mono")
            out["view1.pm_mono"], out["view2.pm_mono"] = fm1, fm2
            p0_1, p0_2 = fm1, fm2
            if v in ("add", "ffm"):
                fs1 = self.point_tokens(pts_smpl1, pos1, "pm_smpl")
                fs2 = self.point_tokens(pts_smpl2, pos2, "pm_smpl")
                out["view1.pm_smpl"], out["view2.pm_smpl"] = fs1, fs2
            if v == "ffm":
                for V, ffm, E, fm, fs in ((1, self.ffm1, e1, fm1, fs1), (2, self.ffm2, e2, fm2, fs2)):
                    cross, gate, fused = ffm(E, fm, fs)
                    out[f"view{V}.ffm.cross"], out[f"view{V}.ffm.gate"] = cross, gate
                    out[f"view{V}.ffm.fused"] = fused
                p0_1, p0_2 = out["view1.ffm.fused"], out["view2.ffm.fused"]
            P = torch.cat([p0_1, p0_2], dim=0)
            f1 = f1 + apply_zero_conv(self.zero_convs[0], P[:B])
            f2 = f2 + apply_zero_conv(self.zero_convs[0], P[B:])
            if v == "add":
                Ps = torch.cat([fs1, fs2], dim=0)
                f1 = f1 + apply_zero_conv(self.zero_convs_smpl[0], Ps[:B])
                f2 = f2 + apply_zero_conv(self.zero_convs_smpl[0], Ps[B:])
        out["view1.dec.inject0"], out["view2.dec.inject0"] = f1, f2
        entries1, entries2 = [e1], [e2]  # the DPT head's inputs (docs/model.md §15.6)

        for l in range(self.dec_depth):
            g1 = self.dec_blocks[l](f1, f2, pos1, pos2)
            g2 = self.dec_blocks2[l](f2, f1, pos2, pos1)
            if l < self.n_pc:
                P = self.dec_blocks_pc[l](P, pos_pc)
                out[f"view1.pc.block{l}"], out[f"view2.pc.block{l}"] = P[:B], P[B:]
                g1 = g1 + apply_zero_conv(self.zero_convs[l + 1], P[:B])
                g2 = g2 + apply_zero_conv(self.zero_convs[l + 1], P[B:])
                if v == "add":
                    Ps = self.dec_blocks_pc_smpl[l](Ps, pos_pc)
                    out[f"view1.pcs.block{l}"], out[f"view2.pcs.block{l}"] = Ps[:B], Ps[B:]
                    g1 = g1 + apply_zero_conv(self.zero_convs_smpl[l + 1], Ps[:B])
                    g2 = g2 + apply_zero_conv(self.zero_convs_smpl[l + 1], Ps[B:])
            f1, f2 = g1, g2
            out[f"view1.dec.block{l}"], out[f"view2.dec.block{l}"] = f1, f2
            entries1.append(f1)
            entries2.append(f2)

        o1, o2 = self.dec_norm(f1), self.dec_norm(f2)
        out["view1.dec.out"], out["view2.dec.out"] = o1, o2

        if self.head_type == "linear":
            feat1, raw1 = self.downstream_head1(o1, H1, W1)
            feat2, raw2 = self.downstream_head2(o2, H2, W2)
            out["view1.head.proj"], out["view2.head.proj"] = feat1, feat2
        else:
            entries1[-1], entries2[-1] = o1, o2
            raw1 = self.downstream_head1(entries1, H1, W1)
            raw2 = self.downstream_head2(entries2, H2, W2)
        out["view1.head.raw"], out["view2.head.raw"] = raw1, raw2
        pts1, conf1 = postprocess(raw1)
        pts2, conf2 = postprocess(raw2)
        out["view1.pts3d"], out["view1.conf"] = pts1, conf1
        out["view2.pts3d_in_other_view"], out["view2.conf"] = pts2, conf2
        return out


def model_from_config(cfg: dict, variant: str | None = None) -> Model:
    """cfg: the HF-style config dict. variant defaults to cfg['fusion'] if present, else 'dust3r'."""
    if variant is None:
        variant = cfg.get("fusion", "dust3r")
    return Model(cfg["enc_embed_dim"], cfg["enc_depth"], cfg["enc_num_heads"], cfg["dec_embed_dim"],
                 cfg["dec_depth"], cfg["dec_num_heads"], variant=variant, pm_depth=cfg.get("pm_depth", 0),
                 head_type=cfg.get("head_type", "linear"))


def detect_variant(keys) -> tuple[str, int]:
    """docs/model.md §14.3: (variant, pm_depth) from checkpoint key names."""
    keys = list(keys)
    if any(k.startswith("ffm1.") for k in keys):
        v = "ffm"
    elif any(k.startswith("dec_blocks_pc_smpl.") for k in keys):
        v = "add"
    elif any(k.startswith("pm_mono.") for k in keys):
        v = "none"
    elif any(k.startswith("patch_embed_point_cloud.") for k in keys):
        v = "align3r"
    else:
        v = "dust3r"
    idx = {int(k.split(".")[2]) for k in keys if k.startswith("pm_mono.blocks.")}
    return v, len(idx)


def load_case(case_dir: str, dtype=torch.float64) -> Model:
    """Build + load a model from an HF-style folder (config.json + model.safetensors)."""
    import json
    import os

    from safetensors.torch import load_file

    cfg = json.load(open(os.path.join(case_dir, "config.json")))
    sd = canonical_keys(load_file(os.path.join(case_dir, "model.safetensors")))
    variant, pm_depth = detect_variant(sd)
    if variant == "none" and pm_depth == 0 and "patch_embed_point_cloud.proj.weight" in sd:
        variant = "align3r"
    cfg = dict(cfg, pm_depth=pm_depth)
    m = model_from_config(cfg, variant)
    m.load_state_dict(sd, strict=True)
    return m.to(dtype).eval()
