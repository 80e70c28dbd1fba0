"""Build ``models/body/open_body.npz``: an open body model in SMPL's ``.npz`` layout.

Source: the ``anny`` package (NAVER, Apache-2.0 code; MakeHuman CC0 data). No SMPL data
is read or included. The steps, all deterministic (fixed seeds, float64,
single-threaded BLAS and torch; two runs write the same bytes):

1. Sample ``N_SHAPES`` realistic adult phenotypes with Anny's WHO-calibrated
   ``SimpleShapeDistribution`` (morphological age uniform in [20, 70] years, gender
   uniform in [0, 1], height / weight / muscle / proportions drawn conditionally on age
   and gender) and build their rest meshes and rig (Anny's default 104-bone rig, a
   pruned MakeHuman rig).
2. Move every mesh from Anny's frame (Z up, facing -Y, metres) to SMPL's (Y up, facing
   +Z, the body's left at +X) and re-pose Anny's A-pose into SMPL's T-pose by linear
   blend skinning with Anny's own weights: upper arms horizontal along +-X, elbows and
   wrists straight, palms down, thumbs forward. Legs, spine and head stay as they are.
3. Drop the mouth-interior part (tongue / teeth, not visible), keep body and eyes, and
   decimate the mean mesh with meshoptimizer (edge collapse onto a subset of the
   original vertices, so every kept vertex is an exact Anny vertex, with its exact
   shape and skinning data) to about SMPL's vertex count.
4. ``v_template`` = mean T-pose mesh, ``shapedirs`` = the first 10 principal components
   of the sampled meshes, each scaled by its standard deviation (betas ~ N(0, 1)).
5. Joints: SMPL's 24, defined from Anny's bone heads (``JOINT_SOURCES``), re-posed
   with the mesh. ``J_regressor`` is fitted per joint by non-negative least squares with
   rows summing to one, over candidate vertices of the joint's own and neighbouring
   segments near the joint, so that ``J_regressor @ vertices`` reproduces the joints
   over all sampled shapes.
6. ``weights``: Anny's per-bone weights summed onto SMPL's 24 segments
   (``segment_of_bone``) and renormalised. ``posedirs`` are zeros: Anny has no pose
   correctives.

Run from anywhere: ``.venv/bin/python models/body/convert.py`` (about 1 minute on
2 cores; Anny builds its data cache under ``~/.cache/anny`` on first use, ~2 minutes
more). Prints the figures reported in ``README.md``; ``--verify-only`` checks a file.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

# Single-threaded BLAS: the same bits from run to run.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402
import scipy.sparse  # noqa: E402
import scipy.sparse.csgraph  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from npz_io import save_npz_deterministic  # noqa: E402  (this folder's; a script, run by path)

OUT_PATH = HERE / "open_body.npz"

SEED = 20250607
N_SHAPES = 1200  # phenotypes sampled for the PCA and the regressor fit
N_FIT = 400  # of which the J_regressor is fitted on the first N_FIT ...
# ... and checked on the rest (held out).
N_BETAS = 10
N_POSE_BASIS = 207  # SMPL: 23 joints x 9
TARGET_VERTICES = 6890  # SMPL's count; meshoptimizer lands close to it
AGE_RANGE_YEARS = (20.0, 70.0)
FEET_Y_M = -1.15  # sole of the mean body, about where SMPL's template has it

# SMPL joint order, parents (root: 4294967295 as in SMPL's kintree_table).
JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
    "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
]  # fmt: skip
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
ROOT_PARENT_U32 = 4294967295


def _sided(name: str) -> list[str]:
    return [name.replace("{s}", "L"), name.replace("{s}", "R")]


# Each SMPL joint is the mean of these Anny bone heads (MakeHuman rig names).
JOINT_SOURCES: dict[str, list[str]] = {
    "pelvis": ["root"],
    "spine1": ["spine03"],
    "spine2": ["spine02"],
    "spine3": ["spine01"],
    "neck": ["neck01"],
    "head": ["head"],
}
for _side, _s in (("left", "L"), ("right", "R")):
    JOINT_SOURCES.update(
        {
            f"{_side}_hip": [f"upperleg01.{_s}"],
            f"{_side}_knee": [f"lowerleg01.{_s}"],
            f"{_side}_ankle": [f"foot.{_s}"],
            # The ball of the foot: the mean of the five metatarsophalangeal joints.
            f"{_side}_foot": [f"toe{i}-1.{_s}" for i in range(1, 6)],
            f"{_side}_collar": [f"clavicle.{_s}"],
            f"{_side}_shoulder": [f"upperarm01.{_s}"],
            f"{_side}_elbow": [f"lowerarm01.{_s}"],
            f"{_side}_wrist": [f"wrist.{_s}"],
            # The knuckles of the four fingers (metacarpophalangeal joints).
            f"{_side}_hand": [f"finger{i}-1.{_s}" for i in range(2, 6)],
        }
    )


def segment_of_bone(bone: str) -> str:
    """The SMPL segment (joint name) whose rotation moves the vertices of an Anny bone."""
    if bone in ("root", "spine05", "spine04") or bone.startswith("pelvis."):
        return "pelvis"
    if bone == "spine03":
        return "spine1"
    if bone == "spine02":
        return "spine2"
    if bone == "spine01":
        return "spine3"
    if bone.startswith("neck"):
        return "neck"
    if bone in ("head", "jaw") or bone.startswith("eye"):
        return "head"
    if "." not in bone:
        return "head"  # remaining unsided face bones of bigger rigs
    base, side = bone.rsplit(".", 1)
    side = {"L": "left", "R": "right"}[side]
    if base.startswith("upperleg"):
        return f"{side}_hip"
    if base.startswith("lowerleg"):
        return f"{side}_knee"
    if base == "foot":
        return f"{side}_ankle"
    if base.startswith("toe"):
        return f"{side}_foot"
    if base in ("clavicle", "shoulder01"):
        return f"{side}_collar"
    if base.startswith("upperarm"):
        return f"{side}_shoulder"
    if base.startswith("lowerarm"):
        return f"{side}_elbow"
    if base in ("wrist", "finger1-1") or base.startswith("metacarpal"):
        return f"{side}_wrist"  # palm and thumb base
    if base.startswith("finger"):
        return f"{side}_hand"
    return "head"  # sided face bones (eyes, lids, ...) of bigger rigs


# Anny (Z up, facing -Y) to SMPL (Y up, facing +Z): x' = x, y' = z, z' = -y.
SMPL_FROM_ANNY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


# ----------------------------------------------------------------------------- rotations


def rot_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched smallest rotation taking direction a (..., 3) onto direction b (..., 3)."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    angle = np.arctan2(s, c)
    safe = np.where(s > 1e-12, s, 1.0)
    return axis_angle_to_mat(axis / safe[..., None] * angle[..., None])


def axis_angle_to_mat(aa: np.ndarray) -> np.ndarray:
    """Rodrigues, batched (..., 3) -> (..., 3, 3)."""
    theta = np.linalg.norm(aa, axis=-1)
    safe = np.where(theta > 1e-12, theta, 1.0)
    k = aa / safe[..., None]
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(
        aa.shape[:-1] + (3, 3)
    )
    s = np.sin(theta)[..., None, None]
    c = np.cos(theta)[..., None, None]
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + s * K + (1.0 - c) * (K @ K)


def twist_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    return axis_angle_to_mat(axis * angle[..., None])


# ----------------------------------------------------------------------------- Anny


def load_anny():
    """Anny's default full-body model (rig 'anny', topology 'anny'), float64, plain LBS."""
    import warnings

    import anny

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = anny.Anny(rig="anny", topology="anny", skinning_method="lbs")
    return model


