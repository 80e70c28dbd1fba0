//! Latency of a Fish2Mesh graph in tract, the way the runtime runs it: load the ONNX,
//! `into_optimized`, `into_runnable`, spawn one state and reuse it for every run.
//!
//! ```text
//! cargo run --release -p f2m-runtime --example tract_latency -- <model.onnx>... \
//!     [--runs 200] [--warmup 20] [--check inputs_outputs.npz] [--rtol 1e-4] [--profile] [--kernels] [--threads 1]
//!     [--tract-only]
//! ```
//!
//! The plan gets the runtime's short-row softmax and LayerNorm
//! ([`f2m_runtime::infer::accelerate`]) as the runtime's `Engine` does; `--tract-only`
//! leaves tract's own ops in (the comparison). `F2M_PROFILE_NODES=1` makes `--profile`
//! list nodes one by one (with their op info) instead of op kinds, `F2M_PROFILE_TOP=N`
//! how many rows it prints (15).
//!
//! For each graph it prints one line: load+optimise time, median, p99 and min of `runs`
//! timed runs (wall ms) and the process CPU time per run (robust to other load). `--check` reads `image`, `epe` (inputs) and `params` (the reference
//! output, from PyTorch) from an uncompressed npz (`np.savez`) and fails when the maximum
//! of `|tract - params| / max|params|` exceeds `--rtol`; the inputs of the npz are then
//! also the ones timed. Without `--check` the inputs are fixed pseudo-random values of the
//! graph's input shapes. `--profile` also times every node of the optimised plan over
//! the runs and prints the time per op kind (a poor man's `tract dump --profile`);
//! `--kernels` (implies `--profile`) splits the matmuls by the tract-linalg kernel each one
//! runs (`OptMatMul [avx2_mmm_i32_8x8]`): which kernel this CPU got is what decides
//! whether the int8 graph beats the f32 one (`models/edge/MODEL_CARD.md`, "Latency").
//! `--phases` instead times each stage of a cold load, best of 5 (read + decode the
//! protobuf, to an inference model, `into_typed` with pinned shapes, `into_decluttered`,
//! `into_optimized`, `into_runnable` + spawn, the first run) and the same from a tract
//! NNEF archive of the decluttered graph (written to a temporary file): what a device
//! start pays, and what a translate-time NNEF saves.
//! `--threads N` runs tract's kernels on an N-thread pool (`tract-linalg`'s
//! `multithread-mm`, as `Engine::set_threads`); the CPU column then sums every thread.
//!
//! ```text
//! tract_latency --serve --inputs <inputs.npz> [--threads N] [--tract-only | --runtime-ops] <name>=<model.onnx>...
//! ```
//!
//! Serve mode is the tract side of the peer benchmark (`benches/peers/run.py`): it loads
//! every graph through the runtime's own [`f2m_runtime::infer::Engine`] (shapes pinned,
//! optimised, one state reused, EPE set once; `--threads N` and `--tract-only` (tract's
//! own softmax and LayerNorm, [`RowOps::Tract`](f2m_runtime::infer::RowOps::Tract)) apply to the graphs named
//! after them, [`Engine::set_threads`](f2m_runtime::infer::Engine::set_threads)), reads `image` `[K, 1, 3, H, W]` (or
//! `[K, 3, H, W]`) and, for graphs with an EPE input, `epe` `[1, T, C]` from the npz, prints `ready <name> <load_ms>` per
//! graph and then `ready`, and answers one line per command on stdin:
//!
//! - `run <name> <k>`: copy input `k` into the engine's image tensor (not timed), one
//!   [`Engine::run`](f2m_runtime::infer::Engine::run), reply
//!   `ok <wall_ns> <process_cpu_ns> <p0> ... <p156>` (the 157 outputs, or 229 for `rotmat229` graphs, shortest exact f32
//!   text);
//! - `probe <n> <reps>`: a square `n x n` by `n x n` f32 matmul (constant right-hand side)
//!   through tract's own optimised kernel, `reps` timed runs, reply
//!   `ok <best_ns> <median_ns> <kernel info>`;
//! - `quit`. A failed command replies `err <message>` and the worker goes on.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use tract_onnx::prelude::*;

struct Args {
    models: Vec<PathBuf>,
    runs: usize,
    warmup: usize,
    check: Option<PathBuf>,
    rtol: f32,
    profile: bool,
    kernels: bool,
    threads: usize,
    phases: bool,
    tract_only: bool,
}

