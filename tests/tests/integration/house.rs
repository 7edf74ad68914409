//! The house's rooms: no crate has an import circle between its top-level modules (a module
//! that reaches `crate::b` while `b` reaches back), and bc3-agents' modules use only those its
//! `lib.rs` lists before them, so that the crate reads top to bottom.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Each top-level module of the crate at `src` (a file `x.rs` or a folder `x/`) with the
/// top-level modules its source names as `crate::y`.
fn module_uses(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files: Vec<(String, std::path::PathBuf)> = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("readable source folder") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).expect("inside src");
                let top = rel
                    .components()
                    .next()
                    .expect("a component")
                    .as_os_str()
                    .to_string_lossy();
                files.push((top.trim_end_matches(".rs").to_owned(), path.clone()));
            }
        }
    }
    let mut uses: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (module, path) in files {
        // Code only: a doc link to another module is no use of it.
        let text: String = std::fs::read_to_string(&path)
            .expect("readable source")
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let entry = uses.entry(module.clone()).or_default();
        for (i, _) in text.match_indices("crate::") {
            let name: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() && name != module && name.chars().next().is_some_and(|c| c.is_ascii_lowercase()) {
                entry.insert(name);
            }
        }
    }
    uses.remove("lib");
    uses.remove("main");
    let modules: BTreeSet<String> = uses.keys().cloned().collect();
    for used in uses.values_mut() {
        used.retain(|m| modules.contains(m));
    }
    uses
}

/// A circle of modules through `crate::` references, if there is one.
fn circle(uses: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        uses: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == m) {
            let mut c = path[at..].to_vec();
            c.push(m.to_owned());
            return Some(c);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_owned());
        for next in uses.get(m).into_iter().flatten() {
            if let Some(c) = visit(next, uses, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_owned());
        None
    }
    let mut done = BTreeSet::new();
    uses.keys().find_map(|m| visit(m, uses, &mut Vec::new(), &mut done))
}

#[test]
fn no_crate_has_an_import_circle_between_its_modules() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for krate in ["bc3-core", "bc3-envs", "bc3-agents", "bc3-bench", "bc3-py"] {
        let uses = module_uses(&root.join(krate).join("src"));
        assert!(uses.len() >= 3, "{krate}: only {} modules found", uses.len());
        if let Some(c) = circle(&uses) {
            panic!("{krate} has an import circle: {}", c.join(" -> "));
        }
    }
    // The check finds a circle where there is one.
    let made_up: BTreeMap<String, BTreeSet<String>> = [("a", "b"), ("b", "c"), ("c", "a")]
        .into_iter()
        .map(|(m, u)| (m.to_owned(), [u.to_owned()].into_iter().collect()))
        .collect();
    assert_eq!(circle(&made_up).map(|c| c.len()), Some(4));
}

#[test]
fn bc3_agents_modules_use_only_those_listed_before_them() {
    // lib.rs's reading order.
    const ORDER: [&str; 16] = [
        "config",
        "provenance",
        "checkpoint",
        "agent",
        "noise",
        "critics",
        "actor_critic",
        "stochastic",
        "deterministic",
        "builder",
        "bias",
        "events",
        "rollout",
        "theory",
        "step_hook",
        "trainer",
    ];
    let uses = module_uses(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../bc3-agents/src"));
    let rank = |m: &str| {
        ORDER
            .iter()
            .position(|o| *o == m)
            .unwrap_or_else(|| panic!("module {m} is not in ORDER"))
    };
    for (module, used) in &uses {
        for u in used {
            assert!(
                rank(u) < rank(module),
                "bc3-agents: {module} uses {u}, which lib.rs lists after it"
            );
        }
    }
}
