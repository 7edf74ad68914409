//! The deterministic-actor family: TD3 and DDPG differ only by config.
//!
//! One update, top to bottom (the TD3 authors' `TD3.py` order):
//! 1. critics: `a' = clip(mu'(s') + clip(eps, -c, c))` (target smoothing, TD3 only), target
//!    `y = r + gamma (1 - d) agg_k Q'_k(s', a')` without autodiff, regress every member;
//! 2. every `policy_delay` updates: actor maximises `agg_k Q_k(s, mu(s))` (TD3: Q_1), then
//!    Polyak for actor and critic targets.

use bc3_core::phase::{Phase, timed};
use bc3_core::seeding::{self, Stream};
use bc3_core::{Aggregate, BoxSpace, DeterministicActor, ReplayBuffer, soft_update};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};

use crate::agent::BatchPolicy;
use crate::agent::{Agent, PendingMetrics, obs_row, rows};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::AgentConfig;
use crate::critics::{Critics, adam};
use crate::noise::normal;

/// TD3 / DDPG: deterministic tanh actor with a target copy, K-member critic ensemble.
pub struct DeterministicActorCritic {
    config: AgentConfig,
    device: Device,
    obs_dim: usize,
    act_dim: usize,
    actor: DeterministicActor,
    actor_target: DeterministicActor,
    /// The actor without autodiff, refreshed after every actor step (acting).
    actor_eval: DeterministicActor,
    critics: Critics,
    actor_opt: ModuleOptimizer,
    updates: u64,
}

impl DeterministicActorCritic {
    /// Builds the networks on `device` (seeded by `seed`).
    pub fn new(
        config: AgentConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        seed: u64,
        device: &Device,
        target_rule: Box<dyn Aggregate>,
        actor_rule: Box<dyn Aggregate>,
    ) -> Self {
        let mut init_rng = seeding::rng(seed, Stream::ActorInit, 0);
        let act_dim = action_space.dim();
        let actor = DeterministicActor::new(
            obs_dim,
            &config.hidden,
            &action_space.low,
            &action_space.high,
            config.activation,
            &mut init_rng,
            device,
        );
        let critics = Critics::new(&config, (obs_dim, act_dim), seed, device, target_rule, actor_rule);
        Self {
            actor_target: actor.valid(),
            actor_eval: actor.valid(),
            actor,
            critics,
            actor_opt: adam(),
            updates: 0,
            device: device.clone(),
            obs_dim,
            act_dim,
            config,
        }
    }
}

/// `tanh(net(obs))` in `[-1, 1]`, before scaling to the bounds.
fn normalized(actor: &DeterministicActor, obs: Tensor<2>) -> Tensor<2> {
    actor.net.forward(obs).tanh()
}

impl Agent for DeterministicActorCritic {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn act(&mut self, obs: &[f64], explore: bool) -> Vec<f32> {
        let inner = self.device.clone().inner();
        let obs = obs_row(obs, &inner);
        let mut y = normalized(&self.actor_eval, obs);
        if explore && self.config.exploration_noise > 0.0 {
            let noise = normal(
                &mut self.critics.noise_rng,
                1,
                self.act_dim,
                self.config.exploration_noise,
                &inner,
            );
            y = (y + noise).clamp(-1.0, 1.0);
        }
        self.actor_eval.scaling.apply(y).into_data().iter::<f32>().collect()
    }

