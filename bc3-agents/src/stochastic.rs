//! The stochastic-actor family: SAC and BC3 (and REDQ-like rules) differ only by config.
//!
//! One update, top to bottom (CleanRL's `sac_continuous_action.py` order):
//! 1. critics: K mini-batches (bagging mode), `a' ~ pi(s')`, target `y = r + gamma (1 - d)
//!    (agg_k Q'_k(s', a') - alpha log pi(a'|s'))` without autodiff, regress every member;
//! 2. actor, on the critic batch (or a fresh one, `actor_batch`): minimise `alpha log pi(a|s) - agg_k Q_k(s, a)`;
//! 3. temperature (if learned): `-log_alpha (log pi + target_entropy)`;
//! 4. targets: Polyak towards the critics.

use bc3_core::phase::{Phase, time, timed};
use bc3_core::seeding::{self, Stream};
use bc3_core::{Aggregate, BoxSpace, ReplayBuffer, SquashedGaussianActor};
use burn::module::{Module, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};

use crate::agent::BatchPolicy;
use crate::agent::{Agent, Alpha, PendingMetrics, obs_row, rows, to_f64};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::{AgentConfig, Temperature};
use crate::critics::{Critics, adam, scalar};
use crate::noise::normal;

/// `log alpha` as a one-parameter module, so that Adam can step it.
#[derive(Module, Debug)]
pub struct LogAlpha {
    /// `[1]`.
    pub value: Param<Tensor<1>>,
}

/// SAC / BC3: squashed-Gaussian actor, K-member critic ensemble, entropy temperature.
pub struct StochasticActorCritic {
    config: AgentConfig,
    device: Device,
    obs_dim: usize,
    act_dim: usize,
    actor: SquashedGaussianActor,
    /// The actor without autodiff, refreshed after every actor step (acting and targets).
    actor_eval: SquashedGaussianActor,
    critics: Critics,
    log_alpha: LogAlpha,
    target_entropy: f64,
    actor_opt: ModuleOptimizer,
    alpha_opt: Option<ModuleOptimizer>,
    updates: u64,
}

impl StochasticActorCritic {
    /// Builds the networks on `device` (seeded by `seed`) for `obs_dim` observations and actions
    /// in `action_space`, with the given aggregation rules.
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
        let actor = SquashedGaussianActor::new(
            obs_dim,
            &config.hidden,
            &action_space.low,
            &action_space.high,
            config.activation,
            &mut init_rng,
            device,
        );
        let critics = Critics::new(&config, (obs_dim, act_dim), seed, device, target_rule, actor_rule);
        let (initial_alpha, target_entropy, learned) = match config.temperature {
            Temperature::Fixed { alpha } => (alpha, 0.0, false),
            Temperature::Learned {
                initial,
                target_entropy,
            } => (initial, target_entropy.unwrap_or(-(act_dim as f64)), true),
        };
        let log_alpha = LogAlpha {
            value: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![initial_alpha.max(1e-12).ln() as f32], [1]),
                device,
            )),
        };
        Self {
            actor_eval: actor.valid(),
            actor,
            critics,
            log_alpha,
            target_entropy,
            actor_opt: adam(),
            alpha_opt: learned.then(adam),
            updates: 0,
            device: device.clone(),
            obs_dim,
            act_dim,
            config,
        }
    }

    /// Current temperature.
    pub fn alpha(&self) -> f64 {
        if matches!(self.config.temperature, Temperature::Fixed { alpha } if alpha == 0.0) {
            return 0.0;
        }
        scalar(self.log_alpha.value.val().without_autodiff()).exp()
    }

    /// This update's temperature: read on the host where that is free, left on the device on
    /// a GPU (reading it would make every update wait for the previous one).
    fn update_alpha(&self) -> Alpha {
        let fixed = matches!(self.config.temperature, Temperature::Fixed { .. });
        if fixed || bc3_core::device::is_cpu(&self.device) {
            Alpha::Host(self.alpha())
        } else {
            Alpha::Device(Box::new(self.log_alpha.value.val().without_autodiff().detach()))
        }
    }
}

impl Agent for StochasticActorCritic {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn act(&mut self, obs: &[f64], explore: bool) -> Vec<f32> {
        let inner = self.device.clone().inner();
        let obs = obs_row(obs, &inner);
        let action = if explore {
            let eps = normal(&mut self.critics.noise_rng, 1, self.act_dim, 1.0, &inner);
            self.actor_eval.sample(obs, eps).action
        } else {
            self.actor_eval.deterministic(obs)
        };
        action.into_data().iter::<f32>().collect()
    }

