//! The critic side both families share: the online ensemble, its target copy, its optimiser,
//! the two aggregation rules and the sampling/noise streams, with the update steps on them.

use bc3_core::phase::{Phase, time, timed};
use bc3_core::seeding::{self, Stream};
use bc3_core::{
    Aggregate, AggregateCtx, BaggingMode, Batch, CriticEnsemble, CriticEnsembleConfig, ReplayBuffer,
    SquashedGaussianActor, TakeWeights, soft_update,
};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::agent::CriticEstimates;
use crate::agent::{Alpha, rows, to_f64};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::{ActorBatch, AgentConfig};

/// Adam with torch's epsilon (burn's default is 1e-5), fused in place on Flex (same bits as
/// burn's Adam, see [`bc3_core::FusedAdam`]).
pub(crate) fn adam() -> ModuleOptimizer {
    bc3_core::FusedAdam::new(1e-8).init()
}

/// K critics, their Polyak target, and everything random about sampling them.
pub struct Critics {
    /// The trained ensemble.
    pub online: CriticEnsemble,
    /// Its Polyak average, without autodiff.
    pub target: CriticEnsemble,
    opt: ModuleOptimizer,
    target_rule: Box<dyn Aggregate>,
    actor_rule: Box<dyn Aggregate>,
    agg_ctx: AggregateCtx,
    /// Stream of the mini-batch indices.
    pub sample_rng: ChaCha8Rng,
    /// Stream of policy and smoothing noise.
    pub noise_rng: ChaCha8Rng,
    /// The run seed (the value estimates' own aggregation stream derives from it).
    seed: u64,
}

impl Critics {
    /// Builds the ensemble, member k from stream `(seed, CriticInit, k)`; the sampling, noise
    /// and aggregation streams derive from `seed` too (see [`bc3_core::seeding`]).
    pub fn new(
        config: &AgentConfig,
        (obs_dim, act_dim): (usize, usize),
        seed: u64,
        device: &Device,
        target_rule: Box<dyn Aggregate>,
        actor_rule: Box<dyn Aggregate>,
    ) -> Self {
        let mut member_rngs: Vec<ChaCha8Rng> = (0..config.members as u64)
            .map(|k| seeding::rng(seed, Stream::CriticInit, k))
            .collect();
        let online = CriticEnsembleConfig {
            members: config.members,
            obs_dim,
            act_dim,
            hidden: config.hidden.clone(),
            activation: config.activation,
        }
        .init_per_member(&mut member_rngs, device);
        Self {
            target: online.valid(),
            online,
            opt: adam(),
            target_rule,
            actor_rule,
            agg_ctx: AggregateCtx::new(seeding::derive(seed, Stream::Aggregate, 0)),
            sample_rng: seeding::rng(seed, Stream::ReplaySampling, 0),
            noise_rng: seeding::rng(seed, Stream::PolicyNoise, 0),
            seed,
        }
    }

