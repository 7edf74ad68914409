//! Classic-control tasks in pure Rust (fast tests that need no MuJoCo).

pub mod pendulum;

pub use pendulum::Pendulum;
