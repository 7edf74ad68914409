//! `bias RUN_DIR`: the estimation-bias measurement (paper Figure 1) on a run's last checkpoint:
//! M stored pairs, R rollouts each from their restored simulator states; appends to the run's
//! `bias.csv` / `bias-pairs.csv` and prints the report.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use bc3_agents::{AgentBuilder, BiasConfig, Checkpoint, measure_agent_bias};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use clap::Args;

use crate::run_config::load_config;
use crate::run_dir::RunDir;
use crate::sinks::files::append_bias;

/// Arguments of `bias`.
#[derive(Debug, Args)]
pub struct BiasArgs {
    /// A run directory written by `train` (trained with trainer.bias_every > 0 or
    /// trainer.keep_states = true, so that its buffer holds simulator states).
    run_dir: PathBuf,
    /// State-action pairs sampled from the replay buffer (M).
    #[arg(long, default_value_t = 1000)]
    pairs: usize,
    /// Rollouts per pair (R).
    #[arg(long, default_value_t = 10)]
    rollouts: usize,
    /// Env copies per worker stepped in lockstep (32: their MuJoCo data stays in cache).
    #[arg(long, default_value_t = 32)]
    lanes: usize,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Seed of the pair sampling and the policy noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Backend: flex or ndarray.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Print the report without appending it to bias.csv.
    #[arg(long)]
    dry_run: bool,
}

/// Runs the command.
pub fn run(args: &BiasArgs) -> Result<()> {
    let dir = RunDir::new(&args.run_dir);
    let run = load_config(&dir.config(), &[])?;
    let path = dir.checkpoint();
    let checkpoint = Checkpoint::load(&path)?;
    if !checkpoint.buffer.keeps_states() {
        bail!(
            "{} was trained without simulator states in its replay buffer, so its pairs cannot be restored: \
             train with --set trainer.keep_states=true (or trainer.bias_every=N) to measure bias later",
            args.run_dir.display()
        );
    }
    let device = device_by_name(&args.device)?;
    let env = make(&run.env, &EnvOptions::default())?;
    let mut agent =
        AgentBuilder::new(run.agent.clone()).build(env.observation_space().dim(), env.action_space(), 0, &device)?;
    agent.load_state(&checkpoint.agent)?;
    let config = BiasConfig {
        pairs: args.pairs,
        rollouts: args.rollouts,
        lanes: args.lanes,
        threads: args.threads,
        max_steps: 0,
    };
    let env_id = run.env.clone();
    let factory = move || make(&env_id, &EnvOptions::default()).map_err(|e| e.to_string());
    let step = checkpoint.state.step;
    let r = measure_agent_bias(agent.as_ref(), &checkpoint.buffer, &factory, &config, step, args.seed)
        .with_context(|| format!("measuring the bias of {}", path.display()))?;
    println!(
        "{} on {} at step {step}: estimate {:.2} (mean of the {} critics {:.2}, std across them {:.2}); plain return {:.2} (+- {:.2} s.e.), bias {:+.2}; \
         soft return (alpha {}) {:.2} (+- {:.2} s.e.), bias {:+.2}; REDQ normalised bias {:+.3} +- {:.3} \
         (plain: {:+.3} +- {:.3}); {} pairs x {} rollouts, {} env steps in {:.1} s",
        run.agent.name,
        run.env,
        r.estimate,
        r.members.unwrap_or(0),
        r.mean_estimate,
        r.member_std,
        r.true_value,
        r.true_value_sem_pairs,
        r.bias,
        r.alpha,
        r.soft_true_value,
        r.soft_true_value_sem_pairs,
        r.soft_bias,
        r.normalized_bias_mean,
        r.normalized_bias_std,
        r.plain_normalized_bias_mean,
        r.plain_normalized_bias_std,
        r.pairs,
        r.rollouts,
        r.env_steps,
        r.seconds
    );
    if !args.dry_run {
        append_bias(dir.path(), &r).with_context(|| format!("writing {}", dir.file(RunDir::BIAS).display()))?;
        println!("appended to {}", dir.file(RunDir::BIAS).display());
    }
    Ok(())
}
