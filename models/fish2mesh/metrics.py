"""Evaluation metrics (millimetres in, millimetres out).

PA-* use the per-frame similarity transform with scale and the reflection (determinant)
fix, as 4D-Humans `compute_similarity_transform` (Umeyama): the prediction is aligned to
the ground truth before the mean per-point distance is taken.
"""
from __future__ import annotations

import json

import numpy as np

from .contract import CONFIDENCE_HEAD_WEIGHT


def similarity_align(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Align `pred [N,P,3]` to `gt [N,P,3]` by the best s R + t per frame."""
    mu_p = pred.mean(axis=1, keepdims=True)
    mu_g = gt.mean(axis=1, keepdims=True)
    x1 = pred - mu_p
    x2 = gt - mu_g
    var1 = (x1 ** 2).sum(axis=(1, 2))
    k = np.einsum("npi,npj->nij", x1, x2)  # [N,3,3] = X1^T X2
    u, _, vt = np.linalg.svd(k)
    v = np.transpose(vt, (0, 2, 1))
    z = np.tile(np.eye(3), (pred.shape[0], 1, 1))
    z[:, -1, -1] *= np.sign(np.linalg.det(np.einsum("nij,nkj->nik", u, v)))  # det(U V^T)
    r = np.einsum("nij,njk,nlk->nil", v, z, u)  # V Z U^T
    trace = np.einsum("nii->n", np.einsum("nij,njk->nik", r, k))
    scale = trace / np.maximum(var1, 1e-12)
    t = mu_g[:, 0] - scale[:, None] * np.einsum("nij,nj->ni", r, mu_p[:, 0])
    return scale[:, None, None] * np.einsum("nij,npj->npi", r, pred) + t[:, None, :]


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    return float(np.linalg.norm(pred - gt, axis=-1).mean())


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    return mpjpe(similarity_align(pred, gt), gt)


def joint_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """`mpjpe_mm` and `pa_mpjpe_mm` of `pred` against `gt` (`[N,P,3]`, mm)."""
    return {"mpjpe_mm": mpjpe(pred, gt), "pa_mpjpe_mm": pa_mpjpe(pred, gt)}


def emit(result: dict, json_path: str | None) -> int:
    """A tool's result: one JSON line on stdout, and the file `json_path` when given; 0."""
    print(json.dumps(result))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=1)
    return 0


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (scipy)."""
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def confidence_estimate(pred_mm: np.ndarray, d_mm: np.ndarray, w: float = CONFIDENCE_HEAD_WEIGHT) -> np.ndarray:
    """The runtime's error estimate: the weighted geometric mean `pred^w * d^(1-w)` of the
    error head's prediction and the two heads' disagreement when both exist
    (`f2m_runtime::pipeline::confidence_from_estimates`), else the head's."""
    if np.isnan(d_mm).any():
        return pred_mm
    return np.maximum(pred_mm, 1e-3) ** w * np.maximum(d_mm, 1e-3) ** (1 - w)
