//! The CLI's integration tests, one binary (one link of burn + rerun) with a module per
//! command; `common` holds their shared helpers. Filter with `cargo test --release --workspace
//! --test integration MODULE::`, e.g. `train_cli::`. The wgpu training test is its own binary
//! (`gpu_train.rs`), built only by the GPU variant of the test command.

mod bench_cli;
mod build_commit;
mod common;
mod experiments_cli;
mod export_cli;
mod preemption;
mod readme_commands;
mod replay_cli;
mod slurm;
mod train_cli;
mod user_rule;
