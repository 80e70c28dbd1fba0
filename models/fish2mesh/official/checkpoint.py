"""Reading the authors' checkpoint: weights only, every key accounted for.

The official training scripts save `{"epoch", "state_dict", "optimizer", "lr_scheduler"}`
with `torch.save` (`model/train_stage1.py`; the multi-GPU script's DDP adds a `module.`
prefix to every key). The state_dict holds:

- the network's parameters: used, mapped one to one onto `port.OfficialFish2Mesh`;
- `...attention.relative_position_bias_table` `[(2w-1)^2, heads]` and
  `...attention.relative_position_index` `[w^2, w^2]`: ignored, the official attention
  (`window_self_attention_without_pos`) stores them but never adds the bias. The table's
  second dimension still tells the head count of each stage;
- `smpl_model.*`: the SMPL body model's buffers (licensed SMPL data): ignored, dropped,
  never written to any output. The runtime uses the user's own body model instead.

Anything else, a missing key, a wrongly shaped or non-float tensor is an error naming the
key and the expected shape. The file is read with `torch.load(weights_only=True)`: a
pickle that carries code (anything but tensors, numbers, strings and containers) is
refused.
"""
from __future__ import annotations

import hashlib
import pickle
import re
from collections import OrderedDict

import torch

from .port import OfficialConfig, OfficialFish2Mesh

IGNORED_SUFFIXES = {
    "attention.relative_position_bias_table":
        "relative position bias table: stored by the official attention but never added to the logits",
    "attention.relative_position_index":
        "relative position index buffer: only indexes the unused bias table",
}
SMPL_PREFIX = "smpl_model."
SMPL_REASON = "SMPL body-model buffers (licensed SMPL data): dropped, never written out; the runtime uses your own body model"


class CheckpointError(ValueError):
    """A checkpoint that cannot be imported; the message names the file and the key."""


def _shape(t) -> str:
    return "[" + ", ".join(str(d) for d in t) + "]"


def read_state_dict(path: str) -> tuple[OrderedDict, dict]:
    """Load `path` with weights_only=True; return (state_dict, info)."""
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise CheckpointError(
            f"{path}: refused: the pickle holds more than plain tensors and containers "
            f"(torch.load weights_only=True said: {str(e).splitlines()[0]}). "
            "A checkpoint must not carry code; re-save its state_dict alone.") from None
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such file") from None
    except (RuntimeError, EOFError, OSError) as e:
        raise CheckpointError(f"{path}: not a PyTorch checkpoint: {str(e).splitlines()[0]}") from None
    info = {}
    if isinstance(obj, dict) and "state_dict" in obj:
        info = {k: obj[k] for k in ("epoch",) if k in obj}
        info["containers"] = sorted(str(k) for k in obj.keys())
        sd = obj["state_dict"]
    else:
        sd = obj
    if not isinstance(sd, dict):
        raise CheckpointError(f"{path}: expected a dict with key `state_dict` (or a state_dict), found {type(sd).__name__}")
    keys = list(sd.keys())
    if keys and all(isinstance(k, str) and k.startswith("module.") for k in keys):
        sd = OrderedDict((k[len("module."):], v) for k, v in sd.items())
        info["stripped_prefix"] = "module."
    for k, v in sd.items():
        if not isinstance(k, str):
            raise CheckpointError(f"{path}: state_dict key {k!r}: expected a string")
        if not isinstance(v, torch.Tensor):
            raise CheckpointError(f"{path}: key `{k}`: expected a tensor, found {type(v).__name__}")
    return OrderedDict(sd), info


