//! How the estimation-bias experiment samples and rolls out (paper: 1000 pairs x 10 rollouts).

use serde::{Deserialize, Serialize};

/// How many pairs and rollouts, and how to spread them (paper: 1000 pairs, 10 rollouts each).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BiasConfig {
    /// State-action pairs sampled from the replay buffer (M).
    pub pairs: usize,
    /// Rollouts of the current policy from each pair (R).
    pub rollouts: usize,
    /// Env copies per worker stepped in lockstep (the actor's batch size). 32 measured fastest
    /// on Hopper: more lanes evict each other's MuJoCo data from the cache (256: 1.2x slower).
    pub lanes: usize,
    /// Worker threads (0: rayon's default, one per core).
    pub threads: usize,
    /// Stop a rollout after this many steps even without termination (0: only the env's limit).
    pub max_steps: usize,
}

impl Default for BiasConfig {
    fn default() -> Self {
        Self {
            pairs: 1000,
            rollouts: 10,
            lanes: 32,
            threads: 0,
            max_steps: 0,
        }
    }
}
