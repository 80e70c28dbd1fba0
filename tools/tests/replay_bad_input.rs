//! `f2m replay` on bad input: corrupt frames are skipped, counted and reported while the
//! run goes on; a missing or malformed model and tables made for another lens or model
//! are refused with an error that names the file.

mod common;
use common::{f2m_output as f2m, root};

const REC: &str = "tests/fixtures/replay_small.f2mrec";
const MODEL: &str = "tests/fixtures/random_edge.onnx";

#[test]
fn corrupt_frame_is_skipped_and_the_run_goes_on() {
    let dir = std::env::temp_dir().join(format!("f2m_replay_bad_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("flipped.f2mrec");
    let mut bytes = std::fs::read(root().join(REC)).unwrap();
    let mid = bytes.len() / 2; // inside a middle frame's payload
    bytes[mid] ^= 0x5a;
    std::fs::write(&rec, &bytes).unwrap();
    let out_jsonl = dir.join("out.jsonl");
    let out = f2m(&["replay", rec.to_str().unwrap(), "--model", MODEL, "--out", out_jsonl.to_str().unwrap(), "-q"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("3 frames replayed, 1 corrupt skipped"), "{stdout}");
    assert!(stderr.contains("skipped"), "the corrupt frame is reported: {stderr}");
    let lines = std::fs::read_to_string(&out_jsonl).unwrap().lines().count();
    assert_eq!(lines, 3);
}

#[test]
fn missing_model_names_the_file() {
    let out = f2m(&["replay", REC, "--model", "no/such/model.onnx"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no/such/model.onnx"), "{stderr}");
}

#[test]
fn a_file_that_is_not_a_model_is_refused() {
    // The recording itself is no ONNX graph.
    let out = f2m(&["replay", REC, "--model", REC]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("replay_small.f2mrec"), "{stderr}");
}

#[test]
fn tables_for_another_lens_are_refused() {
    // These tables were made for the tiny test model and its own calibration.
    let out = f2m(&["replay", REC, "--model", MODEL, "--tables", "tests/fixtures/tables_tiny"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("remap.f2mt") && stderr.contains("calibration"), "{stderr}");
}

#[test]
fn non_finite_ground_truth_is_named_and_left_out_of_the_accuracy() {
    use f2m_runtime::recording::{Header, NewFrame, Reader, Writer, WriterOptions};
    let dir = std::env::temp_dir().join(format!("f2m_replay_nan_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("nan_gt.f2mrec");
    let mut r = Reader::open(root().join(REC)).unwrap();
    let mut w = Writer::create(&rec, &Header::new(r.calibration_toml().to_string()), WriterOptions::default()).unwrap();
    let mut buf = Vec::new();
    for i in 0..r.frame_count() {
        let f = r.read_frame(i, &mut buf).unwrap();
        let mut gt = f.ground_truth.expect("the fixture has ground truth");
        if i == 1 {
            gt.joints_in_cam_m[3][0] = f32::NAN;
        }
        let meta = f.meta;
        let payload = f.payload.to_vec();
        w.write_frame(&NewFrame { v4l2_sequence: meta.v4l2_sequence, ts_capture_ns: meta.ts_capture_ns, layout: meta.layout, payload: &payload, ground_truth: Some(&gt) })
            .unwrap();
    }
    w.finish().unwrap();
    let out = f2m(&["replay", rec.to_str().unwrap(), "--model", MODEL, "-q"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("frame 1: ground truth joints_in_cam_m[3] is not finite"), "{stderr}");
    assert!(stdout.contains("1 frames with non-finite ground truth left out"), "{stdout}");
    assert!(!stdout.contains("NaN"), "{stdout}");
}
