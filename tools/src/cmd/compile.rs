//! `f2m compile`: translate time for the device's graph. Each ONNX model's shapes are
//! pinned and tract's declutter passes run once here; the result is written beside the
//! model as `<model>.nnef.tar`, tagged with the model id. `f2m replay`, `f2m profile` and
//! `fish2meshd` load that instead of the ONNX graph when its model id matches (about half
//! of the cold start: `docs/firmware.md`), and fall back to the ONNX graph, saying why,
//! when it does not. Each compiled graph is checked against its ONNX graph on the same
//! inputs before this command succeeds.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use f2m_runtime::infer::{compile, compiled_path, CompiledUse, Engine, Shapes};
use f2m_runtime::model::meta::ModelMeta;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Fish2Mesh ONNX graphs (e.g. models/edge/edge_f32.onnx models/edge/edge_int8.onnx).
    #[arg(required = true)]
    pub models: Vec<PathBuf>,
    /// Largest relative difference allowed between the compiled and the ONNX graph's
    /// outputs on the check input.
    #[arg(long, default_value_t = 1e-5)]
    pub rtol: f32,
}

/// A deterministic input in the normalised range (and the model's own EPE rows).
fn fill(engine: &mut Engine, meta: &ModelMeta) -> anyhow::Result<()> {
    let mut x = 0x2545_f491_u32;
    for v in engine.image_mut()? {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *v = (x as f32 / u32::MAX as f32) * 4.0 - 2.0;
    }
    if meta.has_epe_input() {
        let (t, c) = (meta.tokens(), meta.epe_dim as usize);
        let rows = meta.epe_table.len() / c.max(1);
        let epe: Vec<f32> = (0..t * c).map(|i| meta.epe_table[((i / c) % rows.max(1)) * c + i % c]).collect();
        engine.set_epe(&epe)?;
    }
    Ok(())
}

fn outputs(engine: &mut Engine, meta: &ModelMeta) -> anyhow::Result<Vec<f32>> {
    fill(engine, meta)?;
    let mut p = vec![0f32; engine.n_params()];
    engine.run(&mut p)?;
    p.extend(engine.joints_aux().map(|a| a.to_vec()).unwrap_or_default());
    p.extend(engine.error_mm());
    Ok(p)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    for model in &a.models {
        if model.extension().is_none_or(|e| e != "onnx") {
            bail!("{}: expected an ONNX graph (.onnx)", model.display());
        }
        let meta = ModelMeta::from_onnx(model)?;
        let shapes = Shapes::of(&meta);
        let out = compiled_path(model);
        let t0 = Instant::now();
        compile(model, shapes, meta.model_id, &out)?;
        let compile_ms = t0.elapsed().as_secs_f64() * 1e3;
        // Check: the compiled graph is what the runtime loads, and gives the ONNX
        // graph's outputs.
        let t0 = Instant::now();
        let (mut fast, used) = Engine::load_compiled(model, shapes, meta.model_id)?;
        let fast_ms = t0.elapsed().as_secs_f64() * 1e3;
        if used != CompiledUse::Used(out.clone()) {
            bail!("{}: written, but the runtime would not use it: {used:?}", out.display());
        }
        let t0 = Instant::now();
        let mut slow = Engine::load(model, shapes)?;
        let slow_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (y, r) = (outputs(&mut fast, &meta)?, outputs(&mut slow, &meta)?);
        let scale = r.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = y.iter().zip(&r).map(|(a, b)| (a - b).abs() / scale).fold(0f32, f32::max);
        let identical = y.iter().zip(&r).all(|(a, b)| a.to_bits() == b.to_bits());
        if !(worst <= a.rtol) {
            std::fs::remove_file(&out).ok();
            bail!("{}: the compiled graph's outputs differ from the ONNX graph's by {worst:.2e} (relative to the largest), expected <= {:.0e}; removed", out.display(), a.rtol);
        }
        let size = std::fs::metadata(&out).with_context(|| format!("reading {}", out.display()))?.len();
        println!(
            "{} -> {} ({:.1} MB, model {:016x}, compiled in {compile_ms:.0} ms): loads in {fast_ms:.0} ms against {slow_ms:.0} ms from ONNX; outputs {}",
            model.display(),
            out.display(),
            size as f64 / 1e6,
            meta.model_id,
            if identical { "bit-identical".to_string() } else { format!("within {worst:.1e}") },
        );
    }
    Ok(())
}
