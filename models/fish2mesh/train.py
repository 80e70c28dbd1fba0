"""Train a Fish2Mesh variant on a cached equirect dataset (models/fish2mesh/data.py).

    OMP_NUM_THREADS=1 python -m models.fish2mesh.train --variant edge \
        --data models/fish2mesh/runs/data --out models/fish2mesh/runs/edge --steps 6000

Deterministic (fixed seeds, a per-epoch permutation from the seed, no data workers) and
resumable: `--out` holds `last.pt` (model, EMA, optimiser, step, RNG states), written every
`--ckpt-every` steps and on exit; rerunning the same command resumes from it. Step-based
cosine schedule with linear warm-up; AdamW; bf16 autocast on CPU; an EMA of the weights is
what gets evaluated and exported. `log.jsonl` holds the losses, `val` lines the validation
metrics; `--plot` writes the loss curve PNG.

Loss (paper eq. 8): `L = a (L_SMPL + L_orient) + b L_3D + c L_2D` with
* `L_SMPL = mean((R_body - R_body*)^2) + w_beta mean((beta - beta*)^2)` over the 23 body
  rotation matrices (9 entries each) and the 10 betas,
* `L_orient = mean|R_0 - R_0*|` (global orientation matrix, camera frame, L1),
* `L_3D = mean|J - J*|` over the 24 SMPL joints in the camera frame (metres), `J` from the
  predicted rotations and betas through `body.JointDecoder` plus `cam_t_m`,
* `L_2D = mean|pi(J) - j2d*| / image width` through the recording's fisheye lens `pi`
  (Kannala-Brandt / equidistant), over the joints that the ground truth marks `in_image`.
Weights (`--a --b --c --w-beta`, defaults 1, 5, 1, 0.1) put the metric that matters (3D
joints, ~0.1 m early on) on the same scale as the rotation terms.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch

from .body import JointDecoder, load_body_npz, matrix_to_rot6d, rot6d_to_matrix
from .lens import project_kb
from .metrics import mpjpe, pa_mpjpe
from .model import N_BETAS, VARIANTS, Fish2Mesh, config_with

MEAN = np.array([0.485, 0.456, 0.406], np.float32) * 255.0
STD = np.array([0.229, 0.224, 0.225], np.float32) * 255.0


class Split:
    """A cached split: `images.npy` uint8 `[N,H,W,3]` equirect, `labels.npz`, `meta.json`."""

    def __init__(self, root: str, split: str, limit: int | None = None):
        parts = split.split(",")  # several cached splits concatenate (e.g. "train,train_bc")
        ds = [os.path.join(root, p) for p in parts]
        self.meta = [json.load(open(os.path.join(d, "meta.json"))) for d in ds]
        imgs = [np.load(os.path.join(d, "images.npy"), mmap_mode="r") for d in ds]
        self.images = imgs[0] if len(imgs) == 1 else np.concatenate(imgs)
        labs = [dict(np.load(os.path.join(d, "labels.npz"))) for d in ds]
        lab = {k: np.concatenate([l[k] for l in labs]) for k in labs[0]}
        self.rotmats = lab["rotmats"].astype(np.float32)  # [N,24,3,3], joint 0 in cam
        self.betas = lab["betas"].astype(np.float32)  # [N,10]
        self.cam_t_m = lab["cam_t_m"].astype(np.float32)  # [N,3]
        self.joints_in_cam_m = lab["joints_in_cam_m"].astype(np.float32)  # [N,24,3]
        self.lens = lab["lens"].astype(np.float32)  # [N,8] fx fy cx cy k1..k4
        self.fisheye_wh = lab["fisheye_wh"].astype(np.float32)  # [N,2]
        j2d = lab["joints_2d_px"].astype(np.float32)  # [N,24,2], NaN where not projected
        bits = lab["in_image"].astype(np.uint64)[:, None] >> np.arange(24, dtype=np.uint64)[None]
        self.mask_2d = ((bits & 1) == 1) & np.isfinite(j2d).all(-1)  # [N,24]
        self.joints_2d_px = np.nan_to_num(j2d)
        n = len(self.betas) if limit is None else min(limit, len(self.betas))
        self.n = n
        if limit is not None:
            self.images = np.ascontiguousarray(self.images[:n])
        else:
            self.images = np.ascontiguousarray(self.images)  # into RAM: tiny images

    def batch(self, idx: np.ndarray, rng: np.random.Generator | None = None) -> dict[str, torch.Tensor]:
        img = self.images[idx].astype(np.float32)  # [B,H,W,3]
        if rng is not None:  # photometric augmentation only: geometry is the EPE's
            b = len(idx)
            gain = rng.uniform(0.75, 1.25, (b, 1, 1, 1)) * rng.uniform(0.9, 1.1, (b, 1, 1, 3))
            bias = rng.uniform(-20, 20, (b, 1, 1, 1))
            img = np.clip(img * gain + bias, 0, 255).astype(np.float32)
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
        }


def decode(params: torch.Tensor, decoder: JointDecoder):
    params = params.float()
    rot = rot6d_to_matrix(params[:, :144].reshape(-1, 24, 6))
    betas = params[:, 144:154]
    cam_t = params[:, 154:157]
    joints = decoder(rot, betas) + cam_t[:, None, :]
    return rot, betas, cam_t, joints


def losses(params, b, decoder, w):
    rot, betas, cam_t, joints = decode(params, decoder)
    l_smpl = (rot[:, 1:] - b["rotmats"][:, 1:]).square().mean() + w["w_beta"] * (betas - b["betas"]).square().mean()
    l_orient = (rot[:, 0] - b["rotmats"][:, 0]).abs().mean()
    gt = b["joints_in_cam_m"]
    if w.get("j3d_frame", "cam") == "root":
        # pelvis-relative joints (the body's own shape, what PA-MPJPE scores) plus the
        # pelvis position itself, so the placement in the camera frame is still learned
        l_3d = ((joints - joints[:, :1]) - (gt - gt[:, :1])).abs().mean() + (joints[:, 0] - gt[:, 0]).abs().mean()
    else:
        l_3d = (joints - gt).abs().mean()
    lens = b["lens"][:, None, :]
    width = b["fisheye_wh"][:, None, 0:1]
    p2 = project_kb(joints, lens) / width
    g2 = b["joints_2d_px"] / width
    m = b["mask_2d"][..., None]
    l_2d = ((p2 - g2).abs() * m).sum() / (2 * m.sum()).clamp(min=1)
    total = w["a"] * (l_smpl + l_orient) + w["b"] * l_3d + w["c"] * l_2d
    return total, {"smpl": l_smpl.item(), "orient": l_orient.item(), "3d": l_3d.item(), "2d": l_2d.item()}


@torch.no_grad()
def predict(model: Fish2Mesh, split: Split, decoder: JointDecoder, n: int | None = None, bs: int = 64):
    model.eval()
    epe = model.epe_tensor()
    n = split.n if n is None else min(n, split.n)
    out = []
    for s in range(0, n, bs):
        idx = np.arange(s, min(s + bs, n))
        b = split.batch(idx)
        out.append(model(b["image"], epe.expand(len(idx), -1, -1)).float())
    return torch.cat(out)


def evaluate(model, split, decoder, n=None) -> dict[str, float]:
    params = predict(model, split, decoder, n)
    _, _, _, joints = decode(params, decoder)
    m = len(params)
    pred = joints.numpy().astype(np.float64) * 1000.0
    gt = split.joints_in_cam_m[:m].astype(np.float64) * 1000.0
    return {"mpjpe_mm": mpjpe(pred, gt), "pa_mpjpe_mm": pa_mpjpe(pred, gt), "n": m}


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


def lr_at(step, total, base, warmup):
    if step < warmup:
        return base * (step + 1) / warmup
    p = (step - warmup) / max(1, total - warmup)
    return base * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0))))


def save(path, model, ema, opt, step, cfg, args, rng):
    tmp = path + ".tmp"
    torch.save({"model": model.state_dict(), "ema": ema.shadow, "opt": opt.state_dict(), "step": step,
                "config": cfg.__dict__, "args": vars(args), "np_rng": rng.bit_generator.state,
                "torch_rng": torch.get_rng_state()}, tmp)
    os.replace(tmp, path)


def plot(log_path: str, png: str, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(l) for l in open(log_path)]
    tr = [r for r in rows if r.get("kind") == "train"]
    va = [r for r in rows if r.get("kind") == "val"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    if tr:
        s = np.array([r["step"] for r in tr])
        for key in ("loss", "3d", "smpl", "orient", "2d"):
            v = np.array([r[key] for r in tr])
            k = max(1, len(v) // 50)
            vs = np.convolve(v, np.ones(k) / k, mode="valid")
            ax[0].plot(s[k - 1:], vs, label=key)
        ax[0].set_yscale("log"); ax[0].set_xlabel("step"); ax[0].set_title("training losses (smoothed)"); ax[0].legend()
    if va:
        s = [r["step"] for r in va]
        ax[1].plot(s, [r["mpjpe_mm"] for r in va], "o-", label="val MPJPE")
        ax[1].plot(s, [r["pa_mpjpe_mm"] for r in va], "o-", label="val PA-MPJPE")
        ax[1].set_xlabel("step"); ax[1].set_ylabel("mm"); ax[1].set_title("validation (EMA weights)"); ax[1].legend()
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(png)), exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", default="edge", choices=sorted(VARIANTS))
    ap.add_argument("--override", default="{}", help="JSON of Config overrides")
    ap.add_argument("--data", required=True)
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--wd", type=float, default=0.05)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--ema", type=float, default=0.998)
    ap.add_argument("--a", type=float, default=1.0)
    ap.add_argument("--b", type=float, default=5.0)
    ap.add_argument("--c", type=float, default=1.0)
    ap.add_argument("--w-beta", type=float, default=0.1)
    ap.add_argument("--j3d-frame", default="cam", choices=["cam", "root"],
                    help="L_3D on joints in the camera frame, or pelvis-relative joints + the pelvis")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--ckpt-every", type=int, default=250)
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--val-n", type=int, default=512)
    ap.add_argument("--train-limit", type=int, default=None)
    ap.add_argument("--train-splits", default="train", help="comma list of cached splits to train on")
    ap.add_argument("--init", help="start from these weights (fine-tuning; an ema.pt or last.pt)")
    ap.add_argument("--no-bf16", action="store_true")
    ap.add_argument("--plot", default=None, help="loss-curve PNG")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (checkpointed, resumable) after this long")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    from tqdm import tqdm

    torch.manual_seed(a.seed)
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(a.override).items()}
    cfg = config_with(VARIANTS[a.variant], **over)
    model = Fish2Mesh(cfg)
    body = load_body_npz(a.body)
    decoder = JointDecoder(body)
    train = Split(a.data, a.train_splits, a.train_limit)
    val = Split(a.data, "val", a.val_n)
    for s in (train, val):
        if tuple(s.images.shape[1:3]) != tuple(cfg.input_hw):
            sys.exit(f"{a.data}: images are {s.images.shape[1:3]}, the variant expects input_hw {cfg.input_hw}")
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    # HMR-style mean-parameter init of the orientation and camera heads.
    model.set_mean_params(matrix_to_rot6d(torch.from_numpy(train.rotmats[:, 0])).mean(0),
                          torch.from_numpy(train.cam_t_m).mean(0))
    if a.init:
        ck = torch.load(a.init, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["ema"] if ck.get("ema") is not None else ck["model"])
    decay, no_decay = [], []
    for n_, p in model.named_parameters():
        (no_decay if p.ndim < 2 or "epe_table" in n_ else decay).append(p)
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": a.wd}, {"params": no_decay, "weight_decay": 0.0}],
                            lr=a.lr, betas=(0.9, 0.999))
    ema = Ema(model, a.ema)
    step = 0
    last = os.path.join(a.out, "last.pt")
    if os.path.exists(last):
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        ema.shadow = ck["ema"]
        opt.load_state_dict(ck["opt"])
        step = ck["step"]
        rng.bit_generator.state = ck["np_rng"]
        torch.set_rng_state(ck["torch_rng"])
        print(f"resumed {last} at step {step}", flush=True)
    weights = {"a": a.a, "b": a.b, "c": a.c, "w_beta": a.w_beta, "j3d_frame": a.j3d_frame}
    log = open(os.path.join(a.out, "log.jsonl"), "a")
    json.dump({"kind": "start", "step": step, "time": time.time(), "args": vars(a), "config": cfg.__dict__,
               "n_train": train.n}, log, default=str)
    log.write("\n")
    steps_per_epoch = train.n // a.batch
    t_start = time.time()
    bar = tqdm(total=a.steps, initial=step, desc=f"train {cfg.variant}", mininterval=5.0)
    model.train()
    try:
        while step < a.steps:
            epoch, k = divmod(step, steps_per_epoch)
            perm = np.random.default_rng([a.seed, epoch]).permutation(train.n)
            idx = np.sort(perm[k * a.batch:(k + 1) * a.batch])
            b = train.batch(idx, rng)
            for g in opt.param_groups:
                g["lr"] = lr_at(step, a.steps, a.lr, a.warmup)
            epe = model.epe_tensor()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=not a.no_bf16):
                params = model(b["image"], epe.expand(len(idx), -1, -1))
            loss, parts = losses(params, b, decoder, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gn = torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            ema.update(model, step)
            step += 1
            bar.update(1)
            if step % 10 == 0:
                row = {"kind": "train", "step": step, "loss": loss.item(), "lr": opt.param_groups[0]["lr"],
                       "grad_norm": float(gn), "elapsed_s": time.time() - t_start, **parts}
                log.write(json.dumps(row) + "\n")
                bar.set_postfix(loss=f"{row['loss']:.3f}", j3d_mm=f"{parts['3d'] * 1000:.0f}")
            if step % a.ckpt_every == 0 or step == a.steps:
                save(last, model, ema, opt, step, cfg, a, rng)
            if step % a.val_every == 0 or step == a.steps:
                ev = Fish2Mesh(cfg)
                ev.load_state_dict(ema.shadow)
                r = evaluate(ev, val, decoder)
                model.train()
                log.write(json.dumps({"kind": "val", "step": step, **r}) + "\n")
                log.flush()
                tqdm.write(f"step {step}: val {r}")
                torch.save({"model": ev.state_dict(), "ema": None, "config": cfg.__dict__, "step": step,
                            "val": r}, os.path.join(a.out, "ema.pt"))
                if a.plot:
                    plot(os.path.join(a.out, "log.jsonl"), a.plot, f"Fish2Mesh {cfg.variant}")
            if a.max_minutes and (time.time() - t_start) > 60 * a.max_minutes:
                save(last, model, ema, opt, step, cfg, a, rng)
                print(f"stopping after {a.max_minutes} min at step {step} (resumable)", flush=True)
                break
    except KeyboardInterrupt:
        save(last, model, ema, opt, step, cfg, a, rng)
        raise
    bar.close()
    log.write(json.dumps({"kind": "end", "step": step, "time": time.time(), "elapsed_s": time.time() - t_start}) + "\n")
    log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
