//! Workspace-level integration tests, one binary with a module per concern (Gymnasium parity,
//! determinism, resume, bias, ...). Filter with `cargo test --release --workspace --test
//! integration MODULE::`, e.g. `resume::`. The GPU comparison is its own binary (`gpu.rs`),
//! built only by the GPU variant of the test command.

mod bc3_target;
mod bias;
mod checkpoint_fixture;
mod committed_files;
mod configs;
mod custom_aggregate;
mod determinism;
mod feature_sets;
mod float64_replay;
mod gymnasium_parity;
mod house;
mod input_fuzz;
mod learning;
mod reset_noise;
mod resume;
mod seed_independence;
mod snapshot_restore;
mod step_hook;
mod update_flops;
