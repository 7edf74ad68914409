//! Shared build script: bakes MuJoCo's library directory into binaries, tests and doc-tests as an
//! rpath. `cargo::rustc-link-arg` does not reach dependents, so every crate that links libmujoco
//! (through bc3-envs) and has a binary or test names this file as its `build`.
//!
//! For the crates that ship a binary (bc3-bench, bc3-py) it also records the build's git commit
//! as `BC3_BUILD_COMMIT` (`+dirty` when tracked files differed from it), which every checkpoint
//! and `summary.json` carries. Only those crates watch `.git` and the tracked files, so a commit
//! or an edit rebuilds the leaf crate alone.
use std::process::Command;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=../scripts/rpath.rs");
    match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) => println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}"),
        Err(_) => println!(
            "cargo::warning=MUJOCO_DYNAMIC_LINK_DIR is unset: run scripts/bootstrap.sh (the project's .cargo/config.toml sets it)"
        ),
    }
    let package = std::env::var("CARGO_PKG_NAME").unwrap_or_default();
    if matches!(package.as_str(), "bc3-bench" | "bc3-py") {
        println!("cargo::rustc-env=BC3_BUILD_COMMIT={}", build_commit());
    }
}

/// `git rev-parse HEAD` (+`+dirty` when a tracked file differs from it, staged or not), or
/// `unknown` outside a checkout or without git. Asks cargo to rerun when HEAD, the index or the
/// refs move, and when any tracked file changes: an edit that is never staged makes the build
/// `+dirty` too, and undoing it makes it clean again.
fn build_commit() -> String {
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
    };
    println!("cargo::rerun-if-env-changed=BC3_BUILD_COMMIT");
    if let Ok(commit) = std::env::var("BC3_BUILD_COMMIT") {
        return commit;
    }
    let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) else {
        return "unknown".to_owned();
    };
    let git_dir = git_dir.trim();
    // Only files that exist: cargo reruns a build script on every build for a missing one.
    for watched in ["HEAD", "index", "logs/HEAD", "packed-refs"] {
        let path = format!("{git_dir}/{watched}");
        if std::path::Path::new(&path).exists() {
            println!("cargo::rerun-if-changed={path}");
        }
    }
    // Every tracked file of the checkout, not only the crate's: `ls-files` run from the crate's
    // directory (a build script's working directory) would list that subtree alone.
    if let Some(top) = git(&["rev-parse", "--show-toplevel"])
        && let Some(files) = git(&["-C", top.trim(), "ls-files", "-z"])
    {
        let top = std::path::Path::new(top.trim());
        for file in files.split('\0').filter(|f| !f.is_empty()) {
            let path = top.join(file);
            // A tracked file deleted in the work tree is in git status already; watching a
            // missing path would rerun this script on every build.
            if path.exists() {
                println!("cargo::rerun-if-changed={}", path.display());
            }
        }
    }
    let Some(commit) = git(&["rev-parse", "HEAD"]) else {
        return "unknown".to_owned();
    };
    let commit = commit.trim();
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.trim().is_empty());
    if dirty {
        format!("{commit}+dirty")
    } else {
        commit.to_owned()
    }
}
