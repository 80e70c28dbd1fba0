"""Cached-data splits for the tests (the layout of `f2m synth --train-tensors` and
`data.py`: `images.npy`, `labels.npz`, `meta.json`), random images and labels."""
from __future__ import annotations

import json
import os

import numpy as np


def write_split(root: str, name: str, n: int, seed: int, hw=(128, 128)):
    """A split of the cached-data layout (images.npy, labels.npz, meta.json) with joints
    in front of the camera."""
    rng = np.random.default_rng(seed)
    d = os.path.join(root, name)
    os.makedirs(d)
    np.save(os.path.join(d, "images.npy"), rng.integers(0, 255, (n, *hw, 3), dtype=np.uint8))
    j = rng.normal(0, 0.3, (n, 24, 3)).astype(np.float32) + np.array([0, 0.8, 0.4], np.float32)
    rot = np.tile(np.eye(3, dtype=np.float32), (n, 24, 1, 1))
    np.savez(os.path.join(d, "labels.npz"), rotmats=rot, betas=rng.normal(0, 1, (n, 10)).astype(np.float32),
             cam_t_m=j[:, 0].copy(), joints_in_cam_m=j,
             joints_2d_px=rng.uniform(0, 256, (n, 24, 2)).astype(np.float32),
             in_image=np.full(n, (1 << 24) - 1, np.uint32), visible=np.full(n, (1 << 24) - 1, np.uint32),
             subject_id=np.arange(n) // 4, lens=np.tile(np.array([77, 77, 128, 128, 0, 0, 0, 0], np.float32), (n, 1)),
             fisheye_wh=np.tile(np.array([256, 256], np.float32), (n, 1)))
    json.dump({"n": n, "input_hw": list(hw), "fov_deg": [180.0, 180.0]}, open(os.path.join(d, "meta.json"), "w"))