def sample_phenotypes(model, n: int, seed: int):
    """Adult phenotypes from Anny's WHO-calibrated distribution, deterministic."""
    import torch

    from anny.shape_distribution import SimpleShapeDistribution

    torch.manual_seed(seed)
    age_dist = torch.distributions.Uniform(
        low=torch.tensor(AGE_RANGE_YEARS[0], dtype=model.dtype),
        high=torch.tensor(AGE_RANGE_YEARS[1], dtype=model.dtype),
    )
    dist = SimpleShapeDistribution(model, morphological_age_distribution=age_dist)
    ages_years, phen = dist.sample(n)
    return ages_years.numpy(), {k: v for k, v in phen.items()}


def rest_meshes(model, phenotypes: dict, batch: int = 100):
    """Rest vertices (N, V, 3) and bone heads (N, B, 3) in Anny's frame, float64."""
    import torch

    n = len(next(iter(phenotypes.values())))
    verts, heads = [], []
    with torch.no_grad():
        for i in range(0, n, batch):
            kw = {k: v[i : i + batch] for k, v in phenotypes.items()}
            params = model._parse_parameter_kwargs(
                kw, model.phenotype_labels, 0.5, "phenotype_kwargs"
            )
            nb = params.shape[0]
            coeffs = model._get_phenotype_blendshape_coefficients(
                params,
                torch.zeros(nb, len(model.local_change_labels), dtype=model.dtype),
                torch.zeros(nb, len(model.facial_action_labels), dtype=model.dtype),
            )
            rest = model.get_rest_model(coeffs)
            verts.append(rest["rest_vertices"].numpy())
            heads.append(rest["rest_bone_heads"].numpy())
    return np.concatenate(verts), np.concatenate(heads)


