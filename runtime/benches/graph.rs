//! Graph benchmarks (divan): one inference of the shipped edge graph in tract, f32
//! (`models/edge/edge_f32.onnx`) against the quantised form (`models/edge/edge_int8.onnx`),
//! the way the runtime runs it ([`Engine`]: shapes pinned, optimised, one state reused,
//! the EPE tensor set once from the graph's own learned table).
//!
//! `cargo bench -p f2m-runtime --bench graph`. Single thread (tract's default). The image
//! is a fixed deterministic pattern in the range of an ImageNet-normalised frame; tract's
//! run time does not depend on the pixel values. The side-by-side comparison with
//! onnxruntime and PyTorch, interleaved on the same inputs, is `benches/peers/run.py`
//! (`docs/performance.md`).

use std::path::PathBuf;

use divan::{black_box, Bencher};
use f2m_runtime::epe::EpeIndex;
use f2m_runtime::infer::{Engine, Shapes, N_PARAMS};
use f2m_runtime::model::meta::ModelMeta;

fn main() {
    divan::main();
}

fn model(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/edge").join(name)
}

/// The engine of a shipped graph with its EPE tensor and a filled image.
fn engine(name: &str) -> Engine {
    let path = model(name);
    let meta = ModelMeta::from_onnx(&path).unwrap();
    let dim = meta.epe_dim as usize;
    let epe = EpeIndex::build(&meta.epe_spec())
        .unwrap()
        .gather(&meta.epe_table, dim)
        .unwrap();
    let shapes = Shapes {
        input_h: meta.input_h as usize,
        input_w: meta.input_w as usize,
        epe: Some((meta.tokens(), dim)),
    };
    let mut engine = Engine::load(&path, shapes).unwrap();
    engine.set_epe(&epe).unwrap();
    for (i, v) in engine.image_mut().unwrap().iter_mut().enumerate() {
        *v = ((i * 37 % 255) as f32 / 255.0 - 0.45) / 0.226;
    }
    engine
}

fn run(bencher: Bencher, name: &str) {
    let mut engine = engine(name);
    let mut params = [0f32; N_PARAMS];
    engine.run(&mut params).unwrap();
    bencher.bench_local(|| {
        engine.run(black_box(&mut params)).unwrap();
    });
}

#[divan::bench(sample_count = 100, sample_size = 1)]
fn edge_f32(bencher: Bencher) {
    run(bencher, "edge_f32.onnx");
}

#[divan::bench(sample_count = 100, sample_size = 1)]
fn edge_int8(bencher: Bencher) {
    run(bencher, "edge_int8.onnx");
}
