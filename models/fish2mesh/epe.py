"""Egocentric position embedding indices (paper eqs. 5-6), exactly as ARCHITECTURE.md "EPE".

For the token grid `Tw x Th = W/p x H/p`, token `(tx, ty)` (row-major `ty * Tw + tx`) takes
the ray through its centre `u = (tx + 0.5) p`, `v = (ty + 0.5) p` of the equirectangular
image, computed in f64 (`lens.equirect_rays`; degrees to radians as `deg * pi / 180`):

    lambda = (u / W - 0.5) * fov_h,  phi = (0.5 - v / H) * fov_v
    ray_in_cam = (cos(phi) sin(lambda), -sin(phi), cos(phi) cos(lambda))

Each coordinate c in [-1, 1] goes to bin `i = clamp(floor((c + 1) / 2 * B), 0, B - 1)` and
the token's row of the learned table is `(ix * B + iy) * B + iz`.
"""
from __future__ import annotations

import numpy as np

from .lens import equirect_rays


def token_rays_in_cam(input_hw: tuple[int, int], patch: int, fov_deg: tuple[float, float]) -> np.ndarray:
    """Unit rays at the token centres, f64 `[T, 3]`, row-major over (ty, tx)."""
    h, w = input_hw
    if h % patch or w % patch:
        raise ValueError(f"input_hw {input_hw}: expected both divisible by patch {patch}")
    th, tw = h // patch, w // patch
    fov_h = np.float64(fov_deg[0]) * np.pi / 180.0
    fov_v = np.float64(fov_deg[1]) * np.pi / 180.0
    tx, ty = np.meshgrid(np.arange(tw, dtype=np.float64), np.arange(th, dtype=np.float64))
    return equirect_rays((tx + 0.5) * patch, (ty + 0.5) * patch, input_hw, (fov_h, fov_v)).reshape(-1, 3)


def epe_index(input_hw: tuple[int, int], patch: int, fov_deg: tuple[float, float], bins: int) -> np.ndarray:
    """Row of `POS` for every token, u32 `[T]`."""
    ray = token_rays_in_cam(input_hw, patch, fov_deg)
    i = np.floor((ray + 1.0) / 2.0 * bins)
    i = np.clip(i, 0, bins - 1).astype(np.int64)
    idx = (i[:, 0] * bins + i[:, 1]) * bins + i[:, 2]
    return idx.astype(np.uint32)


def occupied_rows(input_hw, patch, fov_deg, bins) -> int:
    """How many distinct table rows the tokens use (a sizing aid for B)."""
    return int(np.unique(epe_index(input_hw, patch, fov_deg, bins)).size)
