//! `f2m compare`: two runs of the same input, pose by pose (e.g. the aarch64 build under
//! qemu against the x86 build, two builds of the daemon, a model before and after a
//! conversion). Inputs are JSONL as `f2m receive --out` (or `f2m replay --out`) writes
//! them; the n-th pose of one is compared with the n-th pose of the other (both runs
//! must process the same frames: recordings replayed with `--no-pace`). Fails (exit 1)
//! when the counts differ or any joint coordinate differs by more than `--tol-m`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::Value;

#[derive(clap::Args)]
pub struct Args {
    /// The reference run (JSONL).
    reference: PathBuf,
    /// The run to check against it (JSONL).
    candidate: PathBuf,
    /// Largest allowed absolute difference of any joint coordinate, metres.
    #[arg(long, default_value_t = 1e-4)]
    tol_m: f64,
    /// The joints field to compare.
    #[arg(long, default_value = "joints_in_head_m")]
    key: String,
}

fn load(path: &Path, key: &str) -> Result<Vec<Vec<[f64; 3]>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not a JSON line", path.display(), i + 1))?;
        let Some(joints) = v.get(key) else { continue };
        let joints = joints
            .as_array()
            .with_context(|| format!("{}:{}: {key}: expected an array of [x, y, z]", path.display(), i + 1))?;
        let mut pose = Vec::with_capacity(joints.len());
        for (j, p) in joints.iter().enumerate() {
            let xyz: Option<Vec<f64>> = p.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect());
            match xyz.as_deref() {
                Some(&[x, y, z]) => pose.push([x, y, z]),
                _ => bail!("{}:{}: {key}[{j}]: expected [x, y, z] numbers", path.display(), i + 1),
            }
        }
        out.push(pose);
    }
    Ok(out)
}

pub fn run(a: Args) -> Result<()> {
    let r = load(&a.reference, &a.key)?;
    let c = load(&a.candidate, &a.key)?;
    let n = r.len().min(c.len());
    let (mut worst, mut worst_at, mut sum, mut count) = (0f64, (0usize, 0usize), 0f64, 0usize);
    for (k, (pr, pc)) in r.iter().zip(&c).enumerate() {
        if pr.len() != pc.len() {
            bail!("pose {k}: {} joints in {} but {} in {}", pr.len(), a.reference.display(), pc.len(), a.candidate.display());
        }
        for (j, (jr, jc)) in pr.iter().zip(pc).enumerate() {
            for d in 0..3 {
                let e = (jr[d] - jc[d]).abs();
                sum += e;
                count += 1;
                if e > worst || e.is_nan() {
                    worst = if e.is_nan() { f64::INFINITY } else { e };
                    worst_at = (k, j);
                }
            }
        }
    }
    println!(
        "{} poses in {}, {} in {}; compared {n}: max |diff| {:.3e} m (pose {}, joint {}), mean {:.3e} m, tolerance {:.0e} m",
        r.len(),
        a.reference.display(),
        c.len(),
        a.candidate.display(),
        worst,
        worst_at.0,
        worst_at.1,
        if count > 0 { sum / count as f64 } else { 0.0 },
        a.tol_m
    );
    if n == 0 {
        bail!("no poses to compare (field {:?})", a.key);
    }
    if r.len() != c.len() {
        bail!("the runs emitted different numbers of poses ({} vs {})", r.len(), c.len());
    }
    if worst > a.tol_m {
        bail!("joints differ by {worst:.3e} m, more than the tolerance {:.0e} m", a.tol_m);
    }
    println!("equal within {:.0e} m", a.tol_m);
    Ok(())
}
