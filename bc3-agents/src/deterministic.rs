//! The deterministic-actor family: TD3 and DDPG differ only by config.
//!
//! One update, top to bottom (the TD3 authors' `TD3.py` order):
//! 1. critics: `a' = clip(mu'(s') + clip(eps, -c, c))` (target smoothing, TD3 only), target
//!    `y = r + gamma (1 - d) agg_k Q'_k(s', a')` without autodiff, regress every member;
//! 2. every `policy_delay` updates: actor maximises `agg_k Q_k(s, mu(s))` (TD3: Q_1), then
//!    Polyak for actor and critic targets.

use bc3_core::phase::{Phase, timed};
use std::collections::BTreeMap;

use bc3_core::{
    DeterministicActor, NamedTensor, NamedTensorError, PolicyShape, ReplayBuffer, TakeWeights, soft_update,
};
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::actor_critic::{ActorCritic, Family, Shared, TrainedActor};
use crate::agent::{BatchPolicy, PendingMetrics, rows};
use crate::checkpoint::{AgentState, CheckpointError, load_module, module_bytes};
use crate::config::AgentConfig;
use crate::noise::normal;

/// TD3 / DDPG: deterministic tanh actor with a target copy, K-member critic ensemble.
pub type DeterministicActorCritic = ActorCritic<Deterministic>;

/// The deterministic family's own state: the actor and its Polyak target.
pub struct Deterministic {
    actor: TrainedActor<DeterministicActor>,
    /// The actor's Polyak average, without autodiff (the critics' targets act with it).
    actor_target: DeterministicActor,
}

/// `tanh(net(obs))` in `[-1, 1]`, before scaling to the bounds.
fn normalized(actor: &DeterministicActor, obs: Tensor<2>) -> Tensor<2> {
    actor.net.forward(obs).tanh()
}

impl Family for Deterministic {
    fn new(_config: &AgentConfig, shape: PolicyShape, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let actor = DeterministicActor::new(shape, rng, device);
        Self {
            actor_target: actor.valid(),
            actor: TrainedActor::new(actor),
        }
    }

    fn act(&mut self, shared: &mut Shared, obs: Tensor<2>, explore: bool) -> Tensor<2> {
        let sigma = shared.config.exploration_noise;
        let mut y = normalized(&self.actor.eval, obs);
        if explore && sigma > 0.0 {
            let noise = normal(&mut shared.critics.noise_rng, 1, shared.act_dim, sigma, &y.device());
            y = (y + noise).clamp(-1.0, 1.0);
        }
        self.actor.eval.scaling.apply(y)
    }

    fn update(&mut self, shared: &mut Shared, buffer: &ReplayBuffer) -> PendingMetrics {
        let c = &shared.config;
        let (k, n, gamma) = (c.members, c.batch_size, c.gamma);
        let critics = &mut shared.critics;
        let inner = shared.device.clone().inner();

        // 1. Critics, with target-policy smoothing (TD3) on the target actor's actions.
        let batch = timed(Phase::BufferSample, || {
            buffer.sample(c.bagging, k, n, &mut critics.sample_rng, &shared.device)
        });
        let y = timed(Phase::TargetValues, || {
            let rows = batch.obs.dims()[0];
            let mut y_next = normalized(&self.actor_target, batch.next_obs.clone().without_autodiff());
            if c.target_noise > 0.0 {
                let eps = normal(&mut critics.noise_rng, rows, shared.act_dim, c.target_noise, &inner)
                    .clamp(-c.target_noise_clip, c.target_noise_clip);
                y_next = (y_next + eps).clamp(-1.0, 1.0);
            }
            let next_actions = self.actor_target.scaling.apply(y_next);
            critics.target_side().target(&batch, next_actions, gamma)
        });
        let (critic_loss_sum, q_mean) = critics.regress(&batch, y, c.critic_lr);

        // 2. Delayed actor and target updates.
        let mut actor_loss_value = None;
        if shared.updates.is_multiple_of(c.policy_delay as u64) {
            let obs = critics.actor_obs(c.actor_batch, &batch, buffer, &shared.device);
            let grads = timed(Phase::ActorForwardBackward, || {
                let actor_loss = critics
                    .actor_value(obs.clone(), self.actor.online.forward(obs))
                    .mean()
                    .neg();
                actor_loss_value = Some(actor_loss.clone().without_autodiff());
                GradientsParams::from_grads(actor_loss.backward(), &self.actor.online)
            });
            self.actor.step(c.actor_lr, grads);
            timed(Phase::TargetUpdate, || {
                let target = self.actor_target.take();
                self.actor_target = soft_update(target, &self.actor.online, c.tau);
            });
            critics.update_target(c.tau);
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

    fn save(&self, state: &mut AgentState) {
        self.actor.save(state);
        state
            .modules
            .insert("actor_target".into(), module_bytes(&self.actor_target));
    }

    fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        self.actor.load(state)?;
        self.actor_target = load_module(self.actor_target.clone(), "actor_target", state)?;
        Ok(())
    }

    fn rollout_policy(&self, shared: &Shared) -> Box<dyn BatchPolicy> {
        Box::new(NoiseFreePolicy {
            actor: self.actor.eval.clone(),
            device: shared.device.clone().inner(),
        })
    }

    fn actor_tensors(&self) -> Vec<NamedTensor> {
        self.actor.tensors()
    }

    fn load_actor_tensors(&mut self, given: &BTreeMap<String, &NamedTensor>) -> Result<(), NamedTensorError> {
        self.actor.load_tensors(given)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actor_critic::polyak_sites::{assert_fourth_update_blends, flat};

    /// DDPG and TD3 move the actor's and the critics' targets towards the online networks at
    /// each target update (TD3's 4th update is one, with its policy delay of 2): online and
    /// target swapped at either call site fails here.
    #[test]
    fn target_updates_blend_the_online_actor_and_critics_into_their_targets() {
        for config in [AgentConfig::ddpg(), AgentConfig::td3()] {
            assert_fourth_update_blends::<Deterministic>(config, |f| {
                vec![("actor", flat(&f.actor_target), flat(&f.actor.online))]
            });
        }
    }
}
