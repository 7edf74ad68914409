//! `train CONFIG`: one run into `runs/<name>/<algo>-<env>-s<seed>/` (resolved `config.toml`,
//! CSV files, `checkpoints/last.bc3`, `summary.json`), or `--resume RUN_DIR`.

use std::fs;
use std::path::{Path, PathBuf};

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use bc3_agents::{
    AgentBuilder, Checkpoint, EventSink, Fanout, Provenance, RunConfig, TrainError, TrainSummary, Trainer,
};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use clap::Args;

use crate::build_info::this_build;
use crate::run_dir::RunDir;
use crate::run_lock::RunLock;
use crate::sinks::files::truncate_to_marks;
use crate::sinks::{FileSink, ProgressSink, RerunMode, RerunSink};
use bc3_core::write_atomic;

/// Exit status of a `train` or `sweep` stopped by SIGINT, SIGTERM or SIGUSR1 after writing its
/// checkpoint (BSD's EX_TEMPFAIL: "try again later"); the run resumes with `--resume`.
pub const EXIT_STOPPED: i32 = 75;

/// A run or sweep stopped on request, resumable; `main` exits with [`EXIT_STOPPED`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Stopped(pub String);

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

/// Reads a run config with `key=value` overrides, naming the file and the offending key on error.
/// A config may name a `base` config (a path relative to itself) and state only the keys it
/// changes ([`bc3_agents::read_config_table`]).
pub fn load_config(path: &Path, overrides: &[String]) -> Result<RunConfig> {
    let mut value = bc3_agents::read_config_table(path)?;
    for item in overrides {
        apply_override(&mut value, item).with_context(|| format!("invalid --set {item}"))?;
    }
    let run: RunConfig = value
        .try_into()
        .with_context(|| format!("invalid config {} (with --set overrides)", path.display()))?;
    run.validate()
        .map_err(|e| anyhow::anyhow!("invalid config {}: {e}", path.display()))?;
    Ok(run)
}

/// Sets `a.b.c = value` in `table`; the value is TOML (`3`, `0.2`, `"mean"`, `[64, 64]`), or a
/// bare string when it does not parse as TOML (`agent.target_rule=redq(2)`).
fn apply_override(table: &mut toml::Table, item: &str) -> Result<()> {
    let Some((key, raw)) = item.split_once('=') else {
        bail!("expected KEY=VALUE")
    };
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_owned()));
    let mut parts: Vec<&str> = key.trim().split('.').collect();
    let last = parts
        .pop()
        .filter(|k| !k.is_empty())
        .ok_or_else(|| anyhow::anyhow!("empty key"))?;
    let mut node = table;
    for part in parts {
        node = node
            .entry(part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow::anyhow!("'{part}' is not a table"))?;
    }
    node.insert(last.to_owned(), value);
    Ok(())
}

/// Runs the command.
pub fn run(args: &TrainArgs) -> Result<()> {
    with_threads(args.threads, || run_in_pool(args))
}

