//! Builds any configured agent; a user's own [`Aggregate`] replaces a rule here, without
//! touching the trainer.

use bc3_core::{Aggregate, AggregateRule, BoxSpace};
use burn::tensor::Device;

use crate::actor_critic::{ActorCritic, Family};
use crate::agent::Agent;
use crate::config::{ActorKind, AgentConfig};
use crate::deterministic::Deterministic;
use crate::stochastic::Stochastic;

/// A config that cannot make an agent.
#[derive(Debug, thiserror::Error)]
#[error("invalid agent config '{name}': {reason}")]
pub struct ConfigError {
    /// Config name.
    pub name: String,
    /// What is wrong.
    pub reason: String,
}

/// `AgentBuilder::new(config).target_rule(Box::new(MyRule)).build(obs_dim, &space, seed, &device)`.
pub struct AgentBuilder {
    config: AgentConfig,
    target_rule: Option<Box<dyn Aggregate>>,
    actor_rule: Option<Box<dyn Aggregate>>,
}

impl AgentBuilder {
    /// Starts from a config; its rules apply unless replaced.
    pub fn new(config: AgentConfig) -> Self {
        Self {
            config,
            target_rule: None,
            actor_rule: None,
        }
    }

    /// Replaces the Bellman-target aggregation with any rule.
    pub fn target_rule(mut self, rule: Box<dyn Aggregate>) -> Self {
        self.target_rule = Some(rule);
        self
    }

    /// Replaces the actor-objective aggregation with any rule.
    pub fn actor_rule(mut self, rule: Box<dyn Aggregate>) -> Self {
        self.actor_rule = Some(rule);
        self
    }

    /// Builds the agent for `obs_dim` observations and actions in `action_space`.
    pub fn build(
        mut self,
        obs_dim: usize,
        action_space: &BoxSpace,
        seed: u64,
        device: &Device,
    ) -> Result<Box<dyn Agent>, ConfigError> {
        let (target_rule, actor_rule) = (self.target_rule.take(), self.actor_rule.take());
        let c = &self.config;
        let err = |reason: String| ConfigError {
            name: c.name.clone(),
            reason,
        };
        c.validate().map_err(err)?;
        if !action_space.is_bounded() {
            return Err(err("the action space must be bounded to scale a tanh policy".into()));
        }
        // The config's rules, a registered one built once by its factory (a rule set on the
        // builder replaces the config's).
        let rule = |given: Option<Box<dyn Aggregate>>, configured: &AggregateRule, key: &str| match given {
            Some(rule) => Ok(rule),
            None => configured.resolve().map_err(|e| err(format!("agent.{key}: {e}"))),
        };
        let target = rule(target_rule, &c.target_rule, "target_rule")?;
        let actor = rule(actor_rule, &c.actor_rule, "actor_rule")?;
        let kind = c.actor;
        Ok(match kind {
            ActorKind::Stochastic => self.into_agent::<Stochastic>(obs_dim, action_space, seed, device, target, actor),
            ActorKind::Deterministic => {
                self.into_agent::<Deterministic>(obs_dim, action_space, seed, device, target, actor)
            }
        })
    }

    /// The agent of family `F` (the config validated) with the given rules.
    fn into_agent<F: Family + 'static>(
        self,
        obs_dim: usize,
        space: &BoxSpace,
        seed: u64,
        device: &Device,
        target: Box<dyn Aggregate>,
        actor: Box<dyn Aggregate>,
    ) -> Box<dyn Agent> {
        Box::new(ActorCritic::<F>::new(
            self.config,
            obs_dim,
            space,
            seed,
            device,
            target,
            actor,
        ))
    }
}
