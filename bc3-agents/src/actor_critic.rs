//! The one agent all four algorithms are: the critic side every family shares ([`Shared`]) plus
//! a family's actor and update ([`Family`]), behind one [`Agent`] impl. SAC and BC3 are
//! [`crate::StochasticActorCritic`], TD3 and DDPG [`crate::DeterministicActorCritic`].

use bc3_core::phase::{Phase, timed};
use bc3_core::seeding::{self, Stream};
use std::collections::BTreeMap;

use bc3_core::{
    Aggregate, BoxSpace, NamedTensor, NamedTensorError, PolicyShape, ReplayBuffer, TakeWeights, load_named_tensors,
};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::agent::{Agent, BatchPolicy, PendingMetrics, obs_row};
use crate::checkpoint::{AgentState, CheckpointError, load_module, load_optimizer, module_bytes, optimizer_bytes};
use crate::config::AgentConfig;
use crate::critics::{Critics, adam};

/// What every family's update reads and writes besides its own actor: the config, the
/// dimensions, the critic ensemble (with the sampling and noise streams) and the update count.
pub struct Shared {
    /// The agent's configuration.
    pub config: AgentConfig,
    /// Where the networks live (autodiff on top of the backend).
    pub device: Device,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// The K critics, their targets, rules and streams.
    pub critics: Critics,
    /// Gradient updates done so far, counting the one in progress.
    pub updates: u64,
}

/// A family's own part of the agent: its actor(s), their optimisers and its update.
pub trait Family: Sized + Send {
    /// Builds the actor side: networks of `shape` (the config's widths, the env's bounds),
    /// weights drawn from `rng` (the run's actor-init stream).
    fn new(config: &AgentConfig, shape: PolicyShape, rng: &mut ChaCha8Rng, device: &Device) -> Self;

    /// The action for `obs` `[1, obs_dim]` (inner device): explored or deterministic.
    fn act(&mut self, shared: &mut Shared, obs: Tensor<2>, explore: bool) -> Tensor<2>;

    /// One gradient update (`shared.updates` already counts it).
    fn update(&mut self, shared: &mut Shared, buffer: &ReplayBuffer) -> PendingMetrics;

    /// Adds the actor side's modules and optimisers to `state`.
    fn save(&self, state: &mut AgentState);

    /// Restores what [`Family::save`] stored.
    fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError>;

    /// A frozen copy of the policy the critics evaluate (see [`Agent::rollout_policy`]).
    fn rollout_policy(&self, shared: &Shared) -> Box<dyn BatchPolicy>;

    /// The online actor's parameters under `actor.*`.
    fn actor_tensors(&self) -> Vec<NamedTensor>;

    /// Sets the online actor's parameters named in `given` (checked against
    /// [`Family::actor_tensors`] by the caller), refreshing its acting copy; its target, if
    /// any, stays (it follows by Polyak averaging).
    fn load_actor_tensors(&mut self, given: &BTreeMap<String, &NamedTensor>) -> Result<(), NamedTensorError>;

    /// Entropy temperature of the soft return (0 without entropy).
    fn entropy_coef(&self) -> f64;
}

/// An off-policy actor-critic: the shared critic side and one family's actor.
pub struct ActorCritic<F> {
    shared: Shared,
    family: F,
}

impl<F: Family> ActorCritic<F> {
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
        let shape = PolicyShape {
            obs_dim,
            hidden: &config.hidden,
            low: &action_space.low,
            high: &action_space.high,
            activation: config.activation,
        };
        let family = F::new(&config, shape, &mut init_rng, device);
        let critics = Critics::new(&config, (obs_dim, act_dim), seed, device, target_rule, actor_rule);
        let shared = Shared {
            config,
            device: device.clone(),
            obs_dim,
            act_dim,
            critics,
            updates: 0,
        };
        Self { shared, family }
    }

    /// The family's own state (its actor, temperature, ...).
    pub fn family(&self) -> &F {
        &self.family
    }
}

impl<F: Family> Agent for ActorCritic<F> {
    fn name(&self) -> &str {
        &self.shared.config.name
    }

    fn act(&mut self, obs: &[f64], explore: bool) -> Vec<f32> {
        let obs = obs_row(obs, &self.shared.device.clone().inner());
        let action = self.family.act(&mut self.shared, obs, explore);
        action.into_data().iter::<f32>().collect()
    }

    fn update(&mut self, buffer: &ReplayBuffer) -> PendingMetrics {
        self.shared.updates += 1;
        self.family.update(&mut self.shared, buffer)
    }

