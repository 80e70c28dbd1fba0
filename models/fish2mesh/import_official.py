"""Convert the authors' published Fish2Mesh checkpoint into a graph this runtime runs.

    python -m models.fish2mesh.import_official --ckpt 142.ckpt --out models/official/official_f32.onnx

Reads the checkpoint with `torch.load(weights_only=True)` (a pickle carrying code is
refused), maps every key onto the project's port of the official network
(`official/port.py`; the report lists what was used and what was ignored and why; the
`smpl_model.*` SMPL buffers are dropped and never written out), exports ONNX (opset 17,
batch 1) under the graph contract of ARCHITECTURE.md, and checks onnxruntime against the
port on a seeded input (`--rtol`).

Graph: input `image` f32 `[1, 3, 224, 224]` (ImageNet-normalised RGB of the input view),
output `params` f32 `[1, 229]` (`fish2mesh.output` = `rotmat229`). The learned
`[3, 224, 224]` position tensor is folded into the graph as a constant added to the image
(`fish2mesh.epe` = `image`: no `epe` input). The input view is metadata
(`fish2mesh.fov_deg`, `fish2mesh.view_rot_deg`, `fish2mesh.view_center_deg`), with the
defaults derived from the official preprocessing (`docs/official-checkpoint.md`):
a 125 x 125 degree equirectangular window centred on the optical axis, turned 90 degrees
counter-clockwise (ffmpeg `transpose=2`).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import onnx
import torch

from . import contract as C
from . import graph
from .official.checkpoint import CheckpointError, load_official
from .official.port import CONFIGS, OfficialFish2Mesh, window_bias

DEFAULT_FOV_DEG = (125.0, 125.0)
DEFAULT_ROT_DEG = 90
DEFAULT_CENTER_DEG = (0.0, 0.0)


def metadata(model: OfficialFish2Mesh, variant: str, fov_deg, rot_deg: int, center_deg, sha256: str | None) -> dict:
    cfg = model.cfg
    meta = {
        C.META_FORMAT: C.FORMAT,
        C.META_VARIANT: variant,
        C.META_INPUT_HW: f"{cfg.img},{cfg.img}",
        C.META_PATCH: str(cfg.patch),
        C.META_FOV_DEG: C.fmt_pair(*fov_deg),
        C.META_EPE: "image",
        C.META_EPE_BINS: "0",
        C.META_EPE_DIM: "0",
        C.META_OUTPUT: C.OUTPUT_ROTMAT229,
        C.META_VIEW_ROT_DEG: str(rot_deg),
        C.META_VIEW_CENTER_DEG: C.fmt_pair(*center_deg),
        C.META_OFFICIAL_CONFIG: json.dumps(cfg.as_dict(), separators=(",", ":")),
    }
    if sha256:
        meta[C.META_SOURCE_SHA256] = sha256
    return meta


def export_onnx(model: OfficialFish2Mesh, path: str, meta: dict) -> onnx.ModelProto:
    model = model.eval().float()
    image = torch.zeros(1, 3, model.cfg.img, model.cfg.img)
    m = graph.trace(model, (image,), [C.INPUT_IMAGE], [C.OUTPUT_PARAMS])
    compact_masks(m, model)
    graph.stamp(m, meta, "fish2mesh.import_official")
    graph.save(m, path)
    return m


def compact_masks(m: onnx.ModelProto, model: OfficialFish2Mesh) -> int:
    """Constant folding writes each shifted block's `[nW, 49, 49]` window bias out in full
    (2.4 MB for the first stage). Replace every such constant by `Sub` of the `[nW, 49]`
    region ids (one small initializer per stage): the same values, computed once by
    tract's own constant folding at load. Returns the number of constants replaced."""
    from onnx import helper, numpy_helper

    stages = {}
    for i, stage in enumerate(model.encoder_layers):
        for blk in stage.blocks:
            if blk.region_ids is not None:
                ids = blk.region_ids
                stages[i] = (ids.numpy().astype(np.float32), window_bias(ids).numpy().astype(np.float32))
    g = m.graph
    added, front, replaced = set(), [], 0
    for node in list(g.node):
        if node.op_type != "Constant" or not node.attribute or not node.attribute[0].t.dims:
            continue
        value = numpy_helper.to_array(node.attribute[0].t)
        for i, (ids, bias) in stages.items():
            if value.size == bias.size and value.dtype == np.float32 and np.array_equal(value.reshape(bias.shape), bias):
                name = f"fish2mesh.official.region_ids.{i}"
                if name not in added:
                    g.initializer.append(numpy_helper.from_array(ids, name=name))
                    g.initializer.append(numpy_helper.from_array(np.array([1], np.int64), name=name + ".ax1"))
                    g.initializer.append(numpy_helper.from_array(np.array([2], np.int64), name=name + ".ax2"))
                    added.add(name)
                out = node.output[0]
                shape = numpy_helper.from_array(np.array(value.shape, np.int64), name=out + ".shape")
                g.initializer.append(shape)
                front += [
                    helper.make_node("Unsqueeze", [name, name + ".ax1"], [out + ".k"], name=out + ".k"),
                    helper.make_node("Unsqueeze", [name, name + ".ax2"], [out + ".q"], name=out + ".q"),
                    helper.make_node("Sub", [out + ".k", out + ".q"], [out + ".d"], name=out + ".d"),
                    helper.make_node("Reshape", [out + ".d", out + ".shape"], [out], name=out + ".r"),
                ]
                g.node.remove(node)
                replaced += 1
                break
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(front + nodes)
    return replaced


