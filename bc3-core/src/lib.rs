//! bc3-core: the data and tensor parts every bc3 crate shares. No I/O, no simulator.
//!
//! - [`env`]: the [`Env`] trait every environment implements, [`BoxSpace`], [`Step`], [`SimState`];
//!   [`wrapper`]: [`Wrapper`], an env around another that overrides a few methods.
//! - [`ensemble`]: the vmapped critic ensemble ([`CriticEnsemble`], stacked `[K, in, out]`).
//! - [`actor`]: [`SquashedGaussianActor`] (SAC/BC3) and [`DeterministicActor`] (TD3/DDPG).
//! - [`aggregate`]: the [`Aggregate`] trait and the built-in rules ([`AggregateRule`]).
//! - [`replay`]: the [`ReplayBuffer`] with bagged sampling ([`BaggingMode`]).
//! - [`kernels`]: how the products and Adam compute (the fused ensemble layer, MKL or the gemm
//!   crate, the in-place Adam pass [`FusedAdam`], FLOP counting): nothing a rule or agent author
//!   needs to touch.
//! - [`named_tensors`]: a module's parameters by path, for export.
//! - [`phase`]: per-phase timers of the training loop (off unless a benchmark turns them on).
//! - [`stats`]: mean, std, median and 95% intervals, defined once for every report;
//!   [`bootstrap`]: IQM, stratified bootstrap intervals, probability of improvement, profiles;
//!   [`permutation`]: the exact permutation test that gates a bootstrap verdict at few seeds.
//! - [`take_weights`]: [`TakeWeights`], moving weights out so an optimiser steps them in place.
//! - [`polyak`]: soft and hard target updates for any module.
//! - [`device`]: run-time backend choice by name.
//! - [`seeding`]: every random stream of a run from `(run seed, purpose, index)`.
//! - [`rule_registry`] (`aggregate::registry`): aggregation rules registered by name, for configs
//!   to name them.

/// The burn version bc3 is built on, re-exported so users implement [`Aggregate`] against it.
pub use burn;

pub mod activation;
pub mod actor;
pub mod aggregate;
pub mod atomic_write;
pub mod bootstrap;
pub mod device;
pub mod ensemble;
pub mod env;
pub mod kernels;
pub mod mlp;
pub mod named_tensors;
pub mod permutation;
pub mod phase;
pub mod polyak;
pub mod replay;
pub mod seeding;
pub mod stats;
pub mod take_weights;
pub mod wrapper;

pub use activation::Activation;
pub use actor::{DeterministicActor, PolicySample, PolicyShape, SquashedGaussianActor};
pub use aggregate::registry as rule_registry;
pub use aggregate::{Aggregate, AggregateCtx, AggregateRule};
pub use atomic_write::{WriteError, write_atomic, write_atomic_with};
pub use device::{cpu_devices, device_by_name};
pub use ensemble::{CriticEnsemble, CriticEnsembleConfig, EnsembleLinear};
pub use env::{Action, BodyPose, BoxSpace, Env, EnvError, GeomKind, GeomShape, RewardTerms, SimState, Step};
pub use kernels::fused_adam::FusedAdam;
pub use named_tensors::{NamedTensor, NamedTensorError, load_named_tensors, named_tensors};
pub use polyak::soft_update;
pub use replay::{BaggingMode, Batch, ReplayBuffer, SampleIndices, Transition};
pub use take_weights::TakeWeights;
pub use wrapper::Wrapper;
