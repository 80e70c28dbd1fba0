"""Fish2Mesh: Swin backbone without relative position bias, EPE, multi-task SMPL heads.

Graph contract (ARCHITECTURE.md "Model graph"): `forward(image [B,3,H,W], epe [B,T,C])
-> params [B,157]` = 24 rotations in 6D (columns a1, a2 of R; joint 0 the global
orientation in the camera frame), 10 betas, `cam_t_m`. The EPE is an *input* of the
graph: the runtime gathers `POS[index]` once per lens and feeds it as a constant, so the
learned table `POS` lives in this module (`epe_table`) and is looked up by `epe_tensor()`
outside `forward` during training as well (same code path as the runtime).

Variants:
* `paper`: patch 2, C 48, depths 2,2,6,2, heads 3,6,12,24, window 7, 224x224 (the
  official code's configuration, with the paper's sphere EPE).
* `edge`: the real-time configuration chosen by tract latency (docs/model.md).
* `edge-no-epe`, `edge-learned-2d-pe`: the ablations (EPE input kept in the graph so
  every variant has the same I/O; for `none` the runtime feeds zeros).
* `tiny`: the edge structure at 32x32, C 16, two stages (the tests' model; not trained).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from .contract import N_BETAS, N_JOINTS, N_PARAMS, OUTPUT_ERROR_MM, OUTPUT_JOINTS_AUX, OUTPUT_PARAMS
from .epe import epe_index


@dataclasses.dataclass(frozen=True)
class Config:
    variant: str
    input_hw: tuple[int, int]
    patch: int
    dim: int
    depths: tuple[int, ...]
    heads: tuple[int, ...]
    window: int
    mlp_ratio: float = 4.0
    drop_path: float = 0.1
    epe: str = "sphere"  # sphere | learned2d | none
    epe_bins: int = 16
    fov_deg: tuple[float, float] = (180.0, 180.0)
    # Heads: the final map is average-pooled to head_grid x head_grid cells (0: one global
    # mean), each cell reduced to head_cell_dim channels, and flattened, so the heads see
    # where in the view the features are (a global mean alone learned far slower here).
    head_grid: int = 0
    head_cell_dim: int = 32
    # Auxiliary heads (training signal; `aux_joints` is also exported as the graph's second
    # output `joints_aux`, which the runtime turns into a confidence, PROTOCOL.md):
    # * aux_joints: the 24 joints relative to the pelvis, camera axes, metres, regressed
    #   directly from the head features;
    # * aux_heatmap_stage: the stage whose token grid gets 24 per-joint heatmaps, read out
    #   by a soft-argmax as equirect (u, v) in [0, 1] (-1: none). Training only: dropped at
    #   export.
    aux_joints: bool = False
    aux_heatmap_stage: int = -1
    # Patch embedding: "patch" (one patch x patch conv, as Swin) or "conv" (a convolutional
    # stem of stride-2 3x3 convolutions down to the same token grid: local edges before the
    # first attention, which learns far faster from scratch on few images; same token grid,
    # the EPE is added after it exactly as before).
    stem: str = "patch"
    # Per-joint pooling of the final map: 24 learned attention maps over the final tokens
    # (softmax over tokens), each pooling a joint's feature and read out by a soft-argmax as
    # the joint's equirect (u, v), supervised like the heatmaps; the pooled features join the
    # grid features in the heads (0: off).
    joint_pool_dim: int = 0
    # Error head (0: off): an MLP of this width on the heads' features (detached: it never
    # changes the pose) and the per-joint pooling maps' peak, entropy and soft-argmax
    # position, regressing the log of the
    # frame's own MPJPE; trained after the pose on the frozen model (`train_conf.py`) and
    # exported as the graph's output `error_mm`, the runtime's confidence (PROTOCOL.md).
    err_head_dim: int = 0

    @property
    def tokens_hw(self) -> tuple[int, int]:
        return self.input_hw[0] // self.patch, self.input_hw[1] // self.patch

    @property
    def n_tokens(self) -> int:
        th, tw = self.tokens_hw
        return th * tw


def _edge(**kw) -> Config:
    # Chosen by tract latency on this machine (docs/model.md): 128x128, patch 4, C 32,
    # three stages (2, 2, 6) at 32x32 / 16x16 / 8x8 tokens, window 4 (divides every stage).
    base = dict(variant="edge", input_hw=(128, 128), patch=4, dim=32, depths=(2, 2, 6),
                heads=(1, 2, 4), window=4, drop_path=0.05, epe="sphere", epe_bins=16, head_grid=4,
                aux_joints=True, aux_heatmap_stage=1)
    base.update(kw)
    return Config(**base)


VARIANTS: dict[str, Config] = {
    "paper": Config(variant="paper", input_hw=(224, 224), patch=2, dim=48, depths=(2, 2, 6, 2),
                    heads=(3, 6, 12, 24), window=7, drop_path=0.2, epe="sphere", epe_bins=16, head_grid=7),
    "edge": _edge(),
    "edge-no-epe": _edge(variant="edge-no-epe", epe="none"),
    "edge-learned-2d-pe": _edge(variant="edge-learned-2d-pe", epe="learned2d"),
    # the edge structure at toy size, for the tests and smoke runs (seconds on one core)
    "tiny": _edge(variant="tiny", input_hw=(32, 32), dim=16, depths=(2, 2), heads=(1, 2), drop_path=0.0,
                  epe_bins=4, head_grid=2),
}


def config_with(cfg: Config, **kw) -> Config:
    return dataclasses.replace(cfg, **kw)


class DropPath(nn.Module):
    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, x):
        if not self.training or self.p == 0.0:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


def shifted_window_mask(h: int, w: int, ws: int, shift: int) -> torch.Tensor:
    """Swin's SW-MSA mask `[nW, ws*ws, ws*ws]`: 0 within a region, -100 across regions."""
    img = torch.zeros(1, h, w, 1)
    cnt = 0
    for hs in (slice(0, -ws), slice(-ws, -shift), slice(-shift, None)):
        for wsl in (slice(0, -ws), slice(-ws, -shift), slice(-shift, None)):
            img[:, hs, wsl, :] = cnt
            cnt += 1
    win = img.view(1, h // ws, ws, w // ws, ws, 1).permute(0, 1, 3, 2, 4, 5).reshape(-1, ws * ws)
    diff = win.unsqueeze(1) - win.unsqueeze(2)
    return torch.where(diff != 0, torch.tensor(-100.0), torch.tensor(0.0))


class WindowAttention(nn.Module):
    """(S)W-MSA without the relative position bias (paper eq. 7).

    `fused = True` (the training default, `set_fused`) computes the same attention with
    `F.scaled_dot_product_attention`, one fused kernel instead of matmul, add, softmax,
    matmul; the exported graph keeps the explicit form, which tract optimises (same
    weights, equal outputs to float rounding: `tests/test_model.py`)."""

    fused = False

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, mask):  # x [nWB, N, C], mask [nW, heads, N, N] or None
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        if self.fused:
            if mask is not None:  # [b, heads, n, n] as [B, nW * heads, n, n] + broadcast mask
                nw = mask.shape[0]
                q, k, v = (t.reshape(b // nw, nw * self.heads, n, c // self.heads) for t in (q, k, v))
                m = mask.reshape(1, nw * self.heads, n, n).to(q.dtype)
                y = F.scaled_dot_product_attention(q, k, v, attn_mask=m, scale=self.scale)
                y = y.reshape(b, self.heads, n, c // self.heads)
            else:
                y = F.scaled_dot_product_attention(q, k, v, scale=self.scale)
            return self.proj(y.transpose(1, 2).reshape(b, n, c))
        attn = (q * self.scale) @ k.transpose(-2, -1)
        if mask is not None:  # [nW, heads, N, N], pre-expanded: a same-shape Add in tract
            nw = mask.shape[0]
            attn = attn.view(b // nw, nw, self.heads, n, n) + mask.unsqueeze(0)
            attn = attn.view(b, self.heads, n, n)
        attn = attn.softmax(dim=-1)
        y = (attn @ v).transpose(1, 2).reshape(b, n, c)
        return self.proj(y)


class SwinBlock(nn.Module):
    def __init__(self, dim, heads, res_hw, window, shift, mlp_ratio, drop_path):
        super().__init__()
        h, w = res_hw
        if min(h, w) <= window:  # window covers the map: no shift (as in Swin)
            window, shift = min(h, w), 0
        if h % window or w % window:
            raise ValueError(f"window {window} must divide the stage resolution {res_hw}")
        self.res_hw, self.window, self.shift = res_hw, window, shift
        self.norm1 = nn.LayerNorm(dim)
        self.attn = WindowAttention(dim, heads)
        self.drop_path = DropPath(drop_path)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)
        if shift > 0:
            m = shifted_window_mask(h, w, window, shift)
            m = m.unsqueeze(1).expand(-1, heads, -1, -1).contiguous()
            self.register_buffer("attn_mask", m, persistent=False)
        else:
            self.attn_mask = None

    def forward(self, x):  # [B, L, C]
        h, w = self.res_hw
        ws, s = self.window, self.shift
        b, l, c = x.shape
        y = self.norm1(x).view(b, h, w, c)
        if s:
            y = torch.roll(y, shifts=(-s, -s), dims=(1, 2))
        y = y.view(b, h // ws, ws, w // ws, ws, c).permute(0, 1, 3, 2, 4, 5).reshape(-1, ws * ws, c)
        y = self.attn(y, self.attn_mask)
        y = y.view(b, h // ws, w // ws, ws, ws, c).permute(0, 1, 3, 2, 4, 5).reshape(b, h, w, c)
        if s:
            y = torch.roll(y, shifts=(s, s), dims=(1, 2))
        x = x + self.drop_path(y.reshape(b, l, c))
        x = x + self.drop_path(self.fc2(F.gelu(self.fc1(self.norm2(x)))))
        return x


class PatchMerging(nn.Module):
    """2x2 neighbouring tokens -> 4C -> LN -> Linear to 2C (halves space, doubles channels)."""

    def __init__(self, dim, res_hw):
        super().__init__()
        self.res_hw = res_hw
        self.norm = nn.LayerNorm(4 * dim)
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)

    def forward(self, x):
        h, w = self.res_hw
        b, l, c = x.shape
        x = x.view(b, h // 2, 2, w // 2, 2, c).permute(0, 1, 3, 4, 2, 5).reshape(b, (h // 2) * (w // 2), 4 * c)
        return self.reduction(self.norm(x))


class Fish2Mesh(nn.Module):
    def __init__(self, cfg: Config):
        super().__init__()
        self.cfg = cfg
        c = cfg.dim
        th, tw = cfg.tokens_hw
        if cfg.stem == "patch":
            self.patch_embed = nn.Conv2d(3, c, kernel_size=cfg.patch, stride=cfg.patch)
        elif cfg.stem == "conv":
            n2 = int(round(math.log2(cfg.patch)))
            if 2 ** n2 != cfg.patch or n2 < 1:
                raise ValueError(f"stem conv needs a power-of-two patch, got {cfg.patch}")
            layers, cin = [], 3
            for i in range(n2):
                cout = c if i == n2 - 1 else max(8, c >> (n2 - 1 - i))
                layers.append(nn.Conv2d(cin, cout, 3, stride=2, padding=1))
                if i < n2 - 1:
                    layers.append(nn.GELU())
                cin = cout
            self.patch_embed = nn.Sequential(*layers)
        else:
            raise ValueError(f"stem {cfg.stem!r}: expected patch | conv")
        self.embed_norm = nn.LayerNorm(c)
        # The learned position table (the graph's unused initializer `fish2mesh.epe_table`).
        if cfg.epe == "sphere":
            self.epe_table = nn.Parameter(torch.randn(cfg.epe_bins ** 3, c) * 0.02)
            idx = epe_index(cfg.input_hw, cfg.patch, cfg.fov_deg, cfg.epe_bins).astype(np.int64)
            self.register_buffer("epe_idx", torch.from_numpy(idx), persistent=False)
        elif cfg.epe == "learned2d":
            self.epe_table = nn.Parameter(torch.randn(cfg.n_tokens, c) * 0.02)
            self.register_buffer("epe_idx", torch.arange(cfg.n_tokens), persistent=False)
        elif cfg.epe == "none":
            self.epe_table = None
        else:
            raise ValueError(f"epe {cfg.epe!r}: expected sphere | learned2d | none")

        n_blocks = sum(cfg.depths)
        dpr = [cfg.drop_path * i / max(n_blocks - 1, 1) for i in range(n_blocks)]
        self.stages = nn.ModuleList()
        self.merges = nn.ModuleList()
        res, dim, k = (th, tw), c, 0
        for si, (depth, heads) in enumerate(zip(cfg.depths, cfg.heads)):
            blocks = nn.Sequential(*[
                SwinBlock(dim, heads, res, cfg.window, 0 if i % 2 == 0 else cfg.window // 2,
                          cfg.mlp_ratio, dpr[k + i]) for i in range(depth)])
            k += depth
            self.stages.append(blocks)
            if si < len(cfg.depths) - 1:
                self.merges.append(PatchMerging(dim, res))
                res, dim = (res[0] // 2, res[1] // 2), dim * 2
        self.norm = nn.LayerNorm(dim)
        self.feat_dim = dim
        self.final_hw = res
        hid = 4 * dim // 2
        if cfg.head_grid:
            g = cfg.head_grid
            if res[0] % g or res[1] % g:
                raise ValueError(f"head_grid {g} must divide the final map {res}")
            self.cell = nn.Linear(dim, cfg.head_cell_dim)
            n_in = g * g * cfg.head_cell_dim
        else:
            self.cell = None
            n_in = dim
        if cfg.joint_pool_dim:
            self.joint_logits = nn.Linear(dim, N_JOINTS)
            self.joint_feat = nn.Linear(dim, cfg.joint_pool_dim)
            n_in += N_JOINTS * cfg.joint_pool_dim
            fh, fw = res
            gv, gu = torch.meshgrid((torch.arange(fh) + 0.5) / fh, (torch.arange(fw) + 0.5) / fw, indexing="ij")
            self.register_buffer("pool_uv", torch.stack([gu.reshape(-1), gv.reshape(-1)], -1), persistent=False)
        else:
            self.joint_logits = None
        self.trunk = nn.Sequential(nn.Linear(n_in, hid), nn.GELU())
        # Multi-task heads on the pooled features.
        self.head_orient = nn.Linear(hid, 6)
        self.head_pose = nn.Linear(hid, (N_JOINTS - 1) * 6)
        self.head_betas = nn.Linear(hid, N_BETAS)
        self.head_cam = nn.Linear(hid, 3)
        self.head_joints = nn.Linear(hid, N_JOINTS * 3) if cfg.aux_joints else None
        if cfg.err_head_dim:
            n_err = hid + (4 * N_JOINTS if cfg.joint_pool_dim else 0)
            self.err_head = nn.Sequential(nn.Linear(n_err, cfg.err_head_dim), nn.GELU(),
                                          nn.Linear(cfg.err_head_dim, 1))
        else:
            self.err_head = None
        if cfg.aux_heatmap_stage >= 0:
            hs = cfg.aux_heatmap_stage
            if hs >= len(cfg.depths):
                raise ValueError(f"aux_heatmap_stage {hs}: the model has {len(cfg.depths)} stages")
            sh, sw = th >> hs, tw >> hs
            self.heat = nn.Linear(c << hs, N_JOINTS)
            # token centres of that stage as equirect (u, v) in [0, 1]
            gv, gu = torch.meshgrid((torch.arange(sh) + 0.5) / sh, (torch.arange(sw) + 0.5) / sw, indexing="ij")
            self.register_buffer("heat_uv", torch.stack([gu.reshape(-1), gv.reshape(-1)], -1), persistent=False)
        else:
            self.heat = None
        # What forward returns: `params` only, or (`params`, `joints_aux`) for export with
        # the confidence output; training uses `forward_train`.
        self.export_aux = cfg.aux_joints
        self._init()

    def _init(self):
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        ident6 = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
        with torch.no_grad():
            for head in (self.head_orient, self.head_pose, self.head_betas, self.head_cam, self.head_joints):
                if head is not None:
                    head.weight.mul_(0.1)
            self.head_orient.bias.copy_(ident6)
            self.head_pose.bias.copy_(ident6.repeat(N_JOINTS - 1))

    def set_mean_params(self, orient6: torch.Tensor, cam_t_m: torch.Tensor, joints_rel_m: torch.Tensor | None = None):
        """HMR-style mean-parameter initialisation of the head biases from the training set."""
        with torch.no_grad():
            self.head_orient.bias.copy_(orient6)
            self.head_cam.bias.copy_(cam_t_m)
            if joints_rel_m is not None and self.head_joints is not None:
                self.head_joints.bias.copy_(joints_rel_m.reshape(-1))

    def epe_tensor(self) -> torch.Tensor:
        """`POS[index]` as `[1, T, C]` (zeros for `none`): what the runtime feeds as `epe`."""
        if self.epe_table is None:
            return torch.zeros(1, self.cfg.n_tokens, self.cfg.dim, device=next(self.parameters()).device)
        return self.epe_table[self.epe_idx].unsqueeze(0)

    def output_names(self) -> list[str]:
        """The graph's outputs, in order: `params`, then `joints_aux` and `error_mm` when
        the model has those heads."""
        names = [OUTPUT_PARAMS]
        if self.export_aux and self.head_joints is not None:
            names.append(OUTPUT_JOINTS_AUX)
        if self.err_head is not None:
            names.append(OUTPUT_ERROR_MM)
        return names

    def forward(self, image, epe):
        out = self.forward_train(image, epe, heat=False)
        names = self.output_names()
        if len(names) == 1:
            return out["params"]
        return tuple(out["log_err_mm"].exp() if k == OUTPUT_ERROR_MM else out[k] for k in names)

    def forward_train(self, image, epe, heat: bool = True) -> dict[str, torch.Tensor]:
        """`params` [B,157]; `joints_aux` [B,24,3] (pelvis-relative, metres) when the
        model has that head; `heat_uv` [B,24,2] (soft-argmax equirect u, v in [0, 1])
        when asked and the model has the heatmap head."""
        res: dict[str, torch.Tensor] = {}
        x = self.patch_embed(image).flatten(2).transpose(1, 2)  # [B, T, C]
        x = self.embed_norm(x) + epe
        for i, stage in enumerate(self.stages):
            x = stage(x)
            if heat and self.heat is not None and i == self.cfg.aux_heatmap_stage:
                logits = self.heat(x).float()  # [B, L, 24]
                prob = logits.softmax(dim=1)
                res["heat_uv"] = torch.einsum("blj,lk->bjk", prob, self.heat_uv)
            if i < len(self.merges):
                x = self.merges[i](x)
        x = self.norm(x)
        b = x.shape[0]
        if self.cell is None:
            feats = [x.mean(dim=1)]
        else:
            g = self.cfg.head_grid
            (h, w), c = self.final_hw, x.shape[2]
            xg = x.view(b, g, h // g, g, w // g, c).mean(dim=(2, 4))  # [B, g, g, C]
            feats = [self.cell(xg).reshape(b, -1)]
        att = None
        if self.joint_logits is not None:
            att = self.joint_logits(x).transpose(1, 2).softmax(dim=-1)  # [B, 24, L]
            feats.append((att @ self.joint_feat(x)).reshape(b, -1))  # [B, 24 * d]
            if heat:
                res["pool_uv"] = att.float() @ self.pool_uv  # [B, 24, 2]
        f = self.trunk(feats[0] if len(feats) == 1 else torch.cat(feats, dim=1))
        if self.err_head is not None:
            if att is None:
                z = f.detach()
            else:  # per joint: the pooling map's peak and entropy, and where it points (u, v)
                a = att.detach()
                ent = -(a * (a + 1e-9).log()).sum(-1)
                z = torch.cat([f.detach(), a.amax(dim=-1), ent, (a @ self.pool_uv).reshape(b, -1)], dim=1)
            res["err_in"] = z
            res["log_err_mm"] = self.err_head(z).view(-1, 1)  # [B, 1]
        res["params"] = torch.cat([self.head_orient(f), self.head_pose(f), self.head_betas(f), self.head_cam(f)], dim=1)
        if self.head_joints is not None:
            res["joints_aux"] = self.head_joints(f).view(-1, N_JOINTS, 3)
        return res


def set_fused(model: nn.Module, on: bool) -> None:
    """Fused (training) or explicit (export) attention, same weights."""
    for m in model.modules():
        if isinstance(m, WindowAttention):
            m.fused = on


def build(variant: str, **overrides) -> Fish2Mesh:
    cfg = VARIANTS[variant]
    if overrides:
        cfg = config_with(cfg, **overrides)
    return Fish2Mesh(cfg)


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def macs(cfg: Config) -> int:
    """Multiply-accumulates of one image (matmuls and the patch conv)."""
    th, tw = cfg.tokens_hw
    c = cfg.dim
    total = th * tw * c * 3 * cfg.patch ** 2
    res = (th, tw)
    for si, depth in enumerate(cfg.depths):
        l = res[0] * res[1]
        ws = min(cfg.window, min(res))
        n = ws * ws
        per = l * c * 3 * c + l * c * c + 2 * l * n * c + 2 * l * c * int(c * cfg.mlp_ratio)
        total += depth * per
        if si < len(cfg.depths) - 1:
            res = (res[0] // 2, res[1] // 2)
            total += res[0] * res[1] * 4 * c * 2 * c
            c *= 2
    return total
