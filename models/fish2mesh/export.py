"""Export a Fish2Mesh model to ONNX (opset 17, batch 1, fixed shapes) with the metadata of
ARCHITECTURE.md "Model graph", and check PyTorch against onnxruntime.

    python -m models.fish2mesh.export --ckpt models/fish2mesh/runs/edge/best.pt --out models/edge/edge_f32.onnx
    python -m models.fish2mesh.export --variant edge --random-seed 0 --out tests/fixtures/random_edge.onnx

`--check-npz` writes the inputs and PyTorch's output (`image`, `epe`, `params`) for the
tract check (`cargo run --release -p f2m-runtime --example tract_latency -- <onnx> --check <npz>`).
"""
from __future__ import annotations

import argparse
import io
import json
import os
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from . import contract as C
from .model import VARIANTS, Config, Fish2Mesh, config_with, set_fused


def metadata(cfg: Config) -> dict[str, str]:
    return {
        C.META_FORMAT: C.FORMAT,
        C.META_VARIANT: cfg.variant,
        C.META_INPUT_HW: f"{cfg.input_hw[0]},{cfg.input_hw[1]}",
        C.META_PATCH: str(cfg.patch),
        C.META_FOV_DEG: C.fmt_pair(*cfg.fov_deg),
        C.META_EPE: cfg.epe,
        C.META_EPE_BINS: str(cfg.epe_bins),
        C.META_EPE_DIM: str(cfg.dim),
    }


def export_onnx(model: Fish2Mesh, path: str, extra_meta: dict[str, str] | None = None,
                f16_weights: bool = False) -> onnx.ModelProto:
    cfg = model.cfg
    model = model.eval().float()
    h, w = cfg.input_hw
    image = torch.zeros(1, 3, h, w)
    epe = model.epe_tensor().detach()
    buf = io.BytesIO()
    set_fused(model, False)  # the explicit attention form (what tract optimises)
    outputs = model.output_names()
    with torch.no_grad():
        torch.onnx.export(model, (image, epe), buf, input_names=[C.INPUT_IMAGE, C.INPUT_EPE],
                          output_names=outputs, opset_version=C.OPSET, dynamo=False, do_constant_folding=True)
    m = onnx.load_from_string(buf.getvalue())
    if model.epe_table is not None:
        table = model.epe_table.detach().cpu().numpy().astype(np.float32)
    else:  # `none`: the contract's initializer still exists, as an empty table
        table = np.zeros((0, cfg.dim), np.float32)
    m.graph.initializer.append(numpy_helper.from_array(table, name=C.EPE_TABLE))
    meta = metadata(cfg)
    meta.update(extra_meta or {})
    del m.metadata_props[:]
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    m.producer_name = "fish2mesh"
    onnx.checker.check_model(m)
    if f16_weights:
        m = f16_weight_storage(m)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    onnx.save(m, path)
    return m


def f16_weight_storage(m: onnx.ModelProto, min_elems: int = 1024) -> onnx.ModelProto:
    """Store the large f32 weights as f16 initializers followed by a `Cast` to f32: the
    same graph (tract folds the casts into f32 constants at load), half the bytes. The
    EPE table initializer stays f32 (the tables tool reads it)."""
    g = m.graph
    casts = []
    keep = []
    for init in g.initializer:
        if init.name != C.EPE_TABLE and init.data_type == onnx.TensorProto.FLOAT:
            arr = numpy_helper.to_array(init)
            if arr.size >= min_elems:
                name16 = init.name + ".f16"
                keep.append(numpy_helper.from_array(arr.astype(np.float16), name=name16))
                casts.append(onnx.helper.make_node("Cast", [name16], [init.name], to=onnx.TensorProto.FLOAT,
                                                   name=init.name + ".cast"))
                continue
        keep.append(init)
    del g.initializer[:]
    g.initializer.extend(keep)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(casts + nodes)
    onnx.checker.check_model(m)
    return m


def check_ort(model: Fish2Mesh, path: str, seed: int = 0, npz_out: str | None = None) -> float:
    """Max relative error |ort - torch| / max|torch| on a random normalised image."""
    import onnxruntime as ort

    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    image = torch.randn(1, 3, *cfg.input_hw, generator=g)
    model = model.eval().float()
    set_fused(model, False)
    with torch.no_grad():
        epe = model.epe_tensor().detach()
        ref = model(image, epe)
        ref = ref[0] if isinstance(ref, tuple) else ref
        ref = ref.numpy()
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    # Basic level: no DequantizeLinear+MatMul fusion into int8 kernels, so a graph with
    # int8-stored weights is computed in f32 as written.
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    out = sess.run([C.OUTPUT_PARAMS], {C.INPUT_IMAGE: image.numpy(), C.INPUT_EPE: epe.numpy()})[0]
    rel = float(np.abs(out - ref).max() / max(np.abs(ref).max(), 1e-12))
    if npz_out:
        np.savez(npz_out, image=image.numpy(), epe=epe.numpy(), params=ref.astype(np.float32))
    return rel


def load_ckpt(path: str) -> Fish2Mesh:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in ck["config"].items()})
    m = Fish2Mesh(cfg)
    m.load_state_dict(ck["ema"] if ck.get("ema") is not None else ck["model"])
    return m


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", help="training checkpoint (.pt)")
    ap.add_argument("--variant", choices=sorted(VARIANTS), help="fixed-random-weights graph of this variant")
    ap.add_argument("--override", default="{}", help='JSON of Config overrides, e.g. {"dim": 48}')
    ap.add_argument("--random-seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--check-npz", help="write image/epe/params of one random input here")
    ap.add_argument("--meta", default="{}", help="extra metadata_props (JSON)")
    ap.add_argument("--f16-weights", action="store_true",
                    help="store weights as f16 + Cast (the test fixture: same graph, half the bytes)")
    ap.add_argument("--rtol", type=float, default=1e-4)
    a = ap.parse_args(argv)
    torch.manual_seed(a.random_seed)
    if a.ckpt:
        model = load_ckpt(a.ckpt)
    elif a.variant:
        over = json.loads(a.override)
        over = {k: tuple(v) if isinstance(v, list) else v for k, v in over.items()}
        model = Fish2Mesh(config_with(VARIANTS[a.variant], **over))
    else:
        ap.error("--ckpt or --variant")
    if a.f16_weights:  # the reference is then the f16-rounded model
        with torch.no_grad():
            for k, p in model.named_parameters():
                if p.numel() >= 1024 and k != "epe_table":
                    p.copy_(p.half().float())
    export_onnx(model, a.out, json.loads(a.meta), a.f16_weights)
    rel = check_ort(model, a.out, npz_out=a.check_npz)
    size = os.path.getsize(a.out)
    print(json.dumps({"out": a.out, "bytes": size, "ort_vs_torch_max_rel": rel, "config": model.cfg.__dict__}, default=str))
    if rel > a.rtol:
        print(f"onnxruntime differs from PyTorch: max rel {rel:.3g} > {a.rtol}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
