//! Confidence and in-view plumbing, end to end through the pipeline and the link packet.
//!
//! - `replay_linear_aux.onnx` (`tests/fixtures/make_joints_aux_onnx.py`): the linear replay
//!   fixture with a second output `joints_aux = 0.01 * params[0..72]` as [1, 24, 3]. The
//!   pipeline's confidence must be `exp(-d / 0.08 m)` with `d` the mean distance between
//!   its pelvis-relative joints and that output, recomputed here from `last_params` (not
//!   from the engine's copy), and the packet must carry it.
//! - `replay_linear_err.onnx`: the same plus a third output `error_mm = 500 * |params[72]|`
//!   as [1, 1]: the confidence must be `exp(-error_mm^(2/3) * d_mm^(1/3) / 80 mm)`, both
//!   recomputed here from `last_params`.
//! - `replay_linear.onnx` (no `joints_aux`): the confidence is unknown, and the packet says
//!   so with `CONFIDENCE_UNKNOWN` (-1), never the in-view fraction.
//! - Both: the packet's in-view mask is the set of joints whose 2D projection lies inside
//!   the image, and the packet survives encode -> decode.

use f2m_runtime::link::{Message, Repr, CONFIDENCE_UNKNOWN, MAX_PACKET_LEN};
use f2m_runtime::pipeline::{
    confidence_from_disagreement, confidence_from_error, confidence_from_estimates, Pose,
};
use f2m_tests::pipeline::REPLAY_RECORDING as RECORDING;

fn run(model: &str, mut check: impl FnMut(&Pose, &[f32], Option<&[f32; 72]>, &f2m_runtime::link::LinkPose)) -> usize {
    let (mut reader, builder, layout) = f2m_tests::pipeline::replay(RECORDING, model, None);
    let (w, h) = (builder.calibration.width_px as f32, builder.calibration.height_px as f32);
    let (mut pipeline, _) = builder.build(layout).unwrap();
    let (mut buf, mut pose, mut frames) = (Vec::new(), Pose::default(), 0);
    let mut bytes = [0u8; MAX_PACKET_LEN];
    for i in 0..reader.frame_count() {
        let frame = reader.read_frame(i, &mut buf).unwrap();
        let meta = frame.meta;
        pipeline.process(&meta.layout, frame.payload, meta.v4l2_sequence, meta.ts_capture_ns, &mut pose).unwrap();
        let packet = pipeline.link_packet(&pose);
        // In-view mask: the joints whose projection falls inside the image.
        let mut mask = 0u32;
        for (j, p) in pose.joints_2d_px.iter().enumerate() {
            if p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h {
                mask |= 1 << j;
            }
        }
        assert_eq!(pose.in_view_mask, mask, "frame {i}");
        assert_eq!(packet.in_view_mask, Some(mask), "frame {i}");
        assert_eq!(mask.count_ones() as f32 / 24.0, pose.in_view_fraction);
        // Through the wire.
        let repr = Repr { sequence: i, ts_emit_ns: 1, message: Message::Pose(packet) };
        repr.check_values().unwrap();
        assert_eq!(Repr::from_bytes(repr.write_to(&mut bytes)), Ok(repr), "frame {i}");
        check(&pose, pipeline.last_params(), pipeline.engine().joints_aux(), &packet);
        frames += 1;
    }
    frames
}

#[test]
fn joints_aux_gives_a_confidence_that_follows_the_disagreement() {
    let mut seen = Vec::new();
    let n = run("tests/fixtures/replay_linear_aux.onnx", |pose, params, aux, packet| {
        let aux = aux.expect("the fixture has a joints_aux output");
        let mut d = 0.0f64;
        for j in 0..24 {
            let want = [0.01 * params[3 * j], 0.01 * params[3 * j + 1], 0.01 * params[3 * j + 2]];
            for k in 0..3 {
                assert!((aux[3 * j + k] - want[k]).abs() <= 1e-6 * want[k].abs().max(1.0), "engine copy of joints_aux");
            }
            let rel = pose.joints_in_cam_m[j] - pose.joints_in_cam_m[0];
            let e = [f64::from(rel.x) - f64::from(want[0]), f64::from(rel.y) - f64::from(want[1]), f64::from(rel.z) - f64::from(want[2])];
            d += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        }
        let d = d / 24.0;
        let want = (-d / 0.08).exp() as f32;
        let got = pose.confidence.expect("a confidence when joints_aux is there");
        assert!((got - want).abs() < 1e-5, "confidence {got} vs exp(-{d:.4} m / 0.08 m) = {want}");
        assert!((pose.aux_disagreement_m.unwrap() as f64 - d).abs() < 1e-5);
        assert_eq!(packet.confidence, got.clamp(0.0, 1.0));
        seen.push(got);
    });
    assert_eq!(n, 4);
    // The documented function: 1 at agreement, 1/e at 8 cm, strictly decreasing.
    assert_eq!(confidence_from_disagreement(0.0), 1.0);
    assert!((confidence_from_disagreement(0.08) - (-1.0f32).exp()).abs() < 1e-6);
    assert!(confidence_from_disagreement(0.05) > confidence_from_disagreement(0.06));
}

