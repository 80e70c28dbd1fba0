"""Held-out corruption splits: a generalisation check beyond the renderer's own look.

Every frame the model trains on comes from one renderer (`f2m synth`). A real headset camera
adds what that renderer never does; this script makes copies of a rendered test split with
four such corruptions, families that training never applies (`train.degrade` uses Gaussian
blur, resolution loss and occluders; `train.photometric` gain, gamma and Gaussian noise):

| name | what | severity |
|---|---|---|
| `jpeg` | JPEG compression (a bandwidth-starved camera, an MJPEG stream) | quality 8-20 |
| `motion` | linear motion blur (head motion during the exposure) | 5-11 px, any angle |
| `lowlight` | 4-10x underexposure, Poisson shot noise, re-amplified, 8-bit | |
| `defocus` | disc (out-of-focus) blur | radius 1.5-3 px |

Labels, meta and frame order are the source split's; each corrupted frame is a pure function
of (`--seed`, corruption, frame index). Applied to the equirect tensors the model reads (the
camera's corruptions would come before the remap; at this size the difference is the remap's
own interpolation).

    python -m models.fish2mesh.corrupt --data models/fish2mesh/runs/data --src test_dr
    python -m models.fish2mesh.report --data ... --onnx models/edge/edge_f32.onnx \
        --split test_dr --split test_dr_c_jpeg --split test_dr_c_motion ...
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys

import numpy as np

CORRUPTIONS = ("jpeg", "motion", "lowlight", "defocus")


def corrupt_one(img: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    """One uint8 `[H, W, 3]` RGB frame, corrupted; uint8 out."""
    import cv2

    if kind == "jpeg":
        q = int(rng.integers(8, 21))
        ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
        if not ok:
            raise RuntimeError("cv2.imencode failed")
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    if kind == "motion":
        n = int(rng.integers(5, 12))
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (n, n))
        k /= max(k.sum(), 1e-6)
        return np.clip(cv2.filter2D(img.astype(np.float32), -1, k, borderType=cv2.BORDER_REFLECT), 0, 255).astype(np.uint8)
    if kind == "lowlight":
        f = float(rng.uniform(4, 10))
        photons = img.astype(np.float64) / f  # mean counts per pixel at a low exposure
        noisy = rng.poisson(photons * 4.0) / 4.0  # a sensor with 4 electrons per 8-bit step
        return np.clip(np.round(noisy * f), 0, 255).astype(np.uint8)
    if kind == "defocus":
        r = float(rng.uniform(1.5, 3.0))
        n = int(np.ceil(r)) * 2 + 1
        yy, xx = np.mgrid[:n, :n] - n // 2
        k = ((xx ** 2 + yy ** 2) <= r * r).astype(np.float32)
        k /= k.sum()
        return np.clip(cv2.filter2D(img.astype(np.float32), -1, k, borderType=cv2.BORDER_REFLECT), 0, 255).astype(np.uint8)
    raise ValueError(f"unknown corruption {kind!r} (expected one of {', '.join(CORRUPTIONS)})")


def make(data: str, src: str, kind: str, seed: int) -> str:
    s = os.path.join(data, src)
    for f in ("images.npy", "labels.npz", "meta.json"):
        if not os.path.isfile(os.path.join(s, f)):
            raise SystemExit(f"{s}: no {f} (expected a split written by `f2m synth --train-tensors`)")
    images = np.load(os.path.join(s, "images.npy"), mmap_mode="r")
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        raise SystemExit(f"{s}/images.npy: dtype {images.dtype} shape {images.shape}, expected uint8 [N, H, W, 3]")
    d = os.path.join(data, f"{src}_c_{kind}")
    tmp = d + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    out = np.lib.format.open_memmap(os.path.join(tmp, "images.npy"), mode="w+", dtype=np.uint8, shape=images.shape)
    k = CORRUPTIONS.index(kind)
    for i in range(len(images)):
        out[i] = corrupt_one(np.asarray(images[i]), kind, np.random.default_rng([seed, k, i]))
    out.flush()
    del out
    shutil.copy(os.path.join(s, "labels.npz"), os.path.join(tmp, "labels.npz"))
    meta = json.load(open(os.path.join(s, "meta.json")))
    meta["corruption"] = {"kind": kind, "seed": seed, "source": src}
    json.dump(meta, open(os.path.join(tmp, "meta.json"), "w"))
    shutil.rmtree(d, ignore_errors=True)
    os.replace(tmp, d)
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--src", default="test_dr", help="the split to corrupt (a folder of --data)")
    ap.add_argument("--kinds", default=",".join(CORRUPTIONS))
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args(argv)
    for kind in a.kinds.split(","):
        if kind not in CORRUPTIONS:
            raise SystemExit(f"--kinds: unknown corruption {kind!r} (expected one of {', '.join(CORRUPTIONS)})")
        print(make(a.data, a.src, kind, a.seed), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
