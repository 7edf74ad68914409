//! bc3-envs: Gymnasium-v5-exact MuJoCo tasks (on mujoco-rs, MuJoCo 3.17.0) and a pure-Rust
//! Pendulum-v1, behind bc3-core's [`bc3_core::Env`] trait.
//!
//! ```no_run
//! use bc3_core::Env;
//! let mut env = bc3_envs::make("Hopper-v5", &bc3_envs::EnvOptions::default()).unwrap();
//! let obs = env.reset(Some(0));
//! let step = env.step(&[0.0; 3]).unwrap();
//! assert_eq!(obs.len(), 11);
//! assert!(step.info("reward_forward").is_some());
//! ```

pub mod classic;
pub mod mujoco;
pub mod numpy_scalar;
pub mod registry;
pub mod time_limit;

pub use registry::{EnvOptions, KNOWN_IDS, MakeError, load_sim, make, mujoco_model};
pub use time_limit::TimeLimit;