/// Mean distance (m) between the pose's pelvis-relative joints and `0.01 * params[0..72]`.
fn fixture_disagreement(pose: &Pose, params: &[f32]) -> f64 {
    let mut d = 0.0f64;
    for j in 0..24 {
        let rel = pose.joints_in_cam_m[j] - pose.joints_in_cam_m[0];
        let e = [
            f64::from(rel.x) - 0.01 * f64::from(params[3 * j]),
            f64::from(rel.y) - 0.01 * f64::from(params[3 * j + 1]),
            f64::from(rel.z) - 0.01 * f64::from(params[3 * j + 2]),
        ];
        d += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    }
    d / 24.0
}

#[test]
fn error_head_and_joints_aux_give_the_geometric_mean_confidence() {
    let mut seen = Vec::new();
    let n = run("tests/fixtures/replay_linear_err.onnx", |pose, params, aux, packet| {
        assert!(aux.is_some());
        let e_mm = 500.0 * f64::from(params[72].abs());
        let got_e = pose.model_error_mm.expect("the fixture has an error_mm output");
        assert!((f64::from(got_e) - e_mm).abs() <= 1e-4 * e_mm.max(1.0), "error_mm {got_e} vs {e_mm}");
        let d_mm = fixture_disagreement(pose, params) * 1000.0;
        let want = (-(e_mm.max(1e-3).powf(2.0 / 3.0) * d_mm.max(1e-3).powf(1.0 / 3.0)) / 80.0).exp() as f32;
        let got = pose.confidence.expect("a confidence");
        assert!((got - want).abs() < 1e-5, "confidence {got} vs exp(-{e_mm:.2}^(2/3) {d_mm:.2}^(1/3) / 80) = {want}");
        assert_eq!(packet.confidence, got);
        seen.push(got);
    });
    assert_eq!(n, 4);
    assert!(seen.windows(2).any(|w| w[0] != w[1]), "the fixture's frames give different confidences: {seen:?}");
    // The documented functions: 1 at zero error, 1/e at 80 mm, monotone; NaN is 0.
    assert_eq!(confidence_from_error(0.0), 1.0);
    assert!((confidence_from_error(80.0) - (-1.0f32).exp()).abs() < 1e-6);
    assert!(confidence_from_error(50.0) > confidence_from_error(60.0));
    assert_eq!(confidence_from_error(f32::NAN), 0.0);
    // e^(2/3) d^(1/3): 64 mm and 125 mm give 16 * 5 = 80 mm.
    assert!((confidence_from_estimates(64.0, 0.125) - confidence_from_error(80.0)).abs() < 1e-5);
}

/// A graph whose `error_mm` is not one value is refused at load, naming the output and
/// the shape expected.
#[test]
fn an_error_output_of_the_wrong_shape_is_refused() {
    let (_, builder, layout) =
        f2m_tests::pipeline::replay(RECORDING, "tests/fixtures/replay_linear_err_bad.onnx", Some("stored"));
    let err = builder.build(layout).err().expect("a 2-value error_mm must be refused").to_string();
    assert!(
        err.contains("replay_linear_err_bad.onnx") && err.contains("error_mm") && err.contains("has 2 values, expected 1"),
        "{err}"
    );
}

#[test]
fn without_joints_aux_the_packet_says_unknown() {
    let n = run("tests/fixtures/replay_linear.onnx", |pose, _, aux, packet| {
        assert!(aux.is_none());
        assert_eq!(pose.confidence, None);
        assert_eq!(pose.aux_disagreement_m, None);
        assert_eq!(packet.confidence, CONFIDENCE_UNKNOWN);
    });
    assert_eq!(n, 4);
}
