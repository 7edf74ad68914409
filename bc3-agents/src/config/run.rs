//! A whole run as one serde value: env id, agent and trainer (what `configs/*.toml` hold).

use serde::{Deserialize, Serialize};

use super::{AgentConfig, TrainerConfig};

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

impl RunConfig {
    /// Checks every range before anything starts, naming the key and the allowed range; `Ok`
    /// carries warnings about settings that are legal but probably not meant (e.g. no update
    /// will ever run).
    pub fn validate(&self) -> Result<Vec<String>, String> {
        self.agent.validate()?;
        let t = &self.trainer;
        let mut warnings = Vec::new();
        if t.total_steps == 0 {
            return Err("trainer.total_steps = 0: must be >= 1".into());
        }
        if t.gradient_steps == 0 {
            return Err("trainer.gradient_steps = 0: must be >= 1 (updates per env step)".into());
        }
        if t.buffer_capacity < self.agent.batch_size {
            return Err(format!(
                "trainer.buffer_capacity = {} is smaller than agent.batch_size = {}: must be >= the batch size",
                t.buffer_capacity, self.agent.batch_size
            ));
        }
        if t.eval_every > 0 && t.eval_episodes == 0 {
            return Err(
                "trainer.eval_episodes = 0 with trainer.eval_every > 0: must be >= 1 (or set eval_every = 0)".into(),
            );
        }
        if t.bias_every > 0 || t.keep_states {
            for (key, value) in [
                ("pairs", t.bias.pairs),
                ("rollouts", t.bias.rollouts),
                ("lanes", t.bias.lanes),
            ] {
                if value == 0 {
                    return Err(format!("trainer.bias.{key} = 0: must be >= 1"));
                }
            }
        }
        if t.learning_starts >= t.total_steps {
            warnings.push(format!(
                "trainer.learning_starts = {} >= trainer.total_steps = {}: no gradient update will run",
                t.learning_starts, t.total_steps
            ));
        }
        Ok(warnings)
    }
}
