//! Helpers the CLI tests share: the built binary, the checkout, scratch directories, output
//! checks and the bootstrap's Python venv.
// Each test binary uses a subset of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `bc3-bench` binary this test build made, without backtraces in its errors.
pub fn bc3_bench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bc3-bench"));
    c.env("RUST_BACKTRACE", "0");
    c
}

/// The checkout's root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh, empty directory for one test of this process.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bc3-test-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Stdout and stderr of a command that must have succeeded.
pub fn ok(out: &Output) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "failed: {text}");
    text
}

/// Stderr of a command that must have failed.
pub fn failed(out: &Output) -> String {
    assert!(!out.status.success(), "should have failed");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The bootstrap venv's `bin` directory if its Python imports `modules` (e.g. `"numpy, rerun"`);
/// `None` means skip, which `BC3_REQUIRE_RERUN` (set by scripts/test.sh) turns into a failure.
pub fn bootstrap_venv(modules: &str) -> Option<PathBuf> {
    let bin = root().join(".deps/rerun-venv/bin");
    let imports = Command::new(bin.join("python"))
        .args(["-c", &format!("import {modules}")])
        .status()
        .is_ok_and(|s| s.success());
    if !imports {
        let msg = format!(".deps/rerun-venv cannot import {modules}: run scripts/bootstrap.sh --rerun");
        assert!(std::env::var_os("BC3_REQUIRE_RERUN").is_none(), "{msg}");
        eprintln!("skipping: {msg}");
    }
    imports.then_some(bin)
}
