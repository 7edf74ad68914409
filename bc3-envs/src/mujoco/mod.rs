//! The MuJoCo tasks, Gymnasium v5 semantics: one file per task plus the shared simulation
//! ([`sim::MujocoSim`]) and env ([`env::MujocoEnv`]).

pub mod ant;
pub mod env;
pub mod half_cheetah;
pub mod hopper;
pub mod humanoid;
pub mod humanoid_standup;
pub mod inverted_double_pendulum;
pub mod inverted_pendulum;
pub mod planar;
pub mod sim;
pub mod walker2d;

pub use ant::Ant;
pub use env::{MujocoEnv, Outcome, Task};
pub use half_cheetah::HalfCheetah;
pub use hopper::{Hopper, HopperBody};
pub use humanoid::{Humanoid, HumanoidReward, HumanoidTask, HumanoidWeights};
pub use humanoid_standup::{HumanoidStandup, StandupWeights};
pub use inverted_double_pendulum::InvertedDoublePendulum;
pub use inverted_pendulum::InvertedPendulum;
pub use planar::{PlanarBody, PlanarWalker, PlanarWeights};
pub use sim::{MujocoSim, Noise};
pub use walker2d::{Walker2d, Walker2dBody};
