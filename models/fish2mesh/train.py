"""Train a Fish2Mesh variant on cached equirect data (`f2m synth --train-tensors` or
`models/fish2mesh/data.py`).

    python -m models.fish2mesh.train --variant edge --data models/fish2mesh/runs/data \
        --train-splits 'train*' --out models/fish2mesh/state/edge --max-minutes 60

Uses the machine and survives being stopped:
* every core: intra-op threads (default: all cores), or one process per core with
  `torchrun --nproc-per-node N -m models.fish2mesh.train ...` (DDP on gloo; the same
  command with `--device cuda` runs DDP on nccl, one GPU per process);
* resumable: `--out` holds `last.pt` (weights, EMA, optimiser, step, images seen, RNG
  states, the shards trained on), written every `--ckpt-every` steps, on SIGTERM / Ctrl-C
  and at `--max-minutes`; rerunning the same command continues the run, on a fresh
  machine too when `--out` is the committed state folder (`models/README.md`);
* precision: bf16 autocast only where the hardware has native bf16 (AVX-512 BF16 / AMX on
  x86, or a CUDA device that supports it): elsewhere it is ~10x slower than f32;
* the schedule does not guess the run's length: linear warm-up, then a constant learning
  rate with an EMA of the weights (what is evaluated and exported); `--decay-at S
  --decay-steps N` adds a final linear cool-down when a run is to be finished;
* data that cannot be memorised: `--train-splits` takes globs over shard folders of
  `--data`; `--reload-every K` re-reads them so a renderer writing new shards while
  training runs (`models/fish2mesh/stream.py`) feeds fresh frames, keeping the newest
  `--pool-shards`.

Loss (paper eq. 8): `L = a (L_SMPL + L_orient) + b L_3D + c L_2D`, plus training-only
auxiliary terms:
* `L_SMPL = mean((R_body - R_body*)^2) + w_beta mean((beta - beta*)^2)`, `L_orient =
  mean|R_0 - R_0*|`;
* `L_3D`: L1 of the pelvis-relative joints plus the L1 of the pelvis (`--j3d-frame root`)
  or of the joints in the camera frame (`cam`), `J` through `body.JointDecoder`;
* `L_2D = mean|pi(J) - j2d*| / image width` through the recording's fisheye lens, over
  the joints the ground truth marks `in_image`;
* `w_aux3d * L1(joints_aux - (J* - J*_pelvis))`: a direct joint head (kept in the
  exported graph as `joints_aux`; the runtime's confidence);
* `w_heat * L1(heat_uv - uv*)`: soft-argmax of 24 per-joint heatmaps on a token grid vs
  the joints' equirect positions (in front of the camera only); dropped at export.

Logged in one metric for train and validation: MPJPE / PA-MPJPE (mm) of the SMPL joints,
on each training batch (`train` rows) and with the EMA weights on a fixed slice of the
training data and on the validation split (`val` rows).
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import signal
import sys
import time

import numpy as np
import torch

from .body import JointDecoder, load_body_npz, matrix_to_rot6d, rot6d_to_matrix
from .contract import IMAGENET_MEAN, IMAGENET_STD, N_JOINTS, PARAMS_BETAS, PARAMS_CAM_T, PARAMS_ROT6D, ROT6D
from .lens import equirect_uv, project_kb
from .metrics import joint_errors
from .model import VARIANTS, Fish2Mesh, config_with, set_fused

MEAN = IMAGENET_MEAN * 255.0
STD = IMAGENET_STD * 255.0


# ------------------------------------------------------------------------------ hardware
def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def native_bf16(device: str) -> bool:
    """True where bf16 matmuls run in hardware: AVX-512 BF16 or AMX-BF16 on x86, a CUDA
    device with bf16; aarch64 `bf16` too. Elsewhere autocast to bf16 is emulated (~10x
    slower than f32 on an AVX2-only host)."""
    if device.startswith("cuda"):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    f = cpu_flags()
    return bool({"avx512_bf16", "amx_bf16", "bf16"} & f)


# ------------------------------------------------------------------------------ data
def resolve_splits(root: str, spec: str) -> list[str]:
    """Comma list of split folders under `root`, each entry a glob (sorted); folders
    without `labels.npz` (a shard still being written) are skipped."""
    out = []
    for part in spec.split(","):
        hits = sorted(glob.glob(os.path.join(root, part)))
        # meta.json is written last (by `f2m synth --train-tensors` and data.py): a folder
        # without it is a shard still being written
        hits = [h for h in hits if all(os.path.isfile(os.path.join(h, f))
                                       for f in ("meta.json", "labels.npz", "images.npy"))]
        if not hits:
            raise FileNotFoundError(f"{root}: no split matches {part!r} (expected folders with images.npy and labels.npz)")
        out.extend(os.path.relpath(h, root) for h in hits)
    return out


class Split:
    """Cached splits: `images.npy` uint8 `[N,H,W,3]` equirect, `labels.npz`, `meta.json`;
    several concatenate (comma list; each entry may be a glob over shard folders)."""

    def __init__(self, root: str, split: str, limit: int | None = None, in_ram: bool = True):
        self.parts = resolve_splits(root, split)
        ds = [os.path.join(root, p) for p in self.parts]
        self.meta = [json.load(open(os.path.join(d, "meta.json"))) for d in ds]
        imgs = [np.load(os.path.join(d, "images.npy"), mmap_mode="r") for d in ds]
        labs = [dict(np.load(os.path.join(d, "labels.npz"))) for d in ds]
        for d, im, l in zip(ds, imgs, labs):
            if len(im) != len(l["betas"]):
                raise ValueError(f"{d}: images.npy has {len(im)} frames, labels.npz {len(l['betas'])}")
        lab = {k: np.concatenate([l[k] for l in labs]) for k in ("rotmats", "betas", "cam_t_m", "joints_in_cam_m",
                                                                 "lens", "fisheye_wh", "joints_2d_px", "in_image")}
        self.subject_id = np.concatenate([l["subject_id"] for l in labs]) if all("subject_id" in l for l in labs) else None
        self.activity = np.concatenate([l["activity"] for l in labs]) if all("activity" in l for l in labs) else None
        n_all = len(lab["betas"])
        n = n_all if limit is None else min(limit, n_all)
        self.n = n
        if len(imgs) == 1:
            self.images = imgs[0][:n]
        else:
            self.images = np.concatenate(imgs)[:n]
        if in_ram:
            self.images = np.ascontiguousarray(self.images)
        self.rotmats = lab["rotmats"][:n].astype(np.float32)  # [N,24,3,3], joint 0 in cam
        self.betas = lab["betas"][:n].astype(np.float32)
        self.cam_t_m = lab["cam_t_m"][:n].astype(np.float32)
        self.joints_in_cam_m = lab["joints_in_cam_m"][:n].astype(np.float32)
        self.lens = lab["lens"][:n].astype(np.float32)  # fx fy cx cy k1..k4
        self.fisheye_wh = lab["fisheye_wh"][:n].astype(np.float32)
        j2d = lab["joints_2d_px"][:n].astype(np.float32)
        bits = lab["in_image"][:n].astype(np.uint64)[:, None] >> np.arange(N_JOINTS, dtype=np.uint64)[None]
        self.mask_2d = ((bits & 1) == 1) & np.isfinite(j2d).all(-1)
        self.joints_2d_px = np.nan_to_num(j2d)
        fov = self.meta[0].get("fov_deg", [180.0, 180.0])
        self.fov_deg = (float(fov[0]), float(fov[1]))
        self.uv_equirect, self.mask_uv = equirect_uv(self.joints_in_cam_m, self.fov_deg)

    def batch(self, idx: np.ndarray, rng: np.random.Generator | None = None,
              degrade_p: float = 0.0) -> dict[str, torch.Tensor]:
        img = self.images[idx].astype(np.float32)  # [B,H,W,3]
        if rng is not None:
            if degrade_p > 0:
                img = degrade(img, rng, degrade_p)
            img = photometric(img, rng)
        img = (img - MEAN) / STD
        return {
            "image": torch.from_numpy(np.ascontiguousarray(img.transpose(0, 3, 1, 2))),
            "rotmats": torch.from_numpy(self.rotmats[idx]),
            "betas": torch.from_numpy(self.betas[idx]),
            "cam_t_m": torch.from_numpy(self.cam_t_m[idx]),
            "joints_in_cam_m": torch.from_numpy(self.joints_in_cam_m[idx]),
            "lens": torch.from_numpy(self.lens[idx]),
            "fisheye_wh": torch.from_numpy(self.fisheye_wh[idx]),
            "joints_2d_px": torch.from_numpy(self.joints_2d_px[idx]),
            "mask_2d": torch.from_numpy(self.mask_2d[idx].astype(np.float32)),
            "uv_equirect": torch.from_numpy(self.uv_equirect[idx]),
            "mask_uv": torch.from_numpy(self.mask_uv[idx].astype(np.float32)),
        }


def photometric(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Photometric augmentation only (geometry is the EPE's): exposure and colour gain,
    offset, gamma, sensor noise, 10% greyscale."""
    b = len(img)
    gain = rng.uniform(0.7, 1.3, (b, 1, 1, 1)) * rng.uniform(0.88, 1.12, (b, 1, 1, 3))
    bias = rng.uniform(-20, 20, (b, 1, 1, 1))
    img = np.clip(img * gain + bias, 0, 255)
    gamma = rng.uniform(0.75, 1.35, (b, 1, 1, 1)).astype(np.float32)
    img = 255.0 * (img / 255.0) ** gamma
    sigma = rng.uniform(0, 6, (b, 1, 1, 1)).astype(np.float32)
    img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
    grey = rng.random(b) < 0.1
    if grey.any():
        img[grey] = img[grey].mean(axis=-1, keepdims=True)
    return np.clip(img, 0, 255).astype(np.float32)


