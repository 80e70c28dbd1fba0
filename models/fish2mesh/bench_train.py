"""Training throughput, recipes side by side on one host (images/s per process).

    python -m models.fish2mesh.bench_train --arms old-f32,old-bf16,new --steps 12 --threads 1

Arms (same batch, same synthetic inputs, interleaved in blocks so load changes hit every
arm alike):
* `old-f32` / `old-bf16`: the recipe before the throughput work, run from the git
  revision `--old-rev` (its `model.py` / `train.py` extracted to a temporary package):
  explicit attention, no auxiliary heads; `old-bf16` is its default (bf16 autocast);
* `new`: this tree's training step (fused attention, auxiliary heads, precision picked by
  `train.native_bf16`); `new-compile` adds `torch.compile`.
Reports median and p90 seconds per step and images/s, with the host's CPU summary.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

FILES = ("__init__.py", "model.py", "train.py", "body.py", "lens.py", "epe.py", "metrics.py")


def old_package(rev: str):
    root = tempfile.mkdtemp(prefix="f2m_old_")
    pkg = os.path.join(root, "oldf2m")
    os.makedirs(pkg)
    for f in FILES:
        src = subprocess.run(["git", "show", f"{rev}:models/fish2mesh/{f}"], capture_output=True, text=True)
        if src.returncode != 0:
            if f == "__init__.py":
                src_text = ""
            else:
                raise SystemExit(f"git show {rev}:models/fish2mesh/{f}: {src.stderr.strip()}")
        else:
            src_text = src.stdout
        open(os.path.join(pkg, f), "w").write(src_text)
    sys.path.insert(0, root)
    return importlib.import_module("oldf2m.model"), importlib.import_module("oldf2m.train")


def fake_batch(bs: int, hw, g: torch.Generator) -> dict:
    n = 24
    rot = torch.eye(3).expand(bs, n, 3, 3).clone()
    j = torch.randn(bs, n, 3, generator=g) * 0.3 + torch.tensor([0.0, 0.8, 0.3])
    lens = torch.tensor([77.0, 77.0, 128.0, 128.0, 0, 0, 0, 0]).expand(bs, 8).clone()
    return {
        "image": torch.randn(bs, 3, *hw, generator=g),
        "rotmats": rot, "betas": torch.zeros(bs, 10), "cam_t_m": torch.tensor([0.0, 0.8, 0.3]).expand(bs, 3).clone(),
        "joints_in_cam_m": j, "lens": lens, "fisheye_wh": torch.tensor([256.0, 256.0]).expand(bs, 2).clone(),
        "joints_2d_px": torch.rand(bs, n, 2, generator=g) * 256, "mask_2d": torch.ones(bs, n),
        "uv_equirect": torch.rand(bs, n, 2, generator=g), "mask_uv": torch.ones(bs, n),
    }


def make_arm(name: str, rev: str, body_path: str):
    from . import train as T
    from .body import JointDecoder, load_body_npz
    from .model import build, set_fused

    decoder = JointDecoder(load_body_npz(body_path))
    w = {"a": 1.0, "b": 5.0, "c": 3.0, "w_beta": 0.1, "j3d_frame": "root", "w_aux3d": 5.0, "w_heat": 5.0}
    if name.startswith("old"):
        M, OT = old_package(rev)
        model = M.build("edge", drop_path=0.0)
        bf16 = name.endswith("bf16")
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3)

        def step(b):
            epe = model.epe_tensor()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                params = model(b["image"], epe.expand(len(b["image"]), -1, -1))
            loss, _ = OT.losses(params, b, decoder, w)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
        return step, bf16
    model = build("edge", drop_path=0.0)
    set_fused(model, True)
    net = T.TrainStep(model)
    if name == "new-compile":
        net = torch.compile(net)
    bf16 = T.native_bf16("cpu")
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)

    def step(b):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = net(b["image"])
        loss, _, _ = T.losses(out, b, decoder, w)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
    return step, bf16


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arms", default="old-f32,old-bf16,new")
    ap.add_argument("--old-rev", default="276120e")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=12, help="timed steps per arm")
    ap.add_argument("--block", type=int, default=3, help="steps per arm before switching")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--body", default="models/body/open_body.npz")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    from .train import platform_summary
    g = torch.Generator().manual_seed(0)
    b = fake_batch(a.batch, (128, 128), g)
    arms = {n: make_arm(n, a.old_rev, a.body) for n in a.arms.split(",")}
    times = {n: [] for n in arms}
    for n, (f, _) in arms.items():
        for _ in range(a.warmup):
            f(b)
    while any(len(v) < a.steps for v in times.values()):
        for n, (f, _) in arms.items():
            for _ in range(min(a.block, a.steps - len(times[n]))):
                t = time.perf_counter()
                f(b)
                times[n].append(time.perf_counter() - t)
    rows = []
    for n, t in times.items():
        t = np.array(t)
        med = float(np.median(t))
        rows.append({"arm": n, "bf16": arms[n][1], "median_s": med, "p90_s": float(np.percentile(t, 90)),
                     "images_per_s": a.batch / med, "steps": len(t)})
    base = rows[0]["images_per_s"]
    host = platform_summary()
    print(f"host: {host}; batch {a.batch}, {a.threads} thread(s), load {os.getloadavg()[0]:.2f}")
    print("| arm | bf16 | s/step median | p90 | images/s | vs first |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['arm']} | {r['bf16']} | {r['median_s']:.3f} | {r['p90_s']:.3f} | {r['images_per_s']:.1f} | "
              f"{r['images_per_s'] / base:.2f}x |")
    if a.json:
        json.dump({"host": host, "batch": a.batch, "threads": a.threads, "rows": rows}, open(a.json, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
