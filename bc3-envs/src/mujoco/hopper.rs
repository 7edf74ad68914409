//! Hopper-v5 (`gymnasium/envs/mujoco/hopper_v5.py`, default arguments).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task};
use super::planar::PlanarWeights;
use super::sim::MujocoSim;

/// One-legged hopper: obs `qpos[1:] ++ clip(qvel, -10, 10)` (11), reward forward + healthy - ctrl.
#[derive(Debug, Clone, Default)]
pub struct Hopper {
    /// Reward weights and reset noise.
    pub weights: PlanarWeights,
}

impl Hopper {
    /// `state_vector()[2:]` in (-100, 100), z in (0.7, inf), angle in (-0.2, 0.2), all strict.
    fn is_healthy(sim: &MujocoSim) -> bool {
        let q = sim.data().qpos();
        let (z, angle) = (q[1], q[2]);
        sim.state_vector().skip(2).all(|s| -100.0 < s && s < 100.0)
            && 0.7 < z
            && z < f64::INFINITY
            && -0.2 < angle
            && angle < 0.2
    }
}

impl Task for Hopper {
    fn id(&self) -> &'static str {
        "Hopper-v5"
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