fn parse_args() -> Result<Args> {
    let mut a = Args { models: Vec::new(), runs: 200, warmup: 20, check: None, rtol: 1e-4, profile: false, kernels: false, threads: 1, phases: false, tract_only: false };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        match s.as_str() {
            "--runs" => a.runs = it.next().context("--runs: expected a count")?.parse()?,
            "--warmup" => a.warmup = it.next().context("--warmup: expected a count")?.parse()?,
            "--check" => a.check = Some(it.next().context("--check: expected an npz path")?.into()),
            "--profile" => a.profile = true,
            "--kernels" => {
                a.profile = true;
                a.kernels = true;
            }
            "--rtol" => a.rtol = it.next().context("--rtol: expected a number")?.parse()?,
            "--phases" => a.phases = true,
            "--tract-only" => a.tract_only = true,
            "--threads" => a.threads = it.next().context("--threads: expected a count")?.parse()?,
            "-h" | "--help" => {
                println!("usage: tract_latency <model.onnx>... [--runs N] [--warmup N] [--check npz] [--rtol R]");
                std::process::exit(0);
            }
            _ if s.starts_with("--") => bail!("unknown option {s}"),
            _ => a.models.push(s.into()),
        }
    }
    if a.models.is_empty() {
        bail!("expected at least one model path");
    }
    if a.runs == 0 {
        bail!("--runs: expected at least 1");
    }
    Ok(a)
}

/// One f32 array of an npz written by `np.savez`.
fn npz_array(path: &Path, name: &str) -> Result<Tensor> {
    let mut npz = npyz::npz::NpzArchive::open(path).with_context(|| format!("{}: open npz", path.display()))?;
    let arr = npz
        .by_name(name)
        .with_context(|| format!("{}: read array `{name}`", path.display()))?
        .with_context(|| format!("{}: no array `{name}`", path.display()))?;
    let shape: Vec<usize> = arr.shape().iter().map(|&d| d as usize).collect();
    let data: Vec<f32> = arr.into_vec().with_context(|| format!("{}: array `{name}`: expected f32", path.display()))?;
    Ok(Tensor::from_shape(&shape, &data)?)
}

/// Deterministic inputs in [-1, 1) for every graph input (xorshift).
fn synthetic_inputs(model: &TypedModel) -> Result<TVec<TValue>> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut out = tvec![];
    for outlet in model.input_outlets()? {
        let fact = model.outlet_fact(*outlet)?;
        let shape: Vec<usize> = fact.shape.as_concrete().context("input shape must be concrete")?.to_vec();
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect();
        out.push(Tensor::from_shape(&shape, &data)?.into_tvalue());
    }
    Ok(out)
}

/// User + system CPU time of this process so far, ms (`/proc/self/stat`, clock ticks of
/// 10 ms; `None` off Linux). Summed over many runs it measures the work of a run without
/// the time the scheduler gave to other processes.
fn process_cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) * 10.0)
}

fn percentile_ms(sorted_ms: &[f64], q: f64) -> f64 {
    let i = ((sorted_ms.len() as f64 - 1.0) * q).round() as usize;
    sorted_ms.get(i).copied().unwrap_or(f64::NAN)
}

/// Per-op-kind time of the plan's nodes, summed over `runs` runs; printed as ms per run.
fn profile(state: &mut TypedSimpleState, inputs: &TVec<TValue>, runs: usize, kernels: bool) -> Result<()> {
    let mut by_op: std::collections::BTreeMap<String, (f64, usize)> = Default::default();
    for _ in 0..runs {
        state.run_plan_with_eval(inputs.clone(), |ctx, op_state, node, input| {
            let t = Instant::now();
            let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
            let mut key = node.op().name().to_string();
            if std::env::var_os("F2M_PROFILE_NODES").is_some() {
                key = format!("{key} {} {}", node.name, node.op().info().unwrap_or_default().join("; "));
            } else if kernels {
                // OptMatMul's info names its kernel: "Mult: m:.. k:.. n:.. with [kernel]".
                let info = node.op().info().unwrap_or_default();
                if let Some(k) = info.iter().find_map(|l| l.split_once(" with [").map(|(_, k)| k.trim_end_matches(']').to_string())) {
                    key = format!("{key} [{k}]");
                }
            }
            let e = by_op.entry(key).or_default();
            e.0 += t.elapsed().as_secs_f64() * 1e3;
            e.1 += 1;
            r
        })?;
    }
    let total: f64 = by_op.values().map(|v| v.0).sum();
    let mut rows: Vec<_> = by_op.into_iter().collect();
    rows.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    for (op, (ms, n)) in rows.iter().take(std::env::var("F2M_PROFILE_TOP").ok().and_then(|v| v.parse().ok()).unwrap_or(15)) {
        println!("  {op:36} {:7.3} ms/run {:5.1} %  ({} nodes)", ms / runs as f64, 100.0 * ms / total, n / runs);
    }
    Ok(())
}

