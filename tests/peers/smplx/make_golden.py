"""Golden vectors for the SMPL forward pass of the open body model, from smplx.

Calls ``smplx.lbs.lbs`` (the reference SMPL forward pass) directly on the arrays of
``models/body/open_body.npz`` (smplx's ``SMPL`` class cannot load another topology: it
unpickles its model file and adds extra joints at SMPL vertex ids), in float64, for
``N_SETS`` random parameter sets, and cross-checks every output against an independent
numpy LBS written here (assert < 1e-9 m).

Parameters (seeded numpy PCG64, so the same on every machine):
    betas           ~ N(0, 1), (N, 10)
    pose_axis_angle ~ N(0, 0.5 rad) per component, all 24 joints, joint 0 the global
                      orientation, (N, 24, 3)
    transl          ~ N(0, 0.3 m), (N, 3)

Writes ``tests/golden/smpl_parity.npz``:
    betas (N, 10) f64, pose_axis_angle (N, 24, 3) f64, transl (N, 3) f64,
    joints (N, 24, 3) f64     smplx's J_transformed + transl (posed joints, metres),
    vertices (N, V, 3) f32    smplx's posed vertices + transl (metres),
    rest_joints (24, 3) f64   J_regressor @ v_template,
    model_sha256 (32,) u8     SHA-256 of the open_body.npz the vectors were made from.

smplx's Rodrigues (``batch_rodrigues``) takes the angle as ``|r + 1e-8|`` and the axis
as ``r / angle``; the numpy reference mirrors that convention so the two agree to
round-off, and the script also prints how far an exact Rodrigues lands from smplx
(about 1e-8 m), which is the floor any other exact implementation will see.

Run: ``.venv/bin/python tests/peers/smplx/make_golden.py`` (a few seconds).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from smplx.lbs import lbs  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "models" / "body" / "open_body.npz"
OUT = ROOT / "tests" / "golden" / "smpl_parity.npz"
sys.path.insert(0, str(ROOT / "models" / "body"))
from npz_io import save_npz_deterministic  # noqa: E402  (numpy only, shared with convert.py)

SEED = 20250608
N_SETS = 100
POSE_STD_RAD = 0.5
TRANSL_STD_M = 0.3
SMPLX_RODRIGUES_EPS = 1e-8  # smplx.lbs.batch_rodrigues: angle = |r + 1e-8|


def load_model(path: Path) -> dict[str, np.ndarray]:
    d = np.load(path)
    m = {k: d[k] for k in d.files}
    parents = m["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    m["parents"] = parents
    return m


def sample(n_betas: int, rng: np.random.Generator):
    betas = rng.standard_normal((N_SETS, n_betas))
    pose = rng.normal(0.0, POSE_STD_RAD, (N_SETS, 24, 3))
    transl = rng.normal(0.0, TRANSL_STD_M, (N_SETS, 3))
    return betas, pose, transl


def run_smplx(m, betas, pose, transl):
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)  # noqa: E731
    nv = m["v_template"].shape[0]
    # smplx keeps posedirs as (P, V * 3): SMPL's (V, 3, P) reshaped and transposed.
    posedirs = m["posedirs"].reshape(nv * 3, -1).T
    with torch.no_grad():
        verts, joints = lbs(
            t(betas),
            t(pose.reshape(len(pose), -1)),
            t(m["v_template"]),
            t(m["shapedirs"]),
            t(posedirs),
            t(m["J_regressor"]),
            torch.as_tensor(m["parents"], dtype=torch.long),
            t(m["weights"]),
            pose2rot=True,
        )
    return verts.numpy() + transl[:, None], joints.numpy() + transl[:, None]


def rodrigues(r: np.ndarray, eps: float) -> np.ndarray:
    """(..., 3) -> (..., 3, 3). eps = 0: exact; eps = 1e-8: smplx's convention."""
    angle = np.linalg.norm(r + eps, axis=-1, keepdims=True)
    k = r / angle
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    z = np.zeros_like(kx)
    K = np.stack([z, -kz, ky, kz, z, -kx, -ky, kx, z], -1).reshape(r.shape[:-1] + (3, 3))
    s, c = np.sin(angle)[..., None], np.cos(angle)[..., None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def numpy_lbs(m, betas, pose, transl, eps):
    """Independent SMPL forward pass: shape blend, joints, forward kinematics, LBS."""
    n = len(betas)
    parents = m["parents"]
    v_shaped = m["v_template"][None] + np.einsum("vck,nk->nvc", m["shapedirs"], betas)
    J = np.einsum("jv,nvc->njc", m["J_regressor"], v_shaped)
    R = rodrigues(pose, eps)  # (n, 24, 3, 3)
    feat = (R[:, 1:] - np.eye(3)).reshape(n, -1)
    v_posed = v_shaped + np.einsum("vcp,np->nvc", m["posedirs"], feat)
    G = np.zeros((n, 24, 4, 4))
    for i in range(24):
        local = np.zeros((n, 4, 4))
        local[:, :3, :3] = R[:, i]
        local[:, :3, 3] = J[:, i] - (J[:, parents[i]] if i > 0 else 0.0)
        local[:, 3, 3] = 1.0
        G[:, i] = local if i == 0 else G[:, parents[i]] @ local
    joints = G[:, :, :3, 3].copy()
    # Skinning transforms: G_i with the rest joint moved to the origin first.
    A = G.copy()
    A[:, :, :3, 3] -= np.einsum("njab,njb->nja", G[:, :, :3, :3], J)
    T = np.einsum("vj,njab->nvab", m["weights"], A)
    verts = np.einsum("nvab,nvb->nva", T[:, :, :3, :3], v_posed) + T[:, :, :3, 3]
    return verts + transl[:, None], joints + transl[:, None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=MODEL)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    torch.set_num_threads(1)

    m = load_model(a.model)
    rng = np.random.default_rng(SEED)
    betas, pose, transl = sample(m["shapedirs"].shape[-1], rng)

    verts, joints = run_smplx(m, betas, pose, transl)
    ref_v, ref_j = numpy_lbs(m, betas, pose, transl, SMPLX_RODRIGUES_EPS)
    dv, dj = np.abs(verts - ref_v).max(), np.abs(joints - ref_j).max()
    print(f"smplx vs numpy LBS (smplx's Rodrigues): max |dvertex| {dv:.3e} m, "
          f"max |djoint| {dj:.3e} m")  # fmt: skip
    assert dv < 1e-9 and dj < 1e-9, (dv, dj)
    ex_v, ex_j = numpy_lbs(m, betas, pose, transl, 0.0)
    print(f"smplx vs exact Rodrigues: max |dvertex| {np.abs(verts - ex_v).max():.3e} m, "
          f"max |djoint| {np.abs(joints - ex_j).max():.3e} m")  # fmt: skip
    # Invariants the golden relies on.
    rest = m["J_regressor"] @ m["v_template"]
    zero_v, zero_j = run_smplx(m, np.zeros((1, betas.shape[1])), np.zeros((1, 24, 3)), np.zeros((1, 3)))
    assert np.abs(zero_j[0] - rest).max() < 1e-12
    assert np.abs(zero_v[0] - m["v_template"]).max() < 1e-12
    v32 = verts.astype(np.float32)
    print(f"float32 rounding of the stored vertices: max {np.abs(v32 - verts).max():.3e} m")

    arrays = {
        "betas": betas,
        "pose_axis_angle": pose,
        "transl": transl,
        "joints": joints,
        "vertices": v32,
        "rest_joints": rest,
        "model_sha256": np.frombuffer(hashlib.sha256(a.model.read_bytes()).digest(), np.uint8),
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    save_npz_deterministic(a.out, arrays)
    back = np.load(a.out)
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and np.array_equal(back[k], v), k
    print(f"wrote {a.out} ({a.out.stat().st_size / 1e6:.2f} MB): {N_SETS} sets, "
          f"{verts.shape[1]} vertices, sha256 {hashlib.sha256(a.out.read_bytes()).hexdigest()[:16]}")  # fmt: skip
    print(f"joint range over the sets: {joints.min():.3f} .. {joints.max():.3f} m")


if __name__ == "__main__":
    main()
