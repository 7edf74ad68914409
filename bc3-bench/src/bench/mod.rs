//! The speed benchmarks (`bench env | ensemble | update | train`).

pub mod ensemble;
pub mod env;
pub mod train;
pub mod update;
