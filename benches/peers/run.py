"""Side-by-side benchmark of the shipped edge graph: tract f32, tract int8, onnxruntime
(f32 and int8) and PyTorch eager, interleaved on the same inputs in one run. Writes
`docs/performance.md` (the whole file) and `docs/performance.png`.

    .venv/bin/python benches/peers/run.py              # from the workspace root
    .venv/bin/python benches/peers/run.py --rounds 600 --warmup 40 --cpu 1
    .venv/bin/python benches/peers/run.py --threads 2 --out docs/performance_2threads.md \
        --plot docs/performance_2threads.png      # every engine on two threads
    .venv/bin/python benches/peers/run.py --scaling models/edge/edge_f32.onnx --threads 2 \
        --out docs/performance_threads_edge.md    # tract alone: 1 thread against 2, run by run

Method:
* Inputs: `--frames` frames of the demo recording (`models/demo/demo.f2mrec`) through the
  runtime's remap table (`models/edge/tables/remap.f2mt`, applied bit for bit as the
  runtime does: `models/fish2mesh/remap_table.py`), ImageNet-normalised; the EPE tensor
  gathered from the graph's own `fish2mesh.epe_table` (`models/fish2mesh/epe.py`). Every
  engine sees exactly the same float arrays.
* tract runs in a child process, `runtime/examples/tract_latency.rs --serve`, through the
  runtime's `Engine` (shapes pinned, optimised, one state reused); it times each run
  itself (wall and thread CPU ns) and returns the 157 outputs. onnxruntime and PyTorch
  are timed here around `InferenceSession.run` / the eager forward (Python call overhead
  included, as a Python user would see it).
* One round runs every engine once on the same input, in an order rotated by one each
  round; `--warmup` rounds first, then `--rounds` measured ones; the garbage collector is
  off during the rounds; this process and the worker are pinned to one CPU (`--cpu`,
  `--no-pin`). Every engine runs `--threads` threads (default 1: tract's default;
  onnxruntime `intra_op_num_threads = --threads`, `inter_op_num_threads = 1`;
  `torch.set_num_threads(--threads)`; tract `Engine::set_threads`, its kernels on a
  private pool); with more than one thread the pinning is to that many CPUs, and no
  engine's pool spins after its run (onnxruntime `session.intra_op.allow_spinning = 0`,
  `OMP_WAIT_POLICY=PASSIVE` for PyTorch; tract's rayon pool sleeps when idle), so the next
  engine of the round finds its cores free.
* PyTorch: the eager `models/fish2mesh/model.py` with the weights taken from the shipped
  `edge_f32.onnx` initializers (Linear weights are found through the bias `Add` that
  follows their `MatMul`, or the node's scope name; all names must map exactly), so it
  runs on a clone without the gitignored checkpoints; `--torch-ckpt` loads a checkpoint
  instead.
* Work: multiply-accumulates of `MatMul` / `Gemm` / `Conv` / `QLinearMatMul` /
  `MatMulInteger` nodes, shapes from ONNX shape inference; FLOPs = 2 MACs.
* Peak: a square f32 matmul (constant right-hand side) through tract's own optimised
  kernel in the worker, and through numpy and torch here, best of `--probe-reps` runs per
  size; the machine's measured single-core peak is the best of all of them.
"""
from __future__ import annotations

import os

# The thread count everywhere (`--threads`, default 1): must be set before numpy / torch
# load their BLAS.
import sys as _sys  # noqa: E402

_THREADS = "1"
if "--threads" in _sys.argv[:-1]:
    _THREADS = _sys.argv[_sys.argv.index("--threads") + 1]
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_k] = _THREADS
# With several threads the engines run interleaved on the same cores, so none may keep
# its pool spinning after a run (onnxruntime's and OpenMP's default): the next engine in
# the round would find its cores taken. Pools sleep when idle (tract's rayon pool does).
if _THREADS != "1":
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import json  # noqa: E402
import datetime  # noqa: E402
import gc  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402
import torch  # noqa: E402
from onnx import numpy_helper, shape_inference  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from models.fish2mesh import f2mrec  # noqa: E402
from models.fish2mesh.epe import epe_index  # noqa: E402
from models.fish2mesh.model import VARIANTS, Config, Fish2Mesh, config_with  # noqa: E402
from models.fish2mesh.remap_table import RuntimeRemap  # noqa: E402

MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
EPE_TABLE = "fish2mesh.epe_table"
WORKER_CMD = ["cargo", "build", "--release", "-q", "-p", "f2m-runtime", "--example", "tract_latency"]
OTHERS = "cargo|rustc|qemu"


def rel(p: Path | str) -> str:
    p = Path(p).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


# ---------------------------------------------------------------------------------------
# Inputs and models


def graph_meta(m: onnx.ModelProto) -> dict[str, str]:
    return {p.key: p.value for p in m.metadata_props}


def config_from_meta(meta: dict[str, str], m: onnx.ModelProto | None = None) -> Config:
    """The model's configuration: the whole of it where the export recorded it
    (`fish2mesh.config`), else the variant's with the recorded geometry, and the per-joint
    pooling width read off the graph (`joint_feat.bias` holds one value per pooled channel)."""
    if "fish2mesh.config" in meta:
        raw = json.loads(meta["fish2mesh.config"])
        return Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
    cfg = VARIANTS[meta["fish2mesh.variant"]]
    if m is not None:
        pool = next((list(i.dims) for i in m.graph.initializer if i.name == "joint_feat.bias"), None)
        if pool is not None:
            cfg = config_with(cfg, joint_pool_dim=int(pool[0]))
    h, w = (int(v) for v in meta["fish2mesh.input_hw"].split(","))
    fh, fv = (float(v) for v in meta["fish2mesh.fov_deg"].split(","))
    cfg = config_with(cfg, input_hw=(h, w), patch=int(meta["fish2mesh.patch"]), fov_deg=(fh, fv),
                      epe=meta["fish2mesh.epe"], epe_bins=int(meta["fish2mesh.epe_bins"]),
                      dim=int(meta["fish2mesh.epe_dim"]))
    return cfg


