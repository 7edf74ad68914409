//! The small interface the trainer drives: act, update, and what an update reports.

use bc3_core::ReplayBuffer;
use burn::tensor::{Device, Tensor, TensorData};

use crate::checkpoint::{AgentState, CheckpointError};

/// Scalars one gradient update reports (SB3's logger names, without the `train/` prefix).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateMetrics {
    /// Mean over members of the critics' 0.5 * MSE to the Bellman target.
    pub critic_loss: f64,
    /// Actor loss (`None` on updates that skip the actor, TD3's delay).
    pub actor_loss: Option<f64>,
    /// Temperature loss (learned temperature only).
    pub alpha_loss: Option<f64>,
    /// Current temperature (stochastic family).
    pub alpha: Option<f64>,
    /// Mean critic estimate on the batch.
    pub q_mean: f64,
    /// Policy entropy estimate `-E[log pi]` (stochastic family).
    pub entropy: Option<f64>,
}

impl UpdateMetrics {
    /// `(name, value)` pairs for sinks.
    pub fn scalars(&self) -> Vec<(&'static str, f64)> {
        let mut v = vec![("critic_loss", self.critic_loss), ("q_mean", self.q_mean)];
        let opt = [
            ("actor_loss", self.actor_loss),
            ("alpha_loss", self.alpha_loss),
            ("alpha", self.alpha),
            ("entropy", self.entropy),
        ];
        v.extend(opt.into_iter().filter_map(|(n, x)| x.map(|x| (n, x))));
        v
    }

    /// The first loss that is not finite, if any (name, value).
    pub fn non_finite(&self) -> Option<(&'static str, f64)> {
        self.scalars().into_iter().find(|(_, v)| !v.is_finite())
    }
}

/// An off-policy agent as the trainer sees it.
pub trait Agent {
    /// Config name (`sac`, `bc3`, ...).
    fn name(&self) -> &str;

    /// Action for one observation: sampled/noisy with `explore`, deterministic otherwise.
    fn act(&mut self, obs: &[f64], explore: bool) -> Vec<f32>;

    /// One gradient update from the buffer.
    fn update(&mut self, buffer: &ReplayBuffer) -> UpdateMetrics;

    /// Gradient updates done so far.
    fn updates(&self) -> u64;

    /// Everything needed to continue exactly where the agent is.
    fn save_state(&self) -> AgentState;

    /// Continues from a saved state; refuses one from another algorithm or other dimensions.
    fn load_state(&mut self, state: &AgentState) -> Result<(), CheckpointError>;
}

/// One observation as a `[1, obs_dim]` f32 tensor on `device` (acting).
pub(crate) fn obs_row(obs: &[f64], device: &Device) -> Tensor<2> {
    let o: Vec<f32> = obs.iter().map(|v| *v as f32).collect();
    Tensor::from_data(TensorData::new(o, [1, obs.len()]), device)
}
