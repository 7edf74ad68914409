//! InvertedDoublePendulum-v5 (`gymnasium/envs/mujoco/inverted_double_pendulum_v5.py`).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, extend_clipped};
use super::sim::{MujocoSim, Noise};
use crate::numpy_scalar::square;

/// Cart with two poles: obs `qpos[:1] ++ sin(qpos[1:]) ++ cos(qpos[1:]) ++ clip(qvel) ++
/// clip(qfrc_constraint)[:1]` (9); terminated when the tip's height `y <= 1`.
#[derive(Debug, Clone)]
pub struct InvertedDoublePendulum {
    /// Alive bonus per step (10).
    pub healthy_reward: f64,
    /// Reset noise: qpos + U(+-scale), qvel + scale * N(0, 1) (0.1).
    pub reset_noise_scale: f64,
}

impl Default for InvertedDoublePendulum {
    fn default() -> Self {
        Self {
            healthy_reward: 10.0,
            reset_noise_scale: 0.1,
        }
    }
}

impl Task for InvertedDoublePendulum {
    fn id(&self) -> &'static str {
        "InvertedDoublePendulum-v5"
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        1 + 2 * (sim.init_qpos().len() - 1) + sim.init_qvel().len() + 1
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.reset_noise_scale;
        sim.reset_with_noise(Noise::Uniform(s), Noise::Normal(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        let d = sim.data();
        let q = d.qpos();
        out.push(q[0]);
        out.extend(q[1..].iter().map(|a| a.sin()));
        out.extend(q[1..].iter().map(|a| a.cos()));
        extend_clipped(out, d.qvel().iter().copied(), -10.0, 10.0);
        out.push(d.qfrc_constraint()[0].clamp(-10.0, 10.0));
    }
    fn outcome(&self, sim: &MujocoSim, _action: Action<'_>, _before: [f64; 2], _after: [f64; 2]) -> Outcome {
        let d = sim.data();
        let [x, _, y] = d.site_xpos()[0];
        let terminated = y <= 1.0;
        let (v1, v2) = (d.qvel()[1], d.qvel()[2]);
        // Gymnasium: `0.01 * x**2 + (y - 2) ** 2` and `1e-3 * v1**2 + 5e-3 * v2**2` on NumPy
        // scalars, whose `**` is the C library's pow.
        let dist_penalty = 0.01 * square(x) + square(y - 2.0);
        let vel_penalty = 1e-3 * square(v1) + 5e-3 * square(v2);
        let alive = if terminated { 0.0 } else { self.healthy_reward };
        Outcome {
            reward: alive - dist_penalty - vel_penalty,
            terminated,
            info: vec![
                ("reward_survive", alive),
                ("distance_penalty", -dist_penalty),
                ("velocity_penalty", -vel_penalty),
            ],
        }
    }
}
