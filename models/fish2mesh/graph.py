"""ONNX plumbing shared by the tools that write or run a Fish2Mesh graph (`export.py`,
`make_fixture.py`, `import_official.py`, `quantize.py`, `report.py`): stamping and saving
a graph under the contract, re-storing its large weights, an onnxruntime session, and the
parity figure every tool checks (`max |got - ref| / max |ref|`).
"""
from __future__ import annotations

import os
import sys

import numpy as np

from .contract import EPE_TABLE, OPSET, write_metadata


def trace(model, args: tuple, input_names: list[str], output_names: list[str]):
    """`model(*args)` traced to ONNX (the TorchScript exporter, opset `OPSET`, constants
    folded, fixed shapes), as a `ModelProto`."""
    import io

    import onnx
    import torch

    buf = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(model, args, buf, input_names=input_names, output_names=output_names,
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
    return onnx.load_from_string(buf.getvalue())


def stamp(m, meta: dict[str, str], producer: str):
    """The contract's metadata and the producer name on `m`, then the ONNX checker."""
    import onnx

    write_metadata(m, meta)
    m.producer_name = producer
    onnx.checker.check_model(m)
    return m


def save(m, path: str) -> None:
    """Write `m` to `path`, making its folder."""
    import onnx

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    onnx.save(m, path)


def store_large_weights(m, store, min_elems: int):
    """Re-store every f32 initializer of at least `min_elems` values but the EPE table
    (the tables tool reads it as f32): `store(name, array)` returns the initializers that
    replace it, in its place, and the node that recomputes `name` from them, put before
    every other node (tract and onnxruntime fold these constants at load)."""
    import onnx
    from onnx import numpy_helper

    g = m.graph
    front, keep = [], []
    for init in g.initializer:
        if init.name != EPE_TABLE and init.data_type == onnx.TensorProto.FLOAT:
            arr = numpy_helper.to_array(init)
            if arr.size >= min_elems:
                inits, node = store(init.name, arr)
                keep += inits
                front.append(node)
                continue
        keep.append(init)
    del g.initializer[:]
    g.initializer.extend(keep)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(front + nodes)
    onnx.checker.check_model(m)
    return m


def session(model, optimisation: str = "all", threads: int = 1):
    """A CPU onnxruntime session of a path or serialised graph. `optimisation`: `all`
    (onnxruntime's default), `basic` (no DequantizeLinear + MatMul fusion into int8
    kernels: int8-stored weights computed in f32 as written) or `none`."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    if optimisation == "basic":
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    elif optimisation == "none":
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    elif optimisation != "all":
        raise ValueError(f"optimisation {optimisation!r}: expected all | basic | none")
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


def max_rel(got: np.ndarray, ref: np.ndarray) -> float:
    """`max |got - ref| / max |ref|`."""
    return float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-12))


def parity_status(rel: float, rtol: float, what: str) -> int:
    """A tool's exit status for its parity check: 1 (and a line on stderr) past `rtol`."""
    if rel > rtol:
        print(f"{what}: max rel {rel:.3g} > {rtol}", file=sys.stderr)
        return 1
    return 0
