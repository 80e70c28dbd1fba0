"""Render the open body model: rest T-pose and two posed meshes, as docs/body_*.png.

Poses the model with our own numpy LBS (``lbs`` below, the same maths as smplx's
``lbs``; the parity golden in ``tests/golden/smpl_parity.npz`` checks the two agree)
and draws shaded triangles with matplotlib, orthographic, from the front-left.

Run: ``.venv/bin/python models/body/render.py`` (after ``convert.py``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
DOCS = ROOT / "docs"

JOINT = {
    n: i
    for i, n in enumerate(
        [
            "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
            "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
            "neck", "left_collar", "right_collar", "head", "left_shoulder",
            "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
            "left_hand", "right_hand",
        ]
    )
}  # fmt: skip


def rodrigues(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3, 3)."""
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    k = aa / np.where(theta > 1e-12, theta, 1.0)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    z = np.zeros_like(kx)
    K = np.stack([z, -kz, ky, kz, z, -kx, -ky, kx, z], -1).reshape(aa.shape[:-1] + (3, 3))
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def lbs(model: dict, betas: np.ndarray, pose_aa: np.ndarray, transl: np.ndarray):
    """SMPL forward pass, float64: (vertices (V, 3), joints (24, 3)), both + transl."""
    parents = model["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    v_shaped = model["v_template"] + model["shapedirs"] @ betas
    J = model["J_regressor"] @ v_shaped
    R = rodrigues(pose_aa.reshape(24, 3))
    pose_feat = (R[1:] - np.eye(3)).reshape(-1)
    v_posed = v_shaped + model["posedirs"] @ pose_feat
    G = np.zeros((24, 4, 4))
    for i in range(24):
        local = np.eye(4)
        local[:3, :3] = R[i]
        local[:3, 3] = J[i] - (J[parents[i]] if i > 0 else 0.0)
        G[i] = local if i == 0 else G[parents[i]] @ local
    joints = G[:, :3, 3].copy()
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], J)
    T = np.einsum("vj,jab->vab", model["weights"], A)
    verts = np.einsum("vab,vb->va", T[:, :3, :3], v_posed) + T[:, :3, 3]
    return verts + transl, joints + transl


def pose_from(angles_deg: dict[str, tuple[float, float, float]]) -> np.ndarray:
    """Axis-angle pose (24, 3) from {joint: (x, y, z) degrees} (rotation vectors)."""
    pose = np.zeros((24, 3))
    for name, aa in angles_deg.items():
        pose[JOINT[name]] = np.deg2rad(aa)
    return pose


# Walking mid-stride: left leg forward, right leg back, arms swinging opposite.
WALK = pose_from(
    {
        "left_hip": (-30, 0, 0),
        "left_knee": (10, 0, 0),
        "right_hip": (20, 0, 0),
        "right_knee": (35, 0, 0),
        "right_ankle": (-10, 0, 0),
        "left_shoulder": (0, 0, -75),
        "right_shoulder": (0, 0, 75),
        "left_elbow": (0, -20, 0),
        "right_elbow": (0, 20, 0),
        "spine1": (5, 0, 0),
    }
)
# Sitting, reaching forward and up with the right arm; head turned towards it.
SIT_REACH = pose_from(
    {
        "left_hip": (-90, 0, 0),
        "right_hip": (-90, 0, 0),
        "left_knee": (90, 0, 0),
        "right_knee": (90, 0, 0),
        "spine2": (10, 0, 0),
        "left_shoulder": (0, 0, -70),
        "left_elbow": (0, -60, 0),
        "right_shoulder": (0, 45, -55),
        "right_elbow": (0, 15, 0),
        "head": (0, -20, 0),
        "neck": (10, 0, 0),
    }
)


def draw_mesh(ax, verts, faces, joints=None, color=(0.72, 0.62, 0.55), elev=10, azim=-60):
    """Shaded triangles in an orthographic mplot3d axes; the model's Y up is drawn up."""
    # Plot axes: x -> X, y -> -Z (depth), z -> Y (up).
    P = np.stack([verts[:, 0], -verts[:, 2], verts[:, 1]], axis=1)
    tri = P[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    # Light from the camera side, a bit from above.
    e, a = np.deg2rad(elev + 25), np.deg2rad(azim + 20)
    light = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
    colors = np.clip(np.asarray(color)[None] * shade[:, None], 0, 1)
    pc = Poly3DCollection(tri, facecolors=colors, edgecolors=colors, linewidths=0.2)
    ax.add_collection3d(pc)
    if joints is not None:  # drawn on top of the mesh, as an x-ray
        ax.computed_zorder = False
        pc.set_zorder(1)
        J = np.stack([joints[:, 0], -joints[:, 2], joints[:, 1]], axis=1)
        ax.scatter(J[:, 0], J[:, 1], J[:, 2], c="crimson", s=7, depthshade=False, zorder=5)
    used = P[np.unique(faces)]
    lo, hi = used.min(0), used.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 * 1.02
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1), zoom=1.3)
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def render(model: dict, betas, pose, path: Path, title: str, views=((10, -60), (10, 30)),
           show_joints: bool = False):  # fmt: skip
    verts, joints = lbs(model, betas, pose, np.zeros(3))
    faces = model["f"].astype(np.int64)
    fig = plt.figure(figsize=(4.0 * len(views), 4.6), dpi=110)
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        last = k == len(views) - 1
        draw_mesh(ax, verts, faces, joints if show_joints and last else None, elev=elev, azim=azim)
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.93, wspace=0)
    fig.savefig(path)
    plt.close(fig)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=HERE / "open_body.npz")
    ap.add_argument("--out-dir", type=Path, default=DOCS)
    a = ap.parse_args()
    d = np.load(a.model)
    model = {k: d[k] for k in d.files}
    model["J_regressor"] = model["J_regressor"].astype(np.float64)
    model["posedirs"] = model["posedirs"].reshape(-1, 3, model["posedirs"].shape[-1])
    a.out_dir.mkdir(parents=True, exist_ok=True)
    zero = np.zeros(model["shapedirs"].shape[-1])
    render(model, zero, np.zeros((24, 3)), a.out_dir / "body_rest.png",
           "open body model: rest T-pose, betas = 0; right: the 24 joints (J_regressor)",
           views=((10, -60), (10, -90)), show_joints=True)  # fmt: skip
    render(model, zero, WALK, a.out_dir / "body_posed_1.png",
           "posed: walking (front-left, back-right)")  # fmt: skip
    b = zero.copy()
    b[0] = 1.5
    render(model, b, SIT_REACH, a.out_dir / "body_posed_2.png",
           "posed: sitting, reaching up with the right arm (beta0 = +1.5: taller)")  # fmt: skip


if __name__ == "__main__":
    main()
