//! Shared helpers of the CLI integration tests. The tiny colour model, temp dirs, the
//! example config text and the fake ODrive axes are the firmware tests' own (included,
//! not copied), so the CLI is tested against the same plant and model.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "../../../runtime/firmware/tests/common/mod.rs"]
pub mod fw;

#[allow(unused_imports)]
pub use fw::{VirtualAxes, colour_model, tmpdir};

/// Writes `firmware.toml` (the example config, in-process bus, lockstep, no frame source,
/// camera `w × h`, model `model.odm`) into `dir`; returns its path.
pub fn write_config(dir: &Path, w: u16, h: u16) -> PathBuf {
    let text = fw::config_text("fake", "lockstep")
        .replacen("width = 224", &format!("width = {w}"), 1)
        .replacen("height = 224", &format!("height = {h}"), 1);
    let p = dir.join("firmware.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A test whose resource is missing says so instead of passing quietly: under `CI=true`
/// (`.ci/run` sets it; CI's machine is set up to have every resource) this panics with
/// `why`, elsewhere it prints `NOT RUN: why` to stderr (as the other crates' tests do) and the
/// caller returns.
pub fn skip_or_fail(why: &str) {
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI=true but {why}: this test must run in CI"
    );
    eprintln!("NOT RUN: {why}");
}

/// Runs the built `omnidrive` binary with `args` and waits for it.
pub fn omnidrive(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_omnidrive"))
        .args(args)
        .output()
        .expect("run omnidrive")
}

/// A process's output as text (lossy).
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The command failed with exit code 1 and said `why` on stderr.
pub fn assert_refused(out: &Output, why: &str) {
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains(why), "{}", text(&out.stderr));
}