    fn update(&mut self, buffer: &ReplayBuffer) -> PendingMetrics {
        let c = &self.config;
        let (k, n, gamma) = (c.members, c.batch_size, c.gamma);
        let alpha = self.update_alpha();
        let inner = self.device.clone().inner();

        // 1. Critics: bagged mini-batches, target without autodiff.
        let batch = timed(Phase::BufferSample, || {
            buffer.sample(c.bagging, k, n, &mut self.critics.sample_rng, &self.device)
        });
        let y = timed(Phase::TargetValues, || {
            let rows = batch.obs.dims()[0];
            let eps = normal(&mut self.critics.noise_rng, rows, self.act_dim, 1.0, &inner);
            self.critics.soft_target(&self.actor_eval, &batch, eps, &alpha, gamma)
        });
        let (critic_loss_sum, q_mean) = self.critics.regress(&batch, y, c.critic_lr);

        // 2. Actor on the critic batch's rows or a fresh one (`actor_batch`); the critics are
        //    frozen (no weight gradients).
        let obs = self.critics.actor_obs(c.actor_batch, &batch, buffer, &self.device);
        let (log_prob, actor_loss_value, grads) = timed(Phase::ActorForwardBackward, || {
            let eps = normal(&mut self.critics.noise_rng, n, self.act_dim, 1.0, &self.device);
            let pi = self.actor.sample(obs.clone(), eps);
            let v = self.critics.actor_value(obs, pi.action);
            let log_prob = pi.log_prob;
            let actor_loss = (alpha.scale(log_prob.clone()) - v).mean();
            let actor_loss_value = actor_loss.clone().without_autodiff();
            let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
            (log_prob, actor_loss_value, grads)
        });
        timed(Phase::Optimiser, || {
            // The acting copy shares the weights' buffers: release it first (rebuilt below).
            drop(self.actor_eval.take());
            let actor = self.actor.take();
            self.actor = self.actor_opt.step(c.actor_lr, actor, grads);
        });
        timed(Phase::TargetUpdate, || self.actor_eval = self.actor.valid());

        // 3. Temperature.
        let (mean_log_prob, alpha_grads) = timed(Phase::Temperature, || {
            let mean_log_prob = log_prob.clone().without_autodiff().mean();
            let grads = self.alpha_opt.is_some().then(|| {
                let target = log_prob.without_autodiff().detach() + self.target_entropy;
                let loss = (self.log_alpha.value.val() * target.autodiff()).mean().neg();
                let value = loss.clone().without_autodiff();
                (value, GradientsParams::from_grads(loss.backward(), &self.log_alpha))
            });
            (mean_log_prob, grads)
        });
        let alpha_loss = match (self.alpha_opt.as_mut(), alpha_grads) {
            (Some(opt), Some((value, grads))) => {
                let _t = time(Phase::Optimiser);
                self.log_alpha = opt.step(c.alpha_lr, self.log_alpha.clone(), grads);
                Some(value)
            }
            _ => None,
        };

        // 4. Target critics.
        self.critics.update_target(c.tau);
        self.updates += 1;

        PendingMetrics {
            critic_loss_sum,
            members: k,
            q_mean,
            actor_loss: Some(actor_loss_value),
            alpha_loss,
            alpha: Some(alpha),
            mean_log_prob: Some(mean_log_prob),
        }
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save_state(&self) -> AgentState {
        let mut state = AgentState::new(&self.config, self.obs_dim, self.act_dim, self.updates);
        self.critics.save(&mut state);
        state.modules.insert("actor".into(), module_bytes(&self.actor));
        state.modules.insert("log_alpha".into(), module_bytes(&self.log_alpha));
        state
            .optimizers
            .insert("actor".into(), optimizer_bytes(&self.actor_opt));
        if let Some(opt) = &self.alpha_opt {
            state.optimizers.insert("alpha".into(), optimizer_bytes(opt));
        }
        state
    }

    fn load_state(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        state.check_fits(&self.config, self.obs_dim, self.act_dim)?;
        self.critics.load(state)?;
        self.actor = load_module(self.actor.clone(), "actor", state)?;
        self.log_alpha = load_module(self.log_alpha.clone(), "log_alpha", state)?;
        self.actor_opt = load_optimizer(adam(), "actor", state)?;
        if self.alpha_opt.is_some() {
            self.alpha_opt = Some(load_optimizer(adam(), "alpha", state)?);
        }
        self.actor_eval = self.actor.valid();
        self.updates = state.updates;
        Ok(())
    }

    fn estimate_values(&self, obs: &[f32], actions: &[f32], n: usize) -> Vec<f64> {
        self.critics.estimate(obs, actions, n, &self.device.clone().inner())
    }

    fn rollout_policy(&self) -> Box<dyn BatchPolicy> {
        Box::new(SampledPolicy {
            actor: self.actor_eval.clone(),
            device: self.device.clone().inner(),
            act_dim: self.act_dim,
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
        self.alpha()
    }
}

/// The squashed-Gaussian policy sampled with given noise (bias rollouts).
#[derive(Clone)]
struct SampledPolicy {
    actor: SquashedGaussianActor,
    device: Device,
    act_dim: usize,
}

impl BatchPolicy for SampledPolicy {
    fn noise_dim(&self) -> usize {
        self.act_dim
    }

    fn act(&mut self, obs: &[f32], n: usize, noise: &[f32]) -> (Vec<f32>, Vec<f64>) {
        let s = self
            .actor
            .sample(rows(obs, n, &self.device), rows(noise, n, &self.device));
        (s.action.into_data().iter::<f32>().collect(), to_f64(s.log_prob))
    }

    fn boxed_clone(&self) -> Box<dyn BatchPolicy> {
        Box::new(self.clone())
    }
}
