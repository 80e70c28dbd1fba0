//! The compiled graph (`f2m compile`, `infer::compile`): the decluttered graph as NNEF
//! beside the ONNX file, tagged with the model id. The pipeline must load it when it was
//! made from this model and give the ONNX graph's poses bit for bit; a compiled graph of
//! another model (or an unreadable one) is passed over with a reason, and `use_compiled:
//! false` never reads it.

use std::path::{Path, PathBuf};

use f2m_runtime::infer::{compile, compiled_path, CompiledUse, Engine, Shapes};
use f2m_runtime::model::meta::ModelMeta;
use f2m_runtime::pipeline::Pose;
use f2m_tests::pipeline::REPLAY_RECORDING as RECORDING;

fn staged(name: &str, fixture: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("f2m-compiled-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let to = d.join(Path::new(fixture).file_name().unwrap());
    std::fs::copy(f2m_tests::workspace_root().join(fixture), &to).unwrap();
    to
}

/// Every pose of the replay recording through `model`, and where the graph came from.
fn poses(model: &Path, use_compiled: bool) -> (Vec<[f32; 72]>, CompiledUse) {
    let (mut reader, mut builder, layout) = f2m_tests::pipeline::replay(RECORDING, "tests/fixtures/replay_linear_err.onnx", None);
    builder.model = model.to_path_buf();
    builder.use_compiled = use_compiled;
    let (mut pipeline, report) = builder.build(layout).unwrap();
    let (mut buf, mut pose, mut out) = (Vec::new(), Pose::default(), Vec::new());
    for i in 0..reader.frame_count() {
        let f = reader.read_frame(i, &mut buf).unwrap();
        pipeline.process(&f.meta.layout, f.payload, f.meta.v4l2_sequence, f.meta.ts_capture_ns, &mut pose).unwrap();
        let mut j = [0f32; 72];
        for (k, p) in pose.joints_in_head_m.iter().enumerate() {
            j[3 * k..3 * k + 3].copy_from_slice(&p.to_array());
        }
        out.push(j);
    }
    (out, report.graph_from)
}

#[test]
fn the_compiled_graph_is_used_and_gives_the_same_poses_bit_for_bit() {
    let model = staged("same", "tests/fixtures/replay_linear_err.onnx");
    let meta = ModelMeta::from_onnx(&model).unwrap();
    compile(&model, Shapes::of(&meta), meta.model_id, &compiled_path(&model)).unwrap();
    assert!(compiled_path(&model).is_file() && !compiled_path(&model).with_extension("tar.partial").exists());
    let (fast, used) = poses(&model, true);
    assert_eq!(used, CompiledUse::Used(compiled_path(&model)));
    let (slow, not) = poses(&model, false);
    assert_eq!(not, CompiledUse::None);
    assert!(!fast.is_empty());
    for (i, (a, b)) in fast.iter().zip(&slow).enumerate() {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "frame {i}: {a:?} vs {b:?}");
    }
    // The engine's optional outputs survive the round trip too.
    let (mut e, _) = Engine::load_compiled(&model, Shapes::of(&meta), meta.model_id).unwrap();
    if let Some((t, c)) = Shapes::of(&meta).epe {
        e.set_epe(&vec![0.1; t * c]).unwrap();
    }
    let mut p = vec![0f32; e.n_params()];
    e.run(&mut p).unwrap();
    assert!(e.error_mm().is_some());
    std::fs::remove_dir_all(model.parent().unwrap()).ok();
}

#[test]
fn a_compiled_graph_of_another_model_is_passed_over_with_the_reason() {
    let model = staged("other", "tests/fixtures/replay_linear_err.onnx");
    let meta = ModelMeta::from_onnx(&model).unwrap();
    // Compiled from this graph but tagged with another model id (as after a re-export).
    compile(&model, Shapes::of(&meta), meta.model_id ^ 1, &compiled_path(&model)).unwrap();
    let (_, used) = poses(&model, true);
    match &used {
        CompiledUse::Stale { path, why } => {
            assert_eq!(path, &compiled_path(&model));
            assert!(why.contains(&format!("{:016x}", meta.model_id)), "{why}");
        }
        other => panic!("expected Stale, found {other:?}"),
    }
    assert!(used.warning().unwrap().contains("f2m compile"));
    // Garbage where the compiled graph should be: passed over too, never a failure.
    std::fs::write(compiled_path(&model), b"not a tar").unwrap();
    let (_, used) = poses(&model, true);
    assert!(matches!(used, CompiledUse::Stale { .. }), "{used:?}");
    std::fs::remove_dir_all(model.parent().unwrap()).ok();
}

#[test]
fn the_shipped_compiled_graph_matches_the_shipped_model() {
    // `models/edge/edge_f32.nnef.tar` must be re-made (`f2m compile`) whenever the model is
    // re-shipped; a stale one would silently cost the cold start its saving.
    let model = f2m_tests::models("edge/edge_f32.onnx");
    let meta = ModelMeta::from_onnx(&model).unwrap();
    let (_, used) = Engine::load_compiled(&model, Shapes::of(&meta), meta.model_id).unwrap();
    assert_eq!(used, CompiledUse::Used(compiled_path(&model)), "run `f2m compile {}`", model.display());
}
