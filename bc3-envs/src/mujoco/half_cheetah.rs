//! HalfCheetah-v5 (`gymnasium/envs/mujoco/half_cheetah_v5.py`, default arguments).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, control_cost};
use super::sim::{MujocoSim, Noise};

/// Planar cheetah: obs `qpos[1:] ++ qvel` (17), reward forward - ctrl, never terminates.
#[derive(Debug, Clone)]
pub struct HalfCheetah {
    /// Weight of `dx/dt` (1.0).
    pub forward_reward_weight: f64,
    /// Weight of `sum(a^2)` (0.1).
    pub ctrl_cost_weight: f64,
    /// Reset noise: qpos + U(+-scale), qvel + scale * N(0, 1) (0.1).
    pub reset_noise_scale: f64,
}

impl Default for HalfCheetah {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
        }
    }
}

impl Task for HalfCheetah {
    fn id(&self) -> &'static str {
        "HalfCheetah-v5"
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        sim.init_qpos().len() - 1 + sim.init_qvel().len()
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Normal(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        out.extend_from_slice(&sim.data().qpos()[1..]);
        out.extend_from_slice(sim.data().qvel());
    }
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        let x_velocity = (after[0] - before[0]) / sim.dt();
        let forward = self.forward_reward_weight * x_velocity;
        let ctrl = control_cost(self.ctrl_cost_weight, action);
        Outcome {
            reward: forward - ctrl,
            terminated: false,
            info: vec![
                ("reward_forward", forward),
                ("reward_ctrl", -ctrl),
                ("x_position", sim.data().qpos()[0]),
                ("x_velocity", x_velocity),
            ],
        }
    }
}
