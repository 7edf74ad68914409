//! HumanoidStandup-v5 (`gymnasium/envs/mujoco/humanoidstandup_v5.py`, default arguments).

use super::env::Outcome;
use super::humanoid::{HumanoidReward, HumanoidTask, sum_sq_cfrc_ext, sum_sq_ctrl};
use super::sim::MujocoSim;

/// Humanoid lying down, rewarded for height: `qpos[2] / timestep - ctrl - impact + 1`; never
/// terminates. (Gymnasium stores `uph_cost_weight` but never uses it; so do we.)
pub type HumanoidStandup = HumanoidTask<StandupWeights>;

/// HumanoidStandup-v5's weights (Gymnasium's defaults).
#[derive(Debug, Clone)]
pub struct StandupWeights {
    /// Weight of `sum(ctrl^2)` (0.1).
    pub ctrl_cost_weight: f64,
    /// Weight of `sum(cfrc_ext^2)` (5e-7), capped at `impact_cost_max`.
    pub impact_cost_weight: f64,
    /// Cap of the impact cost (10).
    pub impact_cost_max: f64,
    /// Reset noise half-width (0.01).
    pub reset_noise_scale: f64,
}

impl Default for StandupWeights {
    fn default() -> Self {
        Self {
            ctrl_cost_weight: 0.1,
            impact_cost_weight: 5e-7,
            impact_cost_max: 10.0,
            reset_noise_scale: 1e-2,
        }
    }
}

impl HumanoidReward for StandupWeights {
    const ID: &'static str = "HumanoidStandup-v5";
    fn reset_noise_scale(&self) -> f64 {
        self.reset_noise_scale
    }
    fn outcome(&self, sim: &MujocoSim, _before: [f64; 2], _after: [f64; 2]) -> Outcome {
        let q = sim.data().qpos();
        let uph = q[2] / sim.timestep();
        let ctrl = self.ctrl_cost_weight * sum_sq_ctrl(sim);
        let impact = (self.impact_cost_weight * sum_sq_cfrc_ext(sim)).min(self.impact_cost_max);
        Outcome {
            reward: uph - ctrl - impact + 1.0,
            terminated: false,
            info: vec![
                ("reward_linup", uph),
                ("reward_quadctrl", -ctrl),
                ("reward_impact", -impact),
                ("x_position", q[0]),
                ("y_position", q[1]),
                ("z_distance_from_origin", q[2] - sim.init_qpos()[2]),
            ],
        }
    }
}
