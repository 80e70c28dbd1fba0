"""Independent Python replica of `f2m replay`: recording -> remap -> onnxruntime -> joints.

For every frame of a `.f2mrec` recording this computes, without any Rust code:

1. the RGB frame (``models/fish2mesh/f2mrec.py``; RGB24 and GREY frames),
2. the fixed-point bilinear remap fisheye -> equirect (entries built here in f64 from the
   recording's stored calibration with ``remap_table.entries_for_positions``, the lens
   projected in numpy; or read from a ``remap.f2mt`` written by ``f2m tables``,
   ``--remap-table``), sampled as the runtime's tensor path does: integer dot product of
   the four weights, times ``1/16384`` in f32, no rounding to u8,
3. the ImageNet-normalised tensor ``image`` ``[1, 3, H, W]`` (ARCHITECTURE.md "Model graph"),
4. the EPE index per ARCHITECTURE.md "EPE" in f64 numpy, and the EPE tensor gathered from
   the model's initializer ``fish2mesh.epe_table``,
5. ``params`` from onnxruntime (CPU),
6. 6D -> R (Gram-Schmidt on columns ``a1, a2``), SMPL joints of
   ``models/body/open_body.npz`` (``J_regressor @ (v_template + shapedirs . betas)``,
   forward kinematics as smplx's ``lbs`` ``J_transformed``) + ``cam_t_m``, in f64,

and compares with the JSON lines ``f2m replay <rec> --model <onnx> --out <jsonl>`` wrote
(``joints_in_cam_m``), or writes a golden file for ``tests/tests/pipeline_golden.rs``.

    .venv/bin/python tests/peers/replay/check_replay.py --rec /tmp/x.f2mrec \
        --model tests/fixtures/random_edge.onnx --jsonl /tmp/x.jsonl [--tol 1e-4]
    .venv/bin/python tests/peers/replay/check_replay.py \
        --rec tests/fixtures/replay_small.f2mrec --model tests/fixtures/random_edge.onnx \
        --write-golden tests/golden/replay_fixture.json

Exit status 1 when the largest joint distance exceeds ``--tol`` (metres).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tomllib
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402
from onnx import numpy_helper  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))
from models.fish2mesh import f2mrec, remap_table  # noqa: E402

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
EDGE = 1.0 + 1e-12  # the runtime's slack at the edge of a lens's range
N_PARAMS = 157


# ---------------------------------------------------------------------------- model
def model_meta(path: Path):
    m = onnx.load(str(path))
    meta = {p.key: p.value for p in m.metadata_props}
    if meta.get("fish2mesh.format") != "1":
        raise ValueError(f"{path}: metadata `fish2mesh.format`: expected 1, found {meta.get('fish2mesh.format')!r}")
    h, w = (int(v) for v in meta["fish2mesh.input_hw"].split(","))
    fov = tuple(float(v) for v in meta["fish2mesh.fov_deg"].split(","))
    table = None
    for t in m.graph.initializer:
        if t.name == "fish2mesh.epe_table":
            table = numpy_helper.to_array(t).astype(np.float32)
    return dict(h=h, w=w, fov_deg=fov, patch=int(meta["fish2mesh.patch"]), epe=meta["fish2mesh.epe"],
                bins=int(meta.get("fish2mesh.epe_bins", "0") or 0), dim=int(meta.get("fish2mesh.epe_dim", "0") or 0),
                table=table, inputs=[i.name for i in m.graph.input])


def equirect_rays(u: np.ndarray, v: np.ndarray, w: int, h: int, fov_deg) -> np.ndarray:
    """ARCHITECTURE.md "Equirectangular input", f64."""
    lam = (u / w - 0.5) * np.deg2rad(fov_deg[0])
    phi = (0.5 - v / h) * np.deg2rad(fov_deg[1])
    return np.stack([np.cos(phi) * np.sin(lam), -np.sin(phi), np.cos(phi) * np.cos(lam)], axis=-1)


def epe_index(meta) -> np.ndarray:
    """ARCHITECTURE.md "EPE": token centre ray -> bins -> `(ix * B + iy) * B + iz`."""
    p, b = meta["patch"], meta["bins"]
    tw, th = meta["w"] // p, meta["h"] // p
    ty, tx = np.meshgrid(np.arange(th, dtype=np.float64), np.arange(tw, dtype=np.float64), indexing="ij")
    ray = equirect_rays((tx + 0.5) * p, (ty + 0.5) * p, meta["w"], meta["h"], meta["fov_deg"]).reshape(-1, 3)
    bins = np.clip(np.floor((ray + 1.0) / 2.0 * b), 0, b - 1).astype(np.int64)
    return (bins[:, 0] * b + bins[:, 1]) * b + bins[:, 2]


def epe_tensor(meta):
    if meta["epe"] == "none":
        return None
    if meta["epe"] == "learned2d":
        return meta["table"][None]
    if meta["epe"] != "sphere":
        raise ValueError(f"metadata `fish2mesh.epe`: expected sphere, learned2d or none, found {meta['epe']!r}")
    return meta["table"][epe_index(meta)][None].astype(np.float32)


# ---------------------------------------------------------------------------- lens + remap
def project(ray: np.ndarray, calib_toml: str):
    """Rays `[...,3]` -> fisheye positions `[...,2]` (NaN where the lens does not map them)
    and the sensor size, for the equidistant and Kannala-Brandt models of docs/calibration.md."""
    c = tomllib.loads(calib_toml)
    lens = c["lens"]
    model = lens["model"]
    if model == "equidistant":
        fx = fy = float(lens["f_px"])
        k = (0.0, 0.0, 0.0, 0.0)
    elif model in ("kannala_brandt", "kannala-brandt", "kb"):
        fx, fy = float(lens["fx_px"]), float(lens["fy_px"])
        k = lens.get("k") or [lens.get(f"k{i}", 0.0) for i in range(1, 5)]
    else:
        raise ValueError(f"stored calibration: field `lens.model`: expected equidistant or kannala_brandt, found {model!r}")
    if "fov_deg" not in lens:
        raise ValueError("stored calibration: field `lens.fov_deg`: expected a value (this replica has no covering-image rule)")
    cx, cy = float(lens["cx_px"]), float(lens["cy_px"])
    max_theta = np.deg2rad(float(lens["fov_deg"])) / 2
    x, y, z = ray[..., 0], ray[..., 1], ray[..., 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    t2 = theta * theta
    k1, k2, k3, k4 = (float(v) for v in k)
    td = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    with np.errstate(invalid="ignore", divide="ignore"):
        dx = np.where(r > 0, x / r, 1.0)
        dy = np.where(r > 0, y / r, 0.0)
    uv = np.stack([cx + fx * td * dx, cy + fy * td * dy], axis=-1)
    uv[theta > max_theta * EDGE] = np.nan
    return uv, int(c["width_px"]), int(c["height_px"])


def remap_entries(meta, calib_toml: str):
    h, w = meta["h"], meta["w"]
    jj, ii = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    uv, sw, sh = project(equirect_rays(ii + 0.5, jj + 0.5, w, h, meta["fov_deg"]), calib_toml)
    return remap_table.entries_for_positions(uv, sw, sh), sw, sh


def image_tensor(rgb: np.ndarray, entries: np.ndarray, sw: int) -> np.ndarray:
    """The runtime's `remap_tensor`: f32 bilinear (no u8 rounding), then ImageNet
    normalisation, `[1, 3, H, W]`; invalid entries get black."""
    h, w = entries.shape[:2]
    e = entries.reshape(-1, 6).astype(np.int64)
    valid = e[:, 0] != remap_table.INVALID
    x, y = np.where(valid, e[:, 0], 0), np.where(valid, e[:, 1], 0)
    base = y * sw + x
    idx = np.stack([base, base + 1, base + sw, base + sw + 1], axis=1)
    flat = rgb.reshape(-1, 3).astype(np.int64)
    acc = (flat[idx] * e[:, 2:6, None]).sum(axis=1)  # exact integers
    c = acc.astype(np.float32) * np.float32(1.0 / remap_table.WEIGHT_ONE)
    c[~valid] = 0.0
    scale = (np.float32(1.0) / (np.float32(255.0) * IMAGENET_STD)).astype(np.float32)
    bias = (-IMAGENET_MEAN / IMAGENET_STD).astype(np.float32)
    t = c * scale + bias
    return np.ascontiguousarray(t.T.reshape(1, 3, h, w).astype(np.float32))


# ---------------------------------------------------------------------------- decode
def rot6d_to_mat(six: np.ndarray) -> np.ndarray:
    """`[24, 6]` (a1, a2) -> `[24, 3, 3]` with columns b1, b2, b3 (Gram-Schmidt)."""
    a1, a2 = six[:, 0:3], six[:, 3:6]
    b1 = a1 / np.linalg.norm(a1, axis=1, keepdims=True)
    b2 = a2 - np.sum(b1 * a2, axis=1, keepdims=True) * b1
    b2 = b2 / np.linalg.norm(b2, axis=1, keepdims=True)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=2)


def rodrigues(aa: np.ndarray) -> np.ndarray:
    """`[24, 3]` axis-angle (radians) -> `[24, 3, 3]`."""
    out = np.zeros((aa.shape[0], 3, 3))
    for i, r in enumerate(aa):
        th = float(np.linalg.norm(r))
        if th < 1e-12:
            out[i] = np.eye(3)
            continue
        k = r / th
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        out[i] = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * (kx @ kx)
    return out


class Body:
    def __init__(self, path: Path):
        d = np.load(path)
        self.v_template = d["v_template"].astype(np.float64)
        self.shapedirs = d["shapedirs"].astype(np.float64)
        self.j_regressor = d["J_regressor"].astype(np.float64)
        parents = d["kintree_table"][0].astype(np.int64)
        parents[0] = -1
        self.parents = parents

    def joints(self, betas: np.ndarray, rots: np.ndarray) -> np.ndarray:
        v = self.v_template + self.shapedirs[:, :, : betas.shape[0]] @ betas
        j = self.j_regressor @ v
        g = np.zeros((24, 4, 4))
        for i in range(24):
            local = np.eye(4)
            local[:3, :3] = rots[i]
            p = self.parents[i]
            local[:3, 3] = j[i] - (j[p] if p >= 0 else 0.0)
            g[i] = local if p < 0 else g[p] @ local
        return g[:, :3, 3]


def decode(params: np.ndarray, body: Body) -> np.ndarray:
    p = params.astype(np.float64).reshape(N_PARAMS)
    rots = rot6d_to_mat(p[:144].reshape(24, 6))
    return body.joints(p[144:154], rots) + p[154:157]


# ---------------------------------------------------------------------------- main
def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rec", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--body", type=Path, default=ROOT / "models" / "body" / "open_body.npz")
    ap.add_argument("--remap-table", type=Path, help="use this remap.f2mt (from `f2m tables`) instead of building the entries")
    ap.add_argument("--jsonl", type=Path, help="output of `f2m replay --out` to compare with")
    ap.add_argument("--write-golden", type=Path)
    ap.add_argument("--frames", type=int)
    ap.add_argument("--tol", type=float, default=1e-4, help="largest joint distance allowed, metres")
    a = ap.parse_args(argv)

    meta = model_meta(a.model)
    rec = f2mrec.Recording(a.rec)
    entries, sw, sh = remap_entries(meta, rec.calibration_toml)
    if a.remap_table:
        rust, tw, th = remap_table.read_table(str(a.remap_table))
        differ = int(np.any(rust != entries, axis=-1).sum())
        print(f"{a.remap_table}: {differ} of {rust.shape[0] * rust.shape[1]} entries differ from the Python build; using the file")
        entries, sw, sh = rust, tw, th
    epe = epe_tensor(meta)
    sess_opt = ort.SessionOptions()
    sess_opt.intra_op_num_threads = 1
    sess_opt.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(a.model), sess_opt, providers=["CPUExecutionProvider"])
    body = Body(a.body)

    n = len(rec) if a.frames is None else min(a.frames, len(rec))
    frames = []
    for i in range(n):
        m, _, gt = rec.read(i)
        if m.pixel_format not in ("RGB24", "GREY"):
            raise ValueError(f"{a.rec}: frame {i}: pixel_format {m.pixel_format}: this replica handles RGB24 and GREY")
        if (m.width_px, m.height_px) != (sw, sh):
            raise ValueError(f"{a.rec}: frame {i}: size {m.width_px}x{m.height_px}, the calibration says {sw}x{sh}")
        feeds = {"image": image_tensor(rec.rgb(i), entries, sw)}
        if epe is not None:
            feeds["epe"] = epe
        params = sess.run(["params"], feeds)[0].reshape(N_PARAMS)
        frames.append(dict(index=i, seq=m.v4l2_sequence, params=params, joints=decode(params, body)))

    worst = 0.0
    if a.jsonl:
        lines = [json.loads(s) for s in a.jsonl.read_text().splitlines() if s.strip()]
        by_seq = {ln["seq"]: ln for ln in lines}
        max_abs, worst_params, worst_decode = 0.0, 0.0, 0.0
        for f in frames:
            ln = by_seq.get(f["seq"])
            if ln is None:
                raise ValueError(f"{a.jsonl}: no line with seq {f['seq']} (frame {f['index']})")
            rust = np.array(ln["joints_in_cam_m"], np.float64)
            d = np.linalg.norm(rust - f["joints"], axis=1)
            max_abs = max(max_abs, float(np.abs(rust - f["joints"]).max()))
            worst = max(worst, float(d.max()))
            # Stage split: the model's output (betas, cam_t_m as printed by replay) and the
            # decoder alone (numpy decode of replay's own betas, rotations, cam_t_m).
            p = f["params"].astype(np.float64)
            d_out = max(float(np.abs(p[144:154] - ln["betas"]).max()), float(np.abs(p[154:157] - ln["cam_t_m"]).max()))
            rots = rodrigues(np.array(ln["pose_axis_angle"], np.float64))
            own = body.joints(np.array(ln["betas"], np.float64), rots) + np.array(ln["cam_t_m"], np.float64)
            d_dec = float(np.linalg.norm(own - rust, axis=1).max())
            worst_params, worst_decode = max(worst_params, d_out), max(worst_decode, d_dec)
            print(f"frame {f['index']} seq {f['seq']}: max joint distance {d.max():.3e} m (joint {int(d.argmax())}); "
                  f"betas/cam_t_m {d_out:.1e}; decoder alone {d_dec:.1e} m")
        print(f"{len(frames)} frames, {a.rec} x {a.model}: max |joints_in_cam_m rust - python| "
              f"= {worst:.3e} m (distance), {max_abs:.3e} m (per coordinate); tol {a.tol:g} m")
        print(f"  stages: max |betas, cam_t_m rust - onnxruntime| {worst_params:.3e}; "
              f"numpy decode of rust's own outputs vs rust joints {worst_decode:.3e} m")

    if a.write_golden:
        out = {
            "what": "joints_in_cam_m of each frame from onnxruntime + numpy (tests/peers/replay/check_replay.py)",
            "recording": rel(a.rec), "recording_sha256": sha256(a.rec),
            "model": rel(a.model), "model_sha256": sha256(a.model),
            "body": rel(a.body), "body_sha256": sha256(a.body),
            "onnxruntime": ort.__version__, "numpy": np.__version__,
            "tol_m": a.tol,
            "frames": [{"index": f["index"], "seq": f["seq"],
                        "params": [float(v) for v in f["params"]],
                        "joints_in_cam_m": [[float(v) for v in j] for j in f["joints"]]} for f in frames],
        }
        a.write_golden.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {a.write_golden} ({len(frames)} frames)")
    return 1 if worst > a.tol else 0


if __name__ == "__main__":
    sys.exit(main())
