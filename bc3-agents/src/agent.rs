//! The small interface the trainer drives: act, update, and what an update reports.

use bc3_core::ReplayBuffer;
use bc3_core::stats::sample_var;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{AgentState, CheckpointError};

/// Scalars one gradient update reports (SB3's logger names, without the `train/` prefix); the
/// columns of `metrics.csv` after the step and update.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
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

/// An update's scalars while they are still on the device. Reading a tensor waits for the
/// device to finish, so the trainer resolves these only every `metrics_every` updates (every
/// update on CPU, where the read is free) and a GPU never stalls on bookkeeping.
#[derive(Debug, Clone)]
pub struct PendingMetrics {
    /// `[1]`: the critic loss summed over the members.
    pub(crate) critic_loss_sum: Tensor<1>,
    /// Members K, the sum's divisor.
    pub(crate) members: usize,
    /// `[1]`: mean critic estimate on the batch.
    pub(crate) q_mean: Tensor<1>,
    /// `[1]`: actor loss, on updates that step the actor.
    pub(crate) actor_loss: Option<Tensor<1>>,
    /// `[1]`: temperature loss (learned temperature only).
    pub(crate) alpha_loss: Option<Tensor<1>>,
    /// The temperature used (stochastic family).
    pub(crate) alpha: Option<Alpha>,
    /// `[1]`: mean `log pi` of the actor's batch (stochastic family).
    pub(crate) mean_log_prob: Option<Tensor<1>>,
}

impl PendingMetrics {
    /// The scalars on the host, read in one transfer.
    pub fn resolve(self) -> UpdateMetrics {
        let (alpha_host, alpha_dev) = match self.alpha {
            Some(Alpha::Host(a)) => (Some(a), None),
            Some(Alpha::Device(t)) => (None, Some(*t)),
            None => (None, None),
        };
        let optional = [self.actor_loss, self.alpha_loss, alpha_dev, self.mean_log_prob];
        let present: Vec<bool> = optional.iter().map(Option::is_some).collect();
        let mut parts = vec![self.critic_loss_sum, self.q_mean];
        parts.extend(optional.into_iter().flatten());
        let values: Vec<f64> = Tensor::cat(parts, 0).into_data().iter::<f32>().map(f64::from).collect();
        let mut rest = values[2..].iter().copied();
        let mut next = |is: bool| if is { rest.next() } else { None };
        let actor_loss = next(present[0]);
        let alpha_loss = next(present[1]);
        let alpha = next(present[2]).map(f64::exp).or(alpha_host);
        let mean_log_prob = next(present[3]);
        UpdateMetrics {
            critic_loss: values[0] / self.members as f64,
            actor_loss,
            alpha_loss,
            alpha,
            q_mean: values[1],
            entropy: mean_log_prob.map(|m| -m),
        }
    }
}

/// The entropy temperature of one update: a host number where reading it is free (CPU, or a
/// fixed temperature), else `log alpha` left on the device so the update never waits for it.
#[derive(Debug, Clone)]
pub enum Alpha {
    /// alpha itself.
    Host(f64),
    /// `[1]`: log alpha, on the inner (non-autodiff) device, detached (boxed: a GPU tensor
    /// handle is large).
    Device(Box<Tensor<1>>),
}

impl Alpha {
    /// `t * alpha` for `t` `[B]` on `t`'s device (autodiff or not).
    pub fn scale(&self, t: Tensor<1>) -> Tensor<1> {
        match self {
            Self::Host(a) => t * *a,
            Self::Device(log_alpha) => {
                let alpha = log_alpha.as_ref().clone().exp();
                let alpha = if t.device().is_autodiff() {
                    alpha.autodiff()
                } else {
                    alpha
                };
                t * alpha
            }
        }
    }
}

/// An off-policy agent as the trainer sees it.
pub trait Agent: Send {
    /// Config name (`sac`, `bc3`, ...).
    fn name(&self) -> &str;

