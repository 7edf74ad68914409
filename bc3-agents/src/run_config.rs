//! A whole run as one serde value: env id, agent and trainer (what `configs/*.toml` hold).

use serde::{Deserialize, Serialize};

use crate::config::AgentConfig;
use crate::trainer::TrainerConfig;

/// Everything that defines a run; unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Registered env id, e.g. `Hopper-v5`.
    pub env: String,
    /// The agent.
    pub agent: AgentConfig,
    /// The loop's schedule and seed.
    pub trainer: TrainerConfig,
}
