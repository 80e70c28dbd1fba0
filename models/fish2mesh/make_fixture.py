"""Write `tests/fixtures/random_edge.onnx`: the real edge architecture with fixed random
weights (seed 0), for runtime tests until (and besides) the trained model.

    python -m models.fish2mesh.make_fixture [--out tests/fixtures/random_edge.onnx]

To stay under 3 MB, every weight tensor of >= 1024 values except the EPE table is stored
as int8 with one f32 scale and a `DequantizeLinear` (tract and onnxruntime fold these
constants at load, so the runtime graph is the f32 edge graph). The PyTorch weights are
rounded to that same grid first, so PyTorch, onnxruntime and tract compute the same
function; the check npz next to it (`random_edge_check.npz`: `image`, `epe`, `params`)
holds one input and PyTorch's output. Deterministic: same bytes on every run.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import onnx
import torch
from onnx import helper, numpy_helper

from . import contract as C
from . import graph
from .export import check_ort, export_onnx
from .model import VARIANTS, Fish2Mesh, config_with

MIN_ELEMS = 1024


def int8_weight_storage(m: onnx.ModelProto) -> onnx.ModelProto:
    def int8(name, a):
        s = np.float32(np.abs(a).max() / np.float32(127.0))
        q = np.clip(np.round(a / s), -127, 127).astype(np.int8)
        return ([numpy_helper.from_array(q, name + ".q8"), numpy_helper.from_array(np.array(s, np.float32), name + ".scale")],
                helper.make_node("DequantizeLinear", [name + ".q8", name + ".scale"], [name], name=name + ".dequant"))

    return graph.store_large_weights(m, int8, MIN_ELEMS)


def round_params_to_int8_grid(model: Fish2Mesh):
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name != "epe_table" and p.numel() >= MIN_ELEMS:
                s = torch.tensor(np.float32(p.abs().max().item() / np.float32(127.0)))
                p.copy_(torch.clamp(torch.round(p / s), -127, 127) * s)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="tests/fixtures/random_edge.onnx")
    ap.add_argument("--variant", default="edge")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    # Without the auxiliary heads: the fixture's graph and bytes stay those of the one output
    # `params` contract the runtime tests were written against.
    model = Fish2Mesh(config_with(VARIANTS[a.variant], aux_joints=False, aux_heatmap_stage=-1)).eval()
    # Random weights give a near-constant output; spread the heads so tests see structure.
    with torch.no_grad():
        for head in (model.head_orient, model.head_pose, model.head_betas, model.head_cam):
            head.weight.mul_(10.0)
    round_params_to_int8_grid(model)
    tmp = a.out + ".f32.tmp"
    export_onnx(model, tmp, {C.META_WEIGHTS: f"random seed {a.seed} (test fixture)"})
    m = int8_weight_storage(onnx.load(tmp))
    os.remove(tmp)
    onnx.save(m, a.out)
    npz = os.path.splitext(a.out)[0] + "_check.npz"
    rel = check_ort(model, a.out, seed=a.seed, npz_out=npz)
    print(json.dumps({"out": a.out, "bytes": os.path.getsize(a.out), "check": npz, "ort_vs_torch_max_rel": rel}))
    if rel > 1e-4 or os.path.getsize(a.out) > 3 << 20:
        print("fixture check failed (rel > 1e-4 or > 3 MiB)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
