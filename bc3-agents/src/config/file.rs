//! Reading a run config file: a config may name a `base` config and state only the keys it
//! changes (the controlled and ablation configs are a few lines over the paper presets).

use std::fs;
use std::path::{Path, PathBuf};

use super::RunConfig;

/// Why a config file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file system refused.
    #[error("reading config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a valid config (bad TOML, a bad `base`, unknown keys).
    #[error("invalid config {path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and the fix where there is one.
        reason: String,
    },
}

/// The sections of a run config that a config laid over its base merges key by key.
const MERGED_SECTIONS: [&str; 3] = ["agent", "trainer", "trainer.bias"];

/// The TOML table of the config at `path`, laid over its `base` config's (a path relative to
/// the file; a base may have a base), without the `base` key: the sections `[agent]`,
/// `[trainer]` and `[trainer.bias]` merge key by key, any other value replaces the base's
/// whole (`temperature = { mode = "fixed", alpha = 0.02 }` is one value).
pub fn read_config_table(path: &Path) -> Result<toml::Table, ConfigFileError> {
    read_with_bases(path, &mut Vec::new())
}

impl RunConfig {
    /// The run config at `path`, its bases resolved (not yet validated: see
    /// [`RunConfig::validate`]).
    pub fn from_file(path: &Path) -> Result<Self, ConfigFileError> {
        read_config_table(path)?
            .try_into()
            .map_err(|e: toml::de::Error| ConfigFileError::Invalid {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })
    }
}

/// [`read_config_table`], with `chain` the files being read (a cycle is refused naming it).
fn read_with_bases(path: &Path, chain: &mut Vec<PathBuf>) -> Result<toml::Table, ConfigFileError> {
    let invalid = |reason: String| ConfigFileError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let text = fs::read_to_string(path).map_err(|source| ConfigFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
    let Some(base) = table.remove("base") else {
        return Ok(table);
    };
    let toml::Value::String(base) = base else {
        return Err(invalid(
            "`base` must be the path of another config, relative to this file (a string), e.g. base = \"../paper/sac-hopper.toml\"".into(),
        ));
    };
    let canonical = fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    if chain.contains(&canonical) {
        let cycle: Vec<String> = chain.iter().map(|p| p.display().to_string()).collect();
        return Err(invalid(format!(
            "it is its own base ({} -> back to it): remove one `base` of the cycle",
            cycle.join(" -> ")
        )));
    }
    chain.push(canonical);
    let base_path = path.parent().unwrap_or(Path::new(".")).join(&base);
    let mut merged = read_with_bases(&base_path, chain).map_err(|e| invalid(format!("its base {base:?}: {e}")))?;
    chain.pop();
    merge_over(&mut merged, table, "");
    Ok(merged)
}

/// Lays `top` (at key path `at`) over `base`: the [`MERGED_SECTIONS`] merge key by key, any
/// other value replaces the base's.
fn merge_over(base: &mut toml::Table, top: toml::Table, at: &str) {
    for (key, value) in top {
        let path = if at.is_empty() {
            key.clone()
        } else {
            format!("{at}.{key}")
        };
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) if MERGED_SECTIONS.contains(&path.as_str()) => {
                merge_over(b, t, &path)
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        fs::write(&path, text).expect("write");
        path
    }

    const BASE: &str = "env = \"Hopper-v5\"\n[agent]\nname = \"sac\"\nmembers = 2\ntemperature = { mode = \"learned\", initial = 1.0 }\n[trainer]\nseed = 3\ntotal_steps = 100\n[trainer.bias]\npairs = 10\nrollouts = 2\n";

    #[test]
    fn a_config_over_a_base_changes_only_its_keys_and_replaces_values_whole() {
        let dir = tempfile::tempdir().expect("tempdir");
        write(dir.path(), "base.toml", BASE);
        fs::create_dir(dir.path().join("sub")).expect("mkdir");
        let top = write(
            &dir.path().join("sub"),
            "top.toml",
            "base = \"../base.toml\"\n[agent]\nmembers = 5\ntemperature = { mode = \"fixed\", alpha = 0.02 }\n[trainer.bias]\npairs = 4\n",
        );
        let t = read_config_table(&top).expect("reads");
        assert!(!t.contains_key("base"));
        let agent = t["agent"].as_table().expect("agent");
        assert_eq!(agent["name"].as_str(), Some("sac"), "inherited");
        assert_eq!(agent["members"].as_integer(), Some(5), "overridden");
        let temperature = agent["temperature"].as_table().expect("table");
        assert_eq!(temperature.len(), 2, "replaced whole, not merged: {temperature:?}");
        assert_eq!(temperature["mode"].as_str(), Some("fixed"));
        let bias = t["trainer"]["bias"].as_table().expect("bias");
        assert_eq!(
            (bias["pairs"].as_integer(), bias["rollouts"].as_integer()),
            (Some(4), Some(2))
        );
        assert_eq!(t["trainer"]["seed"].as_integer(), Some(3));
    }

    #[test]
    fn a_base_cycle_a_missing_base_and_a_bad_base_are_refused_naming_the_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let a = write(dir.path(), "a.toml", "base = \"b.toml\"\nenv = \"Hopper-v5\"\n");
        write(dir.path(), "b.toml", "base = \"a.toml\"\n");
        let err = read_config_table(&a).expect_err("a cycle").to_string();
        assert!(
            err.contains("a.toml") && err.contains("b.toml") && err.contains("cycle"),
            "{err}"
        );
        let c = write(dir.path(), "c.toml", "base = \"nowhere.toml\"\n");
        let err = read_config_table(&c).expect_err("missing").to_string();
        assert!(err.contains("c.toml") && err.contains("nowhere.toml"), "{err}");
        let d = write(dir.path(), "d.toml", "base = 3\n");
        let err = read_config_table(&d).expect_err("not a string").to_string();
        assert!(err.contains("d.toml") && err.contains("must be the path"), "{err}");
    }
}
