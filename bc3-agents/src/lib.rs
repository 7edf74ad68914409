//! bc3-agents: learning on top of bc3-core. It depends on bc3-core only, never on concrete
//! environments, so an agent trains on anything that implements [`bc3_core::Env`].
//!
//! - [`trainer`]: the ONE off-policy loop ([`train`]).
//! - [`soft_ac`]: SAC and BC3 ([`SoftActorCritic`]); [`deterministic`]: TD3 and DDPG.
//! - [`config`]: [`AgentConfig`] presets; [`builder`]: [`AgentBuilder`] (custom rules plug in).
//! - [`events`]: typed events and the [`EventSink`] trait.

pub mod agent;
pub mod bias;
pub mod builder;
pub mod checkpoint;
pub mod config;
pub(crate) mod critic;
pub mod critics;
pub mod deterministic;
pub mod events;
pub(crate) mod noise;
pub mod run_config;
pub mod soft_ac;
pub mod trainer;

pub use agent::{Agent, UpdateMetrics};
pub use bias::{BatchPolicy, BiasConfig, BiasError, BiasReport, PairValue, measure_agent_bias, measure_bias};
pub use builder::{AgentBuilder, ConfigError};
pub use checkpoint::{AgentState, Checkpoint, CheckpointError, LoopState};
pub use config::{ActorBatch, ActorKind, AgentConfig, Temperature};
pub use deterministic::DeterministicActorCritic;
pub use events::{Event, EventSink, MemorySink, Rollout, SinkMarks};
pub use run_config::RunConfig;
pub use soft_ac::SoftActorCritic;
pub use trainer::{TrainError, TrainSummary, Trainer, TrainerConfig, evaluate, record_rollout, train};

/// The README's Rust snippets, compiled (and run, unless marked `no_run`) as doc-tests.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;
