//! What the `f2m` CLI tests share: the workspace root, running `f2m` there, and scratch
//! directories. Each test binary uses some of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root (the tests run `f2m` there, so shipped paths resolve).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `f2m args...` in the workspace root, whatever its exit status.
pub fn f2m_output(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_f2m")).current_dir(root()).args(args).output().unwrap()
}

/// `f2m args...` in the workspace root, which must succeed; its stdout.
pub fn f2m(args: &[&str]) -> String {
    let out = f2m_output(args);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "f2m {args:?} failed: {}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// A scratch directory `f2m_<tag>_<pid>` under the system's temporary directory, created.
pub fn scratch_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("f2m_{tag}_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