/// Best of 5 cold loads, stage by stage (`--phases`).
fn phases(path: &Path) -> Result<()> {
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let onnx = tract_onnx::onnx();
    let nnef = tract_nnef::nnef().with_onnx();
    let nnef_path = std::env::temp_dir().join(format!("f2m-phases-{}.nnef.tar", std::process::id()));
    let mut best = [f64::INFINITY; 11];
    for _ in 0..5 {
        let mut t = [0.0f64; 11];
        let t0 = Instant::now();
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        t[0] = ms(t0);
        let t0 = Instant::now();
        let proto = onnx.proto_model_for_read(&mut bytes.as_slice())?;
        t[1] = ms(t0);
        let t0 = Instant::now();
        let inf = onnx.model_for_proto_model(&proto)?;
        t[2] = ms(t0);
        let t0 = Instant::now();
        let typed = inf.into_typed()?;
        t[3] = ms(t0);
        let t0 = Instant::now();
        let decl = typed.into_decluttered()?;
        t[4] = ms(t0);
        let t0 = Instant::now();
        let opt = decl.clone().into_optimized()?;
        t[5] = ms(t0);
        let t0 = Instant::now();
        let plan = opt.into_runnable()?;
        let mut state = plan.spawn()?;
        t[6] = ms(t0);
        let inputs = synthetic_inputs(plan.model())?;
        let t0 = Instant::now();
        state.run(inputs.clone())?;
        t[7] = ms(t0);
        // The translate-time alternative: the decluttered graph as NNEF (uncompressed tar).
        nnef.write_to_tar(&decl, std::fs::File::create(&nnef_path)?)?;
        let t0 = Instant::now();
        let back = nnef.model_for_path(&nnef_path)?;
        t[8] = ms(t0);
        // The archive holds a decluttered graph: only the codegen passes are left.
        let t0 = Instant::now();
        let mut opt2 = back;
        opt2.optimize()?;
        t[9] = ms(t0);
        let t0 = Instant::now();
        let plan2 = opt2.into_runnable()?;
        let mut state2 = plan2.spawn()?;
        state2.run(inputs)?;
        t[10] = ms(t0);
        for (b, v) in best.iter_mut().zip(t) {
            *b = b.min(v);
        }
    }
    let _ = std::fs::remove_file(&nnef_path);
    let onnx_total: f64 = best[..8].iter().sum();
    let nnef_total: f64 = best[8..].iter().sum();
    println!("{} (best of 5, ms):", path.display());
    for (name, v) in [
        "ONNX: read file",
        "ONNX: decode protobuf",
        "ONNX: to inference model",
        "ONNX: into_typed",
        "ONNX: into_decluttered",
        "into_optimized",
        "into_runnable + spawn",
        "first run",
        "NNEF (decluttered): load",
        "NNEF: optimize (codegen only)",
        "NNEF: runnable + spawn + first run",
    ]
    .iter()
    .zip(best)
    {
        println!("  {name:36} {v:8.1}");
    }
    println!("  {:36} {onnx_total:8.1}\n  {:36} {nnef_total:8.1}", "total from ONNX", "total from NNEF");
    Ok(())
}