def make_inputs(rec_path: Path, remap_path: Path, cfg: Config, table: np.ndarray, n: int):
    """`image [K,1,3,H,W]` from K evenly spaced frames, `epe [1,T,C]`, frame ids."""
    rec = f2mrec.Recording(str(rec_path))
    if len(rec) == 0:
        raise SystemExit(f"{rec_path}: no frames")
    remap = RuntimeRemap.from_file(str(remap_path))
    if (remap.h, remap.w) != tuple(cfg.input_hw):
        raise SystemExit(f"{remap_path}: {remap.h}x{remap.w} output, the graph expects {cfg.input_hw}")
    ids = sorted({int(i) for i in np.linspace(0, len(rec) - 1, min(n, len(rec)))})
    imgs = []
    for i in ids:
        eq = remap(rec.rgb(i)).astype(np.float32) / np.float32(255.0)
        x = ((eq - MEAN) / STD).transpose(2, 0, 1)
        imgs.append(np.ascontiguousarray(x[None], dtype=np.float32))
    image = np.stack(imgs).astype(np.float32)
    if cfg.epe == "sphere":
        idx = epe_index(cfg.input_hw, cfg.patch, cfg.fov_deg, cfg.epe_bins).astype(np.int64)
        epe = table[idx][None].astype(np.float32)
    elif cfg.epe == "learned2d":
        epe = table[None].astype(np.float32)
    else:
        epe = np.zeros((1, cfg.n_tokens, cfg.dim), np.float32)
    return image, np.ascontiguousarray(epe), ids


def torch_from_onnx(m: onnx.ModelProto, cfg: Config) -> Fish2Mesh:
    """The eager model with the ONNX graph's weights; raises KeyError if a name does not map."""
    model = Fish2Mesh(cfg).eval()
    sd = model.state_dict()
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    consumers: dict[str, list] = {}
    for node in m.graph.node:
        for x in node.input:
            consumers.setdefault(x, []).append(node)
    new: dict[str, np.ndarray] = {}
    for k, v in sd.items():
        if k == "epe_table":
            new[k] = inits[EPE_TABLE]
        elif k in inits and tuple(inits[k].shape) == tuple(v.shape):
            new[k] = inits[k]
    # Linear weights exported as `MatMul(x, W^T)` under a generated name.
    for node in m.graph.node:
        if node.op_type != "MatMul" or node.input[1] not in inits or node.input[1] in sd:
            continue
        wt = inits[node.input[1]]
        key = None
        for c in consumers.get(node.output[0], []):
            if c.op_type == "Add":
                for x in c.input:
                    if x.endswith(".bias") and x in sd:
                        key = x[: -len(".bias")] + ".weight"
        if key is None:  # bias-free Linear: its scope, e.g. `/merges.0/reduction/MatMul`
            scope = [s for s in node.name.strip("/").split("/")[:-1] if s]
            cands = [k for k in sd if k.endswith(".weight") and k not in new and scope
                     and k.startswith(scope[0]) and k[: -len(".weight")].endswith(scope[-1])]
            key = cands[0] if len(cands) == 1 else None
        if key is None or key in new or tuple(wt.T.shape) != tuple(sd[key].shape):
            raise KeyError(f"initializer {node.input[1]} (node {node.name}): no unique parameter")
        new[key] = wt.T
    # The training-only heatmap head (`heat`, run only when the forward is asked for
    # heatmaps) is not in the exported graph; it keeps its initial values.
    for k in [k for k in sd if k not in new and k.split(".")[0] == "heat"]:
        new[k] = sd[k].numpy()
    missing = [k for k in sd if k not in new]
    if missing:
        raise KeyError(f"parameters not found in the graph: {missing}")
    model.load_state_dict({k: torch.from_numpy(np.array(v, dtype=np.float32, copy=True)) for k, v in new.items()}, strict=True)
    return model


def torch_from_ckpt(path: Path) -> Fish2Mesh:
    ck = torch.load(str(path), map_location="cpu", weights_only=False)
    cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in ck["config"].items()})
    model = Fish2Mesh(cfg)
    model.load_state_dict(ck["ema"] if ck.get("ema") is not None else ck["model"])
    return model.eval()


def ort_session(path: Path, threads: int = 1) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # the unused `fish2mesh.epe_table` initializer warns otherwise
    if threads > 1:  # see OMP_WAIT_POLICY above: no spinning into the next engine's turn
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


# ---------------------------------------------------------------------------------------
# Work counted from the graph


def count_macs(m: onnx.ModelProto) -> dict[str, int]:
    """MACs per category of one inference (batch 1), shapes from ONNX shape inference."""
    mi = shape_inference.infer_shapes(m, data_prop=True)
    shapes: dict[str, list[int]] = {}
    for vi in list(mi.graph.value_info) + list(mi.graph.input) + list(mi.graph.output):
        shapes[vi.name] = [d.dim_value if d.HasField("dim_value") else -1 for d in vi.type.tensor_type.shape.dim]
    const = set()
    for i in mi.graph.initializer:
        shapes[i.name] = list(i.dims)
        const.add(i.name)
    for node in mi.graph.node:
        if node.op_type == "Constant":
            const.update(node.output)
    out = {"conv": 0, "linear f32": 0, "linear int8": 0, "attention f32": 0, "heads (Gemm) f32": 0}

    def mm(a, b):
        if -1 in a or -1 in b:
            raise ValueError(f"unknown shape {a} x {b}")
        a, b = (a if len(a) > 1 else [1] + a), (b if len(b) > 1 else b + [1])
        batch = np.broadcast_shapes(tuple(a[:-2]), tuple(b[:-2]))
        return int(np.prod(batch, dtype=np.int64)) * a[-2] * a[-1] * b[-1]

    for node in mi.graph.node:
        op = node.op_type
        if op == "MatMul":
            n = mm(shapes[node.input[0]], shapes[node.input[1]])
            dynamic = node.input[0] not in const and node.input[1] not in const
            out["attention f32" if dynamic else "linear f32"] += n
        elif op in ("QLinearMatMul", "MatMulInteger"):
            b_in = node.input[3] if op == "QLinearMatMul" else node.input[1]
            out["linear int8"] += mm(shapes[node.input[0]], shapes[b_in])
        elif op == "Gemm":
            a, b = shapes[node.input[0]], shapes[node.input[1]]
            ta = next((x.i for x in node.attribute if x.name == "transA"), 0)
            tb = next((x.i for x in node.attribute if x.name == "transB"), 0)
            mdim, k = (a[1], a[0]) if ta else (a[0], a[1])
            ndim = b[0] if tb else b[1]
            out["heads (Gemm) f32"] += mdim * k * ndim
        elif op == "Conv":
            w, y = shapes[node.input[1]], shapes[node.output[0]]
            out["conv"] += int(np.prod(y)) * int(np.prod(w[1:]))
    return out


