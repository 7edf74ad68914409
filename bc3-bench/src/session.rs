//! One training invocation into a run directory, whoever drives it: `bc3-bench train` and the
//! Python package's `Agent.learn` both call [`train_session`], so both write the same files
//! (CSVs, `checkpoints/last.bc3`, `run.rrd`, `summary.json`) and resume the same way. A new run's
//! resolved `config.toml` is the caller's to write; a resumed one's is rewritten here once the
//! checkpoint's trainer settings have won, so that the file records what ran.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use bc3_agents::{
    Agent, Checkpoint, ComputePart, EventSink, Fanout, Provenance, RunConfig, RunPart, StepHook, TrainError,
    TrainSummary, Trainer,
};
use bc3_core::{Env, write_atomic};

pub use crate::run_config::{apply_override, load_config};
pub use crate::run_dir::RunDir;
pub use crate::run_lock::RunLock;
pub use crate::sinks::RerunMode;

pub use crate::build_info::this_build;
use crate::sinks::files::truncate_to_marks;
use crate::sinks::{FileSink, ProgressSink, RerunSink};

/// Exit status of a `train` or `sweep` stopped by SIGINT, SIGTERM or SIGUSR1 after writing its
/// checkpoint (BSD's EX_TEMPFAIL: "try again later"); the run resumes with `--resume`.
pub const EXIT_STOPPED: i32 = 75;

/// A run or sweep stopped on request, resumable; `main` exits with [`EXIT_STOPPED`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Stopped(pub String);

/// The message a panicked thread left (its payload when it is a string: `panic!("literal")`
/// gives a `&str`, a formatted `panic!` a `String`), for the error that reports the panic.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into())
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

/// Where a session's warnings go (e.g. Python's `warnings` module); `None` in
/// [`SessionOptions::warn`] prints them to stderr.
pub type WarningSink = Box<dyn FnMut(String) + Send>;

/// Builds a fresh env of the run's task on demand (the bias experiment's rollout lanes).
pub type EnvFactory = Box<dyn Fn() -> std::result::Result<Box<dyn Env>, String> + Send + Sync>;

/// How one invocation starts, reports and stops.
pub struct SessionOptions {
    /// Continue from the run directory's checkpoint (else start at step 0).
    pub resume: bool,
    /// Where the Rerun stream goes besides `run.rrd` (or `Off`).
    pub rerun: RerunMode,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Read the updates' scalars every N-th update (never changes the training).
    pub metrics_every: u64,
    /// Set to stop at the next step boundary after writing a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Fresh envs for the bias experiment (`None`: a run with `trainer.bias_every > 0` fails).
    pub env_factory: Option<EnvFactory>,
    /// Receives the session's warnings (a resume on another build); `None`: stderr.
    pub warn: Option<WarningSink>,
    /// Sees every env step with the agent lent to it, and may stop the run (SB3's callbacks).
    pub step_hook: Option<Box<dyn StepHook>>,
}

/// What a finished invocation left in the run directory.
#[derive(Debug)]
pub struct SessionOutcome {
    /// The run's totals (steps, updates, every evaluation so far).
    pub summary: TrainSummary,
    /// The last evaluation's mean return, if any evaluation ran.
    pub final_eval: Option<f64>,
    /// The Rerun recording written, unless Rerun was off.
    pub recording: Option<PathBuf>,
    /// The step hook stopped the run before `total_steps` (its checkpoint and `summary.json`
    /// are written; the run continues from there).
    pub stopped_by_hook: bool,
}

