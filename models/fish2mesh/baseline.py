"""Reference points for the test metrics: what a model that does not look at the image scores.

    python -m models.fish2mesh.baseline --data models/fish2mesh/runs/data \
        --train-splits train,train_bc --split test

* `mean`: every frame gets the training set's mean body (per-joint mean rotation,
  projected back onto SO(3), mean betas, mean `cam_t_m`, mean global orientation).
* `mean-local`: the mean local pose and betas, but the frame's *true* global
  orientation and translation (what MPJPE would be if only the body pose were unknown).
* `nearest-train` (with `--nn`): for each test frame the training frame whose
  joints are closest after the per-frame similarity transform (an oracle: it looks at
  the answer): the floor that a pose prior of this training set's size allows.

PA-MPJPE of `mean` is the figure any trained model must beat clearly to be looking at
the image at all.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from .body import JointDecoder, load_body_npz
from .metrics import emit, joint_errors, similarity_align
from .train import Split


def project_so3(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., -1] *= d[..., None]
    return u @ vt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--train-splits", default="train")
    ap.add_argument("--split", default="test")
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--nn", action="store_true", help="also the nearest-training-frame oracle (slow)")
    ap.add_argument("--nn-train", type=int, default=20000)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    tr = Split(a.data, a.train_splits, in_ram=False)  # labels; images stay mapped, unread
    te = Split(a.data, a.split, in_ram=False)
    dec = JointDecoder(load_body_npz(a.body))
    n = len(te.betas)
    mean_rot = project_so3(tr.rotmats.astype(np.float64).mean(0))  # [24,3,3]
    mean_beta = tr.betas.mean(0)
    mean_t = tr.cam_t_m.mean(0)
    gt = te.joints_in_cam_m.astype(np.float64) * 1000

    def joints(rot, betas, t):
        with torch.no_grad():
            j = dec(torch.from_numpy(rot.astype(np.float32)), torch.from_numpy(betas.astype(np.float32)))
        return (j.numpy().astype(np.float64) + t[:, None]) * 1000

    r = {"split": a.split, "n": n}
    rot = np.broadcast_to(mean_rot, (n, 24, 3, 3)).copy()
    p = joints(rot, np.broadcast_to(mean_beta, (n, 10)), np.broadcast_to(mean_t, (n, 3)))
    r["mean"] = joint_errors(p, gt)
    rot[:, 0] = te.rotmats[:, 0]
    p = joints(rot, np.broadcast_to(mean_beta, (n, 10)), te.cam_t_m.astype(np.float64))
    r["mean-local"] = joint_errors(p, gt)
    if a.nn:
        rng = np.random.default_rng(0)
        idx = rng.choice(len(tr.betas), min(a.nn_train, len(tr.betas)), replace=False)
        cand = tr.joints_in_cam_m[idx].astype(np.float64) * 1000
        cand = cand - cand.mean(1, keepdims=True)
        best = np.empty(n)
        for i in range(n):
            g = gt[i] - gt[i].mean(0)
            # cheap pre-filter by centred distance, then exact PA on the 64 best
            d = np.linalg.norm(cand - g, axis=-1).mean(-1)
            top = np.argsort(d)[:64]
            gg = np.broadcast_to(g, (len(top), 24, 3))
            best[i] = np.linalg.norm(similarity_align(cand[top], gg) - gg, axis=-1).mean(-1).min()
        r["nearest-train"] = {"pa_mpjpe_mm": float(best.mean()), "train_frames": len(idx)}
    return emit(r, a.json)


if __name__ == "__main__":
    sys.exit(main())
