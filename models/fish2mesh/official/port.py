"""The authors' Fish2Mesh network (`EgoHMR_pos`), written again for this project.

A port for inference and export only: the same parameters under the same state_dict
names as the official checkpoint, the same arithmetic, written for a fixed-shape ONNX
graph (batch 1 at export, no data-dependent control flow). Read from the official
repository (Santa-Clara-Imaginarium-Lab/Fish2Mesh-Human-Mesh-Recovery, 19f6971); no code
is copied from it. What the official forward does, and how this port matches it:

- input `[B, 3, 224, 224]`, ImageNet-normalised, plus the learned `pos_embedding`
  `[3, 224, 224]` (added to the image, broadcast over the batch);
- `patch_embed`: Conv2d(3, C, k=p, s=p) then LayerNorm over channels;
- 4 stages of Swin blocks (window 7, shift 3 on odd blocks, no relative position bias:
  the official attention keeps the bias table in the state_dict but never adds it);
  stages 0-2 end with patch merging (the 2x2 neighbours concatenated in the order
  (0,0), (1,0), (0,1), (1,1) as (row, col), LayerNorm(4C), Linear(4C, 2C, no bias));
- the shifted-window mask quirk: the official `calculate_attention_mask` returns the
  raw differences of the region ids (`id[key] - id[query]`, small integers), not the
  -100 / 0 mask it also computes; those integers are added to the logits. Reproduced;
- head: the last stage's `[14, 14, 8C]` map through conv3x3 8C -> 2C, GELU,
  conv3x3 2C -> C/2, GELU, conv3x3 C/2 -> 2, flattened (channel-major) to 392, then
  Linear(392, 229) = 9 global orientation + 207 body pose (row-major raw 3x3 matrices,
  not orthonormalised) + 10 betas + 3 `pred_cam`;
- GELU is the exact (erf) one, LayerNorm eps 1e-5, attention scale head_dim^-0.5.

The SMPL layer of the official model (`smpl_model.*` buffers) is not part of the port:
the runtime's joint decoder does that job with the user's own body model.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from ..contract import N_ROTMAT229 as N_OUT  # the output's layout: contract.ROTMAT229_SLICES



@dataclass(frozen=True)
class OfficialConfig:
    """Architecture hyper-parameters. `FULL` is the authors' published configuration."""
    img: int = 224
    patch: int = 2
    embed_dim: int = 48
    depths: tuple = (2, 2, 6, 2)
    heads: tuple = (3, 6, 12, 24)
    window: int = 7
    mlp_ratio: float = 4.0

    def validate(self):
        n = len(self.depths)
        if n != len(self.heads) or n < 1:
            raise ValueError(f"depths {self.depths} and heads {self.heads}: expected the same length >= 1")
        side = self.img // self.patch
        for i in range(n):
            if side % self.window:
                raise ValueError(f"stage {i}: map side {side} is not a multiple of window {self.window} "
                                 "(the official code pads; this port supports the unpadded sizes only)")
            dim = self.embed_dim * 2 ** i
            if dim % self.heads[i]:
                raise ValueError(f"stage {i}: dim {dim} not divisible by heads {self.heads[i]}")
            if i < n - 1:
                side //= 2
        if side != self.head_side:
            raise ValueError(f"final map side {side}: the official head expects {self.head_side}")
        if self.embed_dim % 2:
            raise ValueError(f"embed_dim {self.embed_dim}: expected an even number (head conv C/2)")

    @property
    def head_side(self) -> int:
        return 14

    def stage_side(self, i: int) -> int:
        return self.img // self.patch // 2 ** i

    def as_dict(self) -> dict:
        d = asdict(self)
        d["depths"], d["heads"] = list(self.depths), list(self.heads)
        return d


FULL = OfficialConfig()
# Same code path and key layout (four stages, shifted windows in each, patch merging,
# the same head), narrow and shallow: the ONNX graph the CI parity test runs.
REDUCED = OfficialConfig(embed_dim=8, depths=(2, 2, 2, 2), heads=(1, 2, 2, 4))
CONFIGS = {"full": FULL, "reduced": REDUCED}


def region_ids(side: int, window: int, shift: int) -> torch.Tensor:
    """Shifted-window region id of every token, in window-partition order: `[nW, w*w]`."""
    ids = torch.zeros(side, side)
    bounds = [(0, side - window), (side - window, side - shift), (side - shift, side)]
    k = 0
    for r0, r1 in bounds:
        for c0, c1 in bounds:
            ids[r0:r1, c0:c1] = k
            k += 1
    return partition(ids.view(1, side, side, 1), window).reshape(-1, window * window)


def window_bias(ids: torch.Tensor) -> torch.Tensor:
    """The official mask quirk: `bias[w, q, k] = id[w, k] - id[w, q]`."""
    return ids.unsqueeze(1) - ids.unsqueeze(2)


