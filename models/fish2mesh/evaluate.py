"""Test-split metrics of a checkpoint or an exported ONNX graph.

    python -m models.fish2mesh.evaluate --data models/fish2mesh/runs/data --split test \
        (--ckpt runs/edge/ema.pt | --onnx models/edge/edge_int8.onnx) [--json out.json]

MPJPE (24 SMPL joints, camera frame, mm), PA-MPJPE (per-frame similarity transform with
scale and reflection fix, as 4D-Humans `compute_similarity_transform`), PA-MPVPE (the
mesh through a torch LBS, `smplx.lbs.lbs` with `models/body/open_body.npz`, predicted vs
ground-truth parameters, similarity-aligned per frame). ONNX graphs run in onnxruntime
(1 thread, basic graph optimisation) with the `epe` tensor built from the graph's own
table and metadata, as the runtime builds it.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from .body import JointDecoder, lbs_vertices, load_body_npz, rot6d_to_matrix
from .metrics import emit, joint_errors, mpjpe, pa_mpjpe
from .train import Split, decode, predict


def metrics(params: np.ndarray, split: Split, body, mesh_n: int) -> dict:
    dec = JointDecoder(body)
    p = torch.from_numpy(params.astype(np.float32))
    rot, betas, cam_t, joints = decode(p, dec)
    n = len(params)
    pred = joints.numpy().astype(np.float64) * 1000
    gt = split.joints_in_cam_m[:n].astype(np.float64) * 1000
    r = {"n": n, **joint_errors(pred, gt)}
    m = min(mesh_n, n)
    if m:
        vp = lbs_vertices(body, rot[:m].double(), betas[:m].double()).numpy() * 1000
        vg = lbs_vertices(body, torch.from_numpy(split.rotmats[:m]).double(),
                          torch.from_numpy(split.betas[:m]).double()).numpy() * 1000
        r["pa_mpvpe_mm"] = pa_mpjpe(vp, vg)
        r["mpvpe_mm"] = mpjpe(vp + cam_t[:m, None].numpy() * 1000, vg + split.cam_t_m[:m, None] * 1000)
        r["mesh_n"] = m
    return r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--ckpt")
    ap.add_argument("--onnx")
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--mesh-n", type=int, default=1000, help="frames for the mesh metrics")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    split = Split(a.data, a.split, a.n)
    body = load_body_npz(a.body)
    if a.ckpt:
        from .export import load_ckpt
        model = load_ckpt(a.ckpt)
        params = predict(model, split, JointDecoder(body)).numpy()
        src = a.ckpt
    elif a.onnx:
        from .report import onnx_outputs
        params = onnx_outputs(a.onnx, split)[0]
        src = a.onnx
    else:
        ap.error("--ckpt or --onnx")
    return emit({"source": src, "split": a.split, **metrics(params, split, body, a.mesh_n)}, a.json)


if __name__ == "__main__":
    sys.exit(main())
