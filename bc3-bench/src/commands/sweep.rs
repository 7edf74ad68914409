//! `sweep SWEEP_CONFIG...`: a grid of runs (configs x seeds) run locally as parallel processes, or
//! written as a SLURM array script whose `SLURM_ARRAY_TASK_ID` picks the cell. Several sweep
//! files run as one queue, in the order given, so that no job slot idles while the last long
//! cell of one sweep runs and the next sweep waits.
//!
//! A sweep file (TOML, unknown keys rejected):
//! ```toml
//! name = "fig3-low-dim"                 # runs go to <out>/<name>/<algo>-<env>-s<seed>/
//! configs = ["../paper/bc3-hopper.toml", "../paper/sac-hopper.toml"]  # relative to this file
//! seeds = [0, 1, 2, 3, 4]
//! set = ["trainer.eval_every=5000"]     # optional overrides for every cell
//! steps = 300000                        # optional: overrides trainer.total_steps
//! ```

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Deserialize;

use crate::run_config::load_config;
use crate::run_dir::RunDir;
use bc3_core::write_atomic;

/// Arguments of `sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep TOML files (e.g. configs/sweeps/fig3-low-dim.toml); several run as one queue, in order.
    #[arg(required = true, num_args = 1.., value_name = "SWEEP")]
    sweeps: Vec<PathBuf>,
    /// Runs this many cells at once, each with an equal share of the cores (`--threads`).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Writes a SLURM array script to FILE instead of running anything.
    #[arg(long, value_name = "FILE")]
    slurm: Option<PathBuf>,
    /// Runs only grid cell I (what the SLURM script calls; 0-based, see --list).
    #[arg(long, value_name = "I")]
    cell: Option<usize>,
    /// Prints the grid (index, config, seed, run directory, state) and exits.
    #[arg(long)]
    list: bool,
    /// Parent directory of run directories.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Backend of every cell: flex or ndarray.
    #[arg(long, default_value = "flex")]
    device: String,
}

/// A sweep file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// Name of the sweep: the run directories' parent.
    pub name: String,
    /// Run configs, relative to the sweep file.
    pub configs: Vec<PathBuf>,
    /// Seeds of every config.
    pub seeds: Vec<u64>,
    /// `KEY=VALUE` overrides applied to every cell.
    #[serde(default)]
    pub set: Vec<String>,
    /// Overrides every config's `trainer.total_steps`.
    #[serde(default)]
    pub steps: Option<u64>,
}

/// One grid cell: a config at a seed, and where its run lives.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Path of the run config.
    pub config: PathBuf,
    /// Seed.
    pub seed: u64,
    /// Its run directory.
    pub run_dir: PathBuf,
}

/// Where a cell stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// `summary.json` exists.
    Finished,
    /// Started, with a checkpoint to resume from.
    Resumable,
    /// Nothing usable yet.
    Todo,
}

impl Cell {
    /// Finished, resumable or to do, from what is in its run directory.
    pub fn state(&self) -> CellState {
        let dir = RunDir::new(&self.run_dir);
        if dir.is_finished() {
            CellState::Finished
        } else if dir.has_checkpoint() {
            CellState::Resumable
        } else {
            CellState::Todo
        }
    }
}

