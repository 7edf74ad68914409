//! The critic side both families share: the online ensemble, its target copy, its optimiser,
//! the two aggregation rules and the sampling/noise streams, with the update steps on them.

use bc3_core::phase::{Phase, time, timed};
use bc3_core::seeding::{self, Stream};
use bc3_core::{
    Aggregate, AggregateCtx, BaggingMode, Batch, CriticEnsemble, CriticEnsembleConfig, ReplayBuffer,
    SquashedGaussianActor, soft_update,
};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::agent::{rows, to_f64};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::{ActorBatch, AgentConfig};
use crate::critic::{critic_batch_obs, critic_loss, critic_values, scalar, target_values};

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

    /// The target rule over the target critics at `(s', next_actions)`, `[B]`, no autodiff.
    pub fn target_values(&mut self, batch: &Batch, next_actions: Tensor<2>) -> Tensor<1> {
        target_values(
            &self.target,
            self.target_rule.as_ref(),
            &mut self.agg_ctx,
            batch,
            next_actions,
        )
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
        alpha: f64,
        gamma: f64,
    ) -> Tensor<1> {
        let next = actor.sample(batch.next_obs.clone().without_autodiff(), eps);
        let soft_q_next = self.target_values(batch, next.action) - next.log_prob * alpha;
        batch.rewards.clone().without_autodiff() + batch.not_done.clone().without_autodiff() * soft_q_next * gamma
    }

    /// One Adam step of every member towards `y`; returns (loss per member, mean estimate).
    pub fn regress(&mut self, batch: &Batch, y: Tensor<1>, lr: f64) -> (f64, f64) {
        let (loss_value, q_mean, grads) = timed(Phase::CriticForwardBackward, || {
            let q = critic_values(&self.online, batch);
            let q_mean = scalar(q.clone().without_autodiff().mean());
            let loss = critic_loss(q, y, batch);
            let loss_value = scalar(loss.clone().without_autodiff()) / batch.members as f64;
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
        let q = self.online.clone().no_grad().forward_shared(obs, actions);
        self.actor_rule.aggregate(q, &mut self.agg_ctx)
    }

    /// The target rule over the online critics at `(obs, actions)` (`[n, *]` rows), without
    /// autodiff and with its own aggregation stream: `[n]`.
    pub fn estimate(&self, obs: &[f32], actions: &[f32], n: usize, device: &Device) -> Vec<f64> {
        let q = self
            .online
            .valid()
            .forward_shared(rows(obs, n, device), rows(actions, n, device));
        let mut ctx = AggregateCtx::new(seeding::derive(self.seed, Stream::Aggregate, 1));
        to_f64(self.target_rule.aggregate(q, &mut ctx))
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
    }

    /// Restores what [`Critics::save`] stored.
    pub fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        self.online = load_module(self.online.clone(), "critic", state)?;
        self.target = load_module(self.target.clone(), "target", state)?;
        self.opt = load_optimizer(adam(), "critic", state)?;
        self.sample_rng = state.rng("sample")?;
        self.noise_rng = state.rng("noise")?;
        self.agg_ctx.rng = state.rng("aggregate")?;
        Ok(())
    }
}
