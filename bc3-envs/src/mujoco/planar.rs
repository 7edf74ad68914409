//! What Hopper-v5 and Walker2d-v5 share: Gymnasium's `hopper_v5.py` and `walker2d_v5.py` are
//! the same file but for the body and the health test, so their weights, reset, observation
//! and reward live here once, as [`PlanarWalker`]; a [`PlanarBody`] adds the rest.

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, control_cost, extend_clipped};
use super::sim::{MujocoSim, Noise};

/// What sets one planar walker apart: its registered id and its health test.
pub trait PlanarBody: std::fmt::Debug + Clone + Default + Send {
    /// Registered id, e.g. `Hopper-v5`.
    const ID: &'static str;
    /// Gymnasium's `is_healthy` for this body.
    fn is_healthy(sim: &MujocoSim) -> bool;
}

/// A planar walker, obs `qpos[1:] ++ clip(qvel, -10, 10)`, reward forward + healthy - ctrl,
/// terminated when the body `B` is not healthy.
#[derive(Debug, Clone, Default)]
pub struct PlanarWalker<B> {
    /// Reward weights and reset noise.
    pub weights: PlanarWeights,
    /// The id and health test.
    pub body: B,
}

impl<B: PlanarBody> Task for PlanarWalker<B> {
    fn id(&self) -> &'static str {
        B::ID
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        PlanarWeights::obs_dim(sim)
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        self.weights.reset_model(sim)
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        PlanarWeights::observe(sim, out);
    }
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        self.weights.outcome(sim, action, (before, after), B::is_healthy(sim))
    }
}

/// Reward weights and reset noise of a planar walker (Gymnasium's defaults).
#[derive(Debug, Clone)]
pub struct PlanarWeights {
    /// Weight of `dx/dt` (1.0).
    pub forward_reward_weight: f64,
    /// Weight of `sum(a^2)` (1e-3).
    pub ctrl_cost_weight: f64,
    /// Reward per step while healthy (1.0).
    pub healthy_reward: f64,
    /// Reset noise half-width (0.005).
    pub reset_noise_scale: f64,
}

impl Default for PlanarWeights {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            reset_noise_scale: 5e-3,
        }
    }
}

impl PlanarWeights {
    /// `len(qpos) - 1 + len(qvel)`: the x position is left out.
    fn obs_dim(sim: &MujocoSim) -> usize {
        sim.init_qpos().len() - 1 + sim.init_qvel().len()
    }

    /// Initial state plus uniform noise of half-width `reset_noise_scale` on qpos and qvel.
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Uniform(s))
    }

    /// `qpos[1:] ++ clip(qvel, -10, 10)`.
    fn observe(sim: &MujocoSim, out: &mut Vec<f64>) {
        out.extend_from_slice(&sim.data().qpos()[1..]);
        extend_clipped(out, sim.data().qvel().iter().copied(), -10.0, 10.0);
    }

    /// Reward `forward + healthy - ctrl`, terminated when not `healthy`, Gymnasium's info keys.
    fn outcome(
        &self,
        sim: &MujocoSim,
        action: Action<'_>,
        (before, after): ([f64; 2], [f64; 2]),
        healthy: bool,
    ) -> Outcome {
        let x_velocity = (after[0] - before[0]) / sim.dt();
        let forward = self.forward_reward_weight * x_velocity;
        let survive = if healthy { self.healthy_reward } else { 0.0 };
        let ctrl = control_cost(self.ctrl_cost_weight, action);
        let q = sim.data().qpos();
        Outcome {
            reward: forward + survive - ctrl,
            terminated: !healthy,
            info: vec![
                ("reward_forward", forward),
                ("reward_ctrl", -ctrl),
                ("reward_survive", survive),
                ("x_position", q[0]),
                ("z_distance_from_origin", q[1] - sim.init_qpos()[1]),
                ("x_velocity", x_velocity),
            ],
        }
    }
}
