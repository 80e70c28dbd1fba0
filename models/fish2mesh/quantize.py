"""Quantised forms of an exported Fish2Mesh graph, for tract (see docs/model.md for the
measurements that chose the shipped form).

    python -m models.fish2mesh.quantize --onnx models/edge/edge_f32.onnx --data <cache> \
        --form qlinear --select wide --out models/edge/edge_int8.onnx

Forms (each replaces `MatMul(x, W)` of a Linear layer with constant `W [K,N]`):
* `qlinear`: `QuantizeLinear(x) -> QLinearMatMul(x_q, W_q) -> DequantizeLinear`, int8
  activations and weights, symmetric (zero points 0), per-tensor scales from calibration
  (max |x| over the calibration images). prior-art: tract runs this on its integer
  kernel.
* `matmulinteger`: `QuantizeLinear(x) -> MatMulInteger(x_q, W_q) -> Cast -> Mul(s_x s_w)`:
  no output requantisation (more accurate), int32 accumulators.
* `f16`: weights stored in f16 with a Cast (size only; tract folds the cast).

`--select` picks the layers: `all` (every Linear MatMul), `wide` (those with K*N >= the
`--min-weights` threshold: MLP fc1/fc2 and qkv/proj of the wide stages), or a comma list
of substrings of the weight initializer / node names.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import onnx
from onnx import helper, numpy_helper, TensorProto

from . import contract as C
from . import graph


def _inits(g):
    return {i.name: i for i in g.initializer}


def linear_matmuls(m: onnx.ModelProto):
    """(node, weight name, K, N) of every MatMul whose second input is a 2-D initializer."""
    inits = _inits(m.graph)
    out = []
    for n in m.graph.node:
        if n.op_type == "MatMul" and n.input[1] in inits:
            w = inits[n.input[1]]
            if len(w.dims) == 2:
                out.append((n, n.input[1], int(w.dims[0]), int(w.dims[1])))
    return out


def calibrate(m: onnx.ModelProto, names: list[str], feeds: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """max |value| of each named tensor over the calibration feeds (onnxruntime)."""
    mm = onnx.ModelProto()
    mm.CopyFrom(m)
    have = {o.name for o in mm.graph.output}
    for n in names:
        if n not in have:
            mm.graph.output.append(helper.make_tensor_value_info(n, TensorProto.FLOAT, None))
    sess = graph.session(mm.SerializeToString(), "none")
    amax = {n: 0.0 for n in names}
    shapes = {}
    for f in feeds:
        outs = sess.run(names, f)
        for n, v in zip(names, outs):
            amax[n] = max(amax[n], float(np.abs(v).max()))
            shapes[n] = list(v.shape)
    calibrate.shapes = shapes  # the observed (fixed) shapes, for the bias columns
    return amax


def bias_adds(m: onnx.ModelProto, select) -> dict[int, tuple]:
    """For each selected MatMul whose only consumer is `Add(bias)` with a 1-D initializer:
    id(matmul) -> (add node, bias name)."""
    inits = _inits(m.graph)
    consumers: dict[str, list] = {}
    for n in m.graph.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    out = {}
    for n, *_ in select:
        c = consumers.get(n.output[0], [])
        if len(c) == 1 and c[0].op_type == "Add":
            other = [i for i in c[0].input if i != n.output[0]]
            if len(other) == 1 and other[0] in inits and len(inits[other[0]].dims) == 1:
                out[id(n)] = (c[0], other[0])
    return out


def quantize(m: onnx.ModelProto, form: str, select, amax: dict[str, float], per_channel: bool = False,
             fold: dict[int, tuple] | None = None, shapes: dict[str, list[int]] | None = None) -> onnx.ModelProto:
    """`fold` (from `bias_adds`): fold the bias into the integer matmul by appending a
    constant input column `127` (i.e. `amax_x` after dequantisation) and a weight row
    `bias / amax_x`, so the graph is `Q -> QLinearMatMul -> DQ` with no f32 Add between
    matmul and activation; tract then fuses `DQ -> GELU -> Q` into one int8 lookup table."""
    g = m.graph
    inits = _inits(g)
    fold = fold or {}
    folded_adds = {id(v[0]) for v in fold.values()}
    new_nodes = []
    add_inits = []
    drop = set()
    chosen = {id(n) for n, *_ in select}
    for n in g.node:
        if id(n) in folded_adds:
            continue
        if id(n) not in chosen:
            new_nodes.append(n)
            continue
        x, wname = n.input[0], n.input[1]
        y = n.output[0]
        w = numpy_helper.to_array(inits[wname]).astype(np.float32)
        xin = None
        if id(n) in fold:
            add, bname = fold[id(n)]
            y = add.output[0]
            drop.add(bname)
            b = numpy_helper.to_array(inits[bname]).astype(np.float32)
            w = np.concatenate([w, (b / np.float32(max(amax[x], 1e-12)))[None, :]], axis=0)
            lead = shapes[x][:-1]
            xin = (np.full(lead + [1], 127, np.int8), len(lead))
        if per_channel:
            sw = np.maximum(np.abs(w).max(axis=0), 1e-12) / 127.0  # [N]
        else:
            sw = np.float32(max(np.abs(w).max(), 1e-12) / 127.0)
        wq = np.clip(np.round(w / sw), -127, 127).astype(np.int8)
        sx = np.float32(max(amax[x], 1e-12) / 127.0)
        p = n.name or wname
        names = {k: f"{p}.{k}" for k in ("sx", "zx", "wq", "sw", "zw", "sy", "zy", "xq", "yq", "acc", "accf", "sxw")}
        add_inits += [numpy_helper.from_array(np.array(sx, np.float32), names["sx"]),
                      numpy_helper.from_array(np.array(0, np.int8), names["zx"]),
                      numpy_helper.from_array(wq, names["wq"])]
        drop.add(wname)
        new_nodes.append(helper.make_node("QuantizeLinear", [x, names["sx"], names["zx"]], [names["xq"]], name=p + ".qx"))
        if xin is not None:
            add_inits.append(numpy_helper.from_array(xin[0], p + ".one"))
            new_nodes.append(helper.make_node("Concat", [names["xq"], p + ".one"], [names["xq"] + ".1"], axis=xin[1],
                                              name=p + ".cat1"))
            names["xq"] = names["xq"] + ".1"
        if form == "qlinear":
            sy = np.float32(max(amax[y], 1e-12) / 127.0)
            zw = np.zeros(sw.shape, np.int8) if per_channel else np.array(0, np.int8)
            add_inits += [numpy_helper.from_array(np.asarray(sw, np.float32), names["sw"]),
                          numpy_helper.from_array(zw, names["zw"]),
                          numpy_helper.from_array(np.array(sy, np.float32), names["sy"]),
                          numpy_helper.from_array(np.array(0, np.int8), names["zy"])]
            new_nodes.append(helper.make_node(
                "QLinearMatMul", [names["xq"], names["sx"], names["zx"], names["wq"], names["sw"], names["zw"],
                                  names["sy"], names["zy"]], [names["yq"]], name=p + ".qmm"))
            new_nodes.append(helper.make_node("DequantizeLinear", [names["yq"], names["sy"], names["zy"]], [y],
                                              name=p + ".dqy"))
        elif form == "matmulinteger":
            add_inits += [numpy_helper.from_array(np.array(0, np.int8), names["zw"]),
                          numpy_helper.from_array(np.asarray(sx * sw, np.float32), names["sxw"])]
            new_nodes.append(helper.make_node("MatMulInteger", [names["xq"], names["wq"], names["zx"], names["zw"]],
                                              [names["acc"]], name=p + ".mmi"))
            new_nodes.append(helper.make_node("Cast", [names["acc"]], [names["accf"]], to=TensorProto.FLOAT,
                                              name=p + ".cast"))
            new_nodes.append(helper.make_node("Mul", [names["accf"], names["sxw"]], [y], name=p + ".scale"))
        else:
            raise ValueError(form)
    still_used = {i for nn in new_nodes for i in nn.input}
    keep = [i for i in g.initializer if not (i.name in drop and i.name not in still_used)]
    del g.initializer[:]
    g.initializer.extend(keep + add_inits)
    del g.node[:]
    g.node.extend(new_nodes)
    onnx.checker.check_model(m)
    return m


def pick(m, select: str, min_weights: int):
    mms = linear_matmuls(m)
    if select == "all":
        return mms
    if select == "wide":
        return [t for t in mms if t[2] * t[3] >= min_weights]
    keys = select.split(",")
    return [t for t in mms if any(k in t[1] or k in t[0].name for k in keys)]


def calib_feeds(data: str, split: str, n: int, epe: np.ndarray):
    from .train import MEAN, STD

    imgs = np.load(os.path.join(data, split, "images.npy"), mmap_mode="r")
    idx = np.linspace(0, len(imgs) - 1, n).astype(int)
    feeds = []
    for i in idx:
        x = ((imgs[i].astype(np.float32) - MEAN) / STD).transpose(2, 0, 1)[None]
        feeds.append({C.INPUT_IMAGE: np.ascontiguousarray(x), C.INPUT_EPE: epe})
    return feeds


def epe_input(m: onnx.ModelProto) -> np.ndarray:
    """The `epe` tensor from the model's own table and metadata (as the tables tool does)."""
    from .epe import epe_index

    meta = C.read_metadata(m)
    table = numpy_helper.to_array(_inits(m.graph)[C.EPE_TABLE])
    h, w = C.input_hw(meta)
    patch = int(meta[C.META_PATCH])
    fov = C.pair(meta[C.META_FOV_DEG])
    dim = int(meta[C.META_EPE_DIM])
    t = (h // patch) * (w // patch)
    kind = meta[C.META_EPE]
    if kind == "sphere":
        return table[epe_index((h, w), patch, fov, int(meta[C.META_EPE_BINS])).astype(np.int64)][None]
    if kind == "learned2d":
        return table[None]
    return np.zeros((1, t, dim), np.float32)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--onnx", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--form", choices=["qlinear", "matmulinteger", "f16"], default="qlinear")
    ap.add_argument("--select", default="wide")
    ap.add_argument("--min-weights", type=int, default=128 * 512)
    ap.add_argument("--per-channel", action="store_true")
    ap.add_argument("--fold-bias", action="store_true", help="fold Linear biases into the integer matmul")
    ap.add_argument("--data", help="cached dataset for calibration")
    ap.add_argument("--calib-split", default="val")
    ap.add_argument("--calib-n", type=int, default=64)
    ap.add_argument("--list", action="store_true", help="print the Linear MatMuls and exit")
    ap.add_argument("--check-npz", help="write one calibration input and onnxruntime's output of the quantised "
                                        "graph (image, epe, params) for the tract cross-check")
    a = ap.parse_args(argv)
    m = onnx.load(a.onnx)
    if a.list:
        for n, w, k, nn in linear_matmuls(m):
            print(f"{n.name:60s} {w:50s} {k}x{nn}")
        return 0
    if a.form == "f16":
        from .export import f16_weight_storage
        m = f16_weight_storage(m)
        onnx.save(m, a.out)
        print(json.dumps({"out": a.out, "form": "f16", "bytes": os.path.getsize(a.out)}))
        return 0
    sel = pick(m, a.select, a.min_weights)
    epe = epe_input(m)
    if a.data:
        feeds = calib_feeds(a.data, a.calib_split, a.calib_n, epe)
    else:  # no data: random normalised images (only for latency studies)
        rng = np.random.default_rng(0)
        h, w = C.input_hw(C.read_metadata(m))
        feeds = [{C.INPUT_IMAGE: rng.standard_normal((1, 3, h, w)).astype(np.float32), C.INPUT_EPE: epe}
                 for _ in range(8)]
    fold, shapes = {}, None
    if a.fold_bias:
        if a.form != "qlinear":
            ap.error("--fold-bias needs --form qlinear")
        fold = bias_adds(m, sel)
    names = sorted({t[0].input[0] for t in sel} | {t[0].output[0] for t in sel}
                   | {fold[id(t[0])][0].output[0] for t in sel if id(t[0]) in fold})
    amax = calibrate(m, names, feeds)
    shapes = calibrate.shapes
    q = quantize(m, a.form, sel, amax, a.per_channel, fold, shapes)
    meta = {p.key: p for p in q.metadata_props}
    p = meta.get(C.META_QUANT) or q.metadata_props.add()
    p.key = C.META_QUANT
    p.value = (f"{a.form}:{'per-channel' if a.per_channel else 'per-tensor'}:{len(sel)} matmuls"
               f"{':bias folded' if fold else ''}")
    onnx.save(q, a.out)
    if a.check_npz:
        sess = graph.session(a.out)
        f = feeds[len(feeds) // 2]
        np.savez(a.check_npz, image=f[C.INPUT_IMAGE], epe=f[C.INPUT_EPE], params=sess.run([C.OUTPUT_PARAMS], f)[0])
    print(json.dumps({"out": a.out, "form": a.form, "quantised_matmuls": len(sel),
                      "weights": int(sum(k * n for _, _, k, n in sel)), "bytes": os.path.getsize(a.out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
