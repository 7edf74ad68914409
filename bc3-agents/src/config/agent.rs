//! Agent configuration: SAC, BC3, TD3 and DDPG are presets of this one struct.

use bc3_core::{Activation, AggregateRule, BaggingMode};
use serde::{Deserialize, Serialize};

/// Which policy family learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActorKind {
    /// Tanh-squashed Gaussian with an entropy bonus (SAC, BC3).
    Stochastic,
    /// Deterministic tanh policy with Gaussian exploration noise (TD3, DDPG).
    Deterministic,
}

/// The entropy temperature alpha of the stochastic family.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "lowercase", deny_unknown_fields)]
pub enum Temperature {
    /// A constant alpha (BC3).
    Fixed {
        /// The constant.
        alpha: f64,
    },
    /// alpha learned so that the policy entropy tracks a target (SAC v2).
    Learned {
        /// Starting alpha.
        initial: f64,
        /// Target entropy; `None` means `-act_dim`.
        target_entropy: Option<f64>,
    },
}

/// Which observations the actor step trains on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActorBatch {
    /// The rows the critics were just regressed on (SAC's softlearning, SB3, CleanRL and the
    /// TD3 authors' code). With independent (bagged) batches: member 0's N rows. The K
    /// batches are i.i.d., so any member's rows are an unbiased mini-batch, and N rows keep the
    /// actor step the size of SAC's, so that a BC3-vs-SAC comparison changes only the critics.
    Critic,
    /// A fresh mini-batch of N rows drawn for the actor step alone.
    Fresh,
}

/// Everything that distinguishes one off-policy agent from another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Display name (`sac`, `bc3`, ...), also in run directories.
    pub name: String,
    /// Policy family.
    pub actor: ActorKind,
    /// Critic ensemble size K.
    pub members: usize,
    /// How each member's mini-batch is drawn.
    pub bagging: BaggingMode,
    /// Rule over the K target critics in the Bellman target.
    pub target_rule: AggregateRule,
    /// Rule over the K critics in the actor's objective.
    pub actor_rule: AggregateRule,
    /// Hidden widths of actor and critics.
    pub hidden: Vec<usize>,
    /// Hidden nonlinearity.
    pub activation: Activation,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Critic Adam learning rate.
    pub critic_lr: f64,
    /// Temperature Adam learning rate (learned temperature only).
    pub alpha_lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak coefficient of the target networks.
    pub tau: f64,
    /// Mini-batch size N per member.
    pub batch_size: usize,
    /// Entropy temperature (stochastic family).
    pub temperature: Temperature,
    /// Actor and target updates every this many critic updates (TD3: 2).
    pub policy_delay: usize,
    /// Std of the target-policy smoothing noise, in units of the action half-range (TD3: 0.2).
    pub target_noise: f64,
    /// Clip of that noise (TD3: 0.5).
    pub target_noise_clip: f64,
    /// Std of the exploration noise, in units of the action half-range (TD3/DDPG: 0.1).
    pub exploration_noise: f64,
    /// Which rows the actor step uses (every preset: `critic`, as its authors' code does).
    pub actor_batch: ActorBatch,
}

impl AgentConfig {
    /// SAC as its authors run it: K = 2, shared batch, min target and actor objective, learned
    /// temperature with target entropy `-act_dim`, Adam 3e-4, batch 256, tau 0.005.
    pub fn sac() -> Self {
        Self {
            name: "sac".into(),
            actor: ActorKind::Stochastic,
            members: 2,
            bagging: BaggingMode::Shared,
            target_rule: AggregateRule::Min,
            actor_rule: AggregateRule::Min,
            hidden: vec![256, 256],
            activation: Activation::Relu,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            temperature: Temperature::Learned {
                initial: 1.0,
                target_entropy: None,
            },
            policy_delay: 1,
            target_noise: 0.0,
            target_noise_clip: 0.0,
            exploration_noise: 0.0,
            actor_batch: ActorBatch::Critic,
        }
    }

