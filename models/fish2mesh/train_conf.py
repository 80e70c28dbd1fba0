"""Train the error head of a finished pose model: the runtime's confidence.

    python -m models.fish2mesh.train_conf --ckpt models/fish2mesh/state/edge/ema.pt \
        --data models/fish2mesh/runs/data --splits 'stream_*' --val-split val_dr \
        --out models/fish2mesh/state/edge/ema_conf.pt

The pose model is frozen: its heads' features (and the per-joint pooling maps' peaks)
are computed once for `--frames` training frames, with each frame's own MPJPE (camera
frame, mm) as the target; a small MLP (`err_head_dim`) then regresses log MPJPE from
them. Because the features are detached the head cannot change a single pose: the
output checkpoint computes exactly the same `params` / `joints_aux` as the input, plus
the graph output `error_mm` (`export.py`). Fit on training shards, the head is chosen by
the Spearman correlation with the per-frame MPJPE on `--val-split` (a population the
shards do not contain); `report.py` measures it on the test splits.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

import numpy as np
import torch

from .body import JointDecoder, load_body_npz
from .export import load_ckpt
from .metrics import confidence_estimate, spearman
from .model import Fish2Mesh, config_with, set_fused
from .train import Split, decode


@torch.no_grad()
def features(model: Fish2Mesh, split: Split, idx: np.ndarray, dec: JointDecoder, bs: int = 64,
             progress: str = "") -> tuple[np.ndarray, np.ndarray]:
    """The error head's inputs `[N, n_in]`, each frame's MPJPE (mm) `[N]` and the
    disagreement `d` (mm) between its SMPL-decoded and auxiliary pelvis-relative joints
    `[N]` (NaN without the auxiliary head)."""
    model.eval()
    set_fused(model, True)
    epe = model.epe_tensor()
    zs, errs, ds = [], [], []
    t0 = time.time()
    for s in range(0, len(idx), bs):
        i = idx[s:s + bs]
        b = split.batch(i)
        o = model.forward_train(b["image"], epe.expand(len(i), -1, -1), heat=False)
        _, _, _, joints = decode(o["params"], dec)
        e = (joints - b["joints_in_cam_m"]).norm(dim=-1).mean(-1) * 1000
        zs.append(o["err_in"].float().numpy())
        errs.append(e.numpy())
        if "joints_aux" in o:
            ds.append(((joints - joints[:, :1]) - o["joints_aux"].float()).norm(dim=-1).mean(-1).numpy() * 1000)
        else:
            ds.append(np.full(len(i), np.nan, np.float32))
        if progress and (s // bs) % 20 == 0:
            print(f"{progress}: {s + len(i)}/{len(idx)} frames, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    return np.concatenate(zs), np.concatenate(errs), np.concatenate(ds)


def fit(head: torch.nn.Module, z: np.ndarray, y: np.ndarray, zv: np.ndarray, yv: np.ndarray, dv: np.ndarray,
        steps: int, lr: float, seed: int) -> tuple[dict, list[dict]]:
    """AdamW on the mean squared error of log MPJPE with a weight average over the second
    half (robust to the noise of any one validation reading); returns that state and the
    curve (validation Spearman of the confidence, head alone and as the runtime combines it)."""
    g = torch.Generator().manual_seed(seed)
    zt, yt = torch.from_numpy(z), torch.from_numpy(np.log(y)).float()
    zvt = torch.from_numpy(zv)
    mu, sd = zt.mean(0), zt.std(0) + 1e-6
    opt = torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=1e-3)
    avg, n_avg, curve = None, 0, []
    for step in range(1, steps + 1):
        k = torch.randint(0, len(zt), (256,), generator=g)
        pred = head((zt[k] - mu) / sd).view(-1)
        loss = (pred - yt[k]).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step > steps // 2:
            sd_now = head.state_dict()
            if avg is None:
                avg = {k: v.detach().clone() for k, v in sd_now.items()}
            else:
                for k, v in sd_now.items():
                    avg[k].mul_(n_avg / (n_avg + 1)).add_(v.detach() / (n_avg + 1))
            n_avg += 1
        if step % 250 == 0 or step == steps:
            with torch.no_grad():
                pv = head((zvt - mu) / sd).view(-1).numpy()
            curve.append({"step": step, "loss": float(loss.detach()),
                          "val_spearman_head": spearman(-pv, yv),  # confidence = exp(-error)
                          "val_spearman_combined": spearman(-confidence_estimate(np.exp(pv), dv), yv),
                          "val_rmse_log": float(np.sqrt(np.mean((pv - np.log(yv)) ** 2)))})
    assert avg is not None
    return {"state": avg, "mu": mu, "sd": sd}, curve


def fold_normalisation(head: torch.nn.Sequential, mu: torch.Tensor, sd: torch.Tensor) -> None:
    """Fold `(z - mu) / sd` into the first Linear: the exported head takes raw features."""
    lin = head[0]
    with torch.no_grad():
        w = lin.weight / sd[None, :]
        lin.bias.sub_((w * mu[None, :]).sum(1))
        lin.weight.copy_(w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True, help="the pose model (.pt, its EMA weights are used)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--splits", default="stream_*", help="training frames (glob over shard folders)")
    ap.add_argument("--val-split", default="val_dr")
    ap.add_argument("--frames", type=int, default=30000, help="training frames, drawn at random from --splits")
    ap.add_argument("--cache", help="features .npz: reused when it exists (same checkpoint bytes and frames), else written")
    ap.add_argument("--val-frames", type=int, default=2000)
    ap.add_argument("--dim", type=int, default=64, help="err_head_dim")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    base = load_ckpt(a.ckpt)
    if not base.cfg.joint_pool_dim and not base.cfg.aux_joints:
        print(f"{a.ckpt}: note: no per-joint pooling; the head sees the heads' features only", file=sys.stderr)
    cfg = config_with(base.cfg, err_head_dim=a.dim)
    model = Fish2Mesh(cfg)
    missing = model.load_state_dict(base.state_dict(), strict=False)
    if missing.unexpected_keys or any(not k.startswith("err_head.") for k in missing.missing_keys):
        print(f"{a.ckpt}: the checkpoint does not match its own config: {missing}", file=sys.stderr)
        return 1
    dec = JointDecoder(load_body_npz(a.body))
    tr = Split(a.data, a.splits, in_ram=False)
    rng = np.random.default_rng(a.seed)
    idx = np.sort(rng.choice(tr.n, size=min(a.frames, tr.n), replace=False))
    va = Split(a.data, a.val_split, a.val_frames, in_ram=False)
    t0 = time.time()
    # The checkpoint's bytes, not its path: a run that goes on rewrites the same file.
    with open(a.ckpt, "rb") as f:
        ckpt_sha = hashlib.sha256(f.read()).hexdigest()[:16]
    key = f"{a.ckpt}@{ckpt_sha}|{a.splits}|{a.frames}|{a.seed}|{a.val_split}|{a.val_frames}"
    if a.cache and os.path.exists(a.cache) and str(np.load(a.cache)["key"]) == key:
        c = np.load(a.cache)
        z, y, d, zv, yv, dv = (c[k] for k in ("z", "y", "d", "zv", "yv", "dv"))
    else:
        z, y, d = features(model, tr, idx, dec, progress="train frames")
        zv, yv, dv = features(model, va, np.arange(va.n), dec, progress=a.val_split)
        if a.cache:
            np.savez(a.cache, key=key, z=z, y=y, d=d, zv=zv, yv=yv, dv=dv)
    t_feat = time.time() - t0
    res, curve = fit(model.err_head, z, y, zv, yv, dv, a.steps, a.lr, a.seed)
    model.err_head.load_state_dict(res["state"])
    fold_normalisation(model.err_head, res["mu"], res["sd"])
    # the folded head on raw features gives the same validation ranking
    with torch.no_grad():
        pv = model.err_head(torch.from_numpy(zv)).view(-1).numpy()
    r_folded = spearman(-pv, yv)
    r_comb = spearman(-confidence_estimate(np.exp(pv), dv), yv)
    # the head's weight in the combination, read on the validation split (the runtime's
    # constant is the value chosen this way on 2026-12-17)
    weights = {f"{w:.2f}": spearman(-confidence_estimate(np.exp(pv), dv, w), yv) for w in (1.0, 0.8, 2 / 3, 0.5)}
    ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
    ck["config"] = cfg.__dict__
    ck["ema"] = model.state_dict()
    ck.pop("model", None)
    ck.pop("opt", None)
    summary = {"ckpt": a.ckpt, "train_splits": a.splits, "train_frames": int(len(idx)), "shards": tr.parts,
               "val_split": a.val_split, "val_frames": int(va.n), "err_head_dim": a.dim, "steps": a.steps,
               "val_spearman_head_vs_mpjpe": r_folded,
               "val_spearman_combined_vs_mpjpe": r_comb,
               "val_spearman_by_head_weight": weights, "val_spearman_disagreement_vs_mpjpe": spearman(-dv, yv), "train_mpjpe_mm_mean": float(y.mean()),
               "val_mpjpe_mm_mean": float(yv.mean()), "val_pred_mpjpe_mm_mean": float(np.exp(pv).mean()),
               "feature_seconds": t_feat, "curve": curve[-5:]}
    ck["conf_fit"] = summary
    torch.save(ck, a.out)
    print(json.dumps({k: v for k, v in summary.items() if k not in ("curve", "shards")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
