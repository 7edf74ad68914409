//! The build's commit, as every checkpoint and `summary.json` records it (`scripts/rpath.rs`):
//! `+dirty` whenever a tracked file differs from the commit, staged or not, and clean again once
//! it does not. A scratch repository laid out as this one (`scripts/rpath.rs`, a crate beside it
//! naming `../scripts/rpath.rs` as its build script, so that the script's own rerun rule finds
//! its file, as here) with a one-file crate named `bc3-py` (one of the two crates it records a
//! commit for) is built with cargo, edited without staging, and built again. With the script of
//! 2026-12-23, which watched only HEAD, the index and the refs, the edited build said clean.

use std::path::Path;
use std::process::Command;

use crate::common::{ok, root, scratch};

/// Runs `git` in `dir` with a fixed identity.
fn git(dir: &Path, args: &[&str]) -> String {
    ok(&Command::new("git")
        .args(["-c", "user.name=bc3 test", "-c", "user.email=test@example.invalid"])
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap())
}

/// Builds the scratch crate and returns what its binary prints: the commit it was built from.
fn built_commit(dir: &Path) -> String {
    let out = Command::new(env!("CARGO"))
        .args(["build", "--offline", "--quiet"])
        .current_dir(dir.join("crate"))
        .env("CARGO_TARGET_DIR", dir.join("target"))
        .env_remove("BC3_BUILD_COMMIT")
        .env_remove("RUSTFLAGS")
        .output()
        .unwrap();
    ok(&out);
    ok(&Command::new(dir.join("target/debug/bc3-py")).output().unwrap())
        .trim()
        .to_owned()
}

#[test]
fn an_unstaged_edit_of_a_tracked_file_makes_the_build_dirty() {
    let dir = scratch("build-commit");
    std::fs::create_dir_all(dir.join("crate/src")).unwrap();
    std::fs::create_dir_all(dir.join("scripts")).unwrap();
    std::fs::copy(root().join("scripts/rpath.rs"), dir.join("scripts/rpath.rs")).unwrap();
    std::fs::write(
        dir.join("crate/Cargo.toml"),
        "[package]\nname = \"bc3-py\"\nversion = \"0.1.0\"\nedition = \"2024\"\nbuild = \"../scripts/rpath.rs\"\n\n[workspace]\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("crate/src/main.rs"),
        "fn main() {\n    println!(\"{}\", env!(\"BC3_BUILD_COMMIT\"));\n}\n",
    )
    .unwrap();
    std::fs::write(dir.join("notes.md"), "as committed\n").unwrap();
    std::fs::write(dir.join(".gitignore"), "target/\nCargo.lock\n").unwrap();
    git(&dir, &["init", "-q"]);
    git(&dir, &["add", "."]);
    git(&dir, &["commit", "-q", "-m", "first"]);
    let head = git(&dir, &["rev-parse", "HEAD"]).trim().to_owned();

    assert_eq!(built_commit(&dir), head, "a clean tree");
    // The edited file is outside the crate's directory (the build script's working directory),
    // as most of a checkout is: the script must watch the whole checkout's tracked files. Each
    // edit comes a second after the build before it, as a person's would (cargo judges a file
    // by its modification time).
    let edit = |text: &str| {
        std::thread::sleep(std::time::Duration::from_millis(1100));
        std::fs::write(dir.join("notes.md"), text).unwrap();
    };
    // Edited, never staged: the index and HEAD are as they were.
    edit("edited, not staged\n");
    assert_eq!(built_commit(&dir), format!("{head}+dirty"), "an unstaged edit");
    edit("as committed\n");
    assert_eq!(built_commit(&dir), head, "the edit undone");
    // An untracked file is not part of the commit's tree and leaves the build clean.
    std::fs::write(dir.join("scratch.txt"), "untracked\n").unwrap();
    assert_eq!(built_commit(&dir), head, "an untracked file");
    std::fs::remove_dir_all(&dir).ok();
}