fn main() -> Result<()> {
    if std::env::args().nth(1).as_deref() == Some("--serve") {
        return serve::main(std::env::args().skip(2).collect());
    }
    let a = parse_args()?;
    // As the Engine does (its glibc thresholds); F2M_DEFAULT_MALLOC=1 leaves glibc's.
    if std::env::var_os("F2M_DEFAULT_MALLOC").is_none() {
        f2m_runtime::infer::tune_allocator();
    }
    let executor = if a.threads > 1 { multithread::Executor::multithread(a.threads) } else { multithread::Executor::SingleThread };
    multithread::set_default_executor(executor.clone());
    // Experiment: F2M_TRACT_GATES=0 threads every matmul and elementwise op regardless of
    // size (tract's defaults keep small ones on the calling thread).
    if let Ok(g) = std::env::var("F2M_TRACT_GATES") {
        let g: usize = g.parse().context("F2M_TRACT_GATES: expected a count")?;
        multithread::set_threading_panel_threshold(g);
        multithread::set_threading_element_threshold(g);
        multithread::set_threading_mac_threshold(g);
    }
    if a.phases {
        for path in &a.models {
            phases(path)?;
        }
        return Ok(());
    }
    // As `Engine::run` does: every run on one of the pool's threads, so an op's split is a
    // rayon `join` there (F2M_RUN_OUTSIDE_POOL=1: from this thread, each op handed over).
    match executor {
        multithread::Executor::MultiThread(pool) if std::env::var_os("F2M_RUN_OUTSIDE_POOL").is_none() => {
            pool.install(|| bench(&a))
        }
        _ => bench(&a),
    }
}

fn bench(a: &Args) -> Result<()> {
    let mut failed = false;
    for path in &a.models {
        let t0 = Instant::now();
        let typed = tract_onnx::onnx()
            .model_for_path(path)
            .with_context(|| format!("{}: load ONNX", path.display()))?
            .into_typed()
            .with_context(|| format!("{}: type", path.display()))?;
        // What the runtime's Engine does (or, with --tract-only, tract alone).
        let row_ops = if a.tract_only { f2m_runtime::infer::RowOps::Tract } else { f2m_runtime::infer::RowOps::Runtime };
        let (model, n) = f2m_runtime::infer::optimise(typed, false, row_ops).with_context(|| format!("{}: optimise", path.display()))?;
        if !a.tract_only {
            eprintln!("{}: {n:?}", path.display());
        }
        let load_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (inputs, reference) = match &a.check {
            Some(npz) => (
                tvec![npz_array(npz, "image")?.into_tvalue(), npz_array(npz, "epe")?.into_tvalue()],
                Some(npz_array(npz, "params")?),
            ),
            None => (synthetic_inputs(&model)?, None),
        };
        let plan = model.into_runnable()?;
        let mut state = plan.spawn()?;
        let mut out = state.run(inputs.clone())?;
        for _ in 0..a.warmup {
            out = state.run(inputs.clone())?;
        }
        let mut ms = Vec::with_capacity(a.runs);
        let cpu0 = process_cpu_ms();
        for _ in 0..a.runs {
            let t = Instant::now();
            out = state.run(inputs.clone())?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let cpu_ms = match (cpu0, process_cpu_ms()) {
            (Some(a0), Some(a1)) => (a1 - a0) / a.runs as f64,
            _ => f64::NAN,
        };
        ms.sort_by(f64::total_cmp);
        if a.profile {
            profile(&mut state, &inputs, a.runs, a.kernels)?;
        }
        let mut line = format!(
            "{}: load+optimise {:.0} ms, median {:.2} ms, p99 {:.2} ms, min {:.2} ms, cpu {:.2} ms/run ({} runs, {} thread{})",
            path.display(),
            load_ms,
            percentile_ms(&ms, 0.5),
            percentile_ms(&ms, 0.99),
            ms.first().copied().unwrap_or(f64::NAN),
            cpu_ms,
            a.runs,
            a.threads,
            if a.threads == 1 { "" } else { "s" }
        );
        if let Some(want) = reference {
            let got = out.first().context("graph has no output")?.to_plain_array_view::<f32>()?;
            let want = want.to_plain_array_view::<f32>()?;
            if got.shape() != want.shape() {
                bail!("{}: output shape {:?}, expected {:?}", path.display(), got.shape(), want.shape());
            }
            let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-12);
            let max_abs = got.iter().zip(want.iter()).fold(0f32, |m, (g, w)| m.max((g - w).abs()));
            let rel = max_abs / scale;
            line.push_str(&format!(", check max rel {rel:.3e} (max abs {max_abs:.3e})"));
            if !(rel <= a.rtol) {
                line.push_str(&format!(" FAILED > {:e}", a.rtol));
                failed = true;
            }
        }
        println!("{line}");
    }
    if failed {
        bail!("tract output differs from the reference");
    }
    Ok(())
}

/// The `--serve` worker of the peer benchmark (see the module docs).
mod serve {
    use std::io::{BufRead, Write};
    use std::path::{Path, PathBuf};
    use std::time::Instant;

