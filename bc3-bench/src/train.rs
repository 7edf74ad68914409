//! `train CONFIG`: one run into `runs/<name>/<algo>-<env>-s<seed>/` (resolved `config.toml`,
//! CSV files, `checkpoints/last.bc3`, `summary.json`), or `--resume RUN_DIR`.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use bc3_agents::{AgentBuilder, Checkpoint, EventSink, RunConfig, Trainer};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use clap::Args;

use crate::replay::write_atomic;
use crate::sinks::{FileSink, ProgressSink, RerunMode, RerunSink};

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
    /// Backend: flex or ndarray.
    #[arg(long, default_value = "flex")]
    device: String,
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
pub fn load_config(path: &Path, overrides: &[String]) -> Result<RunConfig> {
    let text = fs::read_to_string(path).with_context(|| format!("reading config {}", path.display()))?;
    let mut value: toml::Table = toml::from_str(&text).with_context(|| format!("invalid config {}", path.display()))?;
    for item in overrides {
        apply_override(&mut value, item).with_context(|| format!("invalid --set {item}"))?;
    }
    let run: RunConfig = value
        .try_into()
        .with_context(|| format!("invalid config {} (with --set overrides)", path.display()))?;
    run.agent
        .validate()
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

/// Sends each event to several borrowed sinks.
struct Fanout<'a>(Vec<&'a mut dyn EventSink>);

impl EventSink for Fanout<'_> {
    fn emit(&mut self, event: &bc3_agents::Event) {
        for sink in self.0.iter_mut() {
            sink.emit(event);
        }
    }
}

/// Runs the command.
pub fn run(args: &TrainArgs) -> Result<()> {
    let (run_dir, mut run) = match (&args.resume, &args.config) {
        (Some(dir), _) => (dir.clone(), load_config(&dir.join("config.toml"), &[])?),
        (None, Some(path)) => {
            let mut run = load_config(path, &args.overrides)?;
            if let Some(seed) = args.seed {
                run.trainer.seed = seed;
            }
            if let Some(steps) = args.steps {
                run.trainer.total_steps = steps;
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
                fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
            }
            fs::create_dir_all(dir.join("checkpoints")).with_context(|| format!("creating {}", dir.display()))?;
            write_atomic(&dir.join("config.toml"), toml::to_string_pretty(&run)?.as_bytes())?;
            (dir, run)
        }
        (None, None) => bail!("give a config file, or --resume RUN_DIR"),
    };
    if args.resume.is_some() && args.steps.is_some() {
        run.trainer.total_steps = args.steps.unwrap_or(run.trainer.total_steps);
    }
    crate::sinks::rerun::check_mode(&args.rerun)?;
    let device = device_by_name(&args.device)?;
    let mut env = make(&run.env, &EnvOptions::default())?;
    let mut eval_env = make(&run.env, &EnvOptions::default())?;
    let space = env.action_space().clone();
    let mut agent =
        AgentBuilder::new(run.agent.clone()).build(env.observation_space().dim(), &space, run.trainer.seed, &device)?;
    let checkpoint_path = run_dir.join("checkpoints").join("last.bc3");
    let mut trainer = if args.resume.is_some() {
        let checkpoint = Checkpoint::load(&checkpoint_path)?;
        let mut t = Trainer::resume(checkpoint, agent.as_mut(), env.as_mut(), eval_env.as_mut())?;
        t.set_total_steps(run.trainer.total_steps);
        eprintln!("resuming {} at step {}", run_dir.display(), t.step());
        t
    } else {
        Trainer::new(run.trainer.clone(), agent.as_mut(), env.as_mut(), eval_env.as_mut())
    };
    let env_id = run.env.clone();
    trainer.set_env_factory(Box::new(move || {
        make(&env_id, &EnvOptions::default()).map_err(|e| e.to_string())
    }));
    let recording = run_dir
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
    result?;
    let summary = trainer.summary();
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
        // Bit-identical reruns need the same product library (MKL and the gemm crate round differently).
        "matrix_products": bc3_core::blas::describe(),
    });
    write_atomic(
        &run_dir.join("summary.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!(
        "{}: {} steps, final evaluation {:?}; results in {}{}",
        run.agent.name,
        summary.steps,
        final_eval,
        run_dir.display(),
        recorded.map_or_else(String::new, |p| format!(" (Rerun recording {p})"))
    );
    Ok(())
}
