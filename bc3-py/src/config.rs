//! The run config of a Python `Agent`: a preset by name or a TOML file, with `--set`-style
//! overrides, resolved as `bc3-bench train` resolves it.

use std::path::Path;

use bc3_agents::{AgentConfig, RunConfig, TrainerConfig};
use bc3_bench::session::{apply_override, load_config};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The presets `Agent("name", ...)` accepts.
pub const PRESETS: [&str; 5] = ["sac", "bc3", "bc3-text-alpha", "td3", "ddpg"];

/// Resolves `spec` (a preset name or a TOML path) for `env_id` with `overrides`
/// (`"agent.members=7"`) and `seed` (default: the file's, 0 for a preset); returns the resolved
/// config as TOML with its agent's name and seed (what the run directory is named by).
#[pyfunction]
#[pyo3(signature = (spec, env_id, seed, overrides))]
pub fn resolve_config(
    spec: &str,
    env_id: &str,
    seed: Option<u64>,
    overrides: Vec<String>,
) -> PyResult<(String, String, u64)> {
    let err = |e: anyhow::Error| PyValueError::new_err(format!("{e:#}"));
    let mut run = if let Some(agent) = AgentConfig::preset(spec) {
        let run = RunConfig {
            env: env_id.to_owned(),
            agent,
            trainer: TrainerConfig {
                seed: seed.unwrap_or(0),
                ..TrainerConfig::default()
            },
        };
        let mut table = toml::Table::try_from(&run).map_err(|e| err(e.into()))?;
        for item in &overrides {
            apply_override(&mut table, item).map_err(|e| err(e.context(format!("invalid override {item}"))))?;
        }
        let run: RunConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| err(anyhow::Error::from(e).context("invalid overrides")))?;
        run
    } else if spec.ends_with(".toml") || Path::new(spec).is_file() {
        let mut run = load_config(Path::new(spec), &overrides).map_err(err)?;
        run.env = env_id.to_owned();
        if let Some(seed) = seed {
            run.trainer.seed = seed;
        }
        run
    } else {
        return Err(PyValueError::new_err(format!(
            "'{spec}' is neither a preset ({}) nor a TOML config file",
            PRESETS.join(", ")
        )));
    };
    run.env = env_id.to_owned();
    run.validate().map_err(PyValueError::new_err)?;
    let toml = toml::to_string_pretty(&run).map_err(|e| err(e.into()))?;
    Ok((toml, run.agent.name, run.trainer.seed))
}