    fn updates(&self) -> u64 {
        self.shared.updates
    }

    fn save_state(&self) -> AgentState {
        let s = &self.shared;
        let mut state = AgentState::new(&s.config, s.obs_dim, s.act_dim, s.updates);
        s.critics.save(&mut state);
        self.family.save(&mut state);
        state
    }

    fn load_state(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        let s = &mut self.shared;
        state.check_fits(&s.config, s.obs_dim, s.act_dim)?;
        s.critics.load(state)?;
        self.family.load(state)?;
        s.updates = state.updates;
        Ok(())
    }

    fn critic_estimates(&self, obs: &[f32], actions: &[f32], n: usize) -> crate::agent::CriticEstimates {
        let inner = self.shared.device.clone().inner();
        self.shared.critics.estimate(obs, actions, n, &inner)
    }

    fn rollout_policy(&self) -> Box<dyn BatchPolicy> {
        self.family.rollout_policy(&self.shared)
    }

    fn gamma(&self) -> f64 {
        self.shared.config.gamma
    }

    fn entropy_coef(&self) -> f64 {
        self.family.entropy_coef()
    }

    fn named_tensors(&self) -> Vec<NamedTensor> {
        let mut out = self.family.actor_tensors();
        out.extend(bc3_core::named_tensors("critic", &self.shared.critics.online));
        out
    }

    fn load_named_tensors(&mut self, tensors: &[NamedTensor]) -> Result<(), NamedTensorError> {
        let given: BTreeMap<String, &NamedTensor> = tensors.iter().map(|t| (t.name.clone(), t)).collect();
        // Everything is checked before anything is set, so a refused call changes nothing.
        let current: BTreeMap<String, NamedTensor> =
            self.named_tensors().into_iter().map(|t| (t.name.clone(), t)).collect();
        let unknown: Vec<String> = given.keys().filter(|n| !current.contains_key(*n)).cloned().collect();
        if !unknown.is_empty() {
            return Err(NamedTensorError::Unknown(unknown));
        }
        for (name, new) in &given {
            let expected = &current[name].shape;
            if &new.shape != expected {
                return Err(NamedTensorError::Shape {
                    name: name.clone(),
                    given: new.shape.clone(),
                    expected: expected.clone(),
                });
            }
        }
        let (online, _) = load_named_tensors("critic", self.shared.critics.online.clone(), &given)?;
        self.family.load_actor_tensors(&given)?;
        self.shared.critics.online = online;
        Ok(())
    }
}

/// A trained actor: the autodiff module, its no-autodiff acting copy (refreshed after every
/// step) and its Adam, stored in checkpoints under `actor`.
pub struct TrainedActor<A> {
    /// The module the actor loss differentiates.
    pub online: A,
    /// The same weights without autodiff (acting, targets, rollouts).
    pub eval: A,
    opt: ModuleOptimizer,
}

impl<A: Module + TakeWeights> TrainedActor<A> {
    /// Wraps a freshly built actor with a fresh Adam.
    pub fn new(online: A) -> Self {
        Self {
            eval: online.valid(),
            online,
            opt: adam(),
        }
    }

    /// One Adam step along `grads`, then the acting copy refreshed.
    pub fn step(&mut self, lr: f64, grads: GradientsParams) {
        timed(Phase::Optimiser, || {
            // The acting copy shares the weights' buffers: release it first (rebuilt below).
            drop(self.eval.take());
            let online = self.online.take();
            self.online = self.opt.step(lr, online, grads);
        });
        timed(Phase::TargetUpdate, || self.eval = self.online.valid());
    }

    /// Adds the actor and its optimiser to `state`.
    pub fn save(&self, state: &mut AgentState) {
        state.modules.insert("actor".into(), module_bytes(&self.online));
        state.optimizers.insert("actor".into(), optimizer_bytes(&self.opt));
    }

    /// Restores what [`TrainedActor::save`] stored.
    pub fn load(&mut self, state: &AgentState) -> Result<(), CheckpointError> {
        self.online = load_module(self.online.clone(), "actor", state)?;
        self.opt = load_optimizer(adam(), "actor", state)?;
        self.eval = self.online.valid();
        Ok(())
    }

    /// The online actor's parameters under `actor.*`.
    pub fn tensors(&self) -> Vec<NamedTensor> {
        bc3_core::named_tensors("actor", &self.online)
    }

