//! The stochastic-actor family: SAC and BC3 (and REDQ-like rules) differ only by config.
//!
//! One update, top to bottom (CleanRL's `sac_continuous_action.py` order):
//! 1. critics: K mini-batches (bagging mode), `a' ~ pi(s')`, target `y = r + gamma (1 - d)
//!    (agg_k Q'_k(s', a') - alpha log pi(a'|s'))` without autodiff, regress every member;
//! 2. actor, on the critic batch (or a fresh one, `actor_batch`): minimise `alpha log pi(a|s) - agg_k Q_k(s, a)`;
//! 3. temperature (if learned): `-log_alpha (log pi + target_entropy)`;
//! 4. targets: Polyak towards the critics.

use bc3_core::phase::{Phase, time, timed};
use std::collections::BTreeMap;

use bc3_core::{NamedTensor, NamedTensorError, PolicyShape, ReplayBuffer, SquashedGaussianActor};
use burn::module::{Module, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand_chacha::ChaCha8Rng;

use crate::actor_critic::{ActorCritic, Family, Shared, TrainedActor};
use crate::agent::{Alpha, BatchPolicy, PendingMetrics, rows, to_f64};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::{AgentConfig, Temperature};
use crate::critics::{adam, scalar};
use crate::noise::normal;

/// SAC / BC3: squashed-Gaussian actor, K-member critic ensemble, entropy temperature.
pub type StochasticActorCritic = ActorCritic<Stochastic>;

/// `log alpha` as a one-parameter module, so that Adam can step it.
#[derive(Module, Debug)]
pub struct LogAlpha {
    /// `[1]`.
    pub value: Param<Tensor<1>>,
}

/// The stochastic family's own state: the squashed-Gaussian actor and the temperature.
pub struct Stochastic {
    actor: TrainedActor<SquashedGaussianActor>,
    temperature: Temperature,
    log_alpha: LogAlpha,
    target_entropy: f64,
    /// Adam of `log alpha` (learned temperature only).
    alpha_opt: Option<ModuleOptimizer>,
}

impl StochasticActorCritic {
    /// Current temperature.
    pub fn alpha(&self) -> f64 {
        self.family().alpha()
    }
}

impl Stochastic {
    /// Current temperature.
    pub fn alpha(&self) -> f64 {
        if matches!(self.temperature, Temperature::Fixed { alpha } if alpha == 0.0) {
            return 0.0;
        }
        scalar(self.log_alpha.value.val().without_autodiff()).exp()
    }

    /// This update's temperature: read on the host where that is free, left on the device on
    /// a GPU (reading it would make every update wait for the previous one).
    fn update_alpha(&self, device: &Device) -> Alpha {
        let fixed = matches!(self.temperature, Temperature::Fixed { .. });
        if fixed || bc3_core::device::is_cpu(device) {
            Alpha::Host(self.alpha())
        } else {
            Alpha::Device(Box::new(self.log_alpha.value.val().without_autodiff().detach()))
        }
    }
}

impl Family for Stochastic {
    fn new(config: &AgentConfig, shape: PolicyShape, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let actor = SquashedGaussianActor::new(shape, rng, device);
        let (initial_alpha, target_entropy, learned) = match config.temperature {
            Temperature::Fixed { alpha } => (alpha, 0.0, false),
            Temperature::Learned {
                initial,
                target_entropy,
            } => (initial, target_entropy.unwrap_or(-(shape.act_dim() as f64)), true),
        };
        let log_alpha = LogAlpha {
            value: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![initial_alpha.max(1e-12).ln() as f32], [1]),
                device,
            )),
        };
        Self {
            actor: TrainedActor::new(actor),
            temperature: config.temperature,
            log_alpha,
            target_entropy,
            alpha_opt: learned.then(adam),
        }
    }

    fn act(&mut self, shared: &mut Shared, obs: Tensor<2>, explore: bool) -> Tensor<2> {
        if explore {
            let eps = normal(&mut shared.critics.noise_rng, 1, shared.act_dim, 1.0, &obs.device());
            self.actor.eval.sample(obs, eps).action
        } else {
            self.actor.eval.deterministic(obs)
        }
    }

    fn update(&mut self, shared: &mut Shared, buffer: &ReplayBuffer) -> PendingMetrics {
        let c = &shared.config;
        let (k, n, gamma) = (c.members, c.batch_size, c.gamma);
        let critics = &mut shared.critics;
        let alpha = self.update_alpha(&shared.device);
        let inner = shared.device.clone().inner();

        // 1. Critics: bagged mini-batches, target without autodiff.
        let batch = timed(Phase::BufferSample, || {
            buffer.sample(c.bagging, k, n, &mut critics.sample_rng, &shared.device)
        });
        let y = timed(Phase::TargetValues, || {
            let rows = batch.obs.dims()[0];
            let eps = normal(&mut critics.noise_rng, rows, shared.act_dim, 1.0, &inner);
            critics
                .target_side()
                .soft_target(&self.actor.eval, &batch, eps, &alpha, gamma)
        });
        let (critic_loss_sum, q_mean) = critics.regress(&batch, y, c.critic_lr);

        // 2. Actor on the critic batch's rows or a fresh one (`actor_batch`); the critics are
        //    frozen (no weight gradients).
        let obs = critics.actor_obs(c.actor_batch, &batch, buffer, &shared.device);
        let (log_prob, actor_loss_value, grads) = timed(Phase::ActorForwardBackward, || {
            let eps = normal(&mut critics.noise_rng, n, shared.act_dim, 1.0, &shared.device);
            let pi = self.actor.online.sample(obs.clone(), eps);
            let v = critics.actor_value(obs, pi.action);
            let log_prob = pi.log_prob;
            let actor_loss = (alpha.scale(log_prob.clone()) - v).mean();
            let actor_loss_value = actor_loss.clone().without_autodiff();
            let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor.online);
            (log_prob, actor_loss_value, grads)
        });
        self.actor.step(c.actor_lr, grads);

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
        critics.update_target(c.tau);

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

    fn save(&self, state: &mut AgentState) {
        self.actor.save(state);
        state.modules.insert("log_alpha".into(), module_bytes(&self.log_alpha));
        if let Some(opt) = &self.alpha_opt {
            state.optimizers.insert("alpha".into(), optimizer_bytes(opt));
        }
    }

    fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        self.actor.load(state)?;
        self.log_alpha = load_module(self.log_alpha.clone(), "log_alpha", state)?;
        if self.alpha_opt.is_some() {
            self.alpha_opt = Some(load_optimizer(adam(), "alpha", state)?);
        }
        Ok(())
    }

    fn rollout_policy(&self, shared: &Shared) -> Box<dyn BatchPolicy> {
        Box::new(SampledPolicy {
            actor: self.actor.eval.clone(),
            device: shared.device.clone().inner(),
            act_dim: shared.act_dim,
        })
    }

    fn actor_tensors(&self) -> Vec<NamedTensor> {
        self.actor.tensors()
    }

    fn load_actor_tensors(&mut self, given: &BTreeMap<String, &NamedTensor>) -> Result<(), NamedTensorError> {
        self.actor.load_tensors(given)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actor_critic::polyak_sites::assert_fourth_update_blends;

    /// SAC and BC3 move the critics' target towards the online ensemble at every update:
    /// online and target swapped at the call site fails here.
    /// A rule that names itself as told (and averages).
    struct Named(&'static str);

    impl bc3_core::Aggregate for Named {
        fn aggregate(&self, q: Tensor<2>, _ctx: &mut bc3_core::AggregateCtx) -> Tensor<1> {
            q.mean_dim(0).squeeze_dim(0)
        }
        fn name(&self) -> String {
            self.0.into()
        }
    }

    /// A checkpoint records its rules' own names and loads only into an agent whose rules name
    /// themselves alike: the same config string computing another rule is refused, both named.
    #[test]
    fn a_checkpoint_loads_only_into_an_agent_whose_rules_name_themselves_alike() {
        use crate::agent::Agent;
        let device = bc3_core::device_by_name("flex").expect("flex");
        let space = bc3_core::BoxSpace::new(vec![-1.0], vec![1.0]);
        let config = AgentConfig {
            hidden: vec![8],
            batch_size: 4,
            ..AgentConfig::bc3()
        };
        let make = |target: &'static str| {
            crate::actor_critic::ActorCritic::<Stochastic>::new(
                config.clone(),
                3,
                &space,
                0,
                &device,
                Box::new(Named(target)),
                Box::new(Named("mean")),
            )
        };
        let state = make("rule-a").save_state();
        assert_eq!(state.rules.get("target").map(String::as_str), Some("rule-a"));
        assert_eq!(state.rules.get("actor").map(String::as_str), Some("mean"));
        make("rule-a").load_state(&state).expect("the same rule loads");
        let err = make("rule-b").load_state(&state).expect_err("another rule").to_string();
        assert!(err.contains("'rule-a'") && err.contains("'rule-b'"), "{err}");
    }

    #[test]
    fn every_update_blends_the_online_critics_into_their_target() {
        for config in [AgentConfig::sac(), AgentConfig::bc3()] {
            assert_fourth_update_blends::<Stochastic>(config, |_| Vec::new());
        }
    }
}