# ----------------------------------------------------------------------------- T-pose


def tpose(verts, heads, weights, parents, labels):
    """Re-pose Anny's A-pose into SMPL's T-pose by LBS (SMPL frame in and out).

    verts (N, V, 3), heads (N, B, 3), weights (V, B) dense. Returns the posed vertices,
    the posed bone heads and the rotation angles applied, in degrees, per shape
    ({"shoulder": (N,), "elbow": (N,), "wrist": (N,), "twist": (N,)}, left side).
    """
    n, nb = heads.shape[0], heads.shape[1]
    idx = {b: i for i, b in enumerate(labels)}
    G = np.broadcast_to(np.eye(3), (n, nb, 3, 3)).copy()  # world rotation per bone
    P = heads.copy()  # posed heads
    set_rot: dict[int, np.ndarray] = {}
    angles_deg: dict[str, np.ndarray] = {}

    def angle_deg(r):
        return np.degrees(np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))

    def head(name):
        return heads[:, idx[name]]

    for s, sign in (("L", 1.0), ("R", -1.0)):
        out = np.array([sign, 0.0, 0.0])
        fwd = np.array([0.0, 0.0, 1.0])
        # Shoulder: upper arm (shoulder -> elbow) onto +-X.
        r_sh = rot_between(head(f"lowerarm01.{s}") - head(f"upperarm01.{s}"), out)
        set_rot[idx[f"upperarm01.{s}"]] = r_sh
        # Elbow: forearm (elbow -> wrist), as carried by the shoulder, onto +-X.
        fore = np.einsum("nij,nj->ni", r_sh, head(f"wrist.{s}") - head(f"lowerarm01.{s}"))
        r_el = rot_between(fore, out) @ r_sh
        # Wrist: hand (wrist -> knuckle centre) onto +-X.
        knuckles = np.mean([head(f"finger{i}-1.{s}") for i in range(2, 6)], axis=0)
        hand = np.einsum("nij,nj->ni", r_el, knuckles - head(f"wrist.{s}"))
        r_wr = rot_between(hand, out) @ r_el
        # Twist about the arm axis so the palm faces down: the knuckle line (little
        # finger -> index finger), seen along the arm, must point forward (+Z).
        line = np.einsum(
            "nij,nj->ni", r_wr, head(f"finger2-1.{s}") - head(f"finger5-1.{s}")
        )
        line[:, 0] = 0.0
        # Angle about +X taking the knuckle line onto +Z.
        twist_rad = np.arctan2(np.cross(line, fwd)[:, 0], np.sum(line * fwd, axis=-1))
        # Pronation lives in the forearm: half at its twist bone, half at the wrist.
        x = np.array([1.0, 0.0, 0.0])
        r_tw = twist_about(x, 0.5 * twist_rad) @ r_el
        r_wr = twist_about(x, twist_rad) @ r_wr
        if s == "L":
            angles_deg["shoulder"] = angle_deg(r_sh)
            angles_deg["elbow"] = angle_deg(r_el @ np.swapaxes(r_sh, -1, -2))
            angles_deg["wrist"] = angle_deg(r_wr @ np.swapaxes(twist_about(x, twist_rad) @ r_el, -1, -2))
            angles_deg["twist"] = np.degrees(twist_rad)
        set_rot[idx[f"lowerarm01.{s}"]] = r_el
        set_rot[idx[f"lowerarm02.{s}"]] = r_tw
        set_rot[idx[f"wrist.{s}"]] = r_wr

    for b in range(nb):
        p = parents[b]
        if p >= 0:
            P[:, b] = P[:, p] + np.einsum("nij,nj->ni", G[:, p], heads[:, b] - heads[:, p])
            G[:, b] = G[:, p]
        if b in set_rot:
            G[:, b] = set_rot[b]
    # Per-bone affine x -> G (x - h) + P, blended per vertex.
    A = np.concatenate([G, (P - np.einsum("nbij,nbj->nbi", G, heads))[..., None]], axis=-1)
    A = A.reshape(n, nb, 12)
    M = np.einsum("vb,nbk->nvk", weights, A).reshape(n, -1, 3, 4)
    posed = np.einsum("nvij,nvj->nvi", M[..., :3], verts) + M[..., 3]
    return posed, P, angles_deg