    use anyhow::{bail, Context, Result};
    use f2m_runtime::infer::{Engine, RowOps, Shapes, MAX_PARAMS};
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::einsum::EinSum;

    /// Shape and values of one f32 array of an npz written by `np.savez`.
    fn npz_f32(path: &Path, name: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        let mut npz =
            npyz::npz::NpzArchive::open(path).with_context(|| format!("{}: open npz", path.display()))?;
        let arr = npz
            .by_name(name)
            .with_context(|| format!("{}: read array `{name}`", path.display()))?
            .with_context(|| format!("{}: no array `{name}`", path.display()))?;
        let shape: Vec<usize> = arr.shape().iter().map(|&d| d as usize).collect();
        let data: Vec<f32> =
            arr.into_vec().with_context(|| format!("{}: array `{name}`: expected f32", path.display()))?;
        Ok((shape, data))
    }

    /// CPU time of this process, every thread, ns: robust to time the scheduler gave to
    /// others, and with `--threads N` it counts the pool's threads, which do the work
    /// (`Engine::run` hands the run to one of them). Between requests the process only
    /// waits on stdin.
    fn process_cpu_ns() -> u64 {
        #[cfg(unix)]
        {
            let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
            // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
            let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
            if rc == 0 {
                return ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
            }
        }
        0
    }

    struct Inputs {
        h: usize,
        w: usize,
        /// `K` images of `3 H W` values each.
        images: Vec<f32>,
        /// The EPE `[1, T, C]`, for graphs that take it as an input (the authors' does not).
        epe_tc: Option<(usize, usize)>,
        epe: Vec<f32>,
    }

    impl Inputs {
        fn read(path: &Path) -> Result<Inputs> {
            let (ishape, images) = npz_f32(path, "image")?;
            let (h, w) = match ishape.as_slice() {
                [_, 1, 3, h, w] | [_, 3, h, w] => (*h, *w),
                s => bail!("{}: `image`: expected [K, 1, 3, H, W] or [K, 3, H, W], found {s:?}", path.display()),
            };
            let has_epe = npyz::npz::NpzArchive::open(path)
                .with_context(|| format!("{}: open npz", path.display()))?
                .by_name("epe")
                .with_context(|| format!("{}: read array `epe`", path.display()))?
                .is_some();
            let (epe_tc, epe) = if has_epe {
                let (eshape, epe) = npz_f32(path, "epe")?;
                match eshape.as_slice() {
                    [1, t, c] => (Some((*t, *c)), epe),
                    s => bail!("{}: `epe`: expected [1, T, C], found {s:?}", path.display()),
                }
            } else {
                (None, Vec::new())
            };
            Ok(Inputs { h, w, images, epe_tc, epe })
        }

        fn image(&self, k: usize) -> Option<&[f32]> {
            let n = 3 * self.h * self.w;
            self.images.get(k.checked_mul(n)?..(k + 1).checked_mul(n)?)
        }
    }

    fn run_one(engine: &mut Engine, inputs: &Inputs, k: usize) -> Result<String> {
        let image = inputs.image(k).with_context(|| format!("input {k}: out of range"))?;
        engine.image_mut()?.copy_from_slice(image);
        let mut buf = [0f32; MAX_PARAMS];
        let params = &mut buf[..engine.n_params()];
        let c0 = process_cpu_ns();
        let t0 = Instant::now();
        engine.run(params)?;
        let wall_ns = t0.elapsed().as_nanos();
        let cpu_ns = process_cpu_ns().saturating_sub(c0);
        let mut line = format!("ok {wall_ns} {cpu_ns}");
        for p in params.iter() {
            line.push(' ');
            line.push_str(&p.to_string());
        }
        Ok(line)
    }

