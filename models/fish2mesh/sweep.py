"""Edge sizing sweep: export fixed-random graphs of candidate configurations (for tract
latency) and measure 1-thread bf16 training throughput of each.

    python -m models.fish2mesh.sweep --out /tmp/f2m/sweep [--train-steps 6]
    cargo run --release -p f2m-runtime --example tract_latency -- /tmp/f2m/sweep/*.onnx
"""
from __future__ import annotations

import argparse
import json
import os
import time

import torch

from .export import export_onnx
from .model import VARIANTS, Fish2Mesh, config_with, count_params, macs

CANDIDATES = {
    "r128_c32_d2242_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 4, 2), heads=(1, 2, 4, 8), window=4),
    "r128_c32_d2222_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 2, 2), heads=(1, 2, 4, 8), window=4),
    "r128_c32_d2262_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 6, 2), heads=(1, 2, 4, 8), window=4),
    "r128_c32_d2242_w8": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 4, 2), heads=(1, 2, 4, 8), window=8),
    "r128_c48_d2242_w4": dict(input_hw=(128, 128), dim=48, depths=(2, 2, 4, 2), heads=(2, 4, 8, 16), window=4),
    "r128_c24_d2242_w4": dict(input_hw=(128, 128), dim=24, depths=(2, 2, 4, 2), heads=(1, 2, 4, 8), window=4),
    "r160_c32_d2222_w5": dict(input_hw=(160, 160), dim=32, depths=(2, 2, 2, 2), heads=(1, 2, 4, 8), window=5),
    "r160_c32_d2242_w5": dict(input_hw=(160, 160), dim=32, depths=(2, 2, 4, 2), heads=(1, 2, 4, 8), window=5),
    "r128_c32_d226_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 6), heads=(1, 2, 4), window=4),
    "r128_c32_d224_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 2, 4), heads=(1, 2, 4), window=4),
    "r128_c32_d244_w4": dict(input_hw=(128, 128), dim=32, depths=(2, 4, 4), heads=(1, 2, 4), window=4),
    "r160_c32_d226_w5": dict(input_hw=(160, 160), dim=32, depths=(2, 2, 6), heads=(1, 2, 4), window=5),
    "r192_c32_d2222_w6": dict(input_hw=(192, 192), dim=32, depths=(2, 2, 2, 2), heads=(1, 2, 4, 8), window=6),
}


def train_throughput(model: Fish2Mesh, steps: int, batch: int = 32) -> float:
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    x = torch.randn(batch, 3, *model.cfg.input_hw)
    t0 = None
    for i in range(steps + 1):
        if i == 1:
            t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(x, model.epe_tensor())
        loss = out.float().square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return steps * batch / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--train-steps", type=int, default=0)
    ap.add_argument("--only", nargs="*")
    a = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    os.makedirs(a.out, exist_ok=True)
    for name, over in CANDIDATES.items():
        if a.only and name not in a.only:
            continue
        cfg = config_with(VARIANTS["edge"], variant="edge", **over)
        m = Fish2Mesh(cfg)
        export_onnx(m, os.path.join(a.out, f"{name}.onnx"))
        row = {"name": name, "params": count_params(m), "gmacs": macs(cfg) / 1e9}
        if a.train_steps:
            row["train_img_per_s_1thread_bf16"] = round(train_throughput(m, a.train_steps), 1)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
