//! `fish2meshd --trust`: the shipped artefacts, signed with the development key
//! (`keys/dev-signing.pub`, `docs/signing.md`), start; a tampered, unsigned or
//! re-labelled model, table, body blob, calibration or config is refused before use,
//! with a message naming the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A staged directory, removed when the test is done with it.
struct Staged(PathBuf);

impl std::ops::Deref for Staged {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The shipped artefacts and their signatures, copied into a fresh directory.
fn stage(name: &str) -> Staged {
    let dir = std::env::temp_dir().join(format!("f2m-trust-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("tables")).unwrap();
    let copy = |from: &str, to: &Path| {
        for ext in ["", ".sig"] {
            std::fs::copy(root().join(format!("{from}{ext}")), PathBuf::from(format!("{}{ext}", to.display())))
                .unwrap_or_else(|e| panic!("{from}{ext}: {e} (are the shipped artefacts signed? docs/signing.md)"));
        }
    };
    copy("models/edge/edge_f32.onnx", &dir.join("edge_f32.onnx"));
    copy("models/edge/tables/remap.f2mt", &dir.join("tables/remap.f2mt"));
    copy("models/edge/tables/epe.f2mt", &dir.join("tables/epe.f2mt"));
    copy("models/body/open_body.f2mj", &dir.join("open_body.f2mj"));
    copy("calib/default.toml", &dir.join("default.toml"));
    copy("firmware/fish2meshd.example.toml", &dir.join("fish2meshd.example.toml"));
    Staged(dir)
}

fn run(dir: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "recording:models/demo/demo.f2mrec", "--frames", "1", "--no-pace", "--plaintext"])
        .args(["--link", "udp:127.0.0.1:9", "--trust", "keys/dev-signing.pub"])
        .arg("--model")
        .arg(dir.join("edge_f32.onnx"))
        .arg("--tables")
        .arg(dir.join("tables"))
        .arg("--body")
        .arg(dir.join("open_body.f2mj"))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

fn flip_a_byte(path: &Path) {
    let mut b = std::fs::read(path).unwrap();
    let i = b.len() / 2;
    b[i] ^= 0x01;
    std::fs::write(path, b).unwrap();
}

#[test]
fn signed_artefacts_start_and_each_tampered_one_is_refused_by_name() {
    let dir = stage("ok");
    let out = run(&dir, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the signed shipped artefacts: {stderr}");
    assert!(stderr.contains("every artefact verified"), "{stderr}");

    for (what, file) in [
        ("model", "edge_f32.onnx"),
        ("tables", "tables/remap.f2mt"),
        ("tables", "tables/epe.f2mt"),
        ("body", "open_body.f2mj"),
    ] {
        let dir = stage(&file.replace('/', "_"));
        let path = dir.join(file);
        flip_a_byte(&path);
        let out = run(&dir, &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "tampered {file} must be refused: {stderr}");
        assert!(
            stderr.contains(&format!("refusing the {what}")) && stderr.contains(path.to_str().unwrap()) && stderr.contains("changed after it was signed"),
            "names the {what} file: {stderr}"
        );
    }

    // Unsigned, and a signature copied from another artefact.
    let dir = stage("unsigned");
    std::fs::remove_file(dir.join("edge_f32.onnx.sig")).unwrap();
    let stderr = String::from_utf8_lossy(&run(&dir, &[]).stderr).to_string();
    assert!(stderr.contains("not signed") && stderr.contains("edge_f32.onnx"), "{stderr}");
    let dir = stage("relabelled");
    std::fs::copy(dir.join("tables/epe.f2mt"), dir.join("tables/remap.f2mt")).unwrap();
    std::fs::copy(dir.join("tables/epe.f2mt.sig"), dir.join("tables/remap.f2mt.sig")).unwrap();
    let stderr = String::from_utf8_lossy(&run(&dir, &[]).stderr).to_string();
    assert!(stderr.contains("signed for file `epe.f2mt`"), "{stderr}");
}

#[test]
fn a_tampered_config_or_calibration_is_refused() {
    let dir = stage("config");
    let cfg = dir.join("fish2meshd.example.toml");
    // The signed example config (its link and key are overridden on the command line).
    let out = run(&dir, &["--config", cfg.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "signed config: {stderr}");
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str("\nslow_ms = 1\n");
    std::fs::write(&cfg, text).unwrap();
    let out = run(&dir, &["--config", cfg.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("refusing the configuration") && stderr.contains("fish2meshd.example.toml"), "{stderr}");

    // A camera source reads the calibration file: it must be signed too.
    let dir = stage("calib");
    flip_a_byte(&dir.join("default.toml"));
    let out = Command::new(env!("CARGO_BIN_EXE_fish2meshd"))
        .current_dir(root())
        .args(["--source", "v4l:/dev/video-f2m-missing", "--plaintext", "--link", "udp:127.0.0.1:9"])
        .args(["--trust", "keys/dev-signing.pub", "--model", "models/edge/edge_f32.onnx", "--calib"])
        .arg(dir.join("default.toml"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("refusing the calibration"), "{stderr}");
}

#[test]
fn the_compiled_graph_is_used_only_when_signed() {
    let dir = stage("compiled");
    for ext in ["", ".sig"] {
        std::fs::copy(root().join(format!("models/edge/edge_f32.nnef.tar{ext}")), dir.join(format!("edge_f32.nnef.tar{ext}"))).unwrap();
    }
    let out = run(&dir, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("graph: compiled"), "signed compiled graph: {stderr}");
    // Tampered: passed over with a warning naming it, and the verified ONNX graph runs.
    flip_a_byte(&dir.join("edge_f32.nnef.tar"));
    let out = run(&dir, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("not using the compiled graph") && stderr.contains("edge_f32.nnef.tar"), "{stderr}");
    assert!(stderr.contains("graph: ONNX"), "{stderr}");
    // Unsigned: the same.
    std::fs::remove_file(dir.join("edge_f32.nnef.tar.sig")).unwrap();
    let out = run(&dir, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("not using the compiled graph") && stderr.contains("graph: ONNX"), "{stderr}");
}
