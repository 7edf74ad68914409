//! Walker2d-v5 (`gymnasium/envs/mujoco/walker2d_v5.py`, default arguments, `walker2d_v5.xml`).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, control_cost, extend_clipped};
use super::sim::{MujocoSim, Noise};

/// Planar biped: obs `qpos[1:] ++ clip(qvel, -10, 10)` (17), reward forward + healthy - ctrl.
#[derive(Debug, Clone)]
pub struct Walker2d {
    /// Weight of `dx/dt` (1.0).
    pub forward_reward_weight: f64,
    /// Weight of `sum(a^2)` (1e-3).
    pub ctrl_cost_weight: f64,
    /// Reward per step while healthy (1.0).
    pub healthy_reward: f64,
    /// Reset noise half-width (0.005).
    pub reset_noise_scale: f64,
}

impl Default for Walker2d {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            reset_noise_scale: 5e-3,
        }
    }
}

impl Walker2d {
    /// z in (0.8, 2.0) and angle in (-1, 1), strict.
    fn is_healthy(sim: &MujocoSim) -> bool {
        let q = sim.data().qpos();
        let (z, angle) = (q[1], q[2]);
        0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
    }
}

impl Task for Walker2d {
    fn id(&self) -> &'static str {
        "Walker2d-v5"
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        sim.init_qpos().len() - 1 + sim.init_qvel().len()
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Uniform(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        out.extend_from_slice(&sim.data().qpos()[1..]);
        extend_clipped(out, sim.data().qvel().iter().copied(), -10.0, 10.0);
    }
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        let x_velocity = (after[0] - before[0]) / sim.dt();
        let healthy = Self::is_healthy(sim);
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
