//! Ant-v5 (`gymnasium/envs/mujoco/ant_v5.py`, default arguments, main body 1).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, control_cost, extend_clipped, numpy_pairwise_sum};
use super::sim::{MujocoSim, Noise};

/// Quadruped: obs `qpos[2:] ++ qvel ++ clip(cfrc_ext[1:], -1, 1)` (105).
#[derive(Debug, Clone)]
pub struct Ant {
    /// Weight of the main body's `dx/dt` (1.0).
    pub forward_reward_weight: f64,
    /// Weight of `sum(a^2)` (0.5).
    pub ctrl_cost_weight: f64,
    /// Weight of `sum(clip(cfrc_ext)^2)` (5e-4).
    pub contact_cost_weight: f64,
    /// Reward per step while healthy (1.0).
    pub healthy_reward: f64,
    /// Reset noise: qpos + U(+-scale), qvel + scale * N(0, 1) (0.1).
    pub reset_noise_scale: f64,
}

impl Default for Ant {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.5,
            contact_cost_weight: 5e-4,
            healthy_reward: 1.0,
            reset_noise_scale: 0.1,
        }
    }
}

const MAIN_BODY: usize = 1;

impl Ant {
    /// Finite state and 0.2 <= z <= 1.0 (inclusive).
    fn is_healthy(sim: &MujocoSim) -> bool {
        let z = sim.data().qpos()[2];
        sim.state_vector().all(f64::is_finite) && (0.2..=1.0).contains(&z)
    }

    fn clipped_contact_forces(sim: &MujocoSim) -> impl Iterator<Item = f64> + '_ {
        sim.data().cfrc_ext().iter().flatten().map(|f| f.clamp(-1.0, 1.0))
    }
}

impl Task for Ant {
    fn id(&self) -> &'static str {
        "Ant-v5"
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        sim.init_qpos().len() - 2 + sim.init_qvel().len() + 6 * (sim.model().nbody() as usize - 1)
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Normal(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        out.extend_from_slice(&sim.data().qpos()[2..]);
        out.extend_from_slice(sim.data().qvel());
        extend_clipped(out, sim.data().cfrc_ext()[1..].iter().flatten().copied(), -1.0, 1.0);
    }
    fn progress(&self, sim: &MujocoSim) -> [f64; 2] {
        let p = sim.data().xpos()[MAIN_BODY];
        [p[0], p[1]]
    }
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        let dt = sim.dt();
        let (x_velocity, y_velocity) = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt);
        let healthy = Self::is_healthy(sim);
        let forward = x_velocity * self.forward_reward_weight;
        let survive = if healthy { self.healthy_reward } else { 0.0 };
        let ctrl = control_cost(self.ctrl_cost_weight, action);
        let squares: Vec<f64> = Self::clipped_contact_forces(sim).map(|f| f * f).collect();
        let contact = self.contact_cost_weight * numpy_pairwise_sum(&squares);
        let q = sim.data().qpos();
        Outcome {
            reward: forward + survive - (ctrl + contact),
            terminated: !healthy,
            info: vec![
                ("reward_forward", forward),
                ("reward_ctrl", -ctrl),
                ("reward_contact", -contact),
                ("reward_survive", survive),
                ("x_position", q[0]),
                ("y_position", q[1]),
                ("distance_from_origin", q[0].hypot(q[1])),
                ("x_velocity", x_velocity),
                ("y_velocity", y_velocity),
            ],
        }
    }
}
