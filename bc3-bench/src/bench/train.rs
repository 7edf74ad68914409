//! `bench train`: what users feel, the learning phase of real `train` runs: env steps/s of the
//! paper presets (SAC, BC3, TD3, DDPG) on Hopper-v5 and Humanoid-v5 at each thread count,
//! median of interleaved repeats, with the per-phase breakdown from the trainer's timers
//! ([`bc3_core::phase`]) and the cost of the paper's evaluation protocol.
//!
//! Each case runs the preset's agent and trainer loop (acting, env, replay, one update per
//! step, sinks) after `learning_starts` random steps and a warm-up; no checkpoints or files.
//! "With evaluation" adds the protocol's cost: 10 deterministic episodes every 1000 env steps,
//! measured per evaluation step on the current policy and charged as if every episode ran its
//! full 1000 steps (the steady state of a policy that has learned to stay alive; a fresh
//! policy's episodes are much shorter).

use bc3_core::stats::median;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use bc3_agents::{AgentBuilder, Event, EventSink, RunConfig, Trainer};
use bc3_core::device_by_name;
use bc3_core::phase::{self, Phase};
use bc3_envs::{EnvOptions, make};
use clap::Args;

/// Arguments of `bench train`.
#[derive(Debug, Args)]
pub struct BenchTrainArgs {
    /// Algorithms (presets configs/paper/<algo>-<task>.toml).
    #[arg(long, value_delimiter = ',', default_value = "sac,bc3,td3,ddpg")]
    algos: Vec<String>,
    /// Tasks.
    #[arg(long, value_delimiter = ',', default_value = "Hopper-v5,Humanoid-v5")]
    tasks: Vec<String>,
    /// Thread counts.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Timed learning-phase env steps per repeat.
    #[arg(long, default_value_t = 200)]
    steps: u64,
    /// Repeats (rounds over all cases, interleaved); the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Uniform-random steps before learning (filling the buffer).
    #[arg(long, default_value_t = 1000)]
    learning_starts: u64,
    /// Learning steps before timing: the allocator, the caches and the optimiser's state settle
    /// as in a long run (dead units' Adam moments take ~1000 steps to decay to the subnormal
    /// range; a 30-step warm-up timed a regime that real runs leave early).
    #[arg(long, default_value_t = 1500)]
    warmup: u64,
    /// Backend.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Directory of the presets.
    #[arg(long, default_value = "configs/paper")]
    presets: PathBuf,
    /// Also write the results as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
}

/// A sink that drops events (the benchmark writes no run files).
struct Discard;

impl EventSink for Discard {
    fn emit(&mut self, _event: &Event) {}
}

/// One repeat of one case.
struct Sample {
    /// Learning-phase env steps/s without evaluation.
    steps_per_s: f64,
    /// Deterministic evaluation steps/s (act + env step).
    eval_steps_per_s: f64,
    /// Time per phase over the timed steps.
    phases: Vec<(Phase, Duration)>,
    /// Wall time of the timed steps.
    wall: Duration,
}

fn preset(args: &BenchTrainArgs, algo: &str, task: &str) -> Result<RunConfig> {
    let stem = task.trim_end_matches("-v5").to_lowercase();
    let path = args.presets.join(format!("{algo}-{stem}.toml"));
    let mut run = RunConfig::from_file(&path).context("--algos/--tasks name presets in --presets")?;
    if run.env != task {
        bail!("preset {} is for {}, not {task}", path.display(), run.env);
    }
    let t = &mut run.trainer;
    t.learning_starts = args.learning_starts;
    t.total_steps = args.learning_starts + args.warmup + args.steps;
    t.buffer_capacity = t.total_steps as usize;
    (t.eval_every, t.checkpoint_every, t.video_every, t.bias_every) = (0, 0, 0, 0);
    t.keep_states = false;
    Ok(run)
}

/// Evaluation steps timed per repeat (deterministic acting + env step).
const EVAL_STEPS: usize = 300;

/// One repeat: a fresh run to the end of the warm-up, then the timed steps with the phase
/// timers on, then deterministic evaluation steps of the trained-so-far policy.
fn measure(run: &RunConfig, device: &str, threads: usize, warmup: u64) -> Result<Sample> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let device = device_by_name(device)?;
        let mut env = make(&run.env, &EnvOptions::default())?;
        let mut eval_env = make(&run.env, &EnvOptions::default())?;
        let space = env.action_space().clone();
        let mut agent = AgentBuilder::new(run.agent.clone()).build(
            env.observation_space().dim(),
            &space,
            run.trainer.seed,
            &device,
        )?;
        let t = &run.trainer;
        let mut trainer = Trainer::new(t.clone(), agent.as_mut(), env.as_mut(), eval_env.as_mut());
        trainer.set_metrics_every(Trainer::default_metrics_every(&device));
        trainer.run_until(t.learning_starts + warmup, &mut Discard)?;
        let timed_steps = t.total_steps - trainer.step();
        let _ = phase::take();
        phase::enable(true);
        let start = Instant::now();
        let result = trainer.run_until(t.total_steps, &mut Discard);
        let wall = start.elapsed();
        phase::enable(false);
        let phases = phase::take();
        result?;
        drop(trainer);

        // The evaluation protocol's unit of work: one deterministic step.
        let start = Instant::now();
        let mut obs = eval_env.reset(Some(u64::MAX));
        for i in 0..EVAL_STEPS {
            let s = eval_env.step(&agent.act(&obs, false))?;
            obs = if s.done() {
                eval_env.reset(Some(i as u64))
            } else {
                s.obs
            };
        }
        let eval_steps_per_s = EVAL_STEPS as f64 / start.elapsed().as_secs_f64();
        Ok(Sample {
            steps_per_s: timed_steps as f64 / wall.as_secs_f64(),
            eval_steps_per_s,
            phases,
            wall,
        })
    })
}

