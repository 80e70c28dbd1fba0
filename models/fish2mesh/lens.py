"""The camera geometry of the Python side, written once (camera frame: x right, y down,
z forward, ARCHITECTURE.md "Frames and units"; pixels with the top-left-corner origin of
the contract).

The fisheye lens, Kannala-Brandt (OpenCV `cv::fisheye`): `theta = atan2(|xy|, z)`,
`theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`,
`u = fx theta_d x / |xy| + cx`, `v = fy theta_d y / |xy| + cy`; equidistant is KB with
`k = 0`.
* `lens_from_toml`: a calibration's lens as KB parameters (a dict), `lens_vector` the
  `[8]` vector `fx, fy, cx, cy, k1..k4` the cached labels store;
* `project_np`: numpy f64, NaN past the lens's field of view (the remap table's,
  `remap_table.build_entries`, bit for bit with the runtime's);
* `project_kb`: torch, differentiable (the 2D joint loss of `train.py`).

The equirectangular view (the model's input): pixel position `(u, v)` of a `W x H` image
-> `lambda = (u / W - 0.5) fov_h`, `phi = (0.5 - v / H) fov_v`, ray
`(cos(phi) sin(lambda), -sin(phi), cos(phi) cos(lambda))`.
* `equirect_rays`: that ray (the EPE's token rays, `epe.py`, and the remap's pixel rays);
* `equirect_map`: the fisheye position sampled by every equirect pixel centre;
* `equirect_uv`: its inverse, points -> `(u, v)` in `[0, 1]` (the heatmap targets).

torch is imported by `project_kb` only: the remap replica and the peer scripts that use
it (`tests/peers/replay/`) need numpy alone.
"""
from __future__ import annotations

import tomllib

import numpy as np

KB_MODELS = ("kannala_brandt", "kannala-brandt", "kb")


# ---------------------------------------------------------------------------- the lens
def lens_from_toml(text: str) -> dict:
    """The calibration's lens as KB parameters (fx, fy, cx, cy, k1..k4), pixels with the
    top-left-corner origin; equidistant is KB with k = 0."""
    c = tomllib.loads(text)
    lens = c["lens"]
    model = lens["model"]
    w, h = int(c["width_px"]), int(c["height_px"])
    if model == "equidistant":
        f = float(lens["f_px"])
        p = dict(fx=f, fy=f, cx=float(lens["cx_px"]), cy=float(lens["cy_px"]), k=(0.0, 0.0, 0.0, 0.0))
    elif model in KB_MODELS:
        k = lens.get("k")
        if k is None:
            k = [lens.get(f"k{i}", 0.0) for i in range(1, 5)]
        p = dict(fx=float(lens["fx_px"]), fy=float(lens["fy_px"]), cx=float(lens["cx_px"]), cy=float(lens["cy_px"]),
                 k=tuple(float(v) for v in k))
    else:
        raise ValueError(f"calibration: field `lens.model`: expected equidistant or kannala_brandt, found {model!r}")
    p["width"], p["height"] = w, h
    p["fov_deg"] = float(lens.get("fov_deg", 180.0))
    return p


def lens_vector(p: dict) -> np.ndarray:
    """`[8]` f32: fx, fy, cx, cy, k1..k4 (what `labels.npz` stores as `lens`)."""
    return np.array([p["fx"], p["fy"], p["cx"], p["cy"], *p["k"]], np.float32)


def kb_theta_d(theta, k1, k2, k3, k4):
    """The KB distortion polynomial (numpy arrays or torch tensors alike)."""
    t2 = theta * theta
    return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def _kb_pixels(s, x, y, fx, fy, cx, cy):
    """`(u, v)` from the scale `s = theta_d / |xy|`."""
    return fx * s * x + cx, fy * s * y + cy


def project_np(ray: np.ndarray, p: dict) -> np.ndarray:
    """f64 rays `[...,3]` -> fisheye pixels `[...,2]` (KB), NaN past the lens's FOV."""
    x, y, z = ray[..., 0], ray[..., 1], ray[..., 2]
    r = np.sqrt(x * x + y * y)
    theta = np.arctan2(r, z)
    td = kb_theta_d(theta, *p["k"])
    s = np.where(r > 1e-15, td / np.maximum(r, 1e-300), 0.0)
    uv = np.stack(_kb_pixels(s, x, y, p["fx"], p["fy"], p["cx"], p["cy"]), axis=-1)
    uv[theta > np.deg2rad(p["fov_deg"] / 2)] = np.nan
    return uv


def project_kb(points_in_cam, lens_params):
    """torch `[..., 3]` metres -> `[..., 2]` pixels; `lens_params` = fx, fy, cx, cy, k1..k4
    (shape `[8]` or broadcastable `[..., 8]`)."""
    import torch

    x, y, z = points_in_cam[..., 0], points_in_cam[..., 1], points_in_cam[..., 2]
    r = torch.sqrt(x * x + y * y + 1e-12)
    theta = torch.atan2(r, z)
    p = lens_params
    td = kb_theta_d(theta, p[..., 4], p[..., 5], p[..., 6], p[..., 7])
    return torch.stack(_kb_pixels(td / r, x, y, p[..., 0], p[..., 1], p[..., 2], p[..., 3]), dim=-1)


# ---------------------------------------------------------------------------- the view
def equirect_rays(u: np.ndarray, v: np.ndarray, input_hw, fov_rad) -> np.ndarray:
    """Unit rays `[..., 3]` through equirect pixel positions `u, v` (pixels, f64) of an
    `input_hw` image spanning `fov_rad` (horizontal, vertical, radians)."""
    h, w = input_hw
    lam = (u / w - 0.5) * fov_rad[0]
    phi = (0.5 - v / h) * fov_rad[1]
    return np.stack([np.cos(phi) * np.sin(lam), -np.sin(phi), np.cos(phi) * np.cos(lam)], axis=-1)


def equirect_map(input_hw, fov_deg, p: dict) -> np.ndarray:
    """Fisheye pixel position (u, v) sampled by every equirect pixel centre, f64 `[H,W,2]`."""
    h, w = input_hw
    u = np.arange(w, dtype=np.float64) + 0.5
    v = np.arange(h, dtype=np.float64) + 0.5
    uu, vv = np.meshgrid(u, v)
    ray = equirect_rays(uu, vv, input_hw, (np.deg2rad(fov_deg[0]), np.deg2rad(fov_deg[1])))
    return project_np(ray, p)


def equirect_uv(joints_in_cam_m: np.ndarray, fov_deg) -> tuple[np.ndarray, np.ndarray]:
    """Points -> equirect (u, v) in [0, 1] of the model's input (the inverse of
    `equirect_rays`: lambda = atan2(x, z), phi = asin(-y / |p|)), and whether the point is
    inside the view."""
    p = joints_in_cam_m.astype(np.float64)
    r = np.linalg.norm(p, axis=-1).clip(1e-9)
    lam = np.arctan2(p[..., 0], p[..., 2])
    phi = np.arcsin(np.clip(-p[..., 1] / r, -1, 1))
    u = lam / np.deg2rad(fov_deg[0]) + 0.5
    v = 0.5 - phi / np.deg2rad(fov_deg[1])
    inside = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1) & (r > 0.05)
    return np.stack([u, v], -1).astype(np.float32), inside