/// Runs `f` inside a rayon pool of `threads` workers (0: one per core), the pool every
/// parallel part of a run (products, Adam, Polyak, bias rollouts) uses.
pub fn with_threads<T>(threads: usize, f: impl FnOnce() -> Result<T> + Send) -> Result<T>
where
    T: Send,
{
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("bc3-worker-{i}"))
        .build()
        .context("starting the worker threads")?
        .install(f)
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
    let checkpoint_path = run_dir.checkpoint();
    let provenance = Provenance::current(&this_build());
    // The checkpoint's provenance when this invocation resumed one (summary.json records both).
    let mut resumed_from: Option<Provenance> = None;
    let mut trainer = if args.resume.is_some() {
        let checkpoint = Checkpoint::load(&checkpoint_path)?;
        let written = checkpoint.provenance();
        if let Some(warning) = Provenance::resume_warning(&written, &provenance) {
            eprintln!("warning: {warning}");
        }
        resumed_from = Some(written);
        // Rows written after the checkpoint are written again from it: cut them first.
        if !checkpoint.outputs.is_empty() {
            truncate_to_marks(&run_dir, &checkpoint.outputs)?;
        }
        let mut t = Trainer::resume(checkpoint, agent.as_mut(), env.as_mut(), eval_env.as_mut())?;
        t.set_total_steps(run.trainer.total_steps);
        eprintln!("resuming {} at step {}", run_dir.path().display(), t.step());
        t
    } else {
        Trainer::new(run.trainer.clone(), agent.as_mut(), env.as_mut(), eval_env.as_mut())
    };
    trainer.set_build(this_build());
    trainer.set_stop_flag(stop_on_signals()?);
    trainer.set_metrics_every(
        args.metrics_every
            .unwrap_or_else(|| Trainer::default_metrics_every(&device)),
    );
    let (started, first_step, first_update) = (std::time::Instant::now(), trainer.step(), trainer.agent().updates());
    let env_id = run.env.clone();
    trainer.set_env_factory(Box::new(move || {
        make(&env_id, &EnvOptions::default()).map_err(|e| e.to_string())
    }));
    let recording = run_dir
        .path()
        .file_name()
        .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    let mut rerun = RerunSink::new(&args.rerun, &run_dir, &recording, 10)?;
    let mut files = FileSink::new(&run_dir, 10)?;
    let mut progress = (!args.quiet).then(|| ProgressSink::new(run.trainer.total_steps, trainer.step()));
    let result = {
        let mut sinks: Vec<&mut dyn EventSink> = vec![&mut files];
        if let Some(r) = rerun.as_mut() {
            sinks.push(r);
        }
        if let Some(p) = progress.as_mut() {
            sinks.push(p);
        }
        trainer.run_with_checkpoints(&checkpoint_path, &mut Fanout(sinks))
    };
    files.flush().ok();
    // Dropping the sink flushes the recording.
    let recorded = rerun.take().map(|r| r.path().display().to_string());
    if let Some(p) = &progress {
        p.finish();
    }
    if let Err(TrainError::Interrupted { step, checkpoint }) = &result {
        return Err(Stopped(format!(
            "stopped by a signal at env step {step}; checkpoint written to {}; resume with: bc3-bench train --resume {}",
            checkpoint.display(),
            run_dir.path().display()
        ))
        .into());
    }
    result?;
    let summary = trainer.summary();
    let final_eval = write_summary(
        &run_dir,
        &run,
        &summary,
        Invocation {
            provenance,
            resumed_from,
            started,
            first_step,
            first_update,
        },
    )?;
    let final_eval = final_eval.map_or_else(|| "none (no evaluation ran)".to_owned(), |v| format!("{v:.1}"));
    println!(
        "{}: {} steps, final evaluation return {}; results in {}{}",
        run.agent.name,
        summary.steps,
        final_eval,
        run_dir.path().display(),
        recorded.map_or_else(String::new, |p| format!(" (Rerun recording {p})"))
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

/// What `summary.json` says about the invocation besides the run's results.
struct Invocation {
    /// This process's provenance.
    provenance: Provenance,
    /// The resumed checkpoint's provenance (`None`: the run started here).
    resumed_from: Option<Provenance>,
    /// When the training began (wall-clock speed).
    started: std::time::Instant,
    /// Env step and update count at which this invocation began.
    first_step: u64,
    first_update: u64,
}

/// Writes `summary.json` (results, provenance, this invocation's speed) atomically; the final
/// evaluation's mean return, if any.
fn write_summary(run_dir: &RunDir, run: &RunConfig, summary: &TrainSummary, at: Invocation) -> Result<Option<f64>> {
    let wall = at.started.elapsed().as_secs_f64();
    let final_eval = summary.evaluations.last().map(|e| e.1);
    let best = summary
        .evaluations
        .iter()
        .map(|e| e.1)
        .fold(None, |b: Option<f64>, v| Some(b.map_or(v, |b| b.max(v))));
    let json = serde_json::json!({
        "algo": run.agent.name, "env": run.env, "seed": run.trainer.seed,
        "steps": summary.steps, "updates": summary.updates,
        "final_eval_mean": final_eval, "best_eval_mean": best,
        "evaluations": summary.evaluations,
        // Bit-identical reruns need the same product code path (MKL and the gemm crate, and
        // their AVX2 and AVX-512 paths, round differently), so every summary says what ran.
        "matrix_products": bc3_core::kernels::blas::describe(),
        "provenance": at.provenance,
        // Where this invocation resumed a checkpoint: what wrote it (the run's earlier part),
        // `null` for a run that ran start to end in one process.
        "resumed_from_provenance": at.resumed_from,
        // Speed of this invocation (a resumed run counts from its resume point), evaluation included.
        "wall_seconds": wall,
        "env_steps_per_s": (summary.steps - at.first_step) as f64 / wall.max(1e-9),
        "updates_per_s": (summary.updates - at.first_update) as f64 / wall.max(1e-9),
        "threads": rayon::current_num_threads(),
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
    });
    write_atomic(&run_dir.summary(), serde_json::to_string_pretty(&json)?.as_bytes())?;
    Ok(final_eval)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// A key of the run config (known or misspelt) and a value in any TOML shape or none.
    fn override_item() -> impl Strategy<Value = String> {
        let key = prop_oneof![
            "(agent|trainer)\\.(members|batch_size|gamma|tau|actor_lr|critic_lr|hidden|target_rule|actor_rule|bagging|temperature|total_steps|learning_starts|buffer_capacity|eval_every|eval_episodes|seed|bias\\.pairs|bias\\.lanes)",
            "agent\\.temperature\\.(alpha|initial|mode|target_entropy)",
            "[a-z_.]{0,20}",
            any::<String>(),
        ];
        let value = prop_oneof![
            "-?[0-9]{1,6}(\\.[0-9]{0,3})?",
            "\"?[a-z()0-9,.\\-]{0,12}\"?",
            "\\[[0-9, \\-]{0,10}\\]",
            "\\{ ?mode ?= ?\"[a-z]{0,8}\" ?\\}",
            any::<String>(),
        ];
        (key, value, any::<bool>()).prop_map(|(k, v, eq)| if eq { format!("{k}={v}") } else { format!("{k}{v}") })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn any_set_override_loads_or_errors_never_panics(items in proptest::collection::vec(override_item(), 1..4)) {
            let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/bc3-pendulum.toml");
            if let Err(e) = load_config(&config, &items) {
                // Every refusal names the file and what is wrong.
                let msg = format!("{e:#}");
                prop_assert!(msg.contains("bc3-pendulum.toml") || msg.contains("--set"), "{}", msg);
            }
        }
    }
}
