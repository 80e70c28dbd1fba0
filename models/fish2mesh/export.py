"""Export a Fish2Mesh model to ONNX (opset 17, batch 1, fixed shapes) with the metadata of
ARCHITECTURE.md "Model graph", and check PyTorch against onnxruntime.

    python -m models.fish2mesh.export --ckpt models/fish2mesh/runs/edge/best.pt --out models/edge/edge_f32.onnx
    python -m models.fish2mesh.export --variant edge --random-seed 0 --out tests/fixtures/random_edge.onnx

`--check-npz` writes the inputs and PyTorch's output (`image`, `epe`, `params`) for the
tract check (`cargo run --release -p f2m-runtime --example tract_latency -- <onnx> --check <npz>`).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from . import contract as C
from . import graph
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
        C.META_CONFIG: json.dumps(dataclasses.asdict(cfg), sort_keys=True),
    }


def export_onnx(model: Fish2Mesh, path: str, extra_meta: dict[str, str] | None = None,
                f16_weights: bool = False) -> onnx.ModelProto:
    cfg = model.cfg
    model = model.eval().float()
    h, w = cfg.input_hw
    image = torch.zeros(1, 3, h, w)
    epe = model.epe_tensor().detach()
    set_fused(model, False)  # the explicit attention form (what tract optimises)
    m = graph.trace(model, (image, epe), [C.INPUT_IMAGE, C.INPUT_EPE], model.output_names())
    if model.epe_table is not None:
        table = model.epe_table.detach().cpu().numpy().astype(np.float32)
    else:  # `none`: the contract's initializer still exists, as an empty table
        table = np.zeros((0, cfg.dim), np.float32)
    m.graph.initializer.append(numpy_helper.from_array(table, name=C.EPE_TABLE))
    meta = metadata(cfg)
    meta.update(extra_meta or {})
    graph.stamp(m, meta, "fish2mesh")
    if f16_weights:
        m = f16_weight_storage(m)
    graph.save(m, path)
    return m


def f16_weight_storage(m: onnx.ModelProto, min_elems: int = 1024) -> onnx.ModelProto:
    """Store the large f32 weights as f16 initializers followed by a `Cast` to f32: the
    same graph (tract folds the casts into f32 constants at load), half the bytes. The
    EPE table initializer stays f32 (the tables tool reads it)."""
    def f16(name, arr):
        return ([numpy_helper.from_array(arr.astype(np.float16), name=name + ".f16")],
                onnx.helper.make_node("Cast", [name + ".f16"], [name], to=onnx.TensorProto.FLOAT, name=name + ".cast"))

    return graph.store_large_weights(m, f16, min_elems)


def check_ort(model: Fish2Mesh, path: str, seed: int = 0, npz_out: str | None = None) -> float:
    """Max relative error |ort - torch| / max|torch| on a random normalised image."""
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
    # Basic level: int8-stored weights (the test fixture) are computed in f32 as written.
    sess = graph.session(path, "basic")
    out = sess.run([C.OUTPUT_PARAMS], {C.INPUT_IMAGE: image.numpy(), C.INPUT_EPE: epe.numpy()})[0]
    rel = graph.max_rel(out, ref)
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
    return graph.parity_status(rel, a.rtol, "onnxruntime differs from PyTorch")


if __name__ == "__main__":
    sys.exit(main())