# ----------------------------------------------------------------------------- mesh


def mesh_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label of every vertex."""
    rows = faces[:, [0, 1, 2]].ravel()
    cols = faces[:, [1, 2, 0]].ravel()
    adj = scipy.sparse.coo_matrix(
        (np.ones(rows.size), (rows, cols)), shape=(n_vertices, n_vertices)
    )
    _, labels = scipy.sparse.csgraph.connected_components(adj, directed=False)
    return labels


def keep_body_and_eyes(faces, weights, bone_labels):
    """Vertex mask: the largest component (the body) and the eyeballs; the mouth
    interior (tongue / teeth, a separate closed part inside the head) goes."""
    n = weights.shape[0]
    comp = mesh_components(faces, n)
    keep = np.zeros(n, dtype=bool)
    sizes = np.bincount(comp)
    report = []
    for c in range(len(sizes)):
        idx = np.flatnonzero(comp == c)
        dominant = bone_labels[int(np.argmax(weights[idx].sum(0)))]
        kept = c == int(np.argmax(sizes)) or dominant.startswith("eye")
        keep[idx] = kept
        report.append(f"{'kept' if kept else 'dropped'} part {c}: {len(idx)} vertices ({dominant})")
    return keep, report


def decimate(verts: np.ndarray, faces: np.ndarray, target_vertices: int):
    """Edge-collapse ``faces`` onto a subset of ``verts`` with about ``target_vertices``
    used vertices (meshoptimizer; borders, i.e. the eye-socket rims, locked).
    Returns (kept vertex indices into verts, sorted; faces re-indexed into them)."""
    import meshoptimizer

    idx = np.ascontiguousarray(faces.reshape(-1), dtype=np.uint32)
    pos = np.ascontiguousarray(verts, dtype=np.float32)

    def run(target_index_count: int):
        dst = np.zeros(idx.size, dtype=np.uint32)
        count = meshoptimizer.simplify(
            dst,
            idx,
            pos,
            target_index_count=target_index_count,
            target_error=1.0,
            options=meshoptimizer.SIMPLIFY_LOCK_BORDER,
        )
        tri = dst[:count].reshape(-1, 3)
        return tri, np.unique(tri)

    lo, hi = 3 * target_vertices, idx.size  # index counts bracketing the target
    best = None
    for _ in range(30):  # bisection on the triangle budget, deterministic
        mid = (lo + hi) // 6 * 3
        tri, used = run(mid)
        if best is None or abs(len(used) - target_vertices) < abs(len(best[1]) - target_vertices):
            best = (tri, used)
        if len(used) == target_vertices or hi - lo <= 3:
            break
        if len(used) < target_vertices:
            lo = mid
        else:
            hi = mid
    tri, used = best
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return used.astype(np.int64), remap[tri.astype(np.int64)]


# ----------------------------------------------------------------------------- fits


def joints_from_heads(heads: np.ndarray, bone_labels) -> np.ndarray:
    """(N, B, 3) bone heads -> (N, 24, 3) SMPL joints (JOINT_SOURCES)."""
    idx = {b: i for i, b in enumerate(bone_labels)}
    return np.stack(
        [heads[:, [idx[b] for b in JOINT_SOURCES[j]]].mean(axis=1) for j in JOINT_NAMES],
        axis=1,
    )


def segment_matrix(bone_labels) -> np.ndarray:
    """(B, 24) 0/1 matrix: which SMPL segment each Anny bone's weights go to."""
    M = np.zeros((len(bone_labels), len(JOINT_NAMES)))
    for b, name in enumerate(bone_labels):
        M[b, JOINT_NAMES.index(segment_of_bone(name))] = 1.0
    return M