    /// Action for one observation: sampled/noisy with `explore`, deterministic otherwise.
    fn act(&mut self, obs: &[f64], explore: bool) -> Vec<f32>;

    /// One gradient update from the buffer; its scalars stay on the device until resolved.
    fn update(&mut self, buffer: &ReplayBuffer) -> PendingMetrics;

    /// Gradient updates done so far.
    fn updates(&self) -> u64;

    /// Everything needed to continue exactly where the agent is.
    fn save_state(&self) -> AgentState;

    /// Continues from a saved state; refuses one from another algorithm or other dimensions.
    fn load_state(&mut self, state: &AgentState) -> Result<(), CheckpointError>;

    /// The critics' Q(s, a) for `obs` `[n, obs_dim]` and `actions` `[n, act_dim]`: aggregated
    /// by the target rule (what the Bellman target believes) `[n]`, and every member's `[K, n]`.
    /// Touches no training stream (the bias experiment must not change the run).
    fn critic_estimates(&self, obs: &[f32], actions: &[f32], n: usize) -> CriticEstimates;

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

    /// Sets the parameters named in `tensors` (names and shapes as [`Agent::named_tensors`]
    /// gives them; the others, the targets and the optimisers' moments stay). A refused call
    /// (an unknown name, a wrong shape, a non-finite value) changes nothing.
    fn load_named_tensors(&mut self, tensors: &[bc3_core::NamedTensor]) -> Result<(), bc3_core::NamedTensorError>;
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

/// A policy that acts on a batch of observations from any thread (a frozen copy of an agent's
/// actor).
pub trait BatchPolicy: Send {
    /// Standard-normal numbers it consumes per row (0 for a deterministic policy).
    fn noise_dim(&self) -> usize;
    /// Actions `[n, act_dim]` and their log-probabilities `[n]` (zeros if deterministic) for
    /// observations `[n, obs_dim]`, given `noise` `[n, noise_dim]`.
    fn act(&mut self, obs: &[f32], n: usize, noise: &[f32]) -> (Vec<f32>, Vec<f64>);
    /// An independent copy for another worker.
    fn boxed_clone(&self) -> Box<dyn BatchPolicy>;
}

/// The critics' values at n state-action pairs: what the agent believes (its target rule) and
/// what each member says.
#[derive(Debug, Clone, PartialEq)]
pub struct CriticEstimates {
    /// The target rule's aggregate: `[n]`.
    pub own: Vec<f64>,
    /// Every member's Q, member-major: `[K, n]`.
    pub members: Vec<f64>,
}

impl CriticEstimates {
    /// One critic's values (K = 1: own = the member).
    pub fn single(values: Vec<f64>) -> Self {
        Self {
            own: values.clone(),
            members: values,
        }
    }

    /// Pairs n.
    pub fn len(&self) -> usize {
        self.own.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.own.is_empty()
    }

    /// Members K.
    pub fn k(&self) -> usize {
        self.members.len() / self.own.len().max(1)
    }

    /// Pair j's K member values.
    fn column(&self, j: usize) -> impl Iterator<Item = f64> + '_ {
        let n = self.len();
        (0..self.k()).map(move |k| self.members[k * n + j])
    }

    /// The plain mean over members at every pair: `[n]`.
    pub fn member_mean(&self) -> Vec<f64> {
        (0..self.len())
            .map(|j| self.column(j).sum::<f64>() / self.k().max(1) as f64)
            .collect()
    }

    /// The sample std (ddof 1) over members at every pair, so that ensembles of different K
    /// compare: `[n]`; NaN for one member, which has no spread to estimate.
    pub fn member_std(&self) -> Vec<f64> {
        (0..self.len())
            .map(|j| {
                let values: Vec<f64> = self.column(j).collect();
                if values.len() < 2 {
                    f64::NAN
                } else {
                    sample_var(&values).sqrt()
                }
            })
            .collect()
    }
}