    /// BC3 as the paper's Table 1: K = 5, one mini-batch per critic, mean target over all K
    /// target critics, actor maximises the mean, Adam 1e-4, fixed alpha 0.02. (The paper's text
    /// says alpha = 0.2; [`AgentConfig::bc3_text_alpha`] is that variant.) The paper does not
    /// say which batch its actor step uses; BC3 is built on SAC's code, which reuses the critic
    /// batch, so the actor trains on member 0's rows ([`ActorBatch::Critic`]).
    pub fn bc3() -> Self {
        Self {
            name: "bc3".into(),
            members: 5,
            bagging: BaggingMode::Independent,
            target_rule: AggregateRule::Mean,
            actor_rule: AggregateRule::Mean,
            actor_lr: 1e-4,
            critic_lr: 1e-4,
            temperature: Temperature::Fixed { alpha: 0.02 },
            ..Self::sac()
        }
    }

    /// BC3 with the alpha = 0.2 of the paper's text instead of Table 1's 0.02.
    pub fn bc3_text_alpha() -> Self {
        Self {
            temperature: Temperature::Fixed { alpha: 0.2 },
            ..Self::bc3()
        }
    }

    /// TD3 as its authors' implementation: K = 2, min target, actor maximises Q_1, target
    /// smoothing 0.2 clipped at 0.5, policy delay 2, exploration noise 0.1, Adam 3e-4.
    pub fn td3() -> Self {
        Self {
            name: "td3".into(),
            actor: ActorKind::Deterministic,
            members: 2,
            bagging: BaggingMode::Shared,
            target_rule: AggregateRule::Min,
            actor_rule: AggregateRule::First,
            temperature: Temperature::Fixed { alpha: 0.0 },
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            exploration_noise: 0.1,
            ..Self::sac()
        }
    }

    /// DDPG as in the TD3 authors' "OurDDPG": one critic, no smoothing, no delay.
    pub fn ddpg() -> Self {
        Self {
            name: "ddpg".into(),
            members: 1,
            target_rule: AggregateRule::First,
            policy_delay: 1,
            target_noise: 0.0,
            target_noise_clip: 0.0,
            ..Self::td3()
        }
    }

    /// The preset called `name` (`sac`, `bc3`, `bc3-text-alpha`, `td3`, `ddpg`).
    pub fn preset(name: &str) -> Option<Self> {
        Some(match name {
            "sac" => Self::sac(),
            "bc3" => Self::bc3(),
            "bc3-text-alpha" => Self::bc3_text_alpha(),
            "td3" => Self::td3(),
            "ddpg" => Self::ddpg(),
            _ => return None,
        })
    }

    /// Checks every field's range and the fields against each other, naming the first problem
    /// with its key (`agent.<field>`) and the allowed range.
    pub fn validate(&self) -> Result<(), String> {
        if self.members == 0 {
            return Err("agent.members = 0: must be >= 1".into());
        }
        self.target_rule
            .validate(self.members)
            .map_err(|e| format!("agent.target_rule: {e}"))?;
        self.actor_rule
            .validate(self.members)
            .map_err(|e| format!("agent.actor_rule: {e}"))?;
        for (key, value) in [("batch_size", self.batch_size), ("policy_delay", self.policy_delay)] {
            if value == 0 {
                return Err(format!("agent.{key} = 0: must be >= 1"));
            }
        }
        for (key, value) in [("tau", self.tau), ("gamma", self.gamma)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(format!("agent.{key} = {value}: must lie in [0, 1]"));
            }
        }
        for (key, value) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("agent.{key} = {value}: must be a finite number > 0"));
            }
        }
        for (key, value) in [
            ("target_noise", self.target_noise),
            ("target_noise_clip", self.target_noise_clip),
            ("exploration_noise", self.exploration_noise),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("agent.{key} = {value}: must be a finite number >= 0"));
            }
        }
        match self.temperature {
            Temperature::Fixed { alpha } if !(alpha.is_finite() && alpha >= 0.0) => {
                return Err(format!(
                    "agent.temperature.alpha = {alpha}: must be a finite number >= 0"
                ));
            }
            Temperature::Learned { initial, .. } if !(initial.is_finite() && initial > 0.0) => {
                return Err(format!(
                    "agent.temperature.initial = {initial}: must be a finite number > 0"
                ));
            }
            Temperature::Learned {
                target_entropy: Some(h),
                ..
            } if !h.is_finite() => {
                return Err(format!("agent.temperature.target_entropy = {h}: must be finite"));
            }
            _ => {}
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(format!(
                "agent.hidden = {:?}: must list one or more positive layer widths",
                self.hidden
            ));
        }
        Ok(())
    }
}