def degrade(img: np.ndarray, rng: np.random.Generator, p: float) -> np.ndarray:
    """What a real camera and a real scene do that the renderer does not, each applied to an
    image with probability `p` (in this order): optical blur (Gaussian, sigma 0.3-1.5 px),
    resolution loss (down by 1.5-3x, area, and back up, bilinear) and 1-3 occluders
    (rectangles of a random flat colour plus noise, sides 6-40 px at 128 px: a hand or an
    object in front of the lens, a strap). Geometry and labels are unchanged (the joints
    stay supervised where hidden). JPEG, motion blur, low light and defocus are kept out
    of training on purpose: `corrupt.py` builds its held-out corruption splits from them."""
    import cv2

    b, h, w, _ = img.shape
    out = img.copy()
    for i in range(b):
        if rng.random() < p:
            s = float(rng.uniform(0.3, 1.5))
            out[i] = cv2.GaussianBlur(out[i], (0, 0), sigmaX=s, sigmaY=s, borderType=cv2.BORDER_REFLECT)
        if rng.random() < p:
            f = float(rng.uniform(1.5, 3.0))
            small = cv2.resize(out[i], (max(8, int(w / f)), max(8, int(h / f))), interpolation=cv2.INTER_AREA)
            out[i] = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        if rng.random() < p:
            for _ in range(int(rng.integers(1, 4))):
                rh, rw = (int(v) for v in rng.integers(max(2, h * 6 // 128), max(3, h * 40 // 128) + 1, 2))
                y, x = int(rng.integers(0, h - rh + 1)), int(rng.integers(0, w - rw + 1))
                patch = rng.uniform(0, 255, 3).astype(np.float32) + rng.normal(0, rng.uniform(0, 25), (rh, rw, 3))
                out[i, y:y + rh, x:x + rw] = patch.astype(np.float32)
    return np.clip(out, 0, 255).astype(np.float32)


# ------------------------------------------------------------------------------ loss
def decode(params: torch.Tensor, decoder: JointDecoder):
    params = params.float()
    rot = rot6d_to_matrix(params[:, PARAMS_ROT6D].reshape(-1, N_JOINTS, ROT6D))
    betas = params[:, PARAMS_BETAS]
    cam_t = params[:, PARAMS_CAM_T]
    joints = decoder(rot, betas) + cam_t[:, None, :]
    return rot, betas, cam_t, joints


def losses(out: dict, b, decoder, w):
    params = out["params"]
    rot, betas, cam_t, joints = decode(params, decoder)
    l_smpl = (rot[:, 1:] - b["rotmats"][:, 1:]).square().mean() + w["w_beta"] * (betas - b["betas"]).square().mean()
    l_orient = (rot[:, 0] - b["rotmats"][:, 0]).abs().mean()
    gt = b["joints_in_cam_m"]
    gt_rel = gt - gt[:, :1]
    if w.get("j3d_frame", "cam") == "root":
        l_3d = ((joints - joints[:, :1]) - gt_rel).abs().mean() + (joints[:, 0] - gt[:, 0]).abs().mean()
    else:
        l_3d = (joints - gt).abs().mean()
    lens = b["lens"][:, None, :]
    width = b["fisheye_wh"][:, None, 0:1]
    p2 = project_kb(joints, lens) / width
    g2 = b["joints_2d_px"] / width
    l_2d = masked_l1(p2, g2, b["mask_2d"])
    total = w["a"] * (l_smpl + l_orient) + w["b"] * l_3d + w["c"] * l_2d
    parts = {"smpl": l_smpl.item(), "orient": l_orient.item(), "3d": l_3d.item(), "2d": l_2d.item()}
    if "joints_aux" in out and w["w_aux3d"] > 0:
        ja = out["joints_aux"].float()
        l_aux = (ja - gt_rel).abs().mean()
        total = total + w["w_aux3d"] * l_aux
        parts["aux3d"] = l_aux.item()
    for key, part in (("heat_uv", "heat"), ("pool_uv", "pool")):  # both against the joints' equirect (u, v)
        if key in out and w["w_heat"] > 0:
            l_uv = masked_l1(out[key], b["uv_equirect"], b["mask_uv"])
            total = total + w["w_heat"] * l_uv
            parts[part] = l_uv.item()
    return total, parts, joints


def masked_l1(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean `|a - b|` of `[B, J, 2]` positions over the joints `mask` `[B, J]` marks (0
    where it marks none)."""
    m = mask[..., None]
    return ((a - b).abs() * m).sum() / (2 * m.sum()).clamp(min=1)


@torch.no_grad()
def predict(model: Fish2Mesh, split: Split, decoder: JointDecoder | None = None, n: int | None = None,
            bs: int = 64, idx_all: np.ndarray | None = None, aux: bool = False):
    """SMPL params `[N,157]` of `n` frames (or `idx_all`); with `aux`, also `joints_aux`
    `[N,24,3]` and `error_mm` `[N]` (each `None` when the model lacks that head)."""
    model.eval()
    set_fused(model, True)
    epe = model.epe_tensor()
    if idx_all is None:
        n = split.n if n is None else min(n, split.n)
        idx_all = np.arange(n)
    out, outa, oute = [], [], []
    for s in range(0, len(idx_all), bs):
        idx = idx_all[s:s + bs]
        b = split.batch(idx)
        o = model.forward_train(b["image"], epe.expand(len(idx), -1, -1), heat=False)
        out.append(o["params"].float())
        if aux and "joints_aux" in o:
            outa.append(o["joints_aux"].float())
        if aux and "log_err_mm" in o:
            oute.append(o["log_err_mm"].float().exp().view(-1))
    params = torch.cat(out)
    if aux:
        return params, (torch.cat(outa) if outa else None), (torch.cat(oute) if oute else None)
    return params


def evaluate(model, split, decoder, n=None, idx_all=None) -> dict[str, float]:
    params = predict(model, split, decoder, n, idx_all=idx_all)
    _, _, _, joints = decode(params, decoder)
    idx = np.arange(len(params)) if idx_all is None else idx_all
    pred = joints.numpy().astype(np.float64) * 1000.0
    gt = split.joints_in_cam_m[idx].astype(np.float64) * 1000.0
    r = {**joint_errors(pred, gt), "n": len(idx)}
    if split.subject_id is not None:
        r["subjects"] = int(np.unique(split.subject_id[idx]).size)
    return r


class Ema:
    def __init__(self, model, decay):
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model, step):
        d = min(self.decay, (1 + step) / (10 + step))
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].mul_(d).add_(v.detach(), alpha=1 - d)
            else:
                self.shadow[k].copy_(v)


def lr_at(step: int, base: float, warmup: int, decay_at: int | None = None, decay_steps: int = 0,
          warm_from: int = 0) -> float:
    """Warm-up (from step `warm_from`: a run continued from grown weights warms up again),
    then constant; an optional final linear cool-down to 5 % from `decay_at`."""
    if step - warm_from < warmup:
        return base * (step - warm_from + 1) / warmup
    if decay_at is not None and step >= decay_at:
        p = min(1.0, (step - decay_at) / max(1, decay_steps))
        return base * (1.0 - 0.95 * p)
    return base


def load_expanding(model: Fish2Mesh, sd: dict, name: str) -> list[str]:
    """Load `sd` into `model`, growing where the model is a function-preserving extension:
    the heads' trunk may take more inputs (new per-joint features appended after the old
    ones get zero weights, so the grown model computes what the old one did). Returns the
    model's parameters that `sd` did not have (freshly initialised)."""
    own = model.state_dict()
    new = {}
    for k, v in sd.items():
        if k not in own:
            sys.exit(f"{name}: key {k} is not in the model (variant or overrides differ)")
        if own[k].shape == v.shape:
            new[k] = v
        elif k == "trunk.0.weight" and v.ndim == 2 and v.shape[0] == own[k].shape[0] and v.shape[1] < own[k].shape[1]:
            w = torch.zeros_like(own[k])
            w[:, :v.shape[1]] = v
            new[k] = w
        else:
            sys.exit(f"{name}: {k} is {tuple(v.shape)}, the model expects {tuple(own[k].shape)}")
    model.load_state_dict(new, strict=False)
    return [k for k in own if k not in new]


def save(path, model, ema, opt, state: dict, cfg, args, rng):
    tmp = path + ".tmp"
    torch.save({"model": model.state_dict(), "ema": ema.shadow, "opt": opt.state_dict(), **state,
                "config": cfg.__dict__, "args": vars(args), "np_rng": rng.bit_generator.state,
                "torch_rng": torch.get_rng_state()}, tmp)
    os.replace(tmp, path)


def plot(log_path: str, png: str, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(l) for l in open(log_path) if l.strip()]
    tr = [r for r in rows if r.get("kind") == "train" and "pa_mpjpe_mm" in r]
    va = [r for r in rows if r.get("kind") == "val"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    x_of = (lambda r: r.get("images", r["step"]) / 1000.0)
    for key, ls in (("pa_mpjpe_mm", "-"), ("mpjpe_mm", "--")):
        if tr:
            v = np.array([r[key] for r in tr])
            k = max(1, len(v) // 60)
            vs = np.convolve(v, np.ones(k) / k, mode="valid")
            ax[0].plot([x_of(r) for r in tr][k - 1:], vs, ls, color="C0", label=f"train batch {key[:-3]}")
        if va:
            ax[0].plot([x_of(r) for r in va], [r[key] for r in va], ls + "o", color="C1", label=f"val (EMA) {key[:-3]}")
            tv = [r for r in va if f"train_{key}" in r]
            if tv:
                ax[0].plot([x_of(r) for r in tv], [r[f"train_{key}"] for r in tv], ls + "s", color="C2",
                           label=f"train slice (EMA) {key[:-3]}")
    ax[0].set_xlabel("thousand images seen"); ax[0].set_ylabel("mm"); ax[0].set_title("joint error, one metric")
    ax[0].legend(fontsize=7); ax[0].grid(alpha=0.3)
    lt = [r for r in rows if r.get("kind") == "train"]
    if lt:
        for key in ("loss", "3d", "aux3d", "heat", "smpl", "2d"):
            if key in lt[-1]:
                v = np.array([r.get(key, np.nan) for r in lt])
                k = max(1, len(v) // 60)
                ax[1].plot([x_of(r) for r in lt][k - 1:], np.convolve(v, np.ones(k) / k, mode="valid"), label=key)
        ax[1].set_yscale("log"); ax[1].set_xlabel("thousand images seen"); ax[1].set_title("training loss terms")
        ax[1].legend(fontsize=7); ax[1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(png)), exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


class TrainStep(torch.nn.Module):
    """What DDP wraps: the EPE lookup and the training forward in one module call."""

    def __init__(self, model: Fish2Mesh):
        super().__init__()
        self.model = model

    def forward(self, image):
        epe = self.model.epe_tensor()
        return self.model.forward_train(image, epe.expand(image.shape[0], -1, -1), heat=True)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", default="edge", choices=sorted(VARIANTS))
    ap.add_argument("--override", default="{}", help="JSON of Config overrides")
    ap.add_argument("--data", required=True)
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=10**9, help="stop at this step (default: never; use --max-minutes)")
    ap.add_argument("--batch", type=int, default=32, help="global batch (split over DDP processes)")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--wd", type=float, default=0.05)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--decay-at", type=int, default=None, help="start a final linear cool-down at this step")
    ap.add_argument("--decay-steps", type=int, default=2000)
    ap.add_argument("--ema", type=float, default=0.998)
    ap.add_argument("--a", type=float, default=1.0)
    ap.add_argument("--b", type=float, default=5.0)
    ap.add_argument("--c", type=float, default=3.0)
    ap.add_argument("--w-beta", type=float, default=0.1)
    ap.add_argument("--w-aux3d", type=float, default=5.0)
    ap.add_argument("--w-heat", type=float, default=5.0)
    ap.add_argument("--j3d-frame", default="root", choices=["cam", "root"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--degrade", type=float, default=0.0,
                    help="probability of each of blur, resolution loss and occluders per training image (degrade())")
    ap.add_argument("--threads", type=int, default=0, help="intra-op threads per process (0: cores / processes)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--precision", default="auto", choices=["auto", "f32", "bf16"],
                    help="auto: bf16 autocast only where the hardware has native bf16")
    ap.add_argument("--compile", action="store_true", help="torch.compile the training step")
    ap.add_argument("--ckpt-every", type=int, default=100)
    ap.add_argument("--log-every", type=int, default=10, help="a `train` row in log.jsonl every N steps")
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--val-n", type=int, default=None, help="validation frames (default: the whole split)")
    ap.add_argument("--val-split", default="val")
    ap.add_argument("--train-eval-n", type=int, default=1000, help="training frames scored with the EMA at each validation")
    ap.add_argument("--train-limit", type=int, default=None)
    ap.add_argument("--train-splits", default="train", help="comma list of globs over split folders of --data")
    ap.add_argument("--reload-every", type=int, default=0, help="re-read --train-splits every K steps (new shards)")
    ap.add_argument("--pool-shards", type=int, default=0, help="with --reload-every: train on the newest K shards only")
    ap.add_argument("--init", help="start from these weights (fine-tuning; an ema.pt or last.pt); the heads may grow")
    ap.add_argument("--init-continue", action="store_true",
                    help="with --init: carry its step, images and training time on (one run, grown), warming up again")
    ap.add_argument("--plot", default=None, help="training-curve PNG")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (checkpointed, resumable) after this long")
    return ap.parse_args(argv)


def load_train(a) -> Split:
    spec = a.train_splits
    if a.pool_shards:
        parts = resolve_splits(a.data, spec)
        spec = ",".join(parts[-a.pool_shards:])
    return Split(a.data, spec, a.train_limit, in_ram=False)


def main(argv=None):
    a = parse_args(argv)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    dist = None
    if world > 1:
        import torch.distributed as dist
        dist.init_process_group("nccl" if a.device.startswith("cuda") else "gloo")
    device = torch.device(a.device)
    if a.device.startswith("cuda") and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    threads = a.threads or max(1, (os.cpu_count() or 1) // world)
    torch.set_num_threads(threads)
    bf16 = a.precision == "bf16" or (a.precision == "auto" and native_bf16(a.device))
    if a.batch % world:
        sys.exit(f"--batch {a.batch} must divide over {world} processes")
    local_bs = a.batch // world
    from tqdm import tqdm

    torch.manual_seed(a.seed)
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(a.override).items()}
    cfg = config_with(VARIANTS[a.variant], **over)
    model = Fish2Mesh(cfg)
    set_fused(model, True)
    body = load_body_npz(a.body)
    decoder = JointDecoder(body)
    train = load_train(a)
    val = Split(a.data, a.val_split, a.val_n)
    for name, s in (("train", train), ("val", val)):
        if tuple(s.images.shape[1:3]) != tuple(cfg.input_hw):
            sys.exit(f"{a.data}: {name} images are {s.images.shape[1:3]}, the variant expects input_hw {cfg.input_hw}")
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng([a.seed, rank])
    model.set_mean_params(matrix_to_rot6d(torch.from_numpy(train.rotmats[:, 0])).mean(0),
                          torch.from_numpy(train.cam_t_m).mean(0),
                          torch.from_numpy(train.joints_in_cam_m - train.joints_in_cam_m[:, :1]).mean(0))
    init_state = None
    if a.init:
        ck = torch.load(a.init, map_location="cpu", weights_only=False)
        missing = load_expanding(model, ck["ema"] if ck.get("ema") is not None else ck["model"], a.init)
        if missing:
            print(f"{a.init}: new (freshly initialised) parameters: {missing}", flush=True)
        if a.init_continue:
            init_state = {"step": int(ck["step"]), "images": int(ck.get("images", ck["step"] * a.batch)),
                          "train_seconds": float(ck.get("train_seconds", 0.0)), "warm_from": int(ck["step"]),
                          "init_from": f"{a.init} step {int(ck['step'])}"}
    decay, no_decay = [], []
    for n_, p in model.named_parameters():
        (no_decay if p.ndim < 2 or "epe_table" in n_ else decay).append(p)
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": a.wd}, {"params": no_decay, "weight_decay": 0.0}],
                            lr=a.lr, betas=(0.9, 0.999))
    ema = Ema(model, a.ema)
    state = {"step": 0, "images": 0, "train_seconds": 0.0, "warm_from": 0}
    if init_state is not None:
        state.update(init_state)
    last = os.path.join(a.out, "last.pt")
    if os.path.exists(last):
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        ema.shadow = ck["ema"]
        opt.load_state_dict(ck["opt"])
        state = {"step": ck["step"], "images": ck.get("images", ck["step"] * a.batch),
                 "train_seconds": ck.get("train_seconds", 0.0), "warm_from": ck.get("warm_from", 0)}
        if "init_from" in ck:
            state["init_from"] = ck["init_from"]
        if world == 1:
            rng.bit_generator.state = ck["np_rng"]
            torch.set_rng_state(ck["torch_rng"])
        if rank == 0:
            print(f"resumed {last} at step {state['step']} ({state['images']} images, "
                  f"{state['train_seconds'] / 3600:.2f} h of training)", flush=True)
    model.to(device)
    net = TrainStep(model)
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP
        net = DDP(net, device_ids=[device.index] if device.type == "cuda" else None)
    fwd = torch.compile(net) if a.compile else net
    weights = {"a": a.a, "b": a.b, "c": a.c, "w_beta": a.w_beta, "j3d_frame": a.j3d_frame,
               "w_aux3d": a.w_aux3d, "w_heat": a.w_heat}
    log = open(os.path.join(a.out, "log.jsonl"), "a") if rank == 0 else None
    if log:
        json.dump({"kind": "start", "step": state["step"], "time": time.time(), "args": vars(a), "config": cfg.__dict__,
                   "n_train": train.n, "world": world, "threads": threads, "bf16": bf16,
                   "cpu": platform_summary(), "shards": train.parts[-5:], "n_shards": len(train.parts)},
                  log, default=str)
        log.write("\n")
        log.flush()
    train_eval_idx = np.linspace(0, train.n - 1, min(a.train_eval_n, train.n)).astype(np.int64)
    stop = {"now": False}

    def on_term(signum, frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_term)
    t_start = time.time()
    sec0 = state["train_seconds"]
    step = state["step"]
    bar = tqdm(total=a.steps if a.steps < 10**8 else None, initial=step, desc=f"train {cfg.variant}",
               mininterval=10.0, disable=rank != 0)
    model.train()
    win_t, win_img = time.time(), 0

    def checkpoint():
        state.update(step=step, train_seconds=sec0 + time.time() - t_start, shards=train.parts)
        if rank == 0:
            save(last, model, ema, opt, state, cfg, a, rng)

    # The step the pool was last read for. (Comparing with `state["step"]` instead, as this
    # loop once did, never reloaded: `checkpoint()` moves that to the current step every
    # `--ckpt-every` steps, a divisor of `--reload-every` in every run, so new shards
    # reached the pool only when the process restarted.)
    loaded_at = step
    try:
        while step < a.steps and not stop["now"]:
            if a.reload_every and step % a.reload_every == 0 and step > loaded_at:
                loaded_at = step
                try:
                    train = load_train(a)
                    if rank == 0:
                        print(f"step {step}: pool {train.parts[0]} .. {train.parts[-1]} ({len(train.parts)} shards)",
                              flush=True)
                        if log:  # the newest shard trained on is what `stream.py` continues after
                            log.write(json.dumps({"kind": "pool", "step": step, "first": train.parts[0],
                                                  "last": train.parts[-1], "n_shards": len(train.parts)}) + "\n")
                except (OSError, ValueError) as e:  # a shard removed or half-written: keep the old pool
                    print(f"step {step}: keeping the current shards ({e})", flush=True)
            # Each step draws a fresh random batch (data position = the RNG state; with a
            # pool of shards no frame is seen more than a few times).
            idx = np.sort(np.random.default_rng([a.seed, step]).choice(train.n, a.batch, replace=False))
            idx = idx[rank * local_bs:(rank + 1) * local_bs]
            b = train.batch(idx, rng, a.degrade)
            b = {k: v.to(device, non_blocking=True) for k, v in b.items()}
            for g in opt.param_groups:
                g["lr"] = lr_at(step, a.lr, a.warmup, a.decay_at, a.decay_steps, state["warm_from"])
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = fwd(b["image"])
            loss, parts, joints = losses(out, b, decoder.to(device), weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gn = torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            ema.update(model, step)
            step += 1
            state["images"] += a.batch
            win_img += a.batch
            bar.update(1)
            if step % a.log_every == 0 and rank == 0:
                pj = joints.detach().float().cpu().numpy().astype(np.float64) * 1000
                gj = b["joints_in_cam_m"].cpu().numpy().astype(np.float64) * 1000
                now = time.time()
                row = {"kind": "train", "step": step, "images": state["images"], "loss": loss.item(),
                       "lr": opt.param_groups[0]["lr"], "grad_norm": float(gn),
                       "train_seconds": sec0 + now - t_start, "images_per_s": win_img / max(now - win_t, 1e-9),
                       **joint_errors(pj, gj), **parts}
                win_t, win_img = now, 0
                log.write(json.dumps(row) + "\n")
                bar.set_postfix(pa=f"{row['pa_mpjpe_mm']:.0f}", img_s=f"{row['images_per_s']:.1f}")
            if step % a.ckpt_every == 0:
                checkpoint()
                if log:
                    log.flush()
            if step % a.val_every == 0 and rank == 0:
                ev = Fish2Mesh(cfg)
                ev.load_state_dict(ema.shadow)
                r = evaluate(ev, val, decoder.cpu())
                rt = evaluate(ev, train, decoder, idx_all=train_eval_idx)
                model.train()
                row = {"kind": "val", "step": step, "images": state["images"],
                       "train_seconds": sec0 + time.time() - t_start, **r,
                       "train_mpjpe_mm": rt["mpjpe_mm"], "train_pa_mpjpe_mm": rt["pa_mpjpe_mm"]}
                log.write(json.dumps(row) + "\n")
                log.flush()
                tqdm.write(f"step {step}: val {r} train-slice PA {rt['pa_mpjpe_mm']:.1f}")
                torch.save({"model": ev.state_dict(), "ema": None, "config": cfg.__dict__, "step": step,
                            "images": state["images"], "val": r}, os.path.join(a.out, "ema.pt"))
                if a.plot:
                    plot(os.path.join(a.out, "log.jsonl"), a.plot, f"Fish2Mesh {cfg.variant}")
            if a.max_minutes and (time.time() - t_start) > 60 * a.max_minutes:
                if rank == 0:
                    print(f"stopping after {a.max_minutes} min at step {step} (resumable)", flush=True)
                break
    except KeyboardInterrupt:
        stop["now"] = True
    checkpoint()
    bar.close()
    if log:
        log.write(json.dumps({"kind": "end", "step": step, "images": state["images"], "time": time.time(),
                              "elapsed_s": time.time() - t_start}) + "\n")
        log.close()
    if dist is not None:
        dist.destroy_process_group()
    return 0


def platform_summary() -> str:
    import platform

    f = cpu_flags()
    isa = [x for x in ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_bf16") if x in f]
    model = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()} {model} x{os.cpu_count()} [{' '.join(isa)}] torch {torch.__version__}"


if __name__ == "__main__":
    sys.exit(main())
