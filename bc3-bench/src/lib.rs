//! `bc3-bench`: the command users run: `train`, `eval`, `bias`, `sweep`, `plot`, `report`, `demo`,
//! `replay`, and the speed benchmarks `bench env | ensemble | update | train`; and the library
//! behind it, so that a user's own binary runs the same command line with rules of its own
//! ([`Cli::with_rule`]).

mod allocator;
mod bench;
mod build_info;
mod commands;
mod experiments;
mod run_config;
mod run_dir;
mod run_lock;
pub mod session;
mod sinks;

use commands::{bias as bias_cmd, demo, eval, export, replay, sweep, train};
use experiments::{plot, report, theory as theory_cmd};

use std::path::PathBuf;

use anyhow::Result;

use clap::{Parser, Subcommand};

/// bc3: Bagged Critic for Continuous Control, and the baselines it is compared with.
#[derive(Debug, Parser)]
#[command(name = "bc3-bench", version, about)]
struct CommandLine {
    #[command(subcommand)]
    command: Command,
}

/// The `bc3-bench` command line, with the aggregation rules a binary adds to the built-in ones.
/// `bc3-bench`'s own `main` is `Cli::default().run()`; a user's binary registers its rules
/// first, and its rule names then work in config files, `--set`, `sweep` and `--slurm` (whose
/// cells and array tasks run the same binary):
///
/// ```no_run
/// use bc3_core::burn::tensor::Tensor;
/// use bc3_core::{Aggregate, AggregateCtx};
///
/// /// The median of the K critics (the mean of the middle two for even K).
/// struct Median;
///
/// impl Aggregate for Median {
///     fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
///         let k = q.dims()[0];
///         q.sort(0).narrow(0, (k - 1) / 2, 2 - k % 2).mean_dim(0).squeeze_dim::<1>(0)
///     }
///     fn name(&self) -> String {
///         "median".into()
///     }
/// }
///
/// fn main() -> anyhow::Result<()> {
///     bc3_bench::Cli::default()
///         .with_rule("median", |_params| Ok(Box::new(Median)))
///         .run()
/// }
/// ```
#[derive(Default)]
pub struct Cli {
    rules: Vec<(String, bc3_core::rule_registry::RuleFactory)>,
}

impl Cli {
    /// Adds a rule under `name` (a lowercase identifier that no built-in rule has): configs
    /// then name it as `name`, or `name(x,y)` with numeric parameters that reach `factory`,
    /// whose `Err` is reported as the config's error.
    pub fn with_rule(
        mut self,
        name: &str,
        factory: impl Fn(&[f64]) -> Result<Box<dyn bc3_core::Aggregate>, String> + Send + Sync + 'static,
    ) -> Self {
        self.rules.push((name.to_owned(), std::sync::Arc::new(factory)));
        self
    }

    /// Registers the rules, parses this process's arguments and runs the command. A run or
    /// sweep stopped by a signal has checkpointed: it says how to resume and exits with 75.
    pub fn run(self) -> Result<()> {
        for (name, factory) in self.rules {
            bc3_core::rule_registry::register_rule(&name, factory)?;
        }
        allocator::keep_freed_memory();
        let result = run(CommandLine::parse());
        if let Err(e) = &result
            && let Some(stopped) = e.downcast_ref::<session::Stopped>()
        {
            eprintln!("{stopped}");
            std::process::exit(session::EXIT_STOPPED);
        }
        result
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Trains one run from a TOML config into a run directory (or resumes one).
    Train(train::TrainArgs),
    /// Evaluates the deterministic policy of a run's last checkpoint.
    Eval(eval::EvalArgs),
    /// Writes a run's actor and critics as a safetensors file with a metadata header.
    Export(export::ExportArgs),
    /// Measures the critic's estimation bias on a run's last checkpoint (paper Figure 1).
    Bias(bias_cmd::BiasArgs),
    /// Runs a grid of runs (configs x seeds) as parallel processes, or writes a SLURM script.
    Sweep(sweep::SweepArgs),
    /// Learning curves (mean +- std over seeds) and a results table from run directories.
    Plot(plot::PlotArgs),
    /// The results page (docs/results.md and its figures) from the committed results/ runs.
    Report(report::ReportArgs),
    /// The paper's theorems on finite MDPs: tabular agents on the same aggregation rules,
    /// exact Q*, verdicts with intervals over many seeds (results/theory/).
    Theory(theory_cmd::TheoryArgs),
    /// Runs episodes of an environment with uniformly random actions and prints their returns.
    Demo(demo::DemoArgs),
    /// Replays actions from a given state and writes what each step returned.
    Replay {
        /// Environment id, e.g. Hopper-v5.
        #[arg(long)]
        env: String,
        /// `{"qpos": [...], "qvel": [...]}` set after reset, as Gymnasium's `set_state` does.
        #[arg(long)]
        state: PathBuf,
        /// `[[a0...], [a1...], ...]`.
        #[arg(long)]
        actions: PathBuf,
        /// Output `{"steps": [{"obs", "reward", "terminated", "truncated", "info"}, ...]}`.
        #[arg(long)]
        out: PathBuf,
        /// Precision the actions are applied at: float32 (Gymnasium's action-space dtype) or
        /// float64 (a trajectory recorded with float64 arrays replays bit-identically).
        #[arg(long, value_enum, default_value = "float32")]
        dtype: replay::Dtype,
    },
    /// Speed benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Env steps/s per task with random actions, single thread, against the bare `mj_step`
    /// cost and (if a Python with Gymnasium is given) Gymnasium itself.
    Env(bench::env::BenchEnvArgs),
    /// Forward + backward of the critic ensemble, stacked vs K separate MLPs.
    Ensemble(bench::ensemble::BenchEnsembleArgs),
    /// One full SAC / BC3 gradient update, with 1 and 2 threads.
    Update(bench::update::BenchUpdateArgs),
    /// Learning-phase env steps/s of real `train` runs (SAC, BC3, TD3, DDPG presets) with the
    /// per-phase breakdown and the evaluation protocol's cost, at 1 and 2 threads.
    Train(bench::train::BenchTrainArgs),
}

fn run(cli: CommandLine) -> Result<()> {
    // A misspelt kernel request is refused before any work (elsewhere it would count as unset).
    bc3_core::kernels::blas::requested()?;
    match cli.command {
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Bias(args) => bias_cmd::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Theory(args) => theory_cmd::run(&args),
        Command::Replay {
            env,
            state,
            actions,
            out,
            dtype,
        } => replay::run(&env, &state, &actions, &out, dtype),
        Command::Bench {
            what: BenchCommand::Env(args),
        } => bench::env::run(&args),
        Command::Bench {
            what: BenchCommand::Ensemble(args),
        } => bench::ensemble::run(&args),
        Command::Bench {
            what: BenchCommand::Update(args),
        } => bench::update::run(&args),
        Command::Bench {
            what: BenchCommand::Train(args),
        } => bench::train::run(&args),
    }
}

/// The README's Rust snippets, compiled (and run, unless marked `no_run`) as doc-tests.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;