    fn update(&mut self, buffer: &ReplayBuffer) -> PendingMetrics {
        let c = &self.config;
        let (k, n, gamma) = (c.members, c.batch_size, c.gamma);
        let inner = self.device.clone().inner();

        // 1. Critics, with target-policy smoothing (TD3) on the target actor's actions.
        let batch = timed(Phase::BufferSample, || {
            buffer.sample(c.bagging, k, n, &mut self.critics.sample_rng, &self.device)
        });
        let y = timed(Phase::TargetValues, || {
            let rows = batch.obs.dims()[0];
            let mut y_next = normalized(&self.actor_target, batch.next_obs.clone().without_autodiff());
            if c.target_noise > 0.0 {
                let eps = normal(&mut self.critics.noise_rng, rows, self.act_dim, c.target_noise, &inner)
                    .clamp(-c.target_noise_clip, c.target_noise_clip);
                y_next = (y_next + eps).clamp(-1.0, 1.0);
            }
            let next_actions = self.actor_target.scaling.apply(y_next);
            let q_next = self.critics.target_values(&batch, next_actions);
            batch.rewards.clone().without_autodiff() + batch.not_done.clone().without_autodiff() * q_next * gamma
        });
        let (critic_loss_sum, q_mean) = self.critics.regress(&batch, y, c.critic_lr);
        self.updates += 1;

        // 2. Delayed actor and target updates.
        let mut actor_loss_value = None;
        if self.updates.is_multiple_of(c.policy_delay as u64) {
            let obs = self.critics.actor_obs(c.actor_batch, &batch, buffer, &self.device);
            let grads = timed(Phase::ActorForwardBackward, || {
                let actor_loss = self
                    .critics
                    .actor_value(obs.clone(), self.actor.forward(obs))
                    .mean()
                    .neg();
                actor_loss_value = Some(actor_loss.clone().without_autodiff());
                GradientsParams::from_grads(actor_loss.backward(), &self.actor)
            });
            timed(Phase::Optimiser, || {
                // The acting copy shares the weights' buffers: release it first (rebuilt below).
                drop(self.actor_eval.take());
                let actor = self.actor.take();
                self.actor = self.actor_opt.step(c.actor_lr, actor, grads);
            });
            timed(Phase::TargetUpdate, || {
                self.actor_eval = self.actor.valid();
                let target = self.actor_target.take();
                self.actor_target = soft_update(target, &self.actor, c.tau);
            });
            self.critics.update_target(c.tau);
        }

        PendingMetrics {
            critic_loss_sum,
            members: k,
            q_mean,
            actor_loss: actor_loss_value,
            alpha_loss: None,
            alpha: None,
            mean_log_prob: None,
        }
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save_state(&self) -> AgentState {
        let mut state = AgentState::new(&self.config, self.obs_dim, self.act_dim, self.updates);
        self.critics.save(&mut state);
        state.modules.insert("actor".into(), module_bytes(&self.actor));
        state
            .modules
            .insert("actor_target".into(), module_bytes(&self.actor_target));
        state
            .optimizers
            .insert("actor".into(), optimizer_bytes(&self.actor_opt));
        state
    }

    fn load_state(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        state.check_fits(&self.config, self.obs_dim, self.act_dim)?;
        self.critics.load(state)?;
        self.actor = load_module(self.actor.clone(), "actor", state)?;
        self.actor_target = load_module(self.actor_target.clone(), "actor_target", state)?;
        self.actor_opt = load_optimizer(adam(), "actor", state)?;
        self.actor_eval = self.actor.valid();
        self.updates = state.updates;
        Ok(())
    }

    fn estimate_values(&self, obs: &[f32], actions: &[f32], n: usize) -> Vec<f64> {
        self.critics.estimate(obs, actions, n, &self.device.clone().inner())
    }

    fn rollout_policy(&self) -> Box<dyn BatchPolicy> {
        Box::new(NoiseFreePolicy {
            actor: self.actor_eval.clone(),
            device: self.device.clone().inner(),
        })
    }

    fn gamma(&self) -> f64 {
        self.config.gamma
    }

    fn named_tensors(&self) -> Vec<bc3_core::NamedTensor> {
        let mut out = bc3_core::named_tensors("actor", &self.actor);
        out.extend(bc3_core::named_tensors("critic", &self.critics.online));
        out
    }

    fn entropy_coef(&self) -> f64 {
        0.0
    }
}

/// The deterministic actor without exploration noise (bias rollouts).
#[derive(Clone)]
struct NoiseFreePolicy {
    actor: DeterministicActor,
    device: Device,
}

impl BatchPolicy for NoiseFreePolicy {
    fn noise_dim(&self) -> usize {
        0
    }

    fn act(&mut self, obs: &[f32], n: usize, _noise: &[f32]) -> (Vec<f32>, Vec<f64>) {
        let a = self.actor.forward(rows(obs, n, &self.device));
        (a.into_data().iter::<f32>().collect(), vec![0.0; n])
    }

    fn boxed_clone(&self) -> Box<dyn BatchPolicy> {
        Box::new(self.clone())
    }
}
