"""The graph contract (ARCHITECTURE.md "Model graph (ONNX)", PROTOCOL.md "Confidence"),
written once for the Python side: the SMPL layout of the outputs, the graph's input and
output names, the metadata keys, the input normalisation and the runtime's confidence
constants. Every module that writes or reads a Fish2Mesh graph takes them from here;
the runtime's own copy is Rust (`f2m_runtime::model`, `infer.rs`).

numpy only (no torch, no onnx): the peer scripts may import it.
"""
from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------- SMPL layout
N_JOINTS = 24
N_BETAS = 10
ROT6D = 6  # the first two columns of each rotation, a1 (3), a2 (3)
N_CAM_T = 3
# `params157`: 24 rotations in 6D (joint 0 the global orientation in the camera frame),
# 10 betas, cam_t_m
N_PARAMS = N_JOINTS * ROT6D + N_BETAS + N_CAM_T
assert N_PARAMS == 157
PARAMS_ROT6D = slice(0, N_JOINTS * ROT6D)
PARAMS_BETAS = slice(PARAMS_ROT6D.stop, PARAMS_ROT6D.stop + N_BETAS)
PARAMS_CAM_T = slice(PARAMS_BETAS.stop, N_PARAMS)
# `rotmat229` (the authors' checkpoint): 24 raw row-major 3x3 matrices, 10 betas, pred_cam
ROTMAT229_SLICES = {"global_orient": (0, 9), "body_pose": (9, N_JOINTS * 9),
                    "betas": (N_JOINTS * 9, N_JOINTS * 9 + N_BETAS),
                    "pred_cam": (N_JOINTS * 9 + N_BETAS, N_JOINTS * 9 + N_BETAS + 3)}
N_ROTMAT229 = ROTMAT229_SLICES["pred_cam"][1]
assert N_ROTMAT229 == 229

JOINT_NAMES = ["pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle", "r_ankle", "spine3",
               "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head", "l_shoulder", "r_shoulder", "l_elbow",
               "r_elbow", "l_wrist", "r_wrist", "l_hand", "r_hand"]
assert len(JOINT_NAMES) == N_JOINTS

# ---------------------------------------------------------------------------- graph I/O
OPSET = 17
INPUT_IMAGE = "image"  # f32 [1, 3, H, W], ImageNet-normalised RGB
INPUT_EPE = "epe"  # f32 [1, T, C]
OUTPUT_PARAMS = "params"  # f32 [1, 157] (params157) or [1, 229] (rotmat229)
OUTPUT_JOINTS_AUX = "joints_aux"  # optional, f32 [1, 24, 3], pelvis-relative, metres
OUTPUT_ERROR_MM = "error_mm"  # optional, f32 [1, 1]
EPE_TABLE = "fish2mesh.epe_table"  # initializer used by no node: the tables tool reads it

# ---------------------------------------------------------------------------- metadata_props
FORMAT = "1"
META_FORMAT = "fish2mesh.format"
META_VARIANT = "fish2mesh.variant"
META_INPUT_HW = "fish2mesh.input_hw"  # "H,W"
META_PATCH = "fish2mesh.patch"
META_FOV_DEG = "fish2mesh.fov_deg"  # "fov_h,fov_v"
META_EPE = "fish2mesh.epe"  # sphere | learned2d | image | none
META_EPE_BINS = "fish2mesh.epe_bins"
META_EPE_DIM = "fish2mesh.epe_dim"
# optional
META_OUTPUT = "fish2mesh.output"  # params157 | rotmat229
META_VIEW_ROT_DEG = "fish2mesh.view_rot_deg"
META_VIEW_CENTER_DEG = "fish2mesh.view_center_deg"  # "lon,lat"
# this project's own notes (not hashed into the model id by the runtime)
META_OFFICIAL_CONFIG = "fish2mesh.official_config"
META_SOURCE_SHA256 = "fish2mesh.source_sha256"
META_QUANT = "fish2mesh.quant"
META_WEIGHTS = "fish2mesh.weights"
# The whole training Config as JSON (tools rebuild the eager model from it, e.g. the peer
# benchmark); informational: the runtime neither reads it nor hashes it into the model id.
META_CONFIG = "fish2mesh.config"
EPE_KINDS = ("sphere", "learned2d", "image", "none")
OUTPUT_PARAMS157, OUTPUT_ROTMAT229 = "params157", "rotmat229"

# ---------------------------------------------------------------------------- input
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)

# ---------------------------------------------------------------------------- confidence
# `exp(-e / CONFIDENCE_SCALE_M)`, `e` the weighted geometric mean
# `error_mm^w * d^(1 - w)` with `w = CONFIDENCE_HEAD_WEIGHT`
# (`f2m_runtime::pipeline::CONFIDENCE_HEAD_WEIGHT`)
CONFIDENCE_SCALE_M = 0.08
CONFIDENCE_HEAD_WEIGHT = 2.0 / 3.0


# ---------------------------------------------------------------------------- helpers
def pair(text: str) -> tuple[float, float]:
    """`"a,b"` (the pair-valued keys) -> two floats."""
    a, b = (float(v) for v in text.split(","))
    return a, b


def fmt_pair(a: float, b: float) -> str:
    return f"{a:g},{b:g}"


def read_metadata(m) -> dict[str, str]:
    """An ONNX `ModelProto`'s `metadata_props` as a dict."""
    return {p.key: p.value for p in m.metadata_props}


def write_metadata(m, meta: dict[str, str]) -> None:
    """Replace the `metadata_props` of `m` by `meta`, in its order."""
    del m.metadata_props[:]
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v


def input_hw(meta: dict[str, str]) -> tuple[int, int]:
    h, w = (int(v) for v in meta[META_INPUT_HW].split(","))
    return h, w
