//! Walker2d-v5 (`gymnasium/envs/mujoco/walker2d_v5.py`, default arguments, `walker2d_v5.xml`).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task};
use super::planar::PlanarWeights;
use super::sim::MujocoSim;

/// Planar biped: obs `qpos[1:] ++ clip(qvel, -10, 10)` (17), reward forward + healthy - ctrl.
#[derive(Debug, Clone, Default)]
pub struct Walker2d {
    /// Reward weights and reset noise.
    pub weights: PlanarWeights,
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
        PlanarWeights::obs_dim(sim)
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        self.weights.reset_model(sim)
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        PlanarWeights::observe(sim, out);
    }
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        self.weights
            .outcome(sim, action, (before, after), Self::is_healthy(sim))
    }
}
