//! The parts of an update that both families share: the bagged Bellman target through any
//! aggregation rule, and the critic regression.

use bc3_core::{Aggregate, AggregateCtx, BaggingMode, Batch, CriticEnsemble};
use burn::tensor::Tensor;

/// `Q_target(s', a')` aggregated over the K target critics for every row of `batch`, `[B]`.
///
/// Shared and bootstrap batches: every target critic on the one batch, aggregated per sample.
/// Independent batches (BC3, paper eq. 16): the target for member k's sample is the rule over
/// ALL K target critics at `(s'_k, a'_k)`: one `[K, K*N]` evaluation, aggregated over the
/// first axis. `target` must be a no-autodiff copy (`valid()`), `next_actions` detached.
pub fn target_values(
    target: &CriticEnsemble,
    rule: &dyn Aggregate,
    ctx: &mut AggregateCtx,
    batch: &Batch,
    next_actions: Tensor<2>,
) -> Tensor<1> {
    let next_obs = batch.next_obs.clone().without_autodiff();
    let next_actions = next_actions.without_autodiff();
    match batch.mode {
        BaggingMode::Shared | BaggingMode::Bootstrap => {
            rule.aggregate(target.forward_shared(next_obs, next_actions), ctx)
        }
        BaggingMode::Independent => {
            let (k, n) = (batch.members, batch.batch);
            let [_, o] = next_obs.dims();
            let [_, a] = next_actions.dims();
            let q = target.forward_all(next_obs.reshape([k, n, o]), next_actions.reshape([k, n, a]));
            rule.aggregate(q.reshape([target.members(), k * n]), ctx)
        }
    }
}

/// The critics' estimates of the batch's `(s, a)`, `[K, N]` (member k on its own rows for
/// independent batches).
pub fn critic_values(critic: &CriticEnsemble, batch: &Batch) -> Tensor<2> {
    match batch.mode {
        BaggingMode::Shared | BaggingMode::Bootstrap => critic.forward_shared(batch.obs.clone(), batch.actions.clone()),
        BaggingMode::Independent => {
            let (k, n) = (batch.members, batch.batch);
            let [_, o] = batch.obs.dims();
            let [_, a] = batch.actions.dims();
            critic.forward(
                batch.obs.clone().reshape([k, n, o]),
                batch.actions.clone().reshape([k, n, a]),
            )
        }
    }
}

/// The observations the actor trains on when it reuses the critic batch, `[N, obs_dim]`: the
/// shared batch, or member 0's rows of independent batches (see [`crate::ActorBatch::Critic`]).
pub fn critic_batch_obs(batch: &Batch) -> Tensor<2> {
    match batch.mode {
        BaggingMode::Independent => batch.obs.clone().narrow(0, 0, batch.batch),
        BaggingMode::Shared | BaggingMode::Bootstrap => batch.obs.clone(),
    }
}

/// `sum_k 0.5 * mean_n (Q_k - y)^2` (SB3/CleanRL's loss summed over critics), bootstrap
/// weights applied; `y` is `[B]` and treated as a constant.
pub fn critic_loss(q: Tensor<2>, y: Tensor<1>, batch: &Batch) -> Tensor<1> {
    let [k, n] = q.dims();
    let y = match batch.mode {
        BaggingMode::Independent => y.reshape([k, n]),
        BaggingMode::Shared | BaggingMode::Bootstrap => y.reshape([1, n]).expand([k, n]),
    };
    let sq = (q - y.detach()).powi_scalar(2);
    let sq = match &batch.weights {
        Some(w) => sq * w.clone(),
        None => sq,
    };
    sq.mean_dim(1).sum() * 0.5
}

/// A scalar tensor's value.
pub fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_data().iter::<f32>().next().unwrap_or(f32::NAN))
}
