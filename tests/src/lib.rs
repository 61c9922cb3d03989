//! Workspace-level integration tests live in `tests/tests/`; this library holds the
//! helpers they share (paths to the workspace, the shared DisCoRL data).

use std::path::PathBuf;

/// The workspace root (the folder holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives inside the workspace")
        .to_path_buf()
}

/// `../shared/discorl` beside the checkout, if present. Tests that need it print why
/// they skip when it is absent.
pub fn shared_discorl() -> Option<PathBuf> {
    let dir = std::env::var_os("OMNIDRIVE_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("..").join("shared"))
        .join("discorl");
    dir.is_dir().then_some(dir)
}
