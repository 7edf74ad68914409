//! `train CONFIG`: one run into `runs/<name>/<algo>-<env>-s<seed>/` (resolved `config.toml`,
//! CSV files, `checkpoints/last.bc3`, `summary.json`), or `--resume RUN_DIR`.

use std::fs;
use std::path::PathBuf;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use bc3_agents::{AgentBuilder, RunConfig, Trainer};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use clap::Args;

use crate::run_config::load_config;
use crate::run_dir::RunDir;
use crate::run_lock::RunLock;
use crate::session::{SessionOptions, train_session, with_threads};
use crate::sinks::RerunMode;
use bc3_core::write_atomic;

/// A flag set by the first SIGINT, SIGTERM or SIGUSR1 (the trainer then checkpoints at the next
/// step boundary and stops); a second SIGINT exits at once with status 130.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};
    let flag = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register_conditional_shutdown(SIGINT, 130, Arc::clone(&flag))
        .context("installing the SIGINT handler")?;
    for signal in [SIGINT, SIGTERM, SIGUSR1] {
        signal_hook::flag::register(signal, Arc::clone(&flag)).context("installing a signal handler")?;
    }
    Ok(flag)
}

/// Arguments of `train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// TOML run config (e.g. configs/quick/bc3-pendulum.toml); not needed with --resume.
    config: Option<PathBuf>,
    /// Overrides the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides the config's total env steps.
    #[arg(long)]
    steps: Option<u64>,
    /// Parent directory of run directories.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Run name (default: the config file's stem).
    #[arg(long)]
    name: Option<String>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Replace an existing run directory.
    #[arg(long)]
    force: bool,
    /// Backend: flex or ndarray (CPU), wgpu[:N] or cuda[:N] in a build with that feature.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Read the updates' scalars every N-th update (default: 1 on CPU, 10 on a GPU, where
    /// each read waits for the device). Changes what is logged, never the training.
    #[arg(long)]
    metrics_every: Option<u64>,
    /// Worker threads for the network products, optimiser and bias rollouts (0: one per core).
    /// A given thread count always gives the same results.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Rerun: `save` (default: the run directory's run.rrd), `spawn` (also start a viewer),
    /// `connect[=URL]` (also stream to a running viewer), or `off`. Every mode but `off`
    /// writes run.rrd.
    #[arg(long, default_value = "save", value_parser = clap::value_parser!(RerunMode))]
    rerun: RerunMode,
    /// No progress bar (batch jobs).
    #[arg(long)]
    quiet: bool,
    /// Overrides a config value, e.g. `--set agent.members=7 --set trainer.seed=3`
    /// (validated like the file).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

/// Runs the command.
pub fn run(args: &TrainArgs) -> Result<()> {
    with_threads(args.threads, || run_in_pool(args))
}

fn run_in_pool(args: &TrainArgs) -> Result<()> {
    let (run_dir, run, _lock) = resolve_run(args)?;
    if let Some(warning) = bc3_core::kernels::blas::missing_mkl_warning() {
        eprintln!("warning: {warning}");
    }
    let device = device_by_name(&args.device)?;
    let mut env = make(&run.env, &EnvOptions::default())?;
    let mut eval_env = make(&run.env, &EnvOptions::default())?;
    let space = env.action_space().clone();
    let mut agent =
        AgentBuilder::new(run.agent.clone()).build(env.observation_space().dim(), &space, run.trainer.seed, &device)?;
    let env_id = run.env.clone();
    let options = SessionOptions {
        resume: args.resume.is_some(),
        rerun: args.rerun.clone(),
        progress: !args.quiet,
        metrics_every: args
            .metrics_every
            .unwrap_or_else(|| Trainer::default_metrics_every(&device)),
        stop: stop_on_signals()?,
        env_factory: Some(Box::new(move || {
            make(&env_id, &EnvOptions::default()).map_err(|e| e.to_string())
        })),
        warn: None,
        step_hook: None,
    };
    let outcome = train_session(&run_dir, &run, agent.as_mut(), env.as_mut(), eval_env.as_mut(), options)?;
    let final_eval = outcome
        .final_eval
        .map_or_else(|| "none (no evaluation ran)".to_owned(), |v| format!("{v:.1}"));
    println!(
        "{}: {} steps, final evaluation return {}; results in {}{}",
        run.agent.name,
        outcome.summary.steps,
        final_eval,
        run_dir.path().display(),
        outcome
            .recording
            .map_or_else(String::new, |p| format!(" (Rerun recording {})", p.display()))
    );
    Ok(())
}

/// The run directory and resolved config of a `train` invocation, with the directory's lock:
/// an existing run for `--resume` (its own `config.toml`, `--steps` applied), else a new one
/// made from the config file and the overrides (never over an existing one without `--force`),
/// its resolved `config.toml` written.
fn resolve_run(args: &TrainArgs) -> Result<(RunDir, RunConfig, RunLock)> {
    // The run directory's lock, taken before anything in it is read or written.
    let mut lock: Option<RunLock> = None;
    let (run_dir, mut run) = match (&args.resume, &args.config) {
        (Some(dir), _) => {
            if !dir.is_dir() {
                bail!("--resume {}: no such run directory", dir.display());
            }
            lock = Some(RunLock::acquire(dir)?);
            let dir = RunDir::new(dir);
            let run = load_config(&dir.config(), &[])?;
            (dir, run)
        }
        (None, Some(path)) => {
            let mut run = load_config(path, &args.overrides)?;
            if let Some(seed) = args.seed {
                run.trainer.seed = seed;
            }
            if let Some(steps) = args.steps {
                run.trainer.total_steps = steps;
            }
            // Again with --seed/--steps applied, before the run directory exists.
            for warning in run
                .validate()
                .map_err(|e| anyhow::anyhow!("invalid run ({} with the command-line overrides): {e}", path.display()))?
            {
                eprintln!("warning: {warning}");
            }
            let name = args.name.clone().unwrap_or_else(|| {
                path.file_stem()
                    .map_or("run".into(), |s| s.to_string_lossy().into_owned())
            });
            let dir = args
                .out
                .join(name)
                .join(format!("{}-{}-s{}", run.agent.name, run.env, run.trainer.seed));
            if dir.exists() {
                if !args.force {
                    bail!(
                        "{} already exists: pass --force to replace it, or --resume {} to continue it",
                        dir.display(),
                        dir.display()
                    );
                }
                // Never replace a directory another process is writing.
                let held = RunLock::acquire(&dir)?;
                fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
                drop(held);
            }
            let dir = RunDir::new(dir);
            fs::create_dir_all(dir.checkpoints()).with_context(|| format!("creating {}", dir.path().display()))?;
            (dir, run)
        }
        (None, None) => bail!("give a config file, or --resume RUN_DIR"),
    };
    if lock.is_none() {
        lock = Some(RunLock::acquire(run_dir.path())?);
        write_atomic(&run_dir.config(), toml::to_string_pretty(&run)?.as_bytes())?;
    }
    let lock = lock.context("the run directory's lock")?;
    if args.resume.is_some() && args.steps.is_some() {
        run.trainer.total_steps = args.steps.unwrap_or(run.trainer.total_steps);
        run.validate()
            .map_err(|e| anyhow::anyhow!("invalid --steps for {}: {e}", run_dir.path().display()))?;
    }
    Ok((run_dir, run, lock))
}