def check_ort(model: OfficialFish2Mesh, path: str, seed: int = 0) -> float:
    """Max |ort - port| / max|port| on a seeded normalised image."""
    g = torch.Generator().manual_seed(seed)
    image = torch.randn(1, 3, model.cfg.img, model.cfg.img, generator=g)
    with torch.no_grad():
        ref = model(image).numpy()
    out = graph.session(path).run([C.OUTPUT_PARAMS], {C.INPUT_IMAGE: image.numpy()})[0]
    return graph.max_rel(out, ref)


def parse_pair(s: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in s.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected `a,b` in degrees, found `{s}`") from None
    return a, b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True, help="the official checkpoint (`<epoch>.ckpt`)")
    ap.add_argument("--out", required=True, help="ONNX graph to write")
    ap.add_argument("--config", choices=["auto"] + sorted(CONFIGS), default="auto",
                    help="architecture: read from the tensors' shapes (auto), or insist on one")
    ap.add_argument("--variant", help="fish2mesh.variant (default: official-<config>)")
    ap.add_argument("--fov-deg", default="%g,%g" % DEFAULT_FOV_DEG, type=lambda s: parse_pair(s, "--fov-deg"),
                    help="extent of the equirect window before the turn, `horizontal,vertical` (default %(default)s)")
    ap.add_argument("--view-rot-deg", type=int, default=DEFAULT_ROT_DEG, choices=[0, 90, 180, 270],
                    help="counter-clockwise turn of the window, as ffmpeg transpose=2 gives 90 (default %(default)s)")
    ap.add_argument("--view-center-deg", default="%g,%g" % DEFAULT_CENTER_DEG,
                    type=lambda s: parse_pair(s, "--view-center-deg"),
                    help="longitude,latitude of the window's centre (default %(default)s: the optical axis)")
    ap.add_argument("--rtol", type=float, default=1e-4)
    a = ap.parse_args(argv)
    cfg = None if a.config == "auto" else CONFIGS[a.config]
    try:
        model, report = load_official(a.ckpt, cfg)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    name = next((n for n, c in CONFIGS.items() if c == model.cfg), "custom")
    variant = a.variant or f"official-{name}"
    meta = metadata(model, variant, a.fov_deg, a.view_rot_deg, a.view_center_deg, report.get("sha256"))
    export_onnx(model, a.out, meta)
    rel = check_ort(model, a.out)
    report.update({"out": a.out, "bytes": os.path.getsize(a.out), "variant": variant,
                   "ort_vs_port_max_rel": rel})
    print(json.dumps(report, indent=1, default=str))
    return graph.parity_status(rel, a.rtol, "error: onnxruntime differs from the port")


if __name__ == "__main__":
    sys.exit(main())
