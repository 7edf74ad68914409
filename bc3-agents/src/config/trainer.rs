//! The loop's schedule: steps, evaluation, checkpoints, bias measurements, seed.

use bc3_core::ReplayBuffer;
use serde::{Deserialize, Serialize};

use super::BiasConfig;

/// The loop's schedule (paper protocol: evaluate every 1000 steps over 10 episodes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainerConfig {
    /// Env steps to train for.
    pub total_steps: u64,
    /// Uniform random actions (and no updates) before this many steps.
    pub learning_starts: u64,
    /// Gradient updates per env step (update-to-data ratio).
    pub gradient_steps: usize,
    /// Evaluate every this many env steps (0: never).
    pub eval_every: u64,
    /// Deterministic episodes per evaluation.
    pub eval_episodes: usize,
    /// Replay capacity in transitions.
    pub buffer_capacity: usize,
    /// Seed of every stream of the run.
    pub seed: u64,
    /// Write a checkpoint every this many env steps and at the end (0: only at the end), when
    /// a checkpoint path is given.
    #[serde(default)]
    pub checkpoint_every: u64,
    /// Record one deterministic episode as body poses every this many env steps (0: never),
    /// for 3-D viewers (the Rerun sink).
    #[serde(default)]
    pub video_every: u64,
    /// Measure the critic's estimation bias every this many env steps (0: never; paper:
    /// 100000). Implies `keep_states`.
    #[serde(default)]
    pub bias_every: u64,
    /// Keep every transition's simulator state in the replay buffer, so that `bc3-bench bias`
    /// can measure a checkpoint later (costs ~0.2-1.6 KB per transition, task-dependent).
    #[serde(default)]
    pub keep_states: bool,
    /// Pairs, rollouts and threads of each bias measurement.
    #[serde(default)]
    pub bias: BiasConfig,
}

impl Default for TrainerConfig {
    fn default() -> Self {
        Self {
            total_steps: 1_000_000,
            learning_starts: 10_000,
            gradient_steps: 1,
            eval_every: 1000,
            eval_episodes: 10,
            buffer_capacity: ReplayBuffer::DEFAULT_CAPACITY,
            seed: 0,
            checkpoint_every: 100_000,
            video_every: 0,
            bias_every: 0,
            keep_states: false,
            bias: BiasConfig::default(),
        }
    }
}