def partition(x: torch.Tensor, w: int) -> torch.Tensor:
    """`[B, H, W, C]` -> `[B * nW, w, w, C]`, windows in row-major order."""
    b, h, wd, c = x.shape
    x = x.reshape(b, h // w, w, wd // w, w, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(-1, w, w, c)


def unpartition(x: torch.Tensor, w: int, h: int, wd: int) -> torch.Tensor:
    c = x.shape[-1]
    x = x.reshape(-1, h // w, wd // w, w, w, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(-1, h, wd, c)


class PatchEmbed(nn.Module):
    def __init__(self, patch: int, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch, stride=patch)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x):  # [B, 3, H, W] -> [B, T, C], side
        x = self.proj(x)
        side = x.shape[-1]
        return self.norm(x.flatten(2).transpose(1, 2)), side


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, bias=None):  # x [B * nW, N, C]; bias [nW, N, N] or None
        bnw, n, c = x.shape
        qkv = self.qkv(x).reshape(bnw, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0] * self.scale, qkv[1], qkv[2]
        logits = q @ k.transpose(-2, -1)
        if bias is not None:
            nw = bias.shape[0]
            logits = (logits.reshape(-1, nw, self.heads, n, n) + bias.unsqueeze(1)).reshape(bnw, self.heads, n, n)
        x = (logits.softmax(-1) @ v).transpose(1, 2).reshape(bnw, n, c)
        return self.proj(x)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, dim: int, heads: int, window: int, shift: int, side: int, mlp_ratio: float):
        super().__init__()
        self.window, self.shift, self.side = window, shift, side
        self.norm1 = nn.LayerNorm(dim)
        self.attention = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        if shift:
            # The quirk: raw region-id differences, id[key] - id[query], as the bias.
            self.register_buffer("region_ids", region_ids(side, window, shift), persistent=False)
        else:
            self.region_ids = None

    def forward(self, x):  # [B, T, C]
        b, t, c = x.shape
        s, w = self.side, self.window
        h = self.norm1(x).reshape(b, s, s, c)
        if self.shift:
            h = torch.roll(h, shifts=(-self.shift, -self.shift), dims=(1, 2))
        win = partition(h, w).reshape(-1, w * w, c)
        bias = None
        if self.region_ids is not None:
            ids = self.region_ids
            bias = window_bias(ids)
        h = unpartition(self.attention(win, bias).reshape(-1, w, w, c), w, s, s)
        if self.shift:
            h = torch.roll(h, shifts=(self.shift, self.shift), dims=(1, 2))
        x = x + h.reshape(b, t, c)
        return x + self.mlp(self.norm2(x))


class Downsample(nn.Module):
    def __init__(self, dim: int, side: int):
        super().__init__()
        self.side = side
        self.norm = nn.LayerNorm(4 * dim)
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)

    def forward(self, x):
        b, t, c = x.shape
        s = self.side
        # (row, col) offsets in the order (0,0), (1,0), (0,1), (1,1): column offset major.
        x = x.reshape(b, s // 2, 2, s // 2, 2, c).permute(0, 1, 3, 4, 2, 5)
        return self.reduction(self.norm(x.reshape(b, (s // 2) ** 2, 4 * c)))


class Stage(nn.Module):
    def __init__(self, cfg: OfficialConfig, i: int):
        super().__init__()
        dim, side = cfg.embed_dim * 2 ** i, cfg.stage_side(i)
        self.blocks = nn.ModuleList(
            Block(dim, cfg.heads[i], cfg.window, 0 if j % 2 == 0 else cfg.window // 2, side, cfg.mlp_ratio)
            for j in range(cfg.depths[i]))
        self.downsample = Downsample(dim, side) if i < len(cfg.depths) - 1 else None

    def forward(self, x):
        for blk in self.blocks:
            x = blk(x)
        return self.downsample(x) if self.downsample is not None else x


class OfficialFish2Mesh(nn.Module):
    """`image [B, 3, 224, 224]` (ImageNet-normalised) -> `[B, 229]`."""

    def __init__(self, cfg: OfficialConfig = FULL):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        c = cfg.embed_dim
        self.pos_embedding = nn.Parameter(torch.zeros(3, cfg.img, cfg.img))
        self.patch_embed = PatchEmbed(cfg.patch, c)
        self.encoder_layers = nn.ModuleList(Stage(cfg, i) for i in range(len(cfg.depths)))
        top = c * 2 ** (len(cfg.depths) - 1)
        self.outputHead = nn.Sequential(
            nn.Conv2d(top, 2 * c, 3, padding=1), nn.GELU(),
            nn.Conv2d(2 * c, c // 2, 3, padding=1), nn.GELU(),
            nn.Conv2d(c // 2, 2, 3, padding=1))
        self.regressHead = nn.Linear(2 * cfg.head_side ** 2, N_OUT)

    def forward(self, image):
        x, _ = self.patch_embed(image + self.pos_embedding)
        for stage in self.encoder_layers:
            x = stage(x)
        b, t, c = x.shape
        s = self.cfg.head_side
        x = self.outputHead(x.reshape(b, s, s, c).permute(0, 3, 1, 2))
        return self.regressHead(x.reshape(b, -1))


def macs(cfg: OfficialConfig) -> int:
    """Multiply-accumulates of one 224x224 image (matmuls, convs, attention)."""
    total = 3 * cfg.patch ** 2 * cfg.embed_dim * (cfg.img // cfg.patch) ** 2
    for i, d in enumerate(cfg.depths):
        dim, side = cfg.embed_dim * 2 ** i, cfg.stage_side(i)
        t, n = side * side, cfg.window ** 2
        per = t * dim * 3 * dim + 2 * t * n * dim + t * dim * dim + 2 * t * dim * int(dim * cfg.mlp_ratio)
        total += d * per
        if i < len(cfg.depths) - 1:
            total += (t // 4) * 4 * dim * 2 * dim
    c, s = cfg.embed_dim, cfg.head_side
    top = c * 2 ** (len(cfg.depths) - 1)
    total += s * s * 9 * (top * 2 * c + 2 * c * (c // 2) + (c // 2) * 2) + 2 * s * s * N_OUT
    return total
