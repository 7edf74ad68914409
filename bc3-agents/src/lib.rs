//! bc3-agents: learning on top of bc3-core. It depends on bc3-core only, never on concrete
//! environments, so an agent trains on anything that implements [`bc3_core::Env`].
//!
//! Modules in reading order (each uses only those before it):
//! - [`config`]: every configuration ([`AgentConfig`] presets, [`TrainerConfig`], [`BiasConfig`], [`RunConfig`]);
//! - [`provenance`]: what produced an artefact ([`Provenance`]: build, kernel code path, CPU);
//! - [`checkpoint`]: the typed state of a run on disk;
//! - [`agent`]: the [`Agent`] interface the trainer drives, [`BatchPolicy`] and what the critics
//!   answer ([`CriticEstimates`]); `noise`: Gaussian noise from a run's streams;
//! - `critics`: the critic side both families share ([`TargetCritics`], [`target_values`]);
//!   [`actor_critic`]: the one [`Agent`] impl, [`ActorCritic`], over a [`Family`]; [`stochastic`]: SAC and BC3
//!   ([`StochasticActorCritic`]); [`deterministic`]: TD3 and DDPG ([`DeterministicActorCritic`]);
//!   [`builder`]: [`AgentBuilder`] (custom aggregation rules plug in here);
//! - [`bias`]: the estimation-bias experiment; [`events`]: typed events and [`EventSink`];
//!   [`rollout`]: evaluation episodes and recorded rollouts;
//! - [`theory`]: the paper's theorems on finite MDPs (tabular agents on the same [`bc3_core::Aggregate`] rules);
//! - [`step_hook`]: a per-step hook with the agent lent to it ([`StepHook`], SB3's callbacks);
//! - [`trainer`]: the ONE off-policy loop ([`train`]).

pub mod actor_critic;
pub mod agent;
pub mod bias;
pub mod builder;
pub mod checkpoint;
pub mod config;
pub(crate) mod critics;
pub mod deterministic;
pub mod events;
pub(crate) mod noise;
pub mod provenance;
pub mod rollout;
pub mod step_hook;
pub mod stochastic;
pub mod theory;
pub mod trainer;

pub use actor_critic::{ActorCritic, Family, Shared, TrainedActor};
pub use agent::{Agent, Alpha, BatchPolicy, CriticEstimates, PendingMetrics, UpdateMetrics};
pub use bias::{BiasError, BiasReport, BiasTask, PairValue, measure_agent_bias, measure_bias};
pub use builder::{AgentBuilder, ConfigError};
pub use checkpoint::SinkMarks;
pub use checkpoint::{
    AgentState, Checkpoint, CheckpointError, ComputePart, LoopState, RunPart, SealError, unseal, write_sealed,
};
pub use config::{
    ActorBatch, ActorKind, AgentConfig, BiasConfig, ConfigFileError, RunConfig, Temperature, TrainerConfig,
    read_config_table,
};
pub use critics::{TargetCritics, critic_loss, target_values};
pub use deterministic::{Deterministic, DeterministicActorCritic};
pub use events::{Event, EventSink, Fanout, MemorySink, Rollout};
pub use provenance::{BuildInfo, Provenance};
pub use rollout::{evaluate, record_rollout};
pub use step_hook::{HookControl, StepHook, StepInfo};
pub use stochastic::{Stochastic, StochasticActorCritic};
pub use trainer::{TrainError, TrainSummary, Trainer, train};
