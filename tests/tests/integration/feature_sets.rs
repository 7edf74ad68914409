//! The four builds of the test command agree on the features of every crate they share, so
//! neither the test build, the Python package (maturin builds bc3-py alone) nor the GPU variant
//! recompiles what the CPU build already compiled.
//!
//! Cargo gives a crate built with other features another hash, and everything above it with
//! it: one `default` feature of regex-syntax that only proptest (a dev-dependency) asks for
//! rebuilt arrow, rerun's SDK and burn-core for the test build. bc3-bench's Cargo.toml lists
//! the shared crates with the union of their features (its "feature unification" block); this
//! test reads the three feature resolutions from `cargo tree` and fails, naming the crate and
//! the features to add there, when a dependency change makes them drift apart again.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// Crates whose features the GPU variant changes by design (they gain the wgpu backend), so
/// it rebuilds them anyway; every other shared crate must match.
const GPU_CHANGES_BY_DESIGN: [&str; 5] = ["burn", "burn-backend", "burn-core", "burn-dispatch", "burn-tensor"];

/// `name version` -> the feature lists it is built with (one per instance: host and target
/// builds of a crate may differ), from `cargo tree` over the workspace (or the one package
/// `args` selects with `-p`); workspace members (path packages) are left out.
fn feature_sets(args: &[&str]) -> BTreeMap<String, BTreeSet<String>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
    let out = Command::new(&cargo)
        .current_dir(&root)
        .args(["tree", "--locked", "--prefix", "none", "-f", "{p} [{f}]"])
        // One package (`-p NAME`, as maturin builds bc3-py) or, by default, the workspace.
        .args(if args.contains(&"-p") {
            &[][..]
        } else {
            &["--workspace"][..]
        })
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("running `{cargo} tree`: {e}"));
    assert!(
        out.status.success(),
        "`cargo tree {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    parse_tree(&String::from_utf8_lossy(&out.stdout))
}

/// Parses `cargo tree -f '{p} [{f}]' --prefix none` lines (`regex v1.13.2 [default,std]`,
/// with ` (*)` or ` (proc-macro)` after repeated or host-only entries).
fn parse_tree(text: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut sets: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in text.lines() {
        let Some((package, rest)) = line.split_once(" [") else {
            continue;
        };
        let Some((features, _)) = rest.split_once(']') else {
            continue;
        };
        let package = package.trim_end_matches(" (*)").trim_end_matches(" (proc-macro)");
        if package.contains(" (/") || package.contains(" (file:") {
            continue; // a workspace member: rebuilt per clone anyway
        }
        let mut parts = package.split_whitespace();
        let (Some(name), Some(version)) = (parts.next(), parts.next()) else {
            continue;
        };
        sets.entry(format!("{name} {version}"))
            .or_default()
            .insert(features.to_string());
    }
    sets
}

/// Every crate of `base` that `other` builds with other features, except `allowed`, as a
/// message naming the fix. A feature list of `base` replaced by another in `other` rebuilds the
/// crate and everything above it. Only adding an instance (a second, host-side build for
/// `other`'s own proc-macros) compiles something new but rebuilds nothing, and only dropping one
/// (`other` lacks the crates that needed it, e.g. the GPU variant's missing NdArray) rebuilds
/// nothing at all: neither counts.
fn drift(
    base_name: &str,
    base: &BTreeMap<String, BTreeSet<String>>,
    other_name: &str,
    other: &BTreeMap<String, BTreeSet<String>>,
    allowed: &[&str],
) -> Vec<String> {
    let mut problems = Vec::new();
    for (package, features) in other {
        let name = package.split(' ').next().unwrap_or(package);
        if allowed.contains(&name) {
            continue;
        }
        if let Some(base_features) = base.get(package)
            && !base_features.is_subset(features)
            && !features.is_subset(base_features)
        {
            problems.push(format!(
                "{package}: {base_name} builds it with {base_features:?}, {other_name} with {features:?}; \
                 add it to bc3-bench/Cargo.toml's feature unification block with the union"
            ));
        }
    }
    problems
}

#[test]
fn the_parser_reads_cargo_tree_lines() {
    let sets = parse_tree(
        "regex v1.13.2 [default,std]\nregex v1.13.2 [default,std] (*)\nsyn v2.0.1 [full] (proc-macro)\n\
         bc3-core v0.1.0 (/work/bc3-core) [wgpu]\nno features here\ngetrandom v0.4.4 []\ngetrandom v0.4.4 [std]\n",
    );
    assert_eq!(sets.len(), 3, "{sets:?}");
    assert_eq!(sets["regex v1.13.2"], BTreeSet::from(["default,std".to_string()]));
    assert_eq!(sets["syn v2.0.1"], BTreeSet::from(["full".to_string()]));
    // regex replaced: a rebuild. syn gains a second instance, getrandom loses one: neither.
    let other =
        parse_tree("regex v1.13.2 [std]\nsyn v2.0.1 [full]\nsyn v2.0.1 [default,full]\ngetrandom v0.4.4 [std]\n");
    let problems = drift("A", &sets, "B", &other, &[]);
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert!(
        problems[0].starts_with("regex v1.13.2: A builds it with"),
        "{problems:?}"
    );
    assert!(drift("A", &sets, "B", &other, &["regex"]).is_empty());
}

#[test]
fn cpu_test_and_gpu_builds_share_their_common_crates() {
    // scripts/test.sh's CPU stage leaves bc3-py out (maturin builds it in the Python stage).
    let cpu = feature_sets(&["--exclude", "bc3-py", "-e", "normal,build"]);
    let test = feature_sets(&["--exclude", "bc3-py", "-e", "normal,build,dev"]);
    // The GPU stage's own command line (scripts/test.sh): without the NdArray backend.
    let gpu = feature_sets(&[
        "-e",
        "normal,build,dev",
        "--no-default-features",
        "--features",
        "bc3-core/wgpu",
    ]);
    assert!(
        cpu.len() > 300 && cpu.contains_key("burn-flex v0.22.1") && cpu.contains_key("burn-ndarray v0.22.1"),
        "cargo tree gave {} crates",
        cpu.len()
    );
    assert!(
        gpu.contains_key("burn-wgpu v0.22.1") && !gpu.contains_key("burn-ndarray v0.22.1"),
        "the GPU variant should build wgpu and not NdArray"
    );
    // `pip install ./bc3-py`: maturin builds the one package, with its default features.
    let python = feature_sets(&["-p", "bc3-py", "-e", "normal,build"]);
    assert!(python.contains_key("pyo3 v0.30.1") && python.contains_key("burn-flex v0.22.1"));
    let mut problems = drift("the CPU build", &cpu, "the test build", &test, &[]);
    problems.extend(drift("the CPU build", &cpu, "the Python package build", &python, &[]));
    problems.extend(drift(
        "the test build",
        &test,
        "the GPU variant",
        &gpu,
        &GPU_CHANGES_BY_DESIGN,
    ));
    assert!(
        problems.is_empty(),
        "features drift between builds:\n{}",
        problems.join("\n")
    );
}
