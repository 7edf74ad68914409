//! The small interface the trainer drives: act, update, and what an update reports.

use bc3_core::ReplayBuffer;
use burn::tensor::{Device, Tensor, TensorData};

use crate::bias::BatchPolicy;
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

    /// The critics' estimate Q(s, a) aggregated by the target rule (what the Bellman target
    /// believes), for `obs` `[n, obs_dim]` and `actions` `[n, act_dim]`: `[n]`. Touches no
    /// training stream (the bias experiment must not change the run).
    fn estimate_values(&self, obs: &[f32], actions: &[f32], n: usize) -> Vec<f64>;

    /// A frozen copy of the policy whose Q-function the critics learn (sampled for the
    /// stochastic family, noise-free for the deterministic one), for batched rollouts.
    fn rollout_policy(&self) -> Box<dyn BatchPolicy>;

    /// Discount factor gamma.
    fn gamma(&self) -> f64;

    /// Entropy temperature alpha of the soft return (0 for the deterministic family).
    fn entropy_coef(&self) -> f64;

    /// The actor's (`actor.*`) and the online critics' (`critic.*`) parameters by path, for
    /// export to other frameworks (`bc3-bench export`).
    fn named_tensors(&self) -> Vec<bc3_core::NamedTensor>;
}

/// `[n, values.len() / n]` f32 rows as a tensor on `device`.
pub(crate) fn rows(values: &[f32], n: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values.to_vec(), [n, values.len() / n.max(1)]), device)
}

/// A tensor's values as f64.
pub(crate) fn to_f64(t: Tensor<1>) -> Vec<f64> {
    t.into_data().iter::<f32>().map(f64::from).collect()
}

/// One observation as a `[1, obs_dim]` f32 tensor on `device` (acting).
pub(crate) fn obs_row(obs: &[f64], device: &Device) -> Tensor<2> {
    let o: Vec<f32> = obs.iter().map(|v| *v as f32).collect();
    Tensor::from_data(TensorData::new(o, [1, obs.len()]), device)
}
