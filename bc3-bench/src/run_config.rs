//! A run config file read with `--set KEY=VALUE` overrides, as every command and the Python
//! package read one.

use std::path::Path;

use anyhow::{Context, Result, bail};
use bc3_agents::RunConfig;

/// Reads a run config with `key=value` overrides, naming the file and the offending key on error.
/// A config may name a `base` config (a path relative to itself) and state only the keys it
/// changes ([`bc3_agents::read_config_table`]).
pub fn load_config(path: &Path, overrides: &[String]) -> Result<RunConfig> {
    let mut value = bc3_agents::read_config_table(path)?;
    for item in overrides {
        apply_override(&mut value, item).with_context(|| format!("invalid --set {item}"))?;
    }
    let run: RunConfig = value
        .try_into()
        .with_context(|| format!("invalid config {} (with --set overrides)", path.display()))?;
    run.validate()
        .map_err(|e| anyhow::anyhow!("invalid config {}: {e}", path.display()))?;
    Ok(run)
}

/// Sets `a.b.c = value` in `table`; the value is TOML (`3`, `0.2`, `"mean"`, `[64, 64]`), or a
/// bare string when it does not parse as TOML (`agent.target_rule=redq(2)`).
pub fn apply_override(table: &mut toml::Table, item: &str) -> Result<()> {
    let Some((key, raw)) = item.split_once('=') else {
        bail!("expected KEY=VALUE")
    };
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_owned()));
    let mut parts: Vec<&str> = key.trim().split('.').collect();
    let last = parts
        .pop()
        .filter(|k| !k.is_empty())
        .ok_or_else(|| anyhow::anyhow!("empty key"))?;
    let mut node = table;
    for part in parts {
        node = node
            .entry(part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow::anyhow!("'{part}' is not a table"))?;
    }
    node.insert(last.to_owned(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// A key of the run config (known or misspelt) and a value in any TOML shape or none.
    fn override_item() -> impl Strategy<Value = String> {
        let key = prop_oneof![
            "(agent|trainer)\\.(members|batch_size|gamma|tau|actor_lr|critic_lr|hidden|target_rule|actor_rule|bagging|temperature|total_steps|learning_starts|buffer_capacity|eval_every|eval_episodes|seed|bias\\.pairs|bias\\.lanes)",
            "agent\\.temperature\\.(alpha|initial|mode|target_entropy)",
            "[a-z_.]{0,20}",
            any::<String>(),
        ];
        let value = prop_oneof![
            "-?[0-9]{1,6}(\\.[0-9]{0,3})?",
            "\"?[a-z()0-9,.\\-]{0,12}\"?",
            "\\[[0-9, \\-]{0,10}\\]",
            "\\{ ?mode ?= ?\"[a-z]{0,8}\" ?\\}",
            any::<String>(),
        ];
        (key, value, any::<bool>()).prop_map(|(k, v, eq)| if eq { format!("{k}={v}") } else { format!("{k}{v}") })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn any_set_override_loads_or_errors_never_panics(items in proptest::collection::vec(override_item(), 1..4)) {
            let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/bc3-pendulum.toml");
            if let Err(e) = load_config(&config, &items) {
                // Every refusal names the file and what is wrong.
                let msg = format!("{e:#}");
                prop_assert!(msg.contains("bc3-pendulum.toml") || msg.contains("--set"), "{}", msg);
            }
        }
    }
}
