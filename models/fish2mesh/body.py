"""Differentiable body model pieces for training and evaluation (torch).

* `rot6d_to_matrix` / `matrix_to_rot6d`: the 6D layout of ARCHITECTURE.md (columns a1, a2
  of R, Gram-Schmidt).
* `JointDecoder`: SMPL joints only, from the open body npz (`models/body/open_body.npz`):
  `J = J_regressor @ (v_template + shapedirs . betas)`, then forward kinematics with the
  kinematic tree; no mesh (fast). Joints are in the body frame (root at `J_0`, rotated
  about it by the global orientation), so `joints_in_cam = decode(R, betas) + cam_t_m`.
* `lbs_vertices`: the full mesh through `smplx.lbs.lbs` with the npz arrays (PA-MPVPE).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from .contract import N_BETAS, N_JOINTS


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """`[..., 6]` (a1, a2) -> `[..., 3, 3]` with columns b1, b2, b3."""
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1, eps=1e-8)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(r: torch.Tensor) -> torch.Tensor:
    return torch.cat([r[..., :, 0], r[..., :, 1]], dim=-1)


def _key(npz, *names):
    for n in names:
        if n in npz:
            return np.asarray(npz[n])
    raise KeyError(f"body npz: none of the arrays {names} (have {sorted(npz.keys())})")


def load_body_npz(path: str) -> dict[str, np.ndarray]:
    z = np.load(path, allow_pickle=False)
    out = {
        "v_template": _key(z, "v_template").astype(np.float64),
        "shapedirs": _key(z, "shapedirs").astype(np.float64),
        "J_regressor": _key(z, "J_regressor").astype(np.float64),
        "weights": _key(z, "weights", "lbs_weights").astype(np.float64),
        "posedirs": _key(z, "posedirs").astype(np.float64),
    }
    if "parents" in z:
        parents = np.asarray(z["parents"]).astype(np.int64)
    else:
        parents = np.asarray(z["kintree_table"])[0].astype(np.int64)
    parents = np.where(parents > N_JOINTS, -1, parents)  # uint32 max in SMPL pickles
    parents[0] = -1
    out["parents"] = parents
    if "faces" in z or "f" in z:
        out["faces"] = _key(z, "faces", "f").astype(np.int64)
    out["shapedirs"] = out["shapedirs"][:, :, :N_BETAS]
    return out


class JointDecoder(nn.Module):
    def __init__(self, body: dict[str, np.ndarray]):
        super().__init__()
        jr, vt, sd = body["J_regressor"], body["v_template"], body["shapedirs"]
        self.register_buffer("j_template", torch.tensor(jr @ vt, dtype=torch.float32))  # [24,3]
        self.register_buffer("j_shapedirs", torch.tensor(np.einsum("jv,vkb->jkb", jr, sd), dtype=torch.float32))
        self.parents = [int(p) for p in body["parents"]]

    def rest_joints(self, betas):  # [B,10] -> [B,24,3]
        return self.j_template + torch.einsum("jkb,nb->njk", self.j_shapedirs, betas)

    def forward(self, rotmats, betas):  # [B,24,3,3], [B,10] -> [B,24,3]
        j = self.rest_joints(betas)
        pos = [None] * N_JOINTS
        rot = [None] * N_JOINTS
        for i, p in enumerate(self.parents):
            if p < 0:
                rot[i] = rotmats[:, i]
                pos[i] = j[:, i]
            else:
                rot[i] = rot[p] @ rotmats[:, i]
                pos[i] = pos[p] + (rot[p] @ (j[:, i] - j[:, p]).unsqueeze(-1)).squeeze(-1)
        return torch.stack(pos, dim=1)


def lbs_vertices(body: dict[str, np.ndarray], rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """Mesh vertices in the body frame through smplx's LBS with the npz arrays (f64)."""
    from smplx.lbs import lbs

    d = torch.float64
    vt = torch.tensor(body["v_template"], dtype=d)
    sd = torch.tensor(body["shapedirs"], dtype=d)
    pdirs = torch.tensor(body["posedirs"], dtype=d)
    if pdirs.ndim == 3:  # [V,3,207] -> smplx's [207, V*3]
        pdirs = pdirs.reshape(-1, pdirs.shape[-1]).T
    jr = torch.tensor(body["J_regressor"], dtype=d)
    w = torch.tensor(body["weights"], dtype=d)
    parents = torch.tensor(body["parents"], dtype=torch.long)
    verts, _ = lbs(betas.to(d), rotmats.to(d), vt, sd, pdirs, jr, parents, w, pose2rot=False)
    return verts
