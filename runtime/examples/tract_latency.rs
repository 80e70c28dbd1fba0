//! Latency of a Fish2Mesh graph in tract, the way the runtime runs it: load the ONNX,
//! `into_optimized`, `into_runnable`, spawn one state and reuse it for every run.
//!
//! ```text
//! cargo run --release -p f2m-runtime --example tract_latency -- <model.onnx>... \
//!     [--runs 200] [--warmup 20] [--check inputs_outputs.npz] [--rtol 1e-4] [--profile]
//! ```
//!
//! For each graph it prints one line: load+optimise time, median, p99 and min of `runs`
//! timed runs (wall ms) and the process CPU time per run (robust to other load). `--check` reads `image`, `epe` (inputs) and `params` (the reference
//! output, from PyTorch) from an uncompressed npz (`np.savez`) and fails when the maximum
//! of `|tract - params| / max|params|` exceeds `--rtol`; the inputs of the npz are then
//! also the ones timed. Without `--check` the inputs are fixed pseudo-random values of the
//! graph's input shapes. `--profile` also times every node of the optimised plan over
//! the runs and prints the time per op kind (a poor man's `tract dump --profile`).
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
}

fn parse_args() -> Result<Args> {
    let mut a = Args { models: Vec::new(), runs: 200, warmup: 20, check: None, rtol: 1e-4, profile: false };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        match s.as_str() {
            "--runs" => a.runs = it.next().context("--runs: expected a count")?.parse()?,
            "--warmup" => a.warmup = it.next().context("--warmup: expected a count")?.parse()?,
            "--check" => a.check = Some(it.next().context("--check: expected an npz path")?.into()),
            "--profile" => a.profile = true,
            "--rtol" => a.rtol = it.next().context("--rtol: expected a number")?.parse()?,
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
fn profile(state: &mut TypedSimpleState, inputs: &TVec<TValue>, runs: usize) -> Result<()> {
    let mut by_op: std::collections::BTreeMap<String, (f64, usize)> = Default::default();
    for _ in 0..runs {
        state.run_plan_with_eval(inputs.clone(), |ctx, op_state, node, input| {
            let t = Instant::now();
            let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
            let e = by_op.entry(node.op().name().to_string()).or_default();
            e.0 += t.elapsed().as_secs_f64() * 1e3;
            e.1 += 1;
            r
        })?;
    }
    let total: f64 = by_op.values().map(|v| v.0).sum();
    let mut rows: Vec<_> = by_op.into_iter().collect();
    rows.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    for (op, (ms, n)) in rows.iter().take(15) {
        println!("  {op:24} {:7.3} ms/run {:5.1} %  ({} nodes)", ms / runs as f64, 100.0 * ms / total, n / runs);
    }
    Ok(())
}

fn main() -> Result<()> {
    let a = parse_args()?;
    let mut failed = false;
    for path in &a.models {
        let t0 = Instant::now();
        let model = tract_onnx::onnx()
            .model_for_path(path)
            .with_context(|| format!("{}: load ONNX", path.display()))?
            .into_optimized()
            .with_context(|| format!("{}: optimise", path.display()))?;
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
            profile(&mut state, &inputs, a.runs)?;
        }
        let mut line = format!(
            "{}: load+optimise {:.0} ms, median {:.2} ms, p99 {:.2} ms, min {:.2} ms, cpu {:.2} ms/run ({} runs)",
            path.display(),
            load_ms,
            percentile_ms(&ms, 0.5),
            percentile_ms(&ms, 0.99),
            ms.first().copied().unwrap_or(f64::NAN),
            cpu_ms,
            a.runs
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