# ---------------------------------------------------------------------------------------
# Machine


def sh(cmd: list[str], cwd=ROOT) -> str:
    try:
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=60).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def others_running(own: set[int]) -> list[str]:
    lines = sh(["pgrep", "-fa", OTHERS]).splitlines()
    keep = []
    for ln in lines:
        pid, _, cmd = ln.partition(" ")
        if pid.isdigit() and int(pid) in own:
            continue
        exe = cmd.split(" ", 1)[0]
        if re.search(r"(^|/)(cargo|rustc|qemu[-\w]*)$", exe):
            keep.append(cmd[:100])
    return keep


def cpu_jiffies() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine (/proc/stat)."""
    f = [int(x) for x in open("/proc/stat").readline().split()[1:]]
    idle = f[3] + (f[4] if len(f) > 4 else 0)
    return sum(f) - idle, sum(f)


def proc_jiffies(pid: int) -> int:
    try:
        f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return int(f[11]) + int(f[12])
    except (OSError, IndexError, ValueError):
        return 0


def cpu_info() -> dict[str, str]:
    info = {}
    for ln in sh(["lscpu"]).splitlines():
        k, _, v = ln.partition(":")
        info[k.strip()] = v.strip()
    return info


def cargo_lock_version(crate: str) -> str:
    lock = (ROOT / "Cargo.lock").read_text()
    m = re.search(r'name = "%s"\nversion = "([^"]+)"' % re.escape(crate), lock)
    return m.group(1) if m else "?"


# ---------------------------------------------------------------------------------------
# Engines


class Worker:
    def __init__(self, exe: Path, npz: Path, graphs: dict[str, Path], threads: int = 1,
                 tract_only: dict[str, Path] | None = None, extra: list[str] | None = None):
        """`extra`: more worker arguments after the graphs (e.g. `--threads 2 b=model.onnx`)."""
        cmd = ([str(exe), "--serve", "--inputs", str(npz), "--threads", str(threads)]
               + [f"{k}={v}" for k, v in graphs.items()]
               + (["--tract-only"] + [f"{k}={v}" for k, v in tract_only.items()] if tract_only else [])
               + (extra or []))
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.load_ms = {}
        while True:
            ln = self.p.stdout.readline()
            if not ln:
                raise SystemExit(f"tract worker exited during load (rc {self.p.wait()}): {shlex.join(cmd)}")
            w = ln.split()
            if w == ["ready"]:
                break
            if len(w) == 3 and w[0] == "ready":
                self.load_ms[w[1]] = float(w[2])

    def ask(self, line: str) -> list[str]:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        r = self.p.stdout.readline().split()
        if not r or r[0] != "ok":
            raise RuntimeError(f"tract worker: `{line}` -> {' '.join(r) or 'no reply'}")
        return r[1:]

    def close(self):
        try:
            self.p.stdin.write("quit\n")
            self.p.stdin.flush()
        except OSError:
            pass
        self.p.wait(timeout=30)


def tract_engine(worker: Worker, name: str):
    def run(k: int):
        t0 = time.perf_counter_ns()
        r = worker.ask(f"run {name} {k}")
        rtt = time.perf_counter_ns() - t0
        return int(r[0]), int(r[1]), np.array([float(x) for x in r[2:]], np.float32), rtt
    return run


def ort_engine(sess: ort.InferenceSession, image: np.ndarray, epe: np.ndarray):
    feeds = [{"image": image[k], "epe": epe} for k in range(len(image))]

    def run(k: int):
        f = feeds[k]
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        out = sess.run(["params"], f)[0]
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        return t1 - t0, c1 - c0, out.reshape(-1), None
    return run


def torch_engine(model: Fish2Mesh, image: np.ndarray, epe: np.ndarray):
    imgs = [torch.from_numpy(image[k]) for k in range(len(image))]
    e = torch.from_numpy(epe)

    def run(k: int):
        x = imgs[k]
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        with torch.inference_mode():
            out = model(x, e)
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        if isinstance(out, tuple):  # params first (joints_aux, error_mm follow)
            out = out[0]
        return t1 - t0, c1 - c0, out.numpy().reshape(-1), None
    return run


def probe_numpy(n: int, reps: int) -> float:
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    c = a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        np.matmul(a, b, out=c)
        best = min(best, time.perf_counter_ns() - t0)
    return best


def probe_torch(n: int, reps: int) -> float:
    g = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=g)
    b = torch.randn(n, n, generator=g)
    c = torch.mm(a, b)
    best = float("inf")
    with torch.inference_mode():
        for _ in range(reps):
            t0 = time.perf_counter_ns()
            torch.mm(a, b, out=c)
            best = min(best, time.perf_counter_ns() - t0)
    return best


# ---------------------------------------------------------------------------------------
# Report


def stats_ms(ns: list[int]) -> dict[str, float]:
    a = np.asarray(ns, np.float64) / 1e6
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "min": float(a.min()), "max": float(a.max()), "n": len(a)}


def plot(path: Path, names: list[str], wall: dict[str, list[int]], title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1, 1.5]})
    data = [np.asarray(wall[n]) / 1e6 for n in names]
    ax0.boxplot(data, whis=(1, 99), showfliers=True, flierprops={"markersize": 2, "alpha": 0.4},
                medianprops={"color": "k"})
    ax0.set_xticks(range(1, len(names) + 1), names, rotation=20)
    ax0.set_ylabel("wall ms per inference")
    ax0.set_title("latency (box: quartiles, whiskers: p1-p99)")
    ax0.grid(axis="y", alpha=0.3)
    hi = max(float(np.percentile(d, 99.5)) for d in data)
    lo = min(float(d.min()) for d in data)
    bins = np.linspace(lo * 0.95, hi * 1.02, 90)
    for n, d in zip(names, data):
        ax1.hist(d, bins=bins, histtype="step", linewidth=1.4, label=f"{n} (median {np.median(d):.2f})")
    ax1.set_xlabel("wall ms per inference (up to p99.5)")
    ax1.set_ylabel("runs")
    ax1.set_title("distribution, all engines interleaved")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt_g(x: float) -> str:
    return f"{x / 1e9:.4f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--f32", default="models/edge/edge_f32.onnx")
    ap.add_argument("--int8", default="models/edge/edge_int8.onnx")
    ap.add_argument("--recording", default="models/demo/demo.f2mrec")
    ap.add_argument("--remap", default="models/edge/tables/remap.f2mt")
    ap.add_argument("--frames", type=int, default=8, help="distinct input frames, rotated over the rounds")
    ap.add_argument("--rounds", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--probe-sizes", default="256,512,1024,2048")
    ap.add_argument("--probe-reps", type=int, default=8)
    ap.add_argument("--cpu", type=int, help="pin this process and the tract worker to this CPU "
                    "(default: the highest-numbered CPU this process may use)")
    ap.add_argument("--no-pin", action="store_true", help="let the scheduler move the engines between CPUs")
    ap.add_argument("--torch-ckpt", help="load PyTorch's weights from this checkpoint instead of the ONNX graph")
    ap.add_argument("--worker", default="target/release/examples/tract_latency")
    ap.add_argument("--no-build", action="store_true", help=f"do not run `{' '.join(WORKER_CMD)}` first")
    ap.add_argument("--out", default="docs/performance.md")
    ap.add_argument("--plot", default="docs/performance.png")
    ap.add_argument("--threads", type=int, default=1, help="threads of every engine (parsed before imports)")
    ap.add_argument("--raw", help="also write every measured run (round, input, position, engine, wall/cpu ns) as JSON")
    ap.add_argument("--scaling", metavar="MODEL", help="instead of the peers: tract on MODEL with one thread "
                    "against --threads threads, both engines in one worker, alternating run by run; writes --out")
    a = ap.parse_args(argv)
    if a.rounds < 10 or a.warmup < 0:
        ap.error("--rounds: expected at least 10")
    command = "python benches/peers/run.py" + ("" if argv is None and len(sys.argv) == 1 else
                                                " " + shlex.join(sys.argv[1:] if argv is None else argv))
    f32_path, int8_path = ROOT / a.f32, ROOT / a.int8
    if a.threads < 1 or str(a.threads) != _THREADS:
        ap.error(f"--threads: expected a count >= 1 (read {_THREADS} before the imports)")
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    cpus = None
    if not a.no_pin:
        avail = sorted(os.sched_getaffinity(0))
        if a.cpu is None:
            a.cpu = avail[-1]
        cpus = [a.cpu] + [c for c in reversed(avail) if c != a.cpu][:a.threads - 1]
        if len(cpus) < a.threads:
            ap.error(f"--threads {a.threads}: this process may use only {len(avail)} CPUs")
        os.sched_setaffinity(0, set(cpus))  # the worker inherits it
    else:
        a.cpu = None

    if not a.no_build:
        print("building the tract worker:", " ".join(WORKER_CMD), flush=True)
        subprocess.run(WORKER_CMD, cwd=ROOT, check=True)
    exe = ROOT / a.worker
    if a.scaling:
        return scaling(a, exe, cpus, command)

    m32 = onnx.load(str(f32_path))
    m8 = onnx.load(str(int8_path))
    meta = graph_meta(m32)
    cfg = config_from_meta(meta, m32)
    table = next(numpy_helper.to_array(i) for i in m32.graph.initializer if i.name == EPE_TABLE)
    image, epe, frame_ids = make_inputs(ROOT / a.recording, ROOT / a.remap, cfg, table, a.frames)
    tmp = Path(tempfile.mkdtemp(prefix="f2m_peers_"))
    npz = tmp / "inputs.npz"
    np.savez(npz, image=image, epe=epe)

    if a.torch_ckpt:
        tmodel, torch_src = torch_from_ckpt(ROOT / a.torch_ckpt), f"checkpoint `{a.torch_ckpt}`"
    else:
        try:
            tmodel, torch_src = torch_from_onnx(m32, cfg), f"the initializers of `{a.f32}` (every parameter mapped by name)"
        except KeyError as e:
            ck = ROOT / "models/fish2mesh/state/edge/ema_conf.pt"
            print(f"ONNX weights do not map ({e}); loading {rel(ck)}", flush=True)
            tmodel, torch_src = torch_from_ckpt(ck), f"`{rel(ck)}` (the ONNX initializer names did not map: {e})"

    notes = []
    engines: dict[str, object] = {}
    worker = Worker(exe, npz, {"f32": f32_path, "int8": int8_path}, a.threads, {"f32t": f32_path})
    engines["tract f32"] = tract_engine(worker, "f32")
    engines["tract f32, tract's ops"] = tract_engine(worker, "f32t")
    engines["tract int8"] = tract_engine(worker, "int8")
    engines["onnxruntime f32"] = ort_engine(ort_session(f32_path, a.threads), image, epe)
    try:
        s8 = ort_session(int8_path, a.threads)
        s8.run(["params"], {"image": image[0], "epe": epe})
        engines["onnxruntime int8"] = ort_engine(s8, image, epe)
    except Exception as e:  # noqa: BLE001 (reported in the document)
        notes.append(f"onnxruntime could not run `{a.int8}`: {e}")
    engines["PyTorch f32 (eager)"] = torch_engine(tmodel, image, epe)
    names = list(engines)
    graph_of = {"tract f32": a.f32, "tract f32, tract's ops": a.f32, "tract int8": a.int8, "onnxruntime f32": a.f32,
                "onnxruntime int8": a.int8, "PyTorch f32 (eager)": "model.py, same weights"}
    form_of = {"tract f32": "ONNX f32, tract-optimised at load + the runtime's ops (Linear layers with bias and GELU, softmax, LayerNorm, attention P V, broadcast Add/Mul)",
               "tract f32, tract's ops": "ONNX f32, tract-optimised at load, tract's own ops only",
               "tract int8": "ONNX int8 (QLinearMatMul), tract-optimised + the runtime's ops",
               "onnxruntime f32": "ONNX f32, ORT_ENABLE_ALL", "onnxruntime int8": "ONNX int8, ORT_ENABLE_ALL",
               "PyTorch f32 (eager)": "eager module"}

    own = {os.getpid(), worker.p.pid}
    others_seen: list[str] = []
    samples_with_others = 0
    samples = 0
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    rtt = []
    maxdiff = {n: 0.0 for n in names}
    ref_scale = 0.0
    outputs: dict[tuple[str, int], np.ndarray] = {}
    repeat_diff = {n: 0.0 for n in names}
    raw = []
    load0 = os.getloadavg()
    print(f"{len(names)} engines, {len(frame_ids)} inputs, {a.warmup} warm-up + {a.rounds} rounds", flush=True)
    started = datetime.datetime.now(datetime.timezone.utc)
    gc.collect()
    gc.disable()
    j0, w0 = cpu_jiffies(), proc_jiffies(worker.p.pid)
    own0 = os.times()
    t_start = time.perf_counter()
    try:
        for r in range(-a.warmup, a.rounds):
            k = r % len(frame_ids)
            order = names[r % len(names):] + names[: r % len(names)]
            res = {n: engines[n](k) for n in order}
            if r < 0:
                continue
            ref = res["onnxruntime f32"][2]
            ref_scale = max(ref_scale, float(np.abs(ref).max()))
            for n in names:
                w_ns, c_ns, out, rt = res[n]
                wall[n].append(w_ns)
                cpu[n].append(c_ns)
                raw.append({"round": r, "input": k, "pos": order.index(n), "engine": n, "wall_ns": w_ns,
                            "cpu_ns": c_ns})
                maxdiff[n] = max(maxdiff[n], float(np.abs(out - ref).max()))
                prev = outputs.setdefault((n, k), out)
                repeat_diff[n] = max(repeat_diff[n], float(np.abs(out - prev).max()))
                if rt is not None:
                    rtt.append(rt - w_ns)
            if r % 50 == 0:
                samples += 1
                o = others_running(own)
                if o:
                    samples_with_others += 1
                    others_seen.extend(x for x in o if x not in others_seen)
                print(f"round {r}/{a.rounds}: " + ", ".join(f"{n} {np.median(wall[n]) / 1e6:.2f}" for n in names),
                      flush=True)
    finally:
        gc.enable()
    elapsed = time.perf_counter() - t_start
    j1, w1 = cpu_jiffies(), proc_jiffies(worker.p.pid)
    own1 = os.times()
    load1 = os.getloadavg()
    hz = os.sysconf("SC_CLK_TCK")
    machine_busy_cores = (j1[0] - j0[0]) / max(j1[1] - j0[1], 1) * (os.cpu_count() or 1)
    own_cores = ((own1.user - own0.user + own1.system - own0.system) + (w1 - w0) / hz) / elapsed
    other_cores = max(machine_busy_cores - own_cores, 0.0)

    # Peak probes (after the rounds, so they do not warm anything the rounds measure).
    sizes = [int(x) for x in a.probe_sizes.split(",") if x]
    probes = []
    for n in sizes:
        r = worker.ask(f"probe {n} {a.probe_reps}")
        probes.append(("tract (tract-linalg, worker)", n, int(r[0]), " ".join(r[2:])))
        probes.append(("numpy " + np.__version__, n, probe_numpy(n, a.probe_reps), ""))
        probes.append(("torch " + torch.__version__, n, probe_torch(n, a.probe_reps), ""))
    worker.close()
    import shutil
    shutil.rmtree(tmp, ignore_errors=True)
    peak = max(2 * n ** 3 / ns * 1e9 for _, n, ns, _ in probes)
    tract_peak = max(2 * n ** 3 / ns * 1e9 for e, n, ns, _ in probes if e.startswith("tract"))
    kernel = next((k for e, n, ns, k in probes if e.startswith("tract") and n == max(sizes)), "")
    kern = re.findall(r"\b(\w*mmm\w*)", kernel)

    macs32, macs8 = count_macs(m32), count_macs(m8)
    total32 = sum(macs32.values())
    flops = 2 * total32
    st = {n: stats_ms(wall[n]) for n in names}
    cst = {n: stats_ms(cpu[n]) for n in names}

    # -- document ----------------------------------------------------------------------
    ci = cpu_info()
    flags = set(ci.get("Flags", "").split())
    simd = [f for f in ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_int8") if f in flags]
    date = started.strftime("%Y-%m-%d %H:%M UTC")
    tf, ti, of = st["tract f32"]["median"], st["tract int8"]["median"], st["onnxruntime f32"]["median"]
    idle = samples_with_others == 0 and other_cores < 0.15
    L = []
    L.append("# Performance: the edge graph in tract, onnxruntime and PyTorch\n")
    L.append(f"Generated by `benches/peers/run.py` on {date}; do not edit by hand, rerun it. "
             f"Command (workspace root): `{command}`. The plot: `{a.plot}`.\n")
    L.append(f"One inference of the shipped edge graph (`{a.f32}` / `{a.int8}`, batch 1, image "
             f"`[1,3,{cfg.input_hw[0]},{cfg.input_hw[1]}]`, epe `[1,{cfg.n_tokens},{cfg.dim}]`), every engine "
             f"{'single-threaded' if a.threads == 1 else f'on {a.threads} threads'}, {a.rounds} measured rounds after {a.warmup} warm-up rounds; each round runs every "
             f"engine once on the same input (one of {len(frame_ids)} demo frames, rotating), in an order rotated "
             "by one each round.\n")
    L.append("## Result\n")
    L.append("| engine | graph | form | threads | median ms | p90 ms | p99 ms | min ms | CPU ms (median) | / tract f32 | / tract int8 "
             "| GFLOP/s (median) | % of peak (median / min) | max abs diff vs onnxruntime f32 |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in names:
        s = st[n]
        gf = flops / (s["median"] * 1e-3) / 1e9
        pm = 100 * flops / (s["median"] * 1e-3) / peak
        pmin = 100 * flops / (s["min"] * 1e-3) / peak
        L.append(f"| {n} | {graph_of[n]} | {form_of[n]} | {a.threads} | **{s['median']:.2f}** | {s['p90']:.2f} | {s['p99']:.2f} | {s['min']:.2f} "
                 f"| {cst[n]['median']:.2f} | {s['median'] / tf:.2f} | {s['median'] / ti:.2f} | {gf:.1f} "
                 f"| {pm:.1f} / {pmin:.1f} | {maxdiff[n]:.2e} |")
    L.append("")
    L.append(f"Ratios are of medians (engine / reference). Max |params| of onnxruntime f32 over the inputs: "
             f"{ref_scale:.3f}; the diff column is the largest absolute difference of any of the 157 outputs over "
             "all measured runs. GFLOP/s and % of peak use the f32 graph's work for every engine (the same network), "
             f"{fmt_g(flops)} GFLOP per inference, and the measured peak {peak / 1e9:.1f} GFLOP/s (below). CPU ms is "
             "CPU time per run, which excludes time the scheduler gave to other processes: for tract the worker "
             "process's, every thread (`CLOCK_PROCESS_CPUTIME_ID`), for onnxruntime and PyTorch the calling "
             "thread's (`CLOCK_THREAD_CPUTIME_ID`)" + (", which leaves out the work of their pools' other threads"
                                                        if a.threads > 1 else "") + ".\n")
    line = ("**tract vs onnxruntime** (medians): "
            f"tract f32 / onnxruntime f32 = **{tf / of:.2f}**; tract int8 / onnxruntime f32 = **{ti / of:.2f}**")
    if "onnxruntime int8" in st:
        oi = st["onnxruntime int8"]["median"]
        line += (f"; tract int8 / onnxruntime int8 = **{ti / oi:.2f}**; onnxruntime int8 / onnxruntime f32 = "
                 f"{oi / of:.2f}")
    tt = st["tract f32, tract's ops"]["median"]
    line += (f". With tract's own ops throughout (`RowOps::Tract`: tract's Linear matmuls, bias and GELU, softmax, LayerNorm, attention "
             f"`P V` matmul and broadcasting `Add` / `Mul` instead of the runtime's, `f2m_runtime::infer::optimise`): "
             f"tract f32 / onnxruntime f32 = {tt / of:.2f}; the runtime's ops take tract f32 from {tt:.2f} to "
             f"{tf:.2f} ms ({tt / tf:.2f}x)")
    line += (f". tract int8 / tract f32 = {ti / tf:.2f}. PyTorch eager / tract f32 = "
             f"{st['PyTorch f32 (eager)']['median'] / tf:.2f}. By minimum: tract f32 / onnxruntime f32 = "
             f"{st['tract f32']['min'] / st['onnxruntime f32']['min']:.2f}, by CPU time: "
             f"{cst['tract f32']['median'] / cst['onnxruntime f32']['median']:.2f}.\n")
    L.append(line)
    L.append(f"![latency per engine]({Path(a.plot).name})\n")

    L.append("## Work counted from the graph\n")
    L.append("Multiply-accumulates (MACs) of one inference, from the ONNX nodes with shapes from "
             "`onnx.shape_inference` (data propagation on). Counted: `Conv` (output elements x C_in/group x kh x kw), "
             "`MatMul` with a constant right-hand side (the Linear layers), `MatMul` with two computed operands "
             "(attention: Q K^T and softmax(.) V), `Gemm` (the heads), `QLinearMatMul` / `MatMulInteger` (int8). "
             "Not counted: bias adds, LayerNorm, softmax, GELU (`Erf`), residual adds, reshapes, "
             "quantize / dequantize. FLOPs = 2 x MACs.\n")
    L.append("| category | f32 graph MMAC | int8 graph MMAC |")
    L.append("|---|---|---|")
    for c in macs32:
        L.append(f"| {c} | {macs32[c] / 1e6:.2f} | {macs8[c] / 1e6:.2f} |")
    L.append(f"| **total** | **{total32 / 1e6:.2f}** | **{sum(macs8.values()) / 1e6:.2f}** |")
    from models.fish2mesh.model import macs as formula_macs
    L.append("")
    L.append(f"The f32 graph: {total32 / 1e9:.4f} GMAC = {fmt_g(flops)} GFLOP. For comparison `model.macs()` (the "
             f"formula of `docs/model.md`, patch conv + blocks + merges, no heads) gives "
             f"{formula_macs(cfg) / 1e9:.4f} GMAC. The int8 graph's quantised matmuls carry one extra input "
             "column each (the folded bias, `quantize.py --fold-bias`), hence its slightly larger count; its "
             f"{macs8['linear int8'] / 1e6:.1f} int8 MMAC are {100 * macs8['linear int8'] / max(sum(macs8.values()), 1):.0f} % "
             "of its work.\n")

    L.append("## Peak: matmul probe\n")
    L.append(f"A square n x n by n x n f32 matmul, best of {a.probe_reps} runs per size after one untimed run, "
             "single-threaded, right after the rounds. tract's runs the worker's optimised one-node graph "
             "(`EinSum` `mk,kn->mn` with a constant right-hand side, so the B packing is done at load and the "
             "A packing is timed).\n")
    L.append("| probe | " + " | ".join(f"n = {n}" for n in sizes) + " |")
    L.append("|---|" + "---|" * len(sizes))
    for eng in dict.fromkeys(e for e, *_ in probes):
        row = [f"{2 * n ** 3 / ns:.1f}" for e, n, ns, _ in probes if e == eng]
        L.append(f"| {eng} GFLOP/s | " + " | ".join(row) + " |")
    L.append("")
    L.append(f"Measured single-core f32 peak: **{peak / 1e9:.1f} GFLOP/s** (best of all probes; tract's own kernel: "
             f"{tract_peak / 1e9:.1f} GFLOP/s{', kernel `' + kern[0] + '`' if kern else ''}). The percentages in the "
             "result table are of the first figure.\n")

    L.append("## Setup\n")
    L.append(f"* CPU: {ci.get('Model name', '?')} (family {ci.get('CPU family', '?')}, model {ci.get('Model', '?')}), "
             f"{ci.get('CPU(s)', '?')} CPUs, {ci.get('Thread(s) per core', '?')} thread(s) per core, "
             f"L2 {ci.get('L2 cache', '?')}, L3 {ci.get('L3 cache', '?')}, hypervisor "
             f"{ci.get('Hypervisor vendor', 'none')}; SIMD: {', '.join(simd)}. {platform.platform()}.")
    L.append(f"* Versions: tract-onnx {cargo_lock_version('tract-onnx')} (Cargo.lock; {sh(['rustc', '--version'])}, "
             f"release profile), onnxruntime {ort.__version__} (CPUExecutionProvider, `ORT_ENABLE_ALL`, "
             f"sequential{', no spinning' if a.threads > 1 else ''}), torch {torch.__version__}, numpy {np.__version__}, onnx {onnx.__version__}, "
             f"Python {platform.python_version()}. Pinned: `benches/peers/requirements.txt`.")
    L.append(f"* PyTorch weights: {torch_src}.")
    L.append(f"* Inputs: frames {frame_ids} of `{a.recording}` through `{a.remap}`; the EPE from the graph's "
             f"`{EPE_TABLE}` ({cfg.epe}, {cfg.epe_bins} bins). Every engine gets the same float32 arrays.")
    L.append(f"* tract: `runtime/examples/tract_latency.rs --serve` (child process, f2m_runtime `Engine`), load + "
             f"optimise {worker.load_ms.get('f32', float('nan')):.0f} ms (f32) / "
             f"{worker.load_ms.get('int8', float('nan')):.0f} ms (int8); tract times each run itself; the pipe "
             f"round trip adds a median {np.median(rtt) / 1e3:.0f} us outside the figures. onnxruntime and PyTorch "
             "are timed around the Python call (`perf_counter_ns`), so their figures include the Python binding.")
    affinity = ((f"this process and the tract worker pinned to CPU {a.cpu} (`sched_setaffinity`, so every engine "
                 "runs on the same core; `--no-pin` lets the scheduler choose)" if a.threads == 1 else
                 f"this process and the tract worker pinned to CPUs {sorted(cpus)} (`sched_setaffinity`)")
                if cpus is not None else "not pinned (`--no-pin`)")
    L.append(f"* Run: {elapsed:.0f} s of rounds, {affinity}, garbage collector off. Load average "
             f"{load0[0]:.2f} before, {load1[0]:.2f} after. During the rounds the whole machine was busy "
             f"{machine_busy_cores:.2f} cores on average, this benchmark {own_cores:.2f}, others "
             f"{other_cores:.2f}. `pgrep -f '{OTHERS}'` (checked every 50 rounds): "
             + ("nothing: **the machine was otherwise idle**." if idle else
                f"other processes seen in {samples_with_others} of {samples} checks"
                + (f" ({'; '.join(others_seen[:3])})" if others_seen else "") + "; **the machine was not idle**."))
    L.append(f"* Output stability: the largest difference between two runs of the same engine on the same input "
             f"was {max(repeat_diff.values()):.1e}.")
    L.append("")
    L.append("Rust-side microbenchmark of the two tract graphs alone: `cargo bench -p f2m-runtime --bench graph` "
             "(`runtime/benches/graph.rs`, divan).\n")
    if notes:
        L.append("## Notes\n")
        L.extend(f"* {x}" for x in notes)
        L.append("")
    if a.raw:
        import json
        Path(a.raw).write_text(json.dumps({"command": command, "date": date, "runs": raw}))
    out = ROOT / a.out
    out.write_text("\n".join(L))
    title = (f"Fish2Mesh edge graph, {a.rounds} interleaved rounds, "
             f"{'single thread' if a.threads == 1 else f'{a.threads} threads'}, {ci.get('Model name', '?')}, "
             f"{date}" + ("" if idle else " (machine not idle)"))
    plot(ROOT / a.plot, names, wall, title)
    print(out.read_text())
    return 0


def scaling(a, exe: Path, cpus: list[int] | None, command: str) -> int:
    """tract with one intra-op thread against `--threads`, on one graph, in one worker
    process: the two engines (the same optimised graph loaded twice) run alternately, run
    by run, on the same inputs, so a host whose speed drifts (a shared VM) moves both."""
    if a.threads < 2:
        raise SystemExit("--scaling: expected --threads 2 or more")
    if a.out == "docs/performance.md":
        raise SystemExit("--scaling: name the document with --out (docs/performance.md is the peers')")
    path = ROOT / a.scaling
    m = onnx.load(str(path), load_external_data=False)
    init = {i.name for i in m.graph.initializer}
    inputs = [i for i in m.graph.input if i.name not in init]
    tmp = Path(tempfile.mkdtemp(prefix="f2m_scaling_"))
    npz = tmp / "inputs.npz"
    if [i.name for i in inputs] == ["image"]:
        # A graph without an EPE input (the authors'): seeded normal images of its size; the
        # work does not depend on the values.
        shape = [d.dim_value for d in inputs[0].type.tensor_type.shape.dim]
        image = np.random.default_rng(0).standard_normal((a.frames, *shape), dtype=np.float32)
        np.savez(npz, image=image)
        src = f"{a.frames} seeded normal images {shape}"
    else:
        cfg = config_from_meta(graph_meta(m), m)
        table = next(numpy_helper.to_array(i) for i in m.graph.initializer if i.name == EPE_TABLE)
        image, epe, _ = make_inputs(ROOT / a.recording, ROOT / a.remap, cfg, table, a.frames)
        np.savez(npz, image=image, epe=epe)
        src = f"{a.frames} frames of `{a.recording}` through `{a.remap}`, the graph's EPE"
    names = ["1 thread", f"{a.threads} threads"]
    worker = Worker(exe, npz, {"one": path}, 1, extra=["--threads", str(a.threads), f"many={path}"])
    key = {names[0]: "one", names[1]: "many"}
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    pairs = []
    started = datetime.datetime.now(datetime.timezone.utc)
    own = {os.getpid(), worker.p.pid}
    busy = []
    print(f"{rel(path)}: {a.warmup} warm-up + {a.rounds} rounds of both", flush=True)
    gc.collect()
    gc.disable()
    j0 = cpu_jiffies()
    t0 = time.perf_counter()
    try:
        for r in range(-a.warmup, a.rounds):
            k = r % a.frames
            order = names if r % 2 == 0 else names[::-1]
            got = {}
            for n in order:
                w = worker.ask(f"run {key[n]} {k}")
                got[n] = (int(w[0]), int(w[1]))
            if r < 0:
                continue
            for n in names:
                wall[n].append(got[n][0])
                cpu[n].append(got[n][1])
            pairs.append(got[names[0]][0] / got[names[1]][0])
            if r % 25 == 0:
                busy.extend(others_running(own))
    finally:
        gc.enable()
        worker.close()
    secs = time.perf_counter() - t0
    j1 = cpu_jiffies()
    machine_busy = (j1[0] - j0[0]) / max(j1[1] - j0[1], 1) * (os.cpu_count() or 1)
    st = {n: stats_ms(wall[n]) for n in names}
    cst = {n: stats_ms(cpu[n]) for n in names}
    ci = cpu_info()
    date = started.strftime("%Y-%m-%d %H:%M UTC")
    pr = sorted(pairs)
    q = lambda f: pr[min(len(pr) - 1, int(f * len(pr)))]  # noqa: E731
    L = [f"# Threads: tract with one intra-op thread against {a.threads}, `{rel(path)}`", "",
         f"Generated by `benches/peers/run.py` on {date}; do not edit by hand, rerun it. Command (workspace "
         f"root): `{command}`.", "",
         f"The graph loaded twice into one tract worker (`tract_latency --serve`, f2m_runtime `Engine`, "
         f"`set_threads(1)` and `set_threads({a.threads})`), {a.warmup} warm-up and {a.rounds} measured rounds; "
         f"each round runs both once on the same input, in an order alternating each round. Inputs: {src}.", "",
         "| engine | median ms | p90 ms | p99 ms | min ms | CPU ms (median, every thread) |", "|---|---|---|---|---|---|"]
    for n in names:
        s_ = st[n]
        L.append(f"| tract f32, {n} | **{s_['median']:.2f}** | {s_['p90']:.2f} | {s_['p99']:.2f} | {s_['min']:.2f} "
                 f"| {cst[n]['median']:.2f} |")
    L += ["", f"**{a.threads} threads against 1: {st[names[0]]['median'] / st[names[1]]['median']:.2f}x lower median "
          f"latency** (by minimum {st[names[0]]['min'] / st[names[1]]['min']:.2f}x); per round (the two runs of one "
          f"round divided) the ratio's median is {q(0.5):.2f}x, its 10th and 90th percentiles {q(0.1):.2f}x and "
          f"{q(0.9):.2f}x.", "",
          "## Setup", "",
          f"* CPU: {ci.get('Model name', '?')} (family {ci.get('CPU family', '?')}, model {ci.get('Model', '?')}), "
          f"{os.cpu_count()} CPUs; SIMD: {', '.join(x for x in ('avx2', 'fma', 'avx512f', 'avx512_vnni', 'amx_tile') if x in ci.get('Flags', '').split())}. "
          f"{platform.platform()}.",
          f"* Load: {rel(path)} loaded in {worker.load_ms.get('one', 0):.0f} / {worker.load_ms.get('many', 0):.0f} ms. "
          f"Run: {secs:.0f} s of rounds, " + (f"pinned to CPUs {sorted(cpus)}" if cpus else "not pinned")
          + f"; the machine was busy {machine_busy:.2f} cores on average; "
          + (f"other processes seen: {', '.join(sorted(set(busy)))}" if busy else "`pgrep -f 'cargo|rustc|qemu'` found nothing")
          + ".", ""]
    out = ROOT / a.out
    out.write_text("\n".join(L))
    print(out.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
