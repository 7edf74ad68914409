//! Every configuration in one place, as serde values (what `configs/*.toml` hold): the agent
//! ([`AgentConfig`]: SAC, BC3, TD3 and DDPG are presets of it), the loop's schedule
//! ([`TrainerConfig`]), the bias experiment ([`BiasConfig`]) and a whole run ([`RunConfig`]),
//! read from a file laid over its `base` config ([`read_config_table`]).
//! Nothing here depends on the rest of the crate.

mod agent;
mod bias;
mod file;
mod run;
mod trainer;

pub use agent::{ActorBatch, ActorKind, AgentConfig, Temperature};
pub use bias::BiasConfig;
pub use file::{ConfigFileError, read_config_table};
pub use run::RunConfig;
pub use trainer::TrainerConfig;
