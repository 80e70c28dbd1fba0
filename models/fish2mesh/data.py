"""Build the cached training set: `.f2mrec` recordings -> equirect uint8 images + labels.

    python -m models.fish2mesh.data --rec models/fish2mesh/runs/rec/train.f2mrec \
        --split train --out models/fish2mesh/runs/data --variant edge \
        [--remap-table <remap table written by `f2m tables`>]

Each frame is read with `f2mrec.py`, turned into RGB8, and remapped fisheye ->
equirect with the *runtime's* table (`--remap-table`, byte layout in docs/tables.md,
applied in numpy exactly as the runtime does: fixed-point bilinear, `remap_table.py`).
Without a table file the same entries are built here in f64 from the recording's lens
(`lens.py`) the way the runtime builds them (`remap_table.build_entries`; `python -m
models.fish2mesh.remap_table --compare <table> --rec <f2mrec>` checks the two agree). The images are cached once per dataset as
`<out>/<split>/images.npy` (uint8 `[N,H,W,3]`), with `labels.npz` (rotation matrices from
the axis-angle pose, betas, `cam_t_m` = `transl_m`, joints in the camera frame, fisheye
2D joints, lens parameters) and `meta.json`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from . import f2mrec
from .lens import lens_from_toml, lens_vector
from .model import VARIANTS
from .remap_table import RuntimeRemap, build_entries


# ---------------------------------------------------------------------------- labels
def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rv.reshape(-1, 3).astype(np.float64)).as_matrix().reshape(rv.shape[:-1] + (3, 3))


def build(rec_paths: list[str], split: str, out: str, variant: str, remap_table: str | None, limit: int | None):
    """Cache the frames of `rec_paths` (one lens) as one split."""
    from tqdm import tqdm

    cfg = VARIANTS[variant]
    recs = [f2mrec.Recording(p) for p in rec_paths]
    lens = lens_from_toml(recs[0].calibration_toml)
    for r in recs[1:]:
        if lens_from_toml(r.calibration_toml) != lens:
            raise ValueError(f"{r.path}: lens differs from {recs[0].path}; cache one lens per split")
    frames = [(r, i) for r in recs for i in range(len(r))]
    n = len(frames) if limit is None else min(limit, len(frames))
    if remap_table:
        remap = RuntimeRemap.from_file(remap_table, (lens["width"], lens["height"]))
        if (remap.h, remap.w) != tuple(cfg.input_hw):
            raise ValueError(f"{remap_table}: {remap.h}x{remap.w} output, the variant expects {cfg.input_hw}")
        remap_kind = f"runtime table {os.path.basename(remap_table)}"
    else:
        remap = RuntimeRemap(build_entries(lens, cfg.input_hw, cfg.fov_deg), (lens["width"], lens["height"]))
        remap_kind = "python replica of the runtime table (remap_table.build_entries), fixed-point bilinear"
    d = os.path.join(out, split)
    os.makedirs(d, exist_ok=True)
    h, w = cfg.input_hw
    images = np.lib.format.open_memmap(os.path.join(d, "images.npy.tmp"), mode="w+", dtype=np.uint8, shape=(n, h, w, 3))
    lab = {k: [] for k in ("betas", "pose_axis_angle", "transl_m", "joints_in_cam_m", "joints_2d_px", "in_image",
                           "visible", "subject_id")}
    t0 = time.time()
    for k in tqdm(range(n), desc=f"cache {split}", mininterval=5.0):
        rec, i = frames[k]
        _, _, gt = rec.read(i)
        if gt is None:
            raise ValueError(f"{rec.path}: frame {i}: expected ground truth, found none")
        images[k] = remap(rec.rgb(i))
        for key in lab:
            lab[key].append(gt[key])
    images.flush()
    del images
    os.replace(os.path.join(d, "images.npy.tmp"), os.path.join(d, "images.npy"))
    lab = {k: np.asarray(v) for k, v in lab.items()}
    rot = rotvec_to_matrix(lab["pose_axis_angle"]).astype(np.float32)
    np.savez(os.path.join(d, "labels.npz"), rotmats=rot, betas=lab["betas"], cam_t_m=lab["transl_m"],
             joints_in_cam_m=lab["joints_in_cam_m"], joints_2d_px=lab["joints_2d_px"], in_image=lab["in_image"],
             visible=lab["visible"], subject_id=lab["subject_id"],
             lens=np.tile(lens_vector(lens), (n, 1)),
             fisheye_wh=np.tile(np.array([lens["width"], lens["height"]], np.float32), (n, 1)))
    meta = {"recordings": [os.path.abspath(p) for p in rec_paths], "split": split, "n": n,
            "input_hw": list(cfg.input_hw), "fov_deg": list(cfg.fov_deg), "remap": remap_kind, "lens": lens,
            "seconds": time.time() - t0, "subjects": int(np.unique(lab["subject_id"]).size)}
    json.dump(meta, open(os.path.join(d, "meta.json"), "w"), indent=1)
    return meta


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rec", required=True, nargs="+", help="one or more recordings (same lens)")
    ap.add_argument("--split", required=True, help="name of the cached split (train, val, test, ...)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--variant", default="edge", choices=sorted(VARIANTS))
    ap.add_argument("--remap-table")
    ap.add_argument("--limit", type=int)
    a = ap.parse_args(argv)
    print(json.dumps(build(a.rec, a.split, a.out, a.variant, a.remap_table, a.limit), default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
