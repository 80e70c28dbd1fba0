"""int8 form of a converted official graph (`epe = image`: one `image` input), with the
project's quantiser (`models/fish2mesh/quantize.py`: QLinearMatMul, symmetric int8,
per-tensor, the form tract runs on its integer kernels).

    python -m models.fish2mesh.official.quantize_official --onnx o.onnx --select fc1,fc2 --fold-bias \\
        --calib-npz calib.npz --out o_int8.onnx

Calibration: `--calib-npz` with `image` `[K, 3, 224, 224]` (normalised input-view
images, e.g. frames of your own headset through `f2m tables`' remap), else 8 seeded
N(0, 1) images, which is only good for latency studies (the scales then fit noise, not
frames).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import onnx

from .. import contract as C
from .. import graph
from ..quantize import bias_adds, calibrate, pick, quantize


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--onnx", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--select", default="fc1,fc2", help="as quantize.py: all, wide, or substrings of node names")
    ap.add_argument("--min-weights", type=int, default=128 * 512)
    ap.add_argument("--fold-bias", action="store_true")
    ap.add_argument("--calib-npz")
    ap.add_argument("--calib-n", type=int, default=8)
    a = ap.parse_args(argv)
    m = onnx.load(a.onnx)
    meta = C.read_metadata(m)
    if meta.get(C.META_EPE) != "image":
        ap.error(f"{a.onnx}: {C.META_EPE} = {meta.get(C.META_EPE)!r}; this tool is for converted official "
                 "graphs (epe = image); use models.fish2mesh.quantize for the others")
    h, w = C.input_hw(meta)
    if a.calib_npz:
        imgs = np.load(a.calib_npz)[C.INPUT_IMAGE].astype(np.float32)
        if imgs.ndim != 4 or imgs.shape[1:] != (3, h, w):
            ap.error(f"{a.calib_npz}: `image`: expected [K, 3, {h}, {w}], found {list(imgs.shape)}")
        feeds = [{C.INPUT_IMAGE: imgs[i:i + 1]} for i in range(min(len(imgs), a.calib_n))]
    else:
        rng = np.random.default_rng(0)
        feeds = [{C.INPUT_IMAGE: rng.standard_normal((1, 3, h, w)).astype(np.float32)} for _ in range(a.calib_n)]
    sel = pick(m, a.select, a.min_weights)
    if not sel:
        ap.error(f"--select {a.select}: no Linear MatMul matches")
    fold = bias_adds(m, sel) if a.fold_bias else {}
    names = sorted({t[0].input[0] for t in sel} | {t[0].output[0] for t in sel}
                   | {fold[id(t[0])][0].output[0] for t in sel if id(t[0]) in fold})
    amax = calibrate(m, names, feeds)
    q = quantize(m, "qlinear", sel, amax, False, fold, calibrate.shapes)
    p = q.metadata_props.add()
    p.key = C.META_QUANT
    p.value = f"qlinear:per-tensor:{len(sel)} matmuls{':bias folded' if fold else ''}"
    onnx.save(q, a.out)
    f32, i8 = graph.session(a.onnx, threads=0), graph.session(a.out, threads=0)
    ref, got = f32.run([C.OUTPUT_PARAMS], feeds[0])[0], i8.run([C.OUTPUT_PARAMS], feeds[0])[0]
    print(json.dumps({"out": a.out, "quantised_matmuls": len(sel), "weights": int(sum(k * n for _, _, k, n in sel)),
                      "bytes": os.path.getsize(a.out),
                      "ort_int8_vs_f32_max_rel": graph.max_rel(got, ref)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
