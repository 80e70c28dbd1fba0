//! The One Euro filter's defaults on a 10 s synthetic clip (`f2m synth --frames 300 --fps
//! 30`, one test-split subject) through the shipped model, measured by `f2m eval
//! --filter on`: the joint jitter (mean acceleration) at least halves and MPJPE gets no
//! worse than 3 mm. Without `--filter` eval reports no filtered numbers (off unless asked).

use serde_json::Value;

mod common;
use common::f2m;

#[test]
fn default_filter_halves_jitter_without_costing_accuracy() {
    let dir = std::env::temp_dir().join(format!("f2m_filter_eval_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("clip.f2mrec");
    let rec_s = rec.to_str().unwrap();
    f2m(&["synth", "--out", rec_s, "--frames", "300", "--fps", "30", "--seed", "7", "--split", "test", "--subjects", "1", "--quiet"]);
    let pred = dir.join("pred.jsonl");
    f2m(&["replay", rec_s, "--out", pred.to_str().unwrap(), "-q"]);
    let export = dir.join("export");
    f2m(&["recording", "export", "--out", export.to_str().unwrap(), rec_s]);
    let gt = export.join("gt.jsonl");
    let json = dir.join("eval.json");
    let stdout = f2m(&[
        "eval", "--pred", pred.to_str().unwrap(), "--gt", gt.to_str().unwrap(), "--filter", "on", "--json", json.to_str().unwrap(),
    ]);
    println!("{stdout}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let raw_jitter = v["jitter_mm_per_frame2"].as_f64().unwrap();
    let raw_mpjpe = v["mpjpe_mm"].as_f64().unwrap();
    let f = &v["filtered"];
    let jitter = f["jitter_mm_per_frame2"].as_f64().unwrap();
    let mpjpe = f["mpjpe_mm"].as_f64().unwrap();
    println!("jitter {raw_jitter:.2} -> {jitter:.2} mm/frame^2, MPJPE {raw_mpjpe:.2} -> {mpjpe:.2} mm");
    assert_eq!(v["frames"].as_u64(), Some(300));
    assert!(jitter <= 0.5 * raw_jitter, "jitter {raw_jitter:.2} -> {jitter:.2}: expected at least 50 % lower");
    assert!(mpjpe <= raw_mpjpe + 3.0, "MPJPE {raw_mpjpe:.2} -> {mpjpe:.2}: expected at most 3 mm worse");
    // Off unless asked.
    let json2 = dir.join("eval_raw.json");
    f2m(&["eval", "--pred", pred.to_str().unwrap(), "--gt", gt.to_str().unwrap(), "--json", json2.to_str().unwrap()]);
    let v2: Value = serde_json::from_str(&std::fs::read_to_string(&json2).unwrap()).unwrap();
    assert!(v2["filtered"].is_null());
    assert_eq!(v2["jitter_mm_per_frame2"], v["jitter_mm_per_frame2"]);
    let _ = std::fs::remove_dir_all(&dir);
}
