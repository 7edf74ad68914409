//! InvertedPendulum-v5 (`gymnasium/envs/mujoco/inverted_pendulum_v5.py`, default arguments).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task};
use super::sim::{MujocoSim, Noise};

/// Cart-pole: obs `qpos ++ qvel` (4), reward 1 while `|angle| <= 0.2`.
#[derive(Debug, Clone)]
pub struct InvertedPendulum {
    /// Reset noise half-width (0.01).
    pub reset_noise_scale: f64,
}

impl Default for InvertedPendulum {
    fn default() -> Self {
        Self {
            reset_noise_scale: 1e-2,
        }
    }
}

impl Task for InvertedPendulum {
    fn id(&self) -> &'static str {
        "InvertedPendulum-v5"
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        sim.init_qpos().len() + sim.init_qvel().len()
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Uniform(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        out.extend(sim.state_vector());
    }
    fn outcome(&self, sim: &MujocoSim, _action: Action<'_>, _before: [f64; 2], _after: [f64; 2]) -> Outcome {
        let terminated = !sim.state_vector().all(f64::is_finite) || sim.data().qpos()[1].abs() > 0.2;
        let reward = if terminated { 0.0 } else { 1.0 };
        Outcome {
            reward,
            terminated,
            info: vec![("reward_survive", reward)],
        }
    }
}
