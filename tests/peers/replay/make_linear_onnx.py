"""Write `tests/fixtures/replay_linear.onnx`: a small, well-conditioned Fish2Mesh-shaped
graph for the end-to-end replay golden (`tests/tests/pipeline_golden.rs`).

Why: the random-weight edge fixture (`random_edge.onnx`) amplifies float rounding about
10^3-fold (a 1e-6 perturbation of `image` moves `params` by ~1.5e-4 in onnxruntime
itself, and onnxruntime and PyTorch disagree by 2.5e-4 on the same input), so tract and
onnxruntime cannot agree to 1e-4 m on its joints whatever the pipeline does. This graph
is linear in `image` and `epe` and depends on every pixel position and every token's
EPE row (not only on their means), so a wrong remap entry, channel order, normalisation,
EPE index or gather order changes its output, while round-off stays ~1e-6:

    params[1,157] = base
                  + Flatten(Conv(image, K[4,3,16,16], stride 16)) @ A[256,157]
                  + ReduceSum(epe * Q[1,T,C], axis 1) @ B[C,157]

`base` holds 24 random rotations as 6D (`a1, a2` columns), betas ~ N(0, 0.5) and
`cam_t_m = (0, 0.4, 0.3)`, so the decoder sees a non-trivial pose. Metadata: input
128x128, patch 8 (T = 256), fov 180 x 180, epe sphere with B = 8, C = 8; the
`fish2mesh.epe_table` initializer `[512, 8]` is unused by any node (ARCHITECTURE.md).

    .venv/bin/python tests/peers/replay/make_linear_onnx.py   # deterministic bytes
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

ROOT = Path(__file__).resolve().parents[3]
OUT = ROOT / "tests" / "fixtures" / "replay_linear.onnx"
H = W = 128
PATCH, BINS, C = 8, 8, 8
T = (H // PATCH) * (W // PATCH)
SEED = 20261212


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1).reshape(n, 3, 3)
    # Joint rotations of at most ~0.6 rad, the global orientation arbitrary.
    return r


def build() -> onnx.ModelProto:
    rng = np.random.default_rng(SEED)
    rots = random_rotations(rng, 24)
    small = rng.normal(0, 0.3, size=(23, 3))
    for j in range(1, 24):  # Rodrigues of a small axis-angle for the body joints
        th = np.linalg.norm(small[j - 1])
        k = small[j - 1] / th
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rots[j] = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
    six = np.concatenate([rots[:, :, 0], rots[:, :, 1]], axis=1).reshape(-1)  # a1, a2
    base = np.concatenate([six, rng.normal(0, 0.5, 10), [0.0, 0.4, 0.3]]).astype(np.float32)[None]
    k = (rng.normal(size=(4, 3, 16, 16)) / np.sqrt(768)).astype(np.float32)
    a = (rng.normal(size=(256, 157)) * 0.02).astype(np.float32)
    q = rng.normal(size=(1, T, C)).astype(np.float32)
    b = (rng.normal(size=(C, 157)) * 0.01).astype(np.float32)
    table = rng.normal(size=(BINS ** 3, C)).astype(np.float32)
    inits = [numpy_helper.from_array(x, n) for x, n in [
        (base, "base"), (k, "K"), (a, "A"), (q, "Q"), (b, "B"),
        (np.array([1], np.int64), "axis1"), (table, "fish2mesh.epe_table")]]
    nodes = [
        helper.make_node("Conv", ["image", "K"], ["feat"], kernel_shape=[16, 16], strides=[16, 16]),
        helper.make_node("Flatten", ["feat"], ["flat"], axis=1),
        helper.make_node("MatMul", ["flat", "A"], ["img_part"]),
        helper.make_node("Mul", ["epe", "Q"], ["weighted"]),
        helper.make_node("ReduceSum", ["weighted", "axis1"], ["epe_sum"], keepdims=0),
        helper.make_node("MatMul", ["epe_sum", "B"], ["epe_part"]),
        helper.make_node("Add", ["img_part", "epe_part"], ["delta"]),
        helper.make_node("Add", ["base", "delta"], ["params"]),
    ]
    g = helper.make_graph(
        nodes, "replay_linear",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, H, W]),
         helper.make_tensor_value_info("epe", TensorProto.FLOAT, [1, T, C])],
        [helper.make_tensor_value_info("params", TensorProto.FLOAT, [1, 157])],
        inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], producer_name="f2m-peers-replay")
    m.ir_version = 8
    meta = {"fish2mesh.format": "1", "fish2mesh.variant": "replay-linear", "fish2mesh.input_hw": f"{H},{W}",
            "fish2mesh.patch": str(PATCH), "fish2mesh.fov_deg": "180,180", "fish2mesh.epe": "sphere",
            "fish2mesh.epe_bins": str(BINS), "fish2mesh.epe_dim": str(C),
            "fish2mesh.weights": f"linear test graph, seed {SEED} (tests/peers/replay/make_linear_onnx.py)"}
    for key, value in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = key, value
    onnx.checker.check_model(m)
    return m


def main() -> int:
    m = build()
    OUT.write_bytes(m.SerializeToString())
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
