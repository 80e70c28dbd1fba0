//! `f2m profile` and `f2m eval` end to end on a small synthetic recording with the
//! random-weight fixture model: the JSON each writes, its invariants (p50 <= p99 per
//! stage, PA-MPJPE <= MPJPE), and zero error for ground truth against itself.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

mod common;
use common::{f2m, root};

fn tmp_dir() -> PathBuf {
    common::scratch_dir("profile_eval_test")
}

/// The 6-frame recording, made once for all tests of this file.
fn recording() -> &'static Path {
    static REC: OnceLock<PathBuf> = OnceLock::new();
    REC.get_or_init(|| {
        let rec = tmp_dir().join("six.f2mrec");
        f2m(&["synth", "--quiet", "--out", rec.to_str().unwrap(), "--frames", "6", "--size", "128x128", "--seed", "1"]);
        rec
    })
}

fn model() -> String {
    root().join("tests/fixtures/random_edge.onnx").to_str().unwrap().to_string()
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn num(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or_else(|| panic!("`{key}` missing or not a number in {v}"))
}

#[test]
fn profile_writes_every_stage_with_ordered_percentiles() {
    let dir = tmp_dir();
    let (json, svg) = (dir.join("profile.json"), dir.join("profile.svg"));
    // 8 frames from a 6-frame recording: the recording is looped.
    let rec = recording().to_str().unwrap().to_string();
    f2m(&["profile", &rec, "--model", &model(), "--frames", "8", "--warmup", "1", "--json", json.to_str().unwrap(), "--plot", svg.to_str().unwrap()]);
    let v = read_json(&json);
    assert_eq!(v["frames"].as_u64(), Some(8));
    assert!(num(&v, "fps") > 0.0);
    assert!(num(&v, "jitter_us").is_finite());
    let dropped = v["dropped"].as_u64().unwrap();
    assert_eq!(dropped, v["dropped_stale"].as_u64().unwrap() + v["corrupt"].as_u64().unwrap() + v["failed"].as_u64().unwrap());
    let stages = v["stages"].as_object().unwrap();
    for name in ["decode_remap", "inference", "smpl_decode", "emit", "end_to_end"] {
        let s = &stages[name];
        let q: Vec<f64> = ["min_us", "p50_us", "p90_us", "p99_us", "p999_us", "max_us"].iter().map(|k| num(s, k)).collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{name}: percentiles not ordered: {q:?}");
        assert!(q[1] <= q[3], "{name}: p50 > p99");
        assert!(q[0] >= 1.0, "{name}: min below the histogram's 1 us floor");
    }
    // End to end covers the stages it contains.
    let p50 = |n: &str| num(&stages[n], "p50_us");
    assert!(p50("end_to_end") >= p50("inference"));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
    assert!(text.matches("<polyline").count() >= 5, "one timeline line per stage");
}

#[test]
fn profile_of_a_missing_camera_names_the_device() {
    // The live path itself runs against vivid in tests/vm/run.
    let out = Command::new(env!("CARGO_BIN_EXE_f2m")).current_dir(root()).args(["profile", "v4l:/dev/video-none"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/dev/video-none"), "{err}");
}

#[test]
fn eval_of_the_pipeline_gives_finite_metrics_with_pa_below_plain() {
    let json = tmp_dir().join("eval.json");
    let rec = recording().to_str().unwrap().to_string();
    f2m(&["eval", &rec, "--model", &model(), "--json", json.to_str().unwrap()]);
    let v = read_json(&json);
    assert_eq!(v["frames"].as_u64(), Some(6));
    for k in ["mpjpe_mm", "pa_mpjpe_mm", "mpvpe_mm", "pa_mpvpe_mm"] {
        let x = num(&v, k);
        assert!(x.is_finite() && x >= 0.0, "{k} = {x}");
    }
    assert!(num(&v, "pa_mpjpe_mm") <= num(&v, "mpjpe_mm"));
    assert!(num(&v, "pa_mpvpe_mm") <= num(&v, "mpvpe_mm"));
    // A random-weight model is far off: errors are real, not zero.
    assert!(num(&v, "mpjpe_mm") > 1.0);
    let pj = v["per_joint"].as_object().unwrap();
    assert_eq!(pj.len(), 24);
    // Per-joint means average to the MPJPE (same frames, 24 joints each).
    let mean: f64 = pj.values().map(|j| num(j, "mpjpe_mm")).sum::<f64>() / 24.0;
    assert!((mean - num(&v, "mpjpe_mm")).abs() < 1e-6 * mean.max(1.0));
    let vis = v["visibility"].as_object().unwrap();
    let counts: u64 = ["in_view", "out_of_view"].iter().map(|k| vis[*k]["joint_frames"].as_u64().unwrap()).sum();
    assert_eq!(counts, 6 * 24);
}

#[test]
fn eval_of_ground_truth_against_itself_is_zero() {
    let dir = tmp_dir().join("export");
    let rec = recording().to_str().unwrap().to_string();
    f2m(&["recording", "export", &rec, "--out", dir.to_str().unwrap()]);
    let gt = dir.join("gt.jsonl");
    let json = tmp_dir().join("self.json");
    let calib = dir.join("calibration.toml");
    f2m(&[
        "eval",
        "--pred",
        gt.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let v = read_json(&json);
    assert_eq!(v["frames"].as_u64(), Some(6));
    // < 1e-6 m = 1e-3 mm.
    for k in ["mpjpe_mm", "pa_mpjpe_mm", "mpvpe_mm", "pa_mpvpe_mm"] {
        let x = num(&v, k);
        assert!(x.abs() < 1e-3, "{k} = {x} mm for ground truth against itself");
    }
    // The mask recomputed through the stored calibration matches the stored in_image
    // (the synthesiser computes it the same way): count in-view joints both ways.
    let stored: u64 = std::fs::read_to_string(&gt)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["in_image"].as_u64().unwrap().count_ones() as u64)
        .sum();
    assert_eq!(v["visibility"]["in_view"]["joint_frames"].as_u64(), Some(stored));
}
