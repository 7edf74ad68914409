//! Humanoid-v5 (`gymnasium/envs/mujoco/humanoid_v5.py`, default arguments), and the humanoid
//! body it shares with HumanoidStandup-v5 ([`HumanoidTask`]).

use bc3_core::{Action, EnvError};

use super::env::{Outcome, Task, numpy_pairwise_sum};
use super::sim::{MujocoSim, Noise};

/// What sets one task on Gymnasium's humanoid apart: its id, reset noise, progress and reward.
pub trait HumanoidReward: std::fmt::Debug + Clone + Default + Send {
    /// Registered id, e.g. `Humanoid-v5`.
    const ID: &'static str;
    /// Reset noise half-width on qpos and qvel.
    fn reset_noise_scale(&self) -> f64;
    /// See [`Task::progress`] (x by default).
    fn progress(&self, sim: &MujocoSim) -> [f64; 2] {
        [sim.data().qpos()[0], 0.0]
    }
    /// See [`Task::outcome`] (the humanoid tasks ignore the action: they read `data.ctrl`).
    fn outcome(&self, sim: &MujocoSim, before: [f64; 2], after: [f64; 2]) -> Outcome;
}

/// A task on the humanoid body: obs `qpos[2:] ++ qvel ++ cinert[1:] ++ cvel[1:] ++
/// qfrc_actuator[6:] ++ cfrc_ext[1:]` (348) and uniform reset noise; reward and termination
/// from `R`.
#[derive(Debug, Clone, Default)]
pub struct HumanoidTask<R> {
    /// The task's weights (which also say its reward).
    pub weights: R,
}

impl<R: HumanoidReward> Task for HumanoidTask<R> {
    fn id(&self) -> &'static str {
        R::ID
    }
    fn obs_dim(&self, sim: &MujocoSim) -> usize {
        let nbody = sim.model().nbody() as usize;
        let nv = sim.init_qvel().len();
        sim.init_qpos().len() - 2 + nv + (nbody - 1) * (10 + 6 + 6) + (nv - 6)
    }
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError> {
        let s = self.weights.reset_noise_scale();
        sim.reset_with_noise(Noise::Uniform(s), Noise::Uniform(s))
    }
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>) {
        let d = sim.data();
        out.extend_from_slice(&d.qpos()[2..]);
        out.extend_from_slice(d.qvel());
        out.extend(d.cinert()[1..].iter().flatten());
        out.extend(d.cvel()[1..].iter().flatten());
        out.extend_from_slice(&d.qfrc_actuator()[6..]);
        out.extend(d.cfrc_ext()[1..].iter().flatten());
    }
    fn progress(&self, sim: &MujocoSim) -> [f64; 2] {
        self.weights.progress(sim)
    }
    fn outcome(&self, sim: &MujocoSim, _action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome {
        self.weights.outcome(sim, before, after)
    }
}

/// 3-D humanoid walking: reward 1.25 * mass-centre dx/dt + 5 healthy - ctrl - contact,
/// terminated when the torso leaves z in (1, 2).
pub type Humanoid = HumanoidTask<HumanoidWeights>;

/// Humanoid-v5's weights (Gymnasium's defaults).
#[derive(Debug, Clone)]
pub struct HumanoidWeights {
    /// Weight of the mass centre's `dx/dt` (1.25).
    pub forward_reward_weight: f64,
    /// Weight of `sum(ctrl^2)` (0.1).
    pub ctrl_cost_weight: f64,
    /// Weight of `sum(cfrc_ext^2)` (5e-7), capped at `contact_cost_max`.
    pub contact_cost_weight: f64,
    /// Cap of the contact cost (10).
    pub contact_cost_max: f64,
    /// Reward per step while healthy (5.0).
    pub healthy_reward: f64,
    /// Reset noise half-width (0.01).
    pub reset_noise_scale: f64,
}

impl Default for HumanoidWeights {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.25,
            ctrl_cost_weight: 0.1,
            contact_cost_weight: 5e-7,
            contact_cost_max: 10.0,
            healthy_reward: 5.0,
            reset_noise_scale: 1e-2,
        }
    }
}

/// `sum(ctrl^2)` over the data's controls.
pub(crate) fn sum_sq_ctrl(sim: &MujocoSim) -> f64 {
    let squares: Vec<f64> = sim.data().ctrl().iter().map(|c| c * c).collect();
    numpy_pairwise_sum(&squares)
}

/// `sum(cfrc_ext^2)` over all bodies, world included.
pub(crate) fn sum_sq_cfrc_ext(sim: &MujocoSim) -> f64 {
    // NumPy sums the flattened (nbody, 6) array pairwise: the same order, the same bits.
    let squares: Vec<f64> = sim.data().cfrc_ext().iter().flatten().map(|f| f * f).collect();
    numpy_pairwise_sum(&squares)
}

impl HumanoidReward for HumanoidWeights {
    const ID: &'static str = "Humanoid-v5";
    fn reset_noise_scale(&self) -> f64 {
        self.reset_noise_scale
    }
    fn progress(&self, sim: &MujocoSim) -> [f64; 2] {
        sim.mass_center_xy()
    }
    fn outcome(&self, sim: &MujocoSim, before: [f64; 2], after: [f64; 2]) -> Outcome {
        let dt = sim.dt();
        let (x_velocity, y_velocity) = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt);
        let q = sim.data().qpos();
        let healthy = 1.0 < q[2] && q[2] < 2.0;
        let forward = self.forward_reward_weight * x_velocity;
        let survive = if healthy { self.healthy_reward } else { 0.0 };
        let ctrl = self.ctrl_cost_weight * sum_sq_ctrl(sim);
        let contact = (self.contact_cost_weight * sum_sq_cfrc_ext(sim)).min(self.contact_cost_max);
        Outcome {
            reward: forward + survive - (ctrl + contact),
            terminated: !healthy,
            info: vec![
                ("reward_survive", survive),
                ("reward_forward", forward),
                ("reward_ctrl", -ctrl),
                ("reward_contact", -contact),
                ("x_position", q[0]),
                ("y_position", q[1]),
                ("distance_from_origin", q[0].hypot(q[1])),
                ("x_velocity", x_velocity),
                ("y_velocity", y_velocity),
            ],
        }
    }
}