/// Env steps/s with the paper's protocol: 10 full-length (1000-step) evaluation episodes per
/// 1000 training steps.
fn with_evaluation(steps_per_s: f64, eval_steps_per_s: f64) -> f64 {
    let per_1000 = 1000.0 / steps_per_s + 10.0 * 1000.0 / eval_steps_per_s;
    1000.0 / per_1000
}

/// Runs the benchmark and prints one line per case plus the phase breakdown.
pub fn run(args: &BenchTrainArgs) -> Result<()> {
    if args.repeats == 0 || args.steps == 0 {
        bail!("--repeats and --steps must be >= 1");
    }
    if args.threads.contains(&0) {
        bail!("--threads: thread counts must be >= 1");
    }
    let mut cases = Vec::new();
    for task in &args.tasks {
        for algo in &args.algos {
            let run = preset(args, algo, task)?;
            for &threads in &args.threads {
                cases.push((algo.clone(), task.clone(), threads, run.clone()));
            }
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "bench train: {} cases x {} rounds, {} timed steps each after {} random + {} warm-up steps; {cores} cores; {}",
        cases.len(),
        args.repeats,
        args.steps,
        args.learning_starts,
        args.warmup,
        bc3_core::kernels::blas::describe()
    );
    let mut samples: Vec<Vec<Sample>> = cases.iter().map(|_| Vec::new()).collect();
    // Rounds over all cases, so that a change in machine load spreads over every case.
    for round in 0..args.repeats {
        for (i, (algo, task, threads, run)) in cases.iter().enumerate() {
            let s = measure(run, &args.device, *threads, args.warmup)
                .with_context(|| format!("{algo} {task} {threads} threads"))?;
            eprintln!(
                "round {}/{}: {algo:<5} {task:<12} {threads} thr {:>7.1} steps/s",
                round + 1,
                args.repeats,
                s.steps_per_s
            );
            samples[i].push(s);
        }
    }

    println!(
        "\n{:<5} {:<12} {:>7} {:>12} {:>12} {:>12} {:>10}",
        "algo", "task", "threads", "steps/s", "eval st/s", "+eval st/s", "ms/step"
    );
    let mut rows = Vec::new();
    for ((algo, task, threads, _), s) in cases.iter().zip(&samples) {
        let sps = median(s.iter().map(|x| x.steps_per_s).collect());
        let eval = median(s.iter().map(|x| x.eval_steps_per_s).collect());
        let with_eval = with_evaluation(sps, eval);
        println!(
            "{algo:<5} {task:<12} {threads:>7} {sps:>12.1} {eval:>12.0} {with_eval:>12.1} {:>10.2}",
            1000.0 / sps
        );
        rows.push((algo, task, threads, sps, eval, with_eval, s));
    }

    println!("\nwhere a learning step's time goes (share of the timed wall time, all repeats):");
    let header: Vec<&str> = Phase::ALL.iter().map(|p| p.name()).collect();
    println!(
        "{:<5} {:<12} {:>3} {} {:>7}",
        "algo",
        "task",
        "thr",
        header.iter().map(|h| format!("{h:>9.9}")).collect::<Vec<_>>().join(" "),
        "other"
    );
    for (algo, task, threads, _, _, _, s) in &rows {
        let wall: f64 = s.iter().map(|x| x.wall.as_secs_f64()).sum();
        let shares: Vec<f64> = Phase::ALL
            .iter()
            .map(|p| {
                s.iter()
                    .flat_map(|x| x.phases.iter().filter(|(q, _)| q == p).map(|(_, d)| d.as_secs_f64()))
                    .sum::<f64>()
                    / wall
            })
            .collect();
        let other = 1.0 - shares.iter().sum::<f64>();
        println!(
            "{algo:<5} {task:<12} {threads:>3} {} {:>6.1}%",
            shares
                .iter()
                .map(|v| format!("{:>8.1}%", 100.0 * v))
                .collect::<Vec<_>>()
                .join(" "),
            100.0 * other
        );
    }

    if let Some(path) = &args.csv {
        let mut w = csv::Writer::from_writer(Vec::new());
        let mut head = vec![
            "algo".to_owned(),
            "task".into(),
            "threads".into(),
            "steps_per_s".into(),
            "eval_steps_per_s".into(),
            "steps_per_s_with_eval".into(),
        ];
        head.extend(Phase::ALL.iter().map(|p| format!("ms_{}", p.name())));
        w.write_record(&head)?;
        for (algo, task, threads, sps, eval, with_eval, s) in &rows {
            let steps = (s.len() as u64 * args.steps) as f64;
            let mut rec = vec![
                algo.to_string(),
                task.to_string(),
                threads.to_string(),
                format!("{sps:.3}"),
                format!("{eval:.1}"),
                format!("{with_eval:.3}"),
            ];
            rec.extend(Phase::ALL.iter().map(|p| {
                let total: f64 = s
                    .iter()
                    .flat_map(|x| x.phases.iter().filter(|(q, _)| q == p).map(|(_, d)| d.as_secs_f64()))
                    .sum();
                format!("{:.4}", 1000.0 * total / steps)
            }));
            w.write_record(&rec)?;
        }
        let bytes = w.into_inner().context("writing the CSV")?;
        bc3_core::write_atomic(path, &bytes)?;
        println!("\nwrote {}", path.display());
    }
    Ok(())
}