    /// Sets the online actor's parameters named `actor.*` in `given`, then its acting copy.
    pub fn load_tensors(&mut self, given: &BTreeMap<String, &NamedTensor>) -> Result<(), NamedTensorError> {
        let (online, _) = load_named_tensors("actor", self.online.clone(), given)?;
        self.online = online;
        self.eval = self.online.valid();
        Ok(())
    }
}

/// Test support for the Polyak call sites of both families: a small agent on random
/// transitions, and the check that a target moved to `(1 - tau) target + tau online`.
#[cfg(test)]
pub(crate) mod polyak_sites {
    use super::*;
    use bc3_core::Transition;

    impl<F> ActorCritic<F> {
        /// The critic side (online ensemble and its target).
        pub(crate) fn critics(&self) -> &Critics {
            &self.shared.critics
        }
    }

    /// A `config` agent with 16 x 16 networks and batch 32 (on flex) for 3 observations and 2
    /// actions in [-1, 1], with a buffer of 300 random transitions.
    pub(crate) fn small<F: Family>(mut config: AgentConfig) -> (ActorCritic<F>, ReplayBuffer) {
        config.hidden = vec![16, 16];
        config.batch_size = 32;
        let device = bc3_core::device_by_name("flex").expect("flex");
        let space = BoxSpace::new(vec![-1.0; 2], vec![1.0; 2]);
        let (target, actor) = (
            Box::new(config.target_rule.clone()),
            Box::new(config.actor_rule.clone()),
        );
        let agent = ActorCritic::<F>::new(config, 3, &space, 5, &device, target, actor);
        let mut buffer = ReplayBuffer::new(300, 3, 2, false);
        let value = |i: usize, j: usize| ((i * 31 + j * 17) % 97) as f64 / 48.5 - 1.0;
        for i in 0..300 {
            let obs: Vec<f64> = (0..3).map(|j| value(i, j)).collect();
            let next_obs: Vec<f64> = (0..3).map(|j| value(i + 1, j)).collect();
            let action: Vec<f32> = (0..2).map(|j| value(i, j + 3) as f32).collect();
            buffer.push(Transition {
                obs: &obs,
                action: &action,
                reward: value(i, 7),
                next_obs: &next_obs,
                terminated: i % 50 == 49,
                state: None,
            });
        }
        (agent, buffer)
    }

    /// A module's parameters, flattened in visit order.
    pub(crate) fn flat<M: Module>(m: &M) -> Vec<f32> {
        bc3_core::named_tensors("m", m)
            .into_iter()
            .flat_map(|t| t.data)
            .collect()
    }

    /// Runs 3 updates of a small `config` agent and then a 4th (a target update for policy
    /// delays 1 and 2), and asserts that each target moved to `(1 - tau) target + tau online`:
    /// the critics' and those `family_targets` names (`(name, target, online)`, flattened).
    pub(crate) fn assert_fourth_update_blends<F: Family>(
        config: AgentConfig,
        family_targets: impl Fn(&F) -> Vec<(&'static str, Vec<f32>, Vec<f32>)>,
    ) {
        let (tau, name) = (config.tau, config.name.clone());
        let (mut agent, buffer) = small::<F>(config);
        for _ in 0..3 {
            agent.update(&buffer);
        }
        let targets = |a: &ActorCritic<F>| {
            let mut all = vec![("critic", flat(&a.critics().target), flat(&a.critics().online))];
            all.extend(family_targets(a.family()));
            all
        };
        let before = targets(&agent);
        agent.update(&buffer);
        for ((what, old, _), (_, new, online)) in before.iter().zip(targets(&agent)) {
            assert_blended(old, &online, &new, tau, &format!("{name} {what} target"));
        }
    }

    /// Asserts that `new_target` is `(1 - tau) old_target + tau online` to the bit, in the
    /// blend's own f32 arithmetic. The three must differ, so that online and target swapped
    /// at a call site (or the blend skipped) cannot pass.
    pub(crate) fn assert_blended(old_target: &[f32], online: &[f32], new_target: &[f32], tau: f64, what: &str) {
        assert_eq!(old_target.len(), online.len(), "{what}: shapes");
        let differ = old_target.iter().zip(online).filter(|(t, s)| t != s).count();
        assert!(differ > online.len() / 2, "{what}: online and target must differ");
        let (keep, take) = ((1.0 - tau) as f32, tau as f32);
        for (i, ((t, s), u)) in old_target.iter().zip(online).zip(new_target).enumerate() {
            assert_eq!(
                u.to_bits(),
                (t * keep + s * take).to_bits(),
                "{what}: parameter {i}: {u} is not (1 - {tau}) {t} + {tau} {s}"
            );
        }
    }
}