/// Reads a sweep file and expands its grid (configs outer, seeds inner), checking every config
/// (with the sweep's overrides) so that a typo fails before anything runs.
pub fn load_sweep(path: &Path, out: &Path) -> Result<(SweepConfig, Vec<Cell>)> {
    let text = fs::read_to_string(path).with_context(|| format!("reading sweep {}", path.display()))?;
    let sweep: SweepConfig = toml::from_str(&text).with_context(|| format!("invalid sweep {}", path.display()))?;
    if sweep.name.is_empty() || sweep.name.contains(['/', '\\']) || sweep.name.starts_with('.') {
        bail!(
            "invalid sweep {}: name '{}' must be a plain directory name",
            path.display(),
            sweep.name
        );
    }
    if sweep.configs.is_empty() || sweep.seeds.is_empty() {
        bail!(
            "invalid sweep {}: 'configs' and 'seeds' must not be empty",
            path.display()
        );
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let mut cells = Vec::new();
    for config in &sweep.configs {
        let config = base.join(config);
        let run = load_config(&config, &sweep.set).with_context(|| format!("in sweep {}", path.display()))?;
        for &seed in &sweep.seeds {
            cells.push(Cell {
                config: config.clone(),
                seed,
                run_dir: out
                    .join(&sweep.name)
                    .join(format!("{}-{}-s{seed}", run.agent.name, run.env)),
            });
        }
    }
    let mut dirs: Vec<&PathBuf> = cells.iter().map(|c| &c.run_dir).collect();
    dirs.sort();
    if let Some(w) = dirs.windows(2).find(|w| w[0] == w[1]) {
        bail!(
            "invalid sweep {}: two cells share the run directory {} (give the configs different agent names)",
            path.display(),
            w[0].display()
        );
    }
    Ok((sweep, cells))
}

/// The `train` command line of one cell (resuming it when it has a checkpoint).
/// `threads`: the cell's share of the cores (0: all of them, e.g. a SLURM allocation's).
fn train_args(sweep: &SweepConfig, cell: &Cell, out: &Path, device: &str, threads: usize) -> Vec<String> {
    let mut args: Vec<String> = vec!["train".into()];
    match cell.state() {
        CellState::Resumable => {
            args.extend(["--resume".into(), cell.run_dir.display().to_string()]);
            if let Some(steps) = sweep.steps {
                args.extend(["--steps".into(), steps.to_string()]);
            }
        }
        _ => {
            args.push(cell.config.display().to_string());
            args.extend(["--seed".into(), cell.seed.to_string()]);
            args.extend(["--name".into(), sweep.name.clone()]);
            args.extend(["--out".into(), out.display().to_string()]);
            // A directory without a checkpoint holds nothing worth keeping.
            args.push("--force".into());
            if let Some(steps) = sweep.steps {
                args.extend(["--steps".into(), steps.to_string()]);
            }
            for item in &sweep.set {
                args.extend(["--set".into(), item.clone()]);
            }
        }
    }
    args.extend([
        "--device".into(),
        device.to_owned(),
        "--threads".into(),
        threads.to_string(),
        "--quiet".into(),
    ]);
    args
}

fn spawn(exe: &Path, args: &[String], log: &Path) -> Result<Child> {
    if let Some(dir) = log.parent() {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let err = file.try_clone()?;
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

fn log_path(out: &Path, sweep: &SweepConfig, cell: &Cell) -> PathBuf {
    let stem = cell.run_dir.file_name().map_or_else(|| "cell".into(), |s| s.to_owned());
    out.join(&sweep.name).join("logs").join(stem).with_extension("log")
}

/// The SLURM array script: task `i` runs `bc3-bench sweep FILE --cell i` from this directory.
fn slurm_script(
    exe: &Path,
    sweep_path: &Path,
    sweep: &SweepConfig,
    n: usize,
    out: &Path,
    device: &str,
) -> Result<String> {
    let cwd = std::env::current_dir()?;
    let abs = |p: &Path| if p.is_absolute() { p.to_owned() } else { cwd.join(p) };
    let logs = abs(&out.join(&sweep.name).join("logs"));
    let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', r"'\''"));
    Ok(format!(
        "#!/bin/bash\n\
         # {name}: {n} runs, one per array task (bc3-bench sweep --slurm). Submit: sbatch THIS_FILE\n\
         # Preemption and time limits: SLURM sends USR1 {warn} s before the limit (--signal); the cell\n\
         # checkpoints and exits 75, and the task requeues itself (--requeue + scontrol requeue), so it\n\
         # resumes from its checkpoint. A preempted task is requeued by SLURM and resumes the same way.\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem=8G\n\
         #SBATCH --time=48:00:00\n\
         #SBATCH --signal=B:USR1@{warn}\n\
         #SBATCH --requeue\n\
         #SBATCH --open-mode=append\n\
         #SBATCH --output={logs}/slurm-%A_%a.out\n\
         set -uo pipefail\n\
         mkdir -p {logs_q}\n\
         cd {cwd}\n\
         {exe} sweep {sweep_file} --cell \"$SLURM_ARRAY_TASK_ID\" --out {out_q} --device {device} &\n\
         pid=$!\n\
         trap 'kill -USR1 \"$pid\" 2>/dev/null' USR1 TERM\n\
         wait \"$pid\"; status=$?\n\
         # wait returns early when a trapped signal arrives: wait again for the cell's own status.\n\
         while kill -0 \"$pid\" 2>/dev/null; do wait \"$pid\"; status=$?; done\n\
         if [ \"$status\" = 75 ]; then\n\
           scontrol requeue \"${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}\"\n\
         fi\n\
         exit \"$status\"\n",
        name = sweep.name,
        last = n.saturating_sub(1),
        warn = SLURM_WARN_SECONDS,
        logs = logs.display(),
        logs_q = quote(&logs),
        cwd = quote(&cwd),
        exe = quote(exe),
        sweep_file = quote(&abs(sweep_path)),
        out_q = quote(&abs(out)),
    ))
}

/// Seconds before the time limit at which SLURM sends USR1: room for the running update, a
/// checkpoint of a 1M-transition buffer and a slow disk.
const SLURM_WARN_SECONDS: u32 = 300;

/// Loads every sweep file of the command, refusing two cells (of any files) that share a run
/// directory: one queue must not run one directory twice.
fn load_sweeps(paths: &[PathBuf], out: &Path) -> Result<Vec<(SweepConfig, Vec<Cell>)>> {
    let loaded: Vec<(SweepConfig, Vec<Cell>)> = paths.iter().map(|p| load_sweep(p, out)).collect::<Result<_>>()?;
    let mut owner: std::collections::HashMap<&Path, &Path> = std::collections::HashMap::new();
    for ((_, cells), path) in loaded.iter().zip(paths) {
        for cell in cells {
            if let Some(first) = owner.insert(&cell.run_dir, path) {
                bail!(
                    "sweeps {} and {} both have the run directory {} (one queue runs a directory once: \
                     give one sweep another name, or pass each file once)",
                    first.display(),
                    path.display(),
                    cell.run_dir.display()
                );
            }
        }
    }
    Ok(loaded)
}

/// Runs the command.
pub fn run(args: &SweepArgs) -> Result<()> {
    let loaded = load_sweeps(&args.sweeps, &args.out)?;
    let exe = std::env::current_exe().context("locating the bc3-bench binary")?;
    if args.list {
        for ((sweep, cells), path) in loaded.iter().zip(&args.sweeps) {
            if loaded.len() > 1 {
                println!("# sweep {} ({})", sweep.name, path.display());
            }
            for (i, c) in cells.iter().enumerate() {
                println!(
                    "{i}\t{}\tseed {}\t{}\t{:?}",
                    c.config.display(),
                    c.seed,
                    c.run_dir.display(),
                    c.state()
                );
            }
        }
        return Ok(());
    }
    if loaded.len() > 1 {
        if args.slurm.is_some() || args.cell.is_some() {
            bail!(
                "--slurm and --cell take one sweep file, got {}: write one SLURM script per file \
                 (each array task indexes its own file's grid)",
                loaded.len()
            );
        }
        return run_queue(args, &exe, &loaded);
    }
    let Some((sweep, cells)) = loaded.first() else {
        bail!("no sweep file given");
    };
    let sweep_path = &args.sweeps[0];
    if let Some(path) = &args.slurm {
        let script = slurm_script(&exe, sweep_path, sweep, cells.len(), &args.out, &args.device)?;
        // SLURM opens each task's --output file before the script runs: its directory must exist.
        let logs = args.out.join(&sweep.name).join("logs");
        fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        write_atomic(path, script.as_bytes())?;
        println!(
            "wrote {} ({} array tasks); submit with: sbatch {}",
            path.display(),
            cells.len(),
            path.display()
        );
        return Ok(());
    }
    if let Some(i) = args.cell {
        let stop = crate::commands::train::stop_on_signals()?;
        let cell = cells
            .get(i)
            .with_context(|| format!("--cell {i}: the sweep has {} cells (0..{})", cells.len(), cells.len()))?;
        if cell.state() == CellState::Finished {
            println!("cell {i} ({}) is finished", cell.run_dir.display());
            return Ok(());
        }
        // The cell's `train` writes to this process's output (the SLURM log).
        let mut child = Command::new(&exe)
            .args(train_args(sweep, cell, &args.out, &args.device, 0))
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        let status = wait_forwarding(&mut child, &stop)?;
        if status.code() == Some(crate::session::EXIT_STOPPED) {
            return Err(crate::session::Stopped(format!(
                "cell {i} ({}) stopped by a signal after checkpointing; run the same command again to resume it",
                cell.run_dir.display()
            ))
            .into());
        }
        if !status.success() {
            bail!("cell {i} ({}) failed: {status}", cell.run_dir.display());
        }
        return Ok(());
    }
    run_queue(args, &exe, &loaded)
}

/// Runs the unfinished cells of `sweeps` as one queue (file order, then grid order), `--jobs`
/// at a time, each with an equal share of the cores; a stop signal checkpoints the running ones.
fn run_queue(args: &SweepArgs, exe: &Path, sweeps: &[(SweepConfig, Vec<Cell>)]) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads_per_job = (cores / args.jobs.max(1)).max(1);
    let mut todo: Vec<(&SweepConfig, &Cell)> = Vec::new();
    for (sweep, cells) in sweeps {
        let left: Vec<&Cell> = cells.iter().filter(|c| c.state() != CellState::Finished).collect();
        println!(
            "sweep {}: {} cells, {} finished, {} to run with {} jobs of {} threads (logs in {})",
            sweep.name,
            cells.len(),
            cells.len() - left.len(),
            left.len(),
            args.jobs.max(1),
            threads_per_job,
            args.out.join(&sweep.name).join("logs").display()
        );
        todo.extend(left.into_iter().map(|c| (sweep, c)));
    }
    if sweeps.len() > 1 {
        println!(
            "{} sweeps as one queue: {} cells to run, {} at a time",
            sweeps.len(),
            todo.len(),
            args.jobs.max(1)
        );
    }
    let names: Vec<&str> = sweeps.iter().map(|(s, _)| s.name.as_str()).collect();
    let stop = crate::commands::train::stop_on_signals()?;
    let mut queue = todo.into_iter();
    let mut running: Vec<(&SweepConfig, &Cell, Child)> = Vec::new();
    let mut failed: Vec<String> = Vec::new();
    let mut stopped: Vec<String> = Vec::new();
    let mut forwarded = false;
    loop {
        while running.len() < args.jobs.max(1) && !stop.load(Ordering::SeqCst) {
            let Some((sweep, cell)) = queue.next() else { break };
            let child = spawn(
                exe,
                &train_args(sweep, cell, &args.out, &args.device, threads_per_job),
                &log_path(&args.out, sweep, cell),
            )?;
            println!("started {}", cell.run_dir.display());
            running.push((sweep, cell, child));
        }
        if running.is_empty() {
            break;
        }
        if stop.load(Ordering::SeqCst) && !forwarded {
            // Each running cell checkpoints and stops; nothing new starts.
            for (_, _, child) in &running {
                terminate(child);
            }
            forwarded = true;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].2.try_wait()? {
                let (sweep, cell, _) = running.swap_remove(i);
                if status.success() {
                    println!("finished {}", cell.run_dir.display());
                } else if status.code() == Some(crate::session::EXIT_STOPPED) {
                    println!("stopped {} (checkpointed)", cell.run_dir.display());
                    stopped.push(cell.run_dir.display().to_string());
                } else {
                    let log = log_path(&args.out, sweep, cell);
                    eprintln!("failed {} ({status}); see {}", cell.run_dir.display(), log.display());
                    failed.push(cell.run_dir.display().to_string());
                }
            } else {
                i += 1;
            }
        }
    }
    if !failed.is_empty() {
        bail!(
            "{} of the cells failed: {}; run the sweep again to retry them (finished cells are skipped)",
            failed.len(),
            failed.join(", ")
        );
    }
    if stop.load(Ordering::SeqCst) {
        return Err(crate::session::Stopped(format!(
            "sweep {} stopped by a signal ({} running cells checkpointed); run the same command again to resume",
            names.join(" + "),
            stopped.len()
        ))
        .into());
    }
    Ok(())
}

/// Asks a cell's `train` to checkpoint and stop (SIGTERM).
fn terminate(child: &Child) {
    if let Ok(pid) = libc::pid_t::try_from(child.id()) {
        // SAFETY: kill(2) on a PID we spawned and have not reaped yet; no memory is touched.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
}

/// Waits for `child`, forwarding a stop request (SIGTERM) to it once `stop` is set.
fn wait_forwarding(child: &mut Child, stop: &AtomicBool) -> Result<std::process::ExitStatus> {
    let mut forwarded = false;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if stop.load(Ordering::SeqCst) && !forwarded {
            terminate(child);
            forwarded = true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