    /// The target critics with their rule and its aggregation stream: what a Bellman target reads.
    pub fn target_side(&mut self) -> TargetCritics<'_> {
        TargetCritics {
            critics: &self.target,
            rule: self.target_rule.as_ref(),
            ctx: &mut self.agg_ctx,
        }
    }

    /// One Adam step of every member towards `y`; returns (the loss summed over members, the
    /// mean estimate), both `[1]` and left on the device.
    pub fn regress(&mut self, batch: &Batch, y: Tensor<1>, lr: f64) -> (Tensor<1>, Tensor<1>) {
        let (loss_value, q_mean, grads) = timed(Phase::CriticForwardBackward, || {
            let q = critic_values(&self.online, batch);
            let q_mean = q.clone().without_autodiff().mean();
            let loss = critic_loss(q, y, batch);
            let loss_value = loss.clone().without_autodiff();
            let grads = GradientsParams::from_grads(loss.backward(), &self.online);
            (loss_value, q_mean, grads)
        });
        let _t = time(Phase::Optimiser);
        let online = self.online.take();
        self.online = self.opt.step(lr, online, grads);
        (loss_value, q_mean)
    }

    /// The actor rule over the frozen critics (no weight gradients; gradients reach `actions`).
    pub fn actor_value(&mut self, obs: Tensor<2>, actions: Tensor<2>) -> Tensor<1> {
        // Only the members the rule reads (TD3: Q_1): the others' products would be discarded.
        let (k, frozen) = (self.online.members(), self.online.clone().no_grad());
        let m = self.actor_rule.members_read(k);
        let critics = if m < k { frozen.leading(m) } else { frozen };
        let q = critics.forward_shared(obs, actions);
        self.actor_rule.aggregate(q, &mut self.agg_ctx)
    }

    /// The online critics at `(obs, actions)` (`[n, *]` rows), without autodiff: the target
    /// rule's aggregate (with its own aggregation stream) `[n]` and every member's `[K, n]`.
    pub fn estimate(&self, obs: &[f32], actions: &[f32], n: usize, device: &Device) -> CriticEstimates {
        let q = self
            .online
            .valid()
            .forward_shared(rows(obs, n, device), rows(actions, n, device));
        let mut ctx = AggregateCtx::new(seeding::derive(self.seed, Stream::Aggregate, 1));
        let members: Vec<f64> = q.clone().into_data().iter::<f32>().map(f64::from).collect();
        CriticEstimates {
            own: to_f64(self.target_rule.aggregate(q, &mut ctx)),
            members,
        }
    }

    /// The actor step's observations `[N, obs_dim]`: the critic batch's rows, or a fresh draw
    /// from the sampling stream (see [`ActorBatch`]).
    pub fn actor_obs(&mut self, which: ActorBatch, batch: &Batch, buffer: &ReplayBuffer, device: &Device) -> Tensor<2> {
        match which {
            ActorBatch::Critic => critic_batch_obs(batch),
            ActorBatch::Fresh => {
                let _t = time(Phase::BufferSample);
                buffer
                    .sample(BaggingMode::Shared, 1, batch.batch, &mut self.sample_rng, device)
                    .obs
            }
        }
    }

    /// `target <- (1 - tau) target + tau online`.
    pub fn update_target(&mut self, tau: f64) {
        let _t = time(Phase::TargetUpdate);
        // Moved, not cloned: the blend then writes the only handle to each buffer in place.
        let target = self.target.take();
        self.target = soft_update(target, &self.online, tau);
    }

    /// Adds the critics, the optimiser and the streams to `state`.
    pub fn save(&self, state: &mut AgentState) {
        state.modules.insert("critic".into(), module_bytes(&self.online));
        state.modules.insert("target".into(), module_bytes(&self.target));
        state.optimizers.insert("critic".into(), optimizer_bytes(&self.opt));
        state.rngs.insert("sample".into(), self.sample_rng.clone());
        state.rngs.insert("noise".into(), self.noise_rng.clone());
        state.rngs.insert("aggregate".into(), self.agg_ctx.rng.clone());
        state.rules.insert("target".into(), self.target_rule.name());
        state.rules.insert("actor".into(), self.actor_rule.name());
    }

    /// Restores what [`Critics::save`] stored.
    pub fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        // The rules this agent runs must be the ones the checkpoint's run used, by their own
        // names (a config names the rule; the binary decides what that name computes).
        for (which, rule) in [("target", &self.target_rule), ("actor", &self.actor_rule)] {
            let Some(written) = state.rules.get(which) else {
                return Err(CheckpointError::Incompatible(format!(
                    "the checkpoint names no {which} rule (this agent's is '{}'): it is damaged or was not written by bc3's agent",
                    rule.name()
                )));
            };
            if *written != rule.name() {
                return Err(CheckpointError::Incompatible(format!(
                    "the checkpoint's {which} rule is '{written}', this agent's is '{}': resume with the binary and rule that wrote it",
                    rule.name()
                )));
            }
        }
        self.online = load_module(self.online.clone(), "critic", state)?;
        self.target = load_module(self.target.clone(), "target", state)?;
        self.opt = load_optimizer(adam(), "critic", state)?;
        self.sample_rng = state.rng("sample")?;
        self.noise_rng = state.rng("noise")?;
        self.agg_ctx.rng = state.rng("aggregate")?;
        Ok(())
    }
}