    /// `n x n` times a constant `n x n` through tract's optimised matmul (f32).
    fn probe(n: usize, reps: usize) -> Result<String> {
        if n == 0 || reps == 0 {
            bail!("probe: expected n >= 1 and reps >= 1");
        }
        let mut model = TypedModel::default();
        let a = model.add_source("a", f32::fact([n, n]))?;
        let b_vals: Vec<f32> = (0..n * n).map(|i| ((i * 7919) % 1013) as f32 / 1013.0 - 0.5).collect();
        let b = model.add_const("b", Tensor::from_shape(&[n, n], &b_vals)?)?;
        let c = model.wire_node("mm", EinSum::new("mk,kn->mn".parse()?, f32::datum_type()), &[a, b])?;
        model.select_output_outlets(&c)?;
        let model = model.into_optimized()?;
        let info: Vec<String> = model
            .nodes()
            .iter()
            .filter(|node| node.op().name().contains("MatMul") || node.op().name().contains("EinSum"))
            .map(|node| format!("{} {}", node.op().name(), node.op().info().unwrap_or_default().join("; ")))
            .collect();
        let plan = model.into_runnable()?;
        let mut state = plan.spawn()?;
        let a_vals: Vec<f32> = (0..n * n).map(|i| ((i * 104729) % 997) as f32 / 997.0 - 0.5).collect();
        let input = Tensor::from_shape(&[n, n], &a_vals)?.into_tvalue();
        state.run(tvec![input.clone()])?; // warm-up: packing buffers, caches
        let mut ns = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t0 = Instant::now();
            let out = state.run(tvec![input.clone()])?;
            ns.push(t0.elapsed().as_nanos());
            drop(out);
        }
        ns.sort_unstable();
        let best = ns.first().copied().unwrap_or(0);
        let median = ns.get(ns.len() / 2).copied().unwrap_or(0);
        let info = info.join(" | ").replace(['\n', '\r'], " ");
        Ok(format!("ok {best} {median} {info}"))
    }

    pub fn main(args: Vec<String>) -> Result<()> {
        let mut inputs_path: Option<PathBuf> = None;
        let mut models: Vec<(String, PathBuf, usize, RowOps)> = Vec::new();
        let mut threads = 1usize;
        let mut row_ops = RowOps::Runtime;
        let mut it = args.into_iter();
        while let Some(s) = it.next() {
            if s == "--inputs" {
                inputs_path = Some(it.next().context("--inputs: expected an npz path")?.into());
            } else if s == "--threads" {
                threads = it.next().context("--threads: expected a count")?.parse().context("--threads")?;
            } else if s == "--tract-only" {
                row_ops = RowOps::Tract;
            } else if s == "--runtime-ops" {
                row_ops = RowOps::Runtime;
            } else if let Some((name, path)) = s.split_once('=') {
                models.push((name.to_string(), path.into(), threads, row_ops));
            } else {
                bail!("--serve: expected --inputs <npz> and <name>=<model.onnx> arguments, found {s}");
            }
        }
        let inputs_path = inputs_path.context("--serve: expected --inputs <npz>")?;
        let inputs = Inputs::read(&inputs_path)?;
        let shapes = Shapes { input_h: inputs.h, input_w: inputs.w, epe: inputs.epe_tc };
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        let mut engines: Vec<(String, Engine)> = Vec::new();
        for (name, path, threads, row_ops) in models {
            let t0 = Instant::now();
            let mut engine = Engine::load_with(&path, shapes, row_ops)?;
            if inputs.epe_tc.is_some() {
                engine.set_epe(&inputs.epe)?;
            }
            engine.set_threads(threads)?;
            writeln!(out, "ready {name} {:.1}", t0.elapsed().as_secs_f64() * 1e3)?;
            engines.push((name, engine));
        }
        writeln!(out, "ready")?;
        out.flush()?;
        for line in std::io::stdin().lock().lines() {
            let line = line?;
            let words: Vec<&str> = line.split_whitespace().collect();
            let reply = match words.as_slice() {
                ["run", name, k] => match (engines.iter_mut().find(|(n, _)| n == name), k.parse::<usize>()) {
                    (Some((_, engine)), Ok(k)) => run_one(engine, &inputs, k),
                    (None, _) => Err(anyhow::anyhow!("run: no graph named {name}")),
                    (_, Err(e)) => Err(anyhow::anyhow!("run: input id {k}: {e}")),
                },
                ["probe", n, reps] => match (n.parse::<usize>(), reps.parse::<usize>()) {
                    (Ok(n), Ok(reps)) => probe(n, reps),
                    _ => Err(anyhow::anyhow!("probe: expected `probe <n> <reps>`, found `{line}`")),
                },
                ["quit"] => break,
                _ => Err(anyhow::anyhow!("unknown command `{line}`")),
            };
            match reply {
                Ok(r) => writeln!(out, "{r}")?,
                Err(e) => writeln!(out, "err {}", format!("{e:#}").replace('\n', " "))?,
            }
            out.flush()?;
        }
        Ok(())
    }
}
