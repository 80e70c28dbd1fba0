"""Fresh training data while training runs: render shards with `f2m synth --train-tensors`
(the runtime's remap, no Python on the data path) into `--data`, new subjects, seeds and
training lenses in every shard, keeping the newest `--keep` shards.

    python -m models.fish2mesh.stream --data models/fish2mesh/runs/data --keep 48 --interval-s 90

`train.py --train-splits 'stream_*' --reload-every 500 --pool-shards 40` trains on the
newest 40 of them (fewer than `--keep`, so no shard the trainer may still open is
removed). Shard `k` holds `--subjects` new subjects of the training population
(`--first-subject k * subjects`), motion seed `--seed + k`, lens `--lens[k % n]`,
`--style train`: no frame is seen more than a few times and no subject twice across
shards. `--once N` renders N shards and exits (the one-command GPU run uses it with
one process per core).
"""
from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
import time

TRAIN_LENSES = ["calib/default.toml", "calib/train_equidistant_200.toml", "calib/train_kb_185.toml",
                "calib/train_kb_205.toml"]


def shard_dirs(data: str, prefix: str) -> list[tuple[int, str]]:
    out = []
    for d in glob.glob(os.path.join(data, f"{prefix}_*")):
        m = re.fullmatch(rf"{re.escape(prefix)}_(\d+)", os.path.basename(d))
        if m and os.path.isfile(os.path.join(d, "meta.json")):  # written last: complete
            out.append((int(m.group(1)), d))
    return sorted(out)


def newest_logged(log: str, prefix: str) -> int:
    """The highest `<prefix>_<n>` shard number the training log mentions (-1 if none or no log)."""
    if not os.path.isfile(log):
        return -1
    with open(log, encoding="utf-8", errors="replace") as f:
        nums = [int(n) for n in re.findall(rf"\b{re.escape(prefix)}_(\d+)\b", f.read())]
    return max(nums, default=-1)


def render(a, k: int) -> str:
    d = os.path.join(a.data, f"{a.prefix}_{k:05d}")
    lens = a.lens[k % len(a.lens)]
    cmd = [a.f2m, "synth", "--train-tensors", d, "--model", a.model, "--frames", str(a.frames),
           "--subjects", str(a.subjects), "--first-subject", str(a.first_subject + k * a.subjects),
           "--seed", str(a.seed + k), "--split", "train", "--style", "train", "--lens", lens,
           "--fps", str(a.fps), "--quiet"]
    if os.path.exists(d):
        shutil.rmtree(d)  # an interrupted shard (its files are written last, atomically)
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()}")
    print(f"shard {k}: {a.frames} frames, lens {lens}, {time.time() - t:.1f} s", flush=True)
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--prefix", default="stream")
    ap.add_argument("--f2m", default="target/release/f2m")
    ap.add_argument("--model", default="tests/fixtures/random_edge.onnx",
                    help="any graph with the edge model's input geometry (only its metadata is read)")
    ap.add_argument("--lens", nargs="+", default=TRAIN_LENSES)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--subjects", type=int, default=200)
    ap.add_argument("--fps", type=float, default=2.0, help="clip rate: 10 frames of a subject span 5 s")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--first-subject", type=int, default=100000)
    ap.add_argument("--keep", type=int, default=48)
    ap.add_argument("--interval-s", type=float, default=90.0, help="pause between shards")
    ap.add_argument("--once", type=int, default=0, help="render this many shards and exit")
    ap.add_argument("--start", type=int, default=None,
                    help="first shard index (default: after the newest on disk, or on a machine "
                         "with none, after the newest the training log names)")
    ap.add_argument("--log", default="models/fish2mesh/state/edge/log.jsonl",
                    help="the resumable run's log: its shard names keep a new machine from "
                         "re-rendering subjects the run has already trained on")
    a = ap.parse_args(argv)
    for l in a.lens:
        if not os.path.isfile(l):
            raise SystemExit(f"--lens {l}: no such calibration file")
    have = shard_dirs(a.data, a.prefix)
    k = a.start if a.start is not None else (have[-1][0] + 1 if have else newest_logged(a.log, a.prefix) + 1)
    done = 0
    while True:
        render(a, k)
        k += 1
        done += 1
        if a.once and done >= a.once:
            return 0
        for _, d in shard_dirs(a.data, a.prefix)[:-a.keep]:
            shutil.rmtree(d, ignore_errors=True)
        time.sleep(a.interval_s)


if __name__ == "__main__":
    sys.exit(main())
