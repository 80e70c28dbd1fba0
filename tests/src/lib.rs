//! Shared helpers for the integration tests: paths to committed golden vectors and
//! shipped artefacts, resolved from the workspace root so tests run from any directory.

use std::path::PathBuf;

/// The workspace root (the folder holding the root `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// A file under `tests/golden/`.
pub fn golden(name: &str) -> PathBuf {
    workspace_root().join("tests").join("golden").join(name)
}

/// A file under `models/`.
pub fn models(name: &str) -> PathBuf {
    workspace_root().join("models").join(name)
}