def pca_shape_space(X: np.ndarray, n_components: int, heights: np.ndarray):
    """PCA of flattened meshes X (N, 3V): mean (3V,), directions scaled by their std
    (n_components, 3V), std (n_components,), explained variance ratio (n_components,).
    Signs: component 0 grows with body height; the others have their largest-magnitude
    entry positive."""
    mean = X.mean(axis=0)
    Xc = X - mean
    _, s, vt = np.linalg.svd(Xc, full_matrices=False)
    std = s / np.sqrt(X.shape[0] - 1)
    comps = vt[:n_components].copy()
    for i in range(n_components):
        if i == 0:
            sign = np.sign(np.corrcoef(Xc @ comps[0], heights)[0, 1])
        else:
            sign = np.sign(comps[i][np.argmax(np.abs(comps[i]))])
        comps[i] *= sign
    ratio = (std[:n_components] ** 2) / np.sum(std**2)
    return mean, comps * std[:n_components, None], std[:n_components], ratio


def fit_joint_regressor(verts, joints, seg_of_vertex, parents):
    """Fit J_regressor (24, V) so that J_regressor @ verts[n] ~ joints[n] for every
    shape n: per joint, non-negative least squares over candidate vertices, rows
    summing to one (a heavily weighted extra equation, then an exact renormalisation).

    Candidates of joint j: vertices whose segment is j, its parent or one of its
    children, within max(6 x the nearest such vertex's distance, 25 cm) of the joint in
    the mean shape, at most 2000 of them (the nearest). A wide ring: Anny's joints are
    means of MakeHuman helper vertices inside the body, and a convex combination of
    nearby skin vertices alone cannot follow them (the spine joints sit 5 cm off the
    hull of the back's skin; measured while choosing these numbers). NNLS keeps 7-18
    vertices per joint.
    """
    n, nv, _ = verts.shape
    mean_v, mean_j = verts.mean(0), joints.mean(0)
    children = {j: [c for c, p in enumerate(parents) if p == j] for j in range(24)}
    R = np.zeros((24, nv))
    for j in range(24):
        segs = {j, *children[j]} | ({parents[j]} if parents[j] >= 0 else set())
        elig = np.flatnonzero(np.isin(seg_of_vertex, list(segs)))
        d = np.linalg.norm(mean_v[elig] - mean_j[j], axis=1)
        radius = max(6.0 * d.min(), 0.25)
        cand = elig[d <= radius]
        cand = cand[np.argsort(np.linalg.norm(mean_v[cand] - mean_j[j], axis=1), kind="stable")[:2000]]
        A = verts[:, cand, :].transpose(0, 2, 1).reshape(n * 3, len(cand))
        b = joints[:, j, :].reshape(n * 3)
        lam = 100.0 * np.sqrt(n)
        A = np.vstack([A, lam * np.ones((1, len(cand)))])
        b = np.concatenate([b, [lam]])
        w, _ = scipy.optimize.nnls(A, b, maxiter=50 * len(cand))
        R[j, cand] = w / w.sum()
    return R