/// The target critics, their rule and its aggregation stream (see [`Critics::target_side`]).
pub struct TargetCritics<'a> {
    /// The Polyak-averaged ensemble, without autodiff.
    pub critics: &'a CriticEnsemble,
    /// The target rule.
    pub rule: &'a dyn Aggregate,
    /// Its stream (REDQ's subsets).
    pub ctx: &'a mut AggregateCtx,
}

impl TargetCritics<'_> {
    /// The Bellman target of every row of `batch` at the next actions, `[B]`, no autodiff:
    /// `y = r + gamma (1 - terminated) rule_i Qbar_i(s', a')` (TD3, DDPG; see [`target_values`]).
    pub fn target(&mut self, batch: &Batch, next_actions: Tensor<2>, gamma: f64) -> Tensor<1> {
        let q_next = target_values(self.critics, self.rule, self.ctx, batch, next_actions);
        batch.bellman(q_next, gamma)
    }

    /// The soft Bellman target of every row of `batch` (paper eq. 16), `[B]`, no autodiff:
    /// `y = r + gamma (1 - terminated) (rule_i Qbar_i(s', a') - alpha log pi(a' | s'))` with
    /// `a' ~ pi(s')` reparameterised by `eps` `[B, act_dim]`; for independent batches the rule
    /// runs over ALL K target critics at each member's `(s'_kj, a'_kj)` (see [`target_values`]).
    pub fn soft_target(
        &mut self,
        actor: &SquashedGaussianActor,
        batch: &Batch,
        eps: Tensor<2>,
        alpha: &Alpha,
        gamma: f64,
    ) -> Tensor<1> {
        let next = actor.sample(batch.next_obs.clone().without_autodiff(), eps);
        let soft_q_next =
            target_values(self.critics, self.rule, self.ctx, batch, next.action) - alpha.scale(next.log_prob);
        batch.bellman(soft_q_next, gamma)
    }
}

// The update's building blocks, free functions over the ensemble (pure: no stream state).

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
            let q = target.forward_all(batch.member_rows(next_obs), batch.member_rows(next_actions));
            rule.aggregate(q.reshape([target.members(), batch.members * batch.batch]), ctx)
        }
    }
}

/// The critics' estimates of the batch's `(s, a)`, `[K, N]` (member k on its own rows for
/// independent batches).
pub fn critic_values(critic: &CriticEnsemble, batch: &Batch) -> Tensor<2> {
    match batch.mode {
        BaggingMode::Shared | BaggingMode::Bootstrap => critic.forward_shared(batch.obs.clone(), batch.actions.clone()),
        BaggingMode::Independent => critic.forward(
            batch.member_rows(batch.obs.clone()),
            batch.member_rows(batch.actions.clone()),
        ),
    }
}

/// The observations the actor trains on when it reuses the critic batch, `[N, obs_dim]`: the
/// shared batch, or member 0's rows of independent batches (see [`crate::ActorBatch::Critic`]).
pub fn critic_batch_obs(batch: &Batch) -> Tensor<2> {
    batch.first_member(batch.obs.clone())
}

/// `sum_k 0.5 * mean_n (Q_k - y)^2` (SB3/CleanRL's loss summed over critics), bootstrap
/// weights applied; `y` is `[B]` and treated as a constant.
pub fn critic_loss(q: Tensor<2>, y: Tensor<1>, batch: &Batch) -> Tensor<1> {
    let y = batch.targets_for(y, q.dims());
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