def infer_config(sd: dict, path: str = "checkpoint") -> OfficialConfig:
    """Architecture from the tensors' shapes (the bias tables carry the head counts)."""
    def need(key):
        if key not in sd:
            raise CheckpointError(f"{path}: missing key `{key}` (needed to read the architecture)")
        return sd[key]
    w = need("patch_embed.proj.weight")
    if w.dim() != 4 or w.shape[1] != 3 or w.shape[2] != w.shape[3]:
        raise CheckpointError(f"{path}: key `patch_embed.proj.weight`: expected [C, 3, p, p], found {_shape(w.shape)}")
    embed, patch = int(w.shape[0]), int(w.shape[2])
    img = int(need("pos_embedding").shape[-1])
    stages = sorted({int(m.group(1)) for k in sd for m in [re.match(r"encoder_layers\.(\d+)\.", k)] if m})
    if not stages or stages != list(range(len(stages))):
        raise CheckpointError(f"{path}: encoder_layers.*: expected stages 0..n-1, found {stages}")
    depths, heads, window = [], [], None
    for i in stages:
        blocks = sorted({int(m.group(1)) for k in sd for m in [re.match(rf"encoder_layers\.{i}\.blocks\.(\d+)\.", k)] if m})
        if not blocks or blocks != list(range(len(blocks))):
            raise CheckpointError(f"{path}: encoder_layers.{i}.blocks.*: expected blocks 0..n-1, found {blocks}")
        depths.append(len(blocks))
        key = f"encoder_layers.{i}.blocks.0.attention.relative_position_bias_table"
        if key in sd:
            t = sd[key]
            heads.append(int(t.shape[-1]))
            window = int(round((t.shape[0] ** 0.5 + 1) / 2))
        else:  # no table: fall back to the official head width of 16
            heads.append(max(1, embed * 2 ** i // 16))
    hidden = need("encoder_layers.0.blocks.0.mlp.fc1.weight").shape[0]
    cfg = OfficialConfig(img=img, patch=patch, embed_dim=embed, depths=tuple(depths), heads=tuple(heads),
                         window=window or 7, mlp_ratio=hidden / embed)
    try:
        cfg.validate()
    except ValueError as e:
        raise CheckpointError(f"{path}: the tensors describe an unsupported architecture: {e}") from None
    return cfg


def expected_ignored(cfg: OfficialConfig) -> dict[str, tuple[list[int], str]]:
    out = {}
    n = cfg.window ** 2
    for i, d in enumerate(cfg.depths):
        for j in range(d):
            p = f"encoder_layers.{i}.blocks.{j}."
            out[p + "attention.relative_position_bias_table"] = (
                [(2 * cfg.window - 1) ** 2, cfg.heads[i]], IGNORED_SUFFIXES["attention.relative_position_bias_table"])
            out[p + "attention.relative_position_index"] = ([n, n], IGNORED_SUFFIXES["attention.relative_position_index"])
    return out


def map_state_dict(sd: dict, cfg: OfficialConfig, path: str = "checkpoint") -> tuple[OfficialFish2Mesh, dict]:
    """The port with the checkpoint's weights, and a report of every key's fate."""
    model = OfficialFish2Mesh(cfg)
    want = model.state_dict()
    ignored_spec = expected_ignored(cfg)
    used, ignored, smpl = [], {}, []
    missing = [k for k in want if k not in sd]
    if missing:
        k = missing[0]
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise CheckpointError(f"{path}: missing key `{k}` (expected float {_shape(want[k].shape)}){more}")
    new = OrderedDict()
    for k, v in sd.items():
        if k in want:
            if tuple(v.shape) != tuple(want[k].shape):
                raise CheckpointError(f"{path}: key `{k}`: expected shape {_shape(want[k].shape)}, found {_shape(v.shape)}")
            if not v.is_floating_point():
                raise CheckpointError(f"{path}: key `{k}`: expected a float tensor {_shape(want[k].shape)}, found {v.dtype}")
            if not torch.isfinite(v).all():
                raise CheckpointError(f"{path}: key `{k}`: holds NaN or infinite values")
            new[k] = v.float()
            used.append(k)
        elif k in ignored_spec:
            shape, reason = ignored_spec[k]
            if list(v.shape) != shape:
                raise CheckpointError(f"{path}: key `{k}`: expected shape {_shape(shape)}, found {_shape(v.shape)}")
            ignored[k] = reason
        elif k.startswith(SMPL_PREFIX):
            smpl.append(k)
        else:
            raise CheckpointError(
                f"{path}: unexpected key `{k}` {_shape(v.shape)}: not part of the official EgoHMR_pos layout "
                f"for {cfg.as_dict()}")
    model.load_state_dict(new, strict=True)
    model.eval()
    report = {
        "config": cfg.as_dict(),
        "used": len(used),
        "used_values": int(sum(new[k].numel() for k in used)),
        "ignored": {reason: sum(1 for r in ignored.values() if r == reason) for reason in set(ignored.values())},
        "dropped_smpl_buffers": {"count": len(smpl), "reason": SMPL_REASON},
    }
    return model, report


def load_official(path: str, cfg: OfficialConfig | None = None) -> tuple[OfficialFish2Mesh, dict]:
    sd, info = read_state_dict(path)
    cfg = cfg or infer_config(sd, path)
    model, report = map_state_dict(sd, cfg, path)
    report.update(info)
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    report["sha256"] = h.hexdigest()
    return model, report