/// Trains `agent` on `env` in `run_dir` (whose `config.toml` is `run`) up to
/// `run.trainer.total_steps`, checkpointing as the config says, and writes `summary.json`.
/// A stop request ends it with [`Stopped`] after the checkpoint is written; a failing env or
/// loss ends it with the [`TrainError`] (the last checkpoint stays as it was).
pub fn train_session(
    run_dir: &RunDir,
    run: &RunConfig,
    agent: &mut dyn Agent,
    env: &mut dyn Env,
    eval_env: &mut dyn Env,
    options: SessionOptions,
) -> Result<SessionOutcome> {
    let checkpoint_path = run_dir.checkpoint();
    let provenance = Provenance::current(&this_build());
    let mut warn = options
        .warn
        .unwrap_or_else(|| Box::new(|warning| eprintln!("warning: {warning}")));
    // The checkpoint's provenance when this invocation resumed one (summary.json records both).
    let mut resumed_from: Option<Provenance> = None;
    let mut trainer = if options.resume {
        let checkpoint = Checkpoint::load(&checkpoint_path)?;
        let written = checkpoint.provenance();
        if let Some(warning) = Provenance::resume_warning(&written, &provenance) {
            warn(warning);
        }
        resumed_from = Some(written);
        // Rows written after the checkpoint are written again from it: cut them first.
        if !checkpoint.outputs.is_empty() {
            truncate_to_marks(run_dir, &checkpoint.outputs)?;
        }
        let mut t = Trainer::resume(checkpoint, agent, env, eval_env)?;
        t.set_total_steps(run.trainer.total_steps);
        // The checkpoint's trainer settings won (the caller's `total_steps` aside): record those.
        let settled = RunConfig {
            trainer: t.config().clone(),
            ..run.clone()
        };
        let toml = toml::to_string_pretty(&settled).context("serialising the resumed run's config")?;
        write_atomic(&run_dir.config(), toml.as_bytes())?;
        // Always said (batch logs too: the SLURM test reads it from a requeued cell's log).
        eprintln!("resuming {} at step {}", run_dir.path().display(), t.step());
        t
    } else {
        Trainer::new(run.trainer.clone(), agent, env, eval_env)
    };
    trainer.set_build(this_build());
    trainer.set_stop_flag(options.stop);
    trainer.set_metrics_every(options.metrics_every);
    let (started, first_step, first_update) = (std::time::Instant::now(), trainer.step(), trainer.agent().updates());
    if let Some(factory) = options.env_factory {
        trainer.set_env_factory(factory);
    }
    if let Some(hook) = options.step_hook {
        trainer.set_step_hook(hook);
    }
    let recording = run_dir
        .path()
        .file_name()
        .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    let mut rerun = RerunSink::new(&options.rerun, run_dir, &recording, 10)?;
    let mut files = FileSink::new(run_dir, 10)?;
    let mut progress = options
        .progress
        .then(|| ProgressSink::new(run.trainer.total_steps, trainer.step()));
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
    let recorded = rerun.take().map(|r| r.path().to_owned());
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
    // A hook's stop ends this invocation as a finished one would (SB3's `learn` returns).
    let stopped_by_hook = matches!(result, Err(TrainError::StoppedByHook { .. }));
    if !stopped_by_hook {
        result?;
    }
    let summary = trainer.summary();
    let final_eval = write_summary(
        run_dir,
        run,
        &summary,
        Invocation {
            provenance,
            resumed_from,
            started,
            first_step,
            first_update,
            parts: trainer.parts(),
        },
    )?;
    Ok(SessionOutcome {
        summary,
        final_eval,
        recording: recorded,
        stopped_by_hook,
    })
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
    /// Every part of the run, oldest first (this invocation's last): provenance and compute.
    parts: Vec<RunPart>,
}

/// Writes `summary.json` (results, provenance, this invocation's speed) atomically; the final
/// evaluation's mean return, if any.
fn write_summary(run_dir: &RunDir, run: &RunConfig, summary: &TrainSummary, at: Invocation) -> Result<Option<f64>> {
    let wall = at.started.elapsed().as_secs_f64();
    let final_eval = summary.evaluations.last().map(|e| e.1);
    let compute: Option<Vec<ComputePart>> = at.parts.iter().map(|p| p.compute.clone()).collect();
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
        // bias.csv's and bias-pairs.csv's `member_std`: the sample std over the critics (ddof 1);
        // files of earlier bc3s (ddof 0, no such key) are rescaled by scripts/rewrite_bias_csv.py.
        "member_std_ddof": 1,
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
        // The whole run's compute, every process that ran a part of it (`null`: a part ran on a
        // bc3 that did not meter it; the report then estimates from this invocation's speed).
        "compute": compute.map(|parts| serde_json::json!({
            "core_hours": parts.iter().map(ComputePart::core_hours).sum::<f64>(),
            "seconds": parts.iter().map(|p| p.seconds).sum::<f64>(),
            "parts": parts,
        })),
        // Every part of the run in order, one per process that ran some of its steps, each with
        // its own provenance (a part migrated from a format-4 checkpoint before its last writer
        // has an unknown one) and compute (`null`: not metered): the report lists a cell's code
        // paths from these.
        "parts": at.parts,
    });
    write_atomic(&run_dir.summary(), serde_json::to_string_pretty(&json)?.as_bytes())?;
    Ok(final_eval)
}

#[cfg(test)]
mod tests {
    use super::panic_message;

    #[test]
    fn a_worker_panic_keeps_its_message() {
        let join = |f: fn()| {
            let payload = std::thread::spawn(f).join().unwrap_err();
            panic_message(payload.as_ref())
        };
        assert_eq!(join(|| panic!("a literal")), "a literal");
        assert_eq!(join(|| panic!("formatted {}", 42)), "formatted 42");
        assert_eq!(join(|| std::panic::panic_any(7u32)), "no message");
    }
}
