"""Fisheye projection in torch for the 2D joint loss (camera frame: x right, y down, z
forward, ARCHITECTURE.md "Frames and units").

Kannala-Brandt (OpenCV `cv::fisheye`): `theta = atan2(|xy|, z)`,
`theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`,
`u = fx theta_d x / |xy| + cx`, `v = fy theta_d y / |xy| + cy`; equidistant is KB with
`k = 0`. Pixels use the top-left-corner origin of the contract.
"""
from __future__ import annotations

import dataclasses

import torch


@dataclasses.dataclass(frozen=True)
class Lens:
    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    width: int = 0
    height: int = 0

    def tensor(self, device=None) -> torch.Tensor:
        return torch.tensor([self.fx, self.fy, self.cx, self.cy, *self.k], dtype=torch.float32, device=device)


def project_kb(points_in_cam: torch.Tensor, lens_params: torch.Tensor) -> torch.Tensor:
    """`[..., 3]` metres -> `[..., 2]` pixels; `lens_params` = fx, fy, cx, cy, k1..k4
    (shape `[8]` or broadcastable `[..., 8]`)."""
    x, y, z = points_in_cam[..., 0], points_in_cam[..., 1], points_in_cam[..., 2]
    r = torch.sqrt(x * x + y * y + 1e-12)
    theta = torch.atan2(r, z)
    t2 = theta * theta
    p = lens_params
    fx, fy, cx, cy = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    k1, k2, k3, k4 = p[..., 4], p[..., 5], p[..., 6], p[..., 7]
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    s = theta_d / r
    return torch.stack([fx * s * x + cx, fy * s * y + cy], dim=-1)
