//! `f2m compare`: equal runs pass, a joint moved past the tolerance or a missing pose fails.

use std::path::Path;
use std::process::Command;

fn line(seq: u32, dx: f64) -> String {
    let joints: Vec<[f64; 3]> = (0..24).map(|j| [j as f64 * 0.01 + dx, -0.5, 0.25]).collect();
    serde_json::json!({"seq": seq, "ts_capture_ns": 1000 * seq, "joints_in_head_m": joints}).to_string()
}

fn write(dir: &Path, name: &str, lines: &[String]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

fn compare(a: &Path, b: &Path) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_f2m")).arg("compare").arg(a).arg(b).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn tolerance_and_counts() {
    let dir = std::env::temp_dir().join(format!("f2m-compare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let reference = write(&dir, "ref.jsonl", &[line(0, 0.0), line(1, 0.0), line(2, 0.0)]);
    let close = write(&dir, "close.jsonl", &[line(5, 0.0), line(6, 4e-5), line(7, -9e-5)]);
    let far = write(&dir, "far.jsonl", &[line(0, 0.0), line(1, 2e-4), line(2, 0.0)]);
    let short = write(&dir, "short.jsonl", &[line(0, 0.0), line(1, 0.0)]);

    let (ok, text) = compare(&reference, &close);
    assert!(ok, "{text}");
    assert!(text.contains("max |diff| 9.000e-5 m (pose 2,"), "{text}");
    let (ok, text) = compare(&reference, &far);
    assert!(!ok && text.contains("more than the tolerance"), "{text}");
    let (ok, text) = compare(&reference, &short);
    assert!(!ok && text.contains("different numbers of poses (3 vs 2)"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
