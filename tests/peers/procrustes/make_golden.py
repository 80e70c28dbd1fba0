"""Golden vectors for PA-MPJPE: the 4D-Humans similarity transform (Umeyama, with scale
and the reflection fix), as in `hmr2/utils/pose_utils.py::compute_similarity_transform`,
re-typed here in numpy (same formula: SVD of the cross-covariance, det correction,
scale = trace(R K) / var1).

Writes tests/golden/procrustes.json: cases of (pred, gt) 24x3 point sets with the aligned
prediction and the PA-MPJPE, checked by tests/tests/procrustes_golden.rs.
Run: .venv/bin/python tests/peers/procrustes/make_golden.py
"""
import json
import pathlib

import numpy as np
from scipy.spatial.transform import Rotation


def compute_similarity_transform(S1, S2):
    """S1, S2: (N, 3). Returns S1 aligned to S2 (the 4D-Humans formula)."""
    S1 = S1.T
    S2 = S2.T
    mu1 = S1.mean(axis=1, keepdims=True)
    mu2 = S2.mean(axis=1, keepdims=True)
    X1 = S1 - mu1
    X2 = S2 - mu2
    var1 = np.sum(X1 ** 2)
    K = X1 @ X2.T
    U, s, Vh = np.linalg.svd(K)
    V = Vh.T
    Z = np.eye(3)
    Z[-1, -1] *= np.sign(np.linalg.det(U @ V.T))
    R = V @ Z @ U.T
    scale = np.trace(R @ K) / var1
    t = mu2 - scale * (R @ mu1)
    S1_hat = scale * R @ S1 + t
    return S1_hat.T, scale


def main():
    rng = np.random.default_rng(20261212)
    cases = []
    for i in range(50):
        gt = rng.normal(0, 0.4, size=(24, 3))
        rot = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        scale = rng.uniform(0.6, 1.6)
        noise = rng.normal(0, 0.03 if i % 2 else 0.15, size=(24, 3))
        pred = scale * (gt @ rot.T) + rng.normal(0, 1.0, size=3) + noise
        if i % 10 == 9:
            pred[:, 0] *= -1.0  # a mirrored prediction: the determinant fix matters
        # f32 inputs as the Rust side reads them.
        pred = pred.astype(np.float32).astype(np.float64)
        gt = gt.astype(np.float32).astype(np.float64)
        aligned, s = compute_similarity_transform(pred, gt)
        pa = float(np.linalg.norm(aligned - gt, axis=1).mean())
        mp = float(np.linalg.norm(pred - gt, axis=1).mean())
        cases.append({
            "pred": pred.tolist(), "gt": gt.tolist(), "aligned": aligned.tolist(),
            "scale": float(s), "pa_mpjpe": pa, "mpjpe": mp,
        })
    out = pathlib.Path(__file__).resolve().parents[2] / "golden" / "procrustes.json"
    out.write_text(json.dumps({"source": "4D-Humans compute_similarity_transform (numpy)", "cases": cases}))
    print(f"wrote {out} ({len(cases)} cases)")


if __name__ == "__main__":
    main()