def joint_errors_mm(R, verts, joints):
    """Per-shape, per-joint Euclidean error of R @ verts against joints, in mm."""
    pred = np.einsum("jv,nvc->njc", R, verts)
    return 1000.0 * np.linalg.norm(pred - joints, axis=-1)


# ----------------------------------------------------------------------------- output


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def body_height_m(v: np.ndarray) -> np.ndarray:
    """Standing height (top of head to sole) of T-pose meshes (..., V, 3)."""
    return v[..., 1].max(axis=-1) - v[..., 1].min(axis=-1)


def signed_volume_m3(v: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (positive for outward-facing triangles; the eye holes of the
    body are closed by the eyeballs, up to a small gap)."""
    tri = v[faces.astype(np.int64)]
    return float(np.einsum("fi,fi->f", np.cross(tri[:, 0], tri[:, 1]), tri[:, 2]).sum() / 6.0)


def build(out_path: Path) -> dict[str, np.ndarray]:
    import torch

    torch.set_num_threads(1)
    model = load_anny()
    labels = list(model.bone_labels)
    parents = [int(p) for p in model.bone_parents]
    assert parents[0] < 0 and all(p < i for i, p in enumerate(parents) if i > 0), parents
    weights_bones = model.dense_vertex_bone_weights.numpy().astype(np.float64)
    faces_full = model.faces.numpy().astype(np.int64)
    assert faces_full.shape[1] == 3, "expected Anny's triangulated topology"
    print(
        f"anny {getattr(__import__('anny'), '__version__', '?')}: {len(model.template_vertices)} vertices, "
        f"{len(faces_full)} triangles, {len(labels)} bones"
    )

    ages, phen = sample_phenotypes(model, N_SHAPES, SEED)
    posed_v, posed_h, angles = [], [], []
    for i in range(0, N_SHAPES, 100):
        v, h = rest_meshes(model, {k: x[i : i + 100] for k, x in phen.items()})
        v, h = v @ SMPL_FROM_ANNY.T, h @ SMPL_FROM_ANNY.T
        pv, ph, ang = tpose(v, h, weights_bones, parents, labels)
        posed_v.append(pv)
        posed_h.append(ph)
        angles.append(ang)
    for k in angles[0]:
        a = np.concatenate([x[k] for x in angles])
        print(f"A-pose -> T-pose, {k}: {a.mean():+.1f} deg (range {a.min():+.1f} .. {a.max():+.1f})")
    V_full = np.concatenate(posed_v)
    H = np.concatenate(posed_h)
    del posed_v

    keep, report = keep_body_and_eyes(faces_full, weights_bones, labels)
    for line in report:
        print(line)
    faces_keep = faces_full[keep[faces_full].all(axis=1)]
    kept_idx, faces = decimate(V_full.mean(axis=0), faces_keep, TARGET_VERTICES)
    V = V_full[:, kept_idx]
    del V_full
    print(f"decimated {int(keep.sum())} -> {len(kept_idx)} vertices, {len(faces)} triangles")

    joints = joints_from_heads(H, labels)
    dy = FEET_Y_M - V.mean(axis=0)[:, 1].min()
    V[..., 1] += dy
    joints[..., 1] += dy

    heights = body_height_m(V)
    n, nv = V.shape[:2]
    mean, dirs, std, ratio = pca_shape_space(V.reshape(n, -1), N_BETAS, heights)
    v_template = mean.reshape(nv, 3)
    shapedirs = dirs.reshape(N_BETAS, nv, 3).transpose(1, 2, 0).copy()

    w24 = (weights_bones @ segment_matrix(labels))[kept_idx]
    w24 /= w24.sum(axis=1, keepdims=True)
    seg_of_vertex = np.argmax(w24, axis=1)

    J_regressor = fit_joint_regressor(V[:N_FIT], joints[:N_FIT], seg_of_vertex, SMPL_PARENTS)

    kintree = np.zeros((2, 24), dtype=np.int64)
    kintree[0] = [ROOT_PARENT_U32 if p < 0 else p for p in SMPL_PARENTS]
    kintree[1] = np.arange(24)
    arrays = {
        "v_template": v_template.astype(np.float64),
        "f": faces.astype(np.uint32),
        "shapedirs": shapedirs.astype(np.float64),
        "posedirs": np.zeros((nv, 3, N_POSE_BASIS), dtype=np.float64),
        "J_regressor": J_regressor.astype(np.float64),
        "J": (J_regressor @ v_template).astype(np.float64),
        "weights": w24.astype(np.float64),
        "kintree_table": kintree,
        "joint_names": np.array(JOINT_NAMES),
    }
    save_npz_deterministic(out_path, arrays)

    # ---- figures
    fit, held = slice(0, N_FIT), slice(N_FIT, None)
    e_fit = joint_errors_mm(J_regressor, V[fit], joints[fit])
    e_held = joint_errors_mm(J_regressor, V[held], joints[held])
    comps = dirs / std[:, None]
    betas_held = (V[held].reshape(-1, nv * 3) - mean) @ comps.T / std
    V_model = v_template + np.einsum("vck,nk->nvc", shapedirs, betas_held)
    e_model = joint_errors_mm(J_regressor, V_model, joints[held])
    v_err_mm = 1000.0 * np.linalg.norm(V_model - V[held], axis=-1)
    print(f"phenotypes: {N_SHAPES} adults, age {ages.min():.1f}-{ages.max():.1f} y, "
          f"height {heights.min():.3f}-{heights.max():.3f} m (mean {heights.mean():.3f})")  # fmt: skip
    print("PCA std per beta (m, largest vertex displacement):",
          np.round(np.abs(dirs.reshape(N_BETAS, nv, 3)).max(axis=(1, 2)), 4).tolist())  # fmt: skip
    print(f"PCA variance explained by {N_BETAS} betas: {100 * ratio.sum():.2f} % "
          f"({', '.join(f'{100 * r:.1f}' for r in ratio)})")  # fmt: skip
    print(f"held-out mesh error with 10 betas: mean {v_err_mm.mean():.2f} mm, "
          f"max {v_err_mm.max():.2f} mm")  # fmt: skip
    print(f"J_regressor residual (fit set, {N_FIT} shapes): mean {e_fit.mean():.3f} mm, "
          f"max {e_fit.max():.3f} mm")  # fmt: skip
    print(f"J_regressor residual (held out, {n - N_FIT} shapes): mean {e_held.mean():.3f} mm, "
          f"max {e_held.max():.3f} mm")  # fmt: skip
    print(f"model joints (10 betas) vs Anny joints (held out): mean {e_model.mean():.3f} mm, "
          f"max {e_model.max():.3f} mm")  # fmt: skip
    print("per joint held-out regressor residual, mean / max mm:")
    for j, name in enumerate(JOINT_NAMES):
        print(f"  {j:2d} {name:15s} {e_held[:, j].mean():6.3f} / {e_held[:, j].max():6.3f}"
              f"   ({int((J_regressor[j] > 0).sum())} vertices)")  # fmt: skip
    for k in range(N_BETAS):
        vs = [v_template + b * shapedirs[:, :, k] for b in (-2.0, 0.0, 2.0)]
        hs = [body_height_m(v) for v in vs]
        vol = [1000.0 * signed_volume_m3(v, faces) for v in vs]
        print(f"beta{k} = -2 / 0 / +2: height {hs[0]:.3f} / {hs[1]:.3f} / {hs[2]:.3f} m, "
              f"volume {vol[0]:.1f} / {vol[1]:.1f} / {vol[2]:.1f} l")  # fmt: skip
    return arrays


def verify(path: Path) -> None:
    """Load the file back and check the layout and invariants; print the rest joints."""
    d = np.load(path)
    nv = d["v_template"].shape[0]
    expect = {
        "v_template": ((nv, 3), np.float64),
        "f": ((d["f"].shape[0], 3), np.uint32),
        "shapedirs": ((nv, 3, N_BETAS), np.float64),
        "posedirs": ((nv, 3, N_POSE_BASIS), np.float64),
        "J_regressor": ((24, nv), np.float64),
        "J": ((24, 3), np.float64),
        "weights": ((nv, 24), np.float64),
        "kintree_table": ((2, 24), np.int64),
    }
    for k, (shape, dtype) in expect.items():
        assert d[k].shape == shape and d[k].dtype == dtype, (k, d[k].shape, d[k].dtype)
    assert list(d["joint_names"]) == JOINT_NAMES
    assert d["f"].max() == nv - 1 and np.unique(d["f"]).size == nv, "unused vertices"
    wsum = d["weights"].sum(1)
    rsum = d["J_regressor"].sum(1)
    assert np.abs(wsum - 1).max() < 1e-12 and d["weights"].min() >= 0
    assert np.abs(rsum - 1).max() < 1e-12 and d["J_regressor"].min() >= 0
    assert d["kintree_table"][0, 0] == ROOT_PARENT_U32
    assert list(d["kintree_table"][0, 1:]) == SMPL_PARENTS[1:]
    assert not d["posedirs"].any()
    J = d["J_regressor"] @ d["v_template"]
    assert np.abs(J - d["J"]).max() == 0.0
    # Anatomy: left is +X, up is +Y, the face and toes point +Z.
    jn = {n: J[i] for i, n in enumerate(JOINT_NAMES)}
    for side, sign in (("left", 1), ("right", -1)):
        for part in ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist", "hand"):
            assert sign * jn[f"{side}_{part}"][0] > 0, (side, part)
        assert jn[f"{side}_foot"][2] > jn[f"{side}_ankle"][2] + 0.05  # toes forward
        # T-pose: shoulder, elbow, wrist, hand level and in a line along +-X.
        arm = np.array([jn[f"{side}_{p}"] for p in ("shoulder", "elbow", "wrist", "hand")])
        assert np.ptp(arm[:, 1]) < 0.03 and np.all(sign * np.diff(arm[:, 0]) > 0.05)
    chain = ["left_foot", "left_ankle", "left_knee", "left_hip", "pelvis", "spine1",
             "spine2", "spine3", "neck", "head"]  # fmt: skip
    ys = [jn[c][1] for c in chain]
    assert all(a < b for a, b in zip(ys[:-1], ys[1:])), ys
    volume_m3 = signed_volume_m3(d["v_template"], d["f"])
    assert volume_m3 > 0.03, f"faces not outward-facing (signed volume {volume_m3})"
    print(f"{path.name}: {nv} vertices, {d['f'].shape[0]} triangles, "
          f"{path.stat().st_size / 1e6:.2f} MB, sha256 {sha256(path)[:16]}")  # fmt: skip
    print(f"weights rows sum to 1 within {np.abs(wsum - 1).max():.1e}; "
          f"J_regressor rows within {np.abs(rsum - 1).max():.1e}")  # fmt: skip
    print("rest joints (J_regressor @ v_template), metres:")
    for i, name in enumerate(JOINT_NAMES):
        p = SMPL_PARENTS[i]
        bone = np.linalg.norm(J[i] - J[p]) if p >= 0 else 0.0
        print(f"  {i:2d} {name:15s} {J[i][0]:+.4f} {J[i][1]:+.4f} {J[i][2]:+.4f}"
              f"   parent {JOINT_NAMES[p] if p >= 0 else '-':15s} {bone:.3f} m")  # fmt: skip
    print(f"template height {body_height_m(d['v_template']):.3f} m, "
          f"feet at y = {d['v_template'][:, 1].min():+.3f} m, "
          f"signed volume {volume_m3 * 1000:.1f} l (outward faces)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT_PATH)
    ap.add_argument("--verify-only", action="store_true", help="check an existing file")
    a = ap.parse_args()
    if not a.verify_only:
        build(a.out)
    verify(a.out)


if __name__ == "__main__":
    main()
