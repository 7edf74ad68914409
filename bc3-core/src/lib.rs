//! bc3-core: the data and tensor parts every bc3 crate shares. No I/O, no simulator.
//!
//! - [`env`]: the [`Env`] trait that every environment implements, its [`BoxSpace`]s, [`Step`]
//!   results and restorable [`SimState`] snapshots.
//! - [`ensemble`]: the vmapped critic ensemble ([`CriticEnsemble`], stacked `[K, in, out]`).

pub mod activation;
pub mod ensemble;
pub mod env;

pub use activation::Activation;
pub use ensemble::{CriticEnsemble, CriticEnsembleConfig, EnsembleLinear};
pub use env::{BodyPose, BoxSpace, Env, EnvError, GeomKind, GeomShape, RewardTerms, SimState, Step};
