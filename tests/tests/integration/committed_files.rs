//! What the committed result and documentation files may hold: no absolute path of the machine
//! that wrote them (a library is named by name and version, a scratch file by a marker such as `<scratch>`),
//! so that results compare across machines and say nothing about one checkout.

use std::path::{Path, PathBuf};

/// Text files under `dir`, recursively.
fn text_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            text_files(&path, out);
        } else if path
            .extension()
            .is_some_and(|e| ["md", "txt", "json", "csv", "toml", "jsonl"].iter().any(|x| e == *x))
        {
            out.push(path);
        }
    }
}

/// The absolute paths in `text`: a `/` that starts a token and is followed by one of the top
/// directories a machine's files live under.
fn absolute_paths(text: &str) -> Vec<String> {
    const ROOTS: [&str; 8] = ["root/", "home/", "work/", "tmp/", "usr/", "opt/", "var/", "mnt/"];
    let bytes = text.as_bytes();
    let mut found = Vec::new();
    for (i, _) in text.match_indices('/') {
        let starts_token = i == 0 || b" \t\n\"'`(=:,;[".contains(&bytes[i - 1]);
        if starts_token && ROOTS.iter().any(|r| text[i + 1..].starts_with(r)) {
            let end = text[i..]
                .find([' ', '"', '\n', ')', ',', ';', '`'])
                .map_or(text.len(), |e| i + e);
            found.push(text[i..end].to_owned());
        }
    }
    found
}

#[test]
fn the_path_finder_finds_paths_and_leaves_names_alone() {
    assert_eq!(
        absolute_paths(r#"MKL (2026.2, /work/main/.deps/mkl/lib/libmkl_rt.so.3)"#),
        vec!["/work/main/.deps/mkl/lib/libmkl_rt.so.3"]
    );
    assert_eq!(absolute_paths("results: /tmp/umb-1.json\n"), vec!["/tmp/umb-1.json"]);
    assert!(absolute_paths("gemm AVX2/FMA kernels, docs/bench/x.md, <scratch>/bc3-base, 1/2").is_empty());
}

#[test]
fn committed_results_and_docs_hold_no_absolute_paths() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = Vec::new();
    for dir in ["results", "docs"] {
        text_files(&root.join(dir), &mut files);
    }
    assert!(
        files.len() > 50,
        "only {} files found under results/ and docs/",
        files.len()
    );
    let offenders: Vec<String> = files
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).unwrap_or_default();
            absolute_paths(&text)
                .into_iter()
                .map(move |p| format!("{}: {p}", f.display()))
        })
        .collect();
    assert!(
        offenders.is_empty(),
        "absolute paths in committed files (name libraries by name and version, scratch files by a marker such as <scratch>):\n{}",
        offenders.join("\n")
    );
}
