//! `eval RUN_DIR [--episodes N]`: the deterministic policy of a run's last checkpoint on a
//! fresh env; prints mean and std and writes `eval-checkpoint.json` into the run directory.

use std::path::PathBuf;

use anyhow::Result;
use bc3_agents::{AgentBuilder, Checkpoint, evaluate};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use clap::Args;

use crate::run_config::load_config;
use crate::run_dir::RunDir;
use bc3_core::write_atomic;

/// Arguments of `eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run directory written by `train`.
    run_dir: PathBuf,
    /// Deterministic episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the evaluation resets.
    #[arg(long, default_value_t = 12345)]
    seed: u64,
    /// Backend: flex or ndarray.
    #[arg(long, default_value = "flex")]
    device: String,
}

/// Runs the command.
pub fn run(args: &EvalArgs) -> Result<()> {
    let dir = RunDir::new(&args.run_dir);
    let run = load_config(&dir.config(), &[])?;
    let checkpoint = Checkpoint::load(&dir.checkpoint())?;
    let device = device_by_name(&args.device)?;
    let mut env = make(&run.env, &EnvOptions::default())?;
    let space = env.action_space().clone();
    let mut agent = AgentBuilder::new(run.agent.clone()).build(env.observation_space().dim(), &space, 0, &device)?;
    agent.load_state(&checkpoint.agent)?;
    let (mean, std, returns) = evaluate(agent.as_mut(), env.as_mut(), args.episodes, args.seed)?;
    let json = serde_json::json!({
        "step": checkpoint.state.step, "episodes": args.episodes, "mean": mean, "std": std, "returns": returns,
    });
    write_atomic(&dir.eval_report(), serde_json::to_string_pretty(&json)?.as_bytes())?;
    println!(
        "{} on {} at step {}: {mean:.2} +- {std:.2} over {} episodes",
        run.agent.name, run.env, checkpoint.state.step, args.episodes
    );
    Ok(())
}
