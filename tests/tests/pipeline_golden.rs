//! End-to-end golden for `f2m replay`: the frames of `tests/fixtures/replay_small.f2mrec`
//! (4 frames, 128 x 128 RGB24, `f2m synth --size 128x128 --frames 4 --seed 3`) through the
//! pipeline built the way replay builds it (the recording's stored calibration, tables
//! built at start, the open body model's joint decoder) must give the joints that
//! onnxruntime + numpy give (`tests/peers/replay/check_replay.py`, which rebuilds remap,
//! normalisation, EPE index and gather, runs onnxruntime on the same ONNX, and decodes
//! 6D -> R, SMPL joints and `cam_t_m` in numpy).
//!
//! Two models:
//! - `replay_linear.onnx` (`tests/peers/replay/make_linear_onnx.py`): linear in `image`
//!   and `epe`, sensitive to every pixel position, channel and token row, well
//!   conditioned; joints must agree to 1e-4 m (measured: 8.2e-7 m) and `params` to 1e-4.
//! - `random_edge.onnx`, the random-weight edge graph: it amplifies float rounding ~10^3
//!   fold (onnxruntime itself moves `params` by 1.5e-4 for a 1e-6 change of `image`, and
//!   differs from PyTorch by 2.5e-4), so tract and onnxruntime agree only to ~8e-4 m
//!   (measured 7.5e-4 m); the bound is 2e-3 m. A real fault (channel order, a one-pixel
//!   shift, a rotated EPE index) moves its joints by 0.1 m and more.
//!
//! Regenerate: `.venv/bin/python tests/peers/replay/check_replay.py --rec
//! tests/fixtures/replay_small.f2mrec --model tests/fixtures/<model>.onnx --write-golden
//! tests/golden/<golden>.json`.

use f2m_runtime::pipeline::Pose;
use f2m_tests::pipeline::REPLAY_RECORDING as RECORDING;
use serde_json::Value;

struct Worst {
    joints_m: f64,
    params: f64,
    frames: usize,
}

fn run_golden(model: &str, golden: &str) -> Worst {
    let g: Value = serde_json::from_str(&std::fs::read_to_string(f2m_tests::golden(golden)).unwrap()).unwrap();
    assert_eq!(g["recording"].as_str(), Some(RECORDING), "{golden}: field `recording`");
    assert_eq!(g["model"].as_str(), Some(model), "{golden}: field `model`");

    let (mut reader, builder, layout) = f2m_tests::pipeline::replay(RECORDING, model, None);
    let (mut pipeline, _) = builder.build(layout).unwrap();

    let frames = g["frames"].as_array().unwrap();
    assert_eq!(frames.len() as u32, reader.frame_count(), "{golden}: one golden frame per recorded frame");
    let mut buf = Vec::new();
    let mut pose = Pose::default();
    let mut worst = Worst { joints_m: 0.0, params: 0.0, frames: 0 };
    for f in frames {
        let i = f["index"].as_u64().unwrap() as u32;
        let frame = reader.read_frame(i, &mut buf).unwrap();
        let meta = frame.meta;
        assert_eq!(Some(u64::from(meta.v4l2_sequence)), f["seq"].as_u64(), "frame {i}: seq");
        pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose).unwrap();
        let want = f["joints_in_cam_m"].as_array().unwrap();
        assert_eq!(want.len(), 24);
        for (j, (got, w)) in pose.joints_in_cam_m.iter().zip(want).enumerate() {
            let w: Vec<f64> = w.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let d = ((f64::from(got.x) - w[0]).powi(2) + (f64::from(got.y) - w[1]).powi(2) + (f64::from(got.z) - w[2]).powi(2)).sqrt();
            assert!(d.is_finite(), "frame {i} joint {j}: {got:?} vs {w:?}");
            worst.joints_m = worst.joints_m.max(d);
        }
        let want_p = f["params"].as_array().unwrap();
        assert_eq!(want_p.len(), pipeline.last_params().len());
        for (got, w) in pipeline.last_params().iter().zip(want_p) {
            worst.params = worst.params.max((f64::from(*got) - w.as_f64().unwrap()).abs());
        }
        worst.frames += 1;
    }
    println!(
        "{model}: {} frames, max |joints_in_cam_m - golden| {:.3e} m, max |params - golden| {:.3e}",
        worst.frames, worst.joints_m, worst.params
    );
    worst
}

#[test]
fn replay_matches_onnxruntime_numpy_on_linear_model() {
    let w = run_golden("tests/fixtures/replay_linear.onnx", "replay_fixture.json");
    assert_eq!(w.frames, 4);
    assert!(w.params <= 1e-4, "max |params - golden| = {:.3e} (bound 1e-4)", w.params);
    assert!(w.joints_m <= 1e-4, "max |joints_in_cam_m - golden| = {:.3e} m (bound 1e-4 m)", w.joints_m);
}

#[test]
fn replay_matches_onnxruntime_numpy_on_random_edge_within_its_rounding_floor() {
    let w = run_golden("tests/fixtures/random_edge.onnx", "replay_fixture_random_edge.json");
    assert_eq!(w.frames, 4);
    assert!(w.joints_m <= 2e-3, "max |joints_in_cam_m - golden| = {:.3e} m (bound 2e-3 m)", w.joints_m);
}

/// The same frames through 1, 2 and 3 intra-op threads give the same bits: every op splits
/// its output in whole rows, tiles or batch elements (`infer::split`, tract's matmul tiles),
/// so no value's arithmetic depends on the thread count. The random edge graph amplifies
/// any rounding difference ~10^3-fold, so a split that changed one would show.
#[test]
fn params_are_bit_identical_whatever_the_thread_count() {
    let model = "tests/fixtures/random_edge.onnx";
    let mut runs: Vec<Vec<Vec<u32>>> = Vec::new();
    for threads in [1, 2, 3] {
        let (mut reader, builder, layout) = f2m_tests::pipeline::replay(RECORDING, model, None);
        let (mut pipeline, _) = builder.build(layout).unwrap();
        pipeline.set_threads(threads).unwrap();
        let (mut buf, mut pose, mut frames) = (Vec::new(), Pose::default(), Vec::new());
        for i in 0..reader.frame_count() {
            let frame = reader.read_frame(i, &mut buf).unwrap();
            let meta = frame.meta;
            pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose).unwrap();
            frames.push(pipeline.last_params().iter().map(|p| p.to_bits()).collect());
        }
        assert_eq!(frames.len(), 4);
        runs.push(frames);
    }
    for (t, run) in runs.iter().enumerate().skip(1) {
        for (i, (a, b)) in runs[0].iter().zip(run).enumerate() {
            let differing = a.iter().zip(b).filter(|(x, y)| x != y).count();
            assert_eq!(differing, 0, "frame {i}: {differing} of {} params differ between 1 and {} threads", a.len(), t + 1);
        }
    }
}
