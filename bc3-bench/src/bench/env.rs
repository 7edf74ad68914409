//! `bench env`: env steps/s per task (random actions, one thread, median of repeats), beside
//! the bare physics cost (`frame_skip` x `mj_step`) and Gymnasium measured in the same run.

use bc3_core::stats::median;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use bc3_core::Env;
use bc3_envs::{EnvOptions, KNOWN_IDS, load_sim, make, mujoco_model};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Arguments of `bench env`.
#[derive(Debug, Args)]
pub struct BenchEnvArgs {
    /// Tasks to measure (default: all registered).
    #[arg(long, value_delimiter = ',')]
    envs: Vec<String>,
    /// Env steps per repeat.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Repeats; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Python with Gymnasium for the side-by-side reference (default: .deps/venv/bin/python if
    /// present; `none` skips it).
    #[arg(long)]
    python: Option<String>,
}

/// Random actions within the bounds, drawn before timing.
fn action_pool(env: &dyn Env) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let s = env.action_space();
    (0..1024)
        .map(|_| {
            s.low
                .iter()
                .zip(&s.high)
                .map(|(l, h)| rng.random_range(*l..=*h) as f32)
                .collect()
        })
        .collect()
}

/// Where one timed repeat started and where it reset: the integration state after each reset
/// and the step index after which it happened.
struct Episodes {
    start: Vec<f64>,
    resets: Vec<(usize, Vec<f64>)>,
}

/// Median env steps/s, and each repeat's episode starts, so that the physics-only loop can
/// simulate exactly the same trajectories.
fn bench_env(id: &str, steps: usize, repeats: usize) -> Result<(f64, Vec<Episodes>)> {
    let mut env = make(id, &EnvOptions::default())?;
    let pool = action_pool(env.as_ref());
    env.reset(Some(0));
    let mut rates = Vec::new();
    let mut episodes = Vec::new();
    for _ in 0..repeats {
        let mut ep = Episodes {
            start: env.snapshot().physics,
            resets: Vec::new(),
        };
        let t0 = Instant::now();
        for i in 0..steps {
            if env.step(&pool[i % pool.len()])?.done() {
                env.reset(None);
                // One snapshot per episode (~0.3 us), far below the timer's noise.
                ep.resets.push((i, env.snapshot().physics));
            }
        }
        rates.push(steps as f64 / t0.elapsed().as_secs_f64());
        episodes.push(ep);
    }
    Ok((median(rates), episodes))
}

/// Median steps/s of `frame_skip` x `mj_step` alone over the same actions from the same
/// episode starts: the same trajectories the env loop simulated, without observations,
/// rewards, `mj_rnePostConstraint` or resets' noise.
fn bench_physics(id: &'static str, steps: usize, repeats: &[Episodes]) -> Result<f64> {
    let mut sim = load_sim(id, &EnvOptions::default())?;
    let env = make(id, &EnvOptions::default())?;
    let pool = action_pool(env.as_ref());
    let mut rates = Vec::new();
    for ep in repeats {
        sim.set_physics_state(&ep.start)?;
        let mut next = ep.resets.iter().peekable();
        let t0 = Instant::now();
        for i in 0..steps {
            sim.step_physics(&pool[i % pool.len()]);
            if let Some((_, state)) = next.next_if(|(at, _)| *at == i) {
                sim.set_physics_state(state)?;
            }
        }
        rates.push(steps as f64 / t0.elapsed().as_secs_f64());
    }
    Ok(median(rates))
}

/// Gymnasium's steps/s per task from `scripts/bench_gymnasium_envs.py`, if a Python is there.
fn bench_gymnasium(python: &str, ids: &[&str], steps: usize, repeats: usize) -> Result<Vec<(String, f64)>> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scripts/bench_gymnasium_envs.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(steps.to_string())
        .arg(repeats.to_string())
        .args(ids)
        .output()
        .with_context(|| format!("running {python} {}", script.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "Gymnasium benchmark failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut rows = Vec::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value = serde_json::from_str(line).with_context(|| format!("bad line {line:?}"))?;
        rows.push((
            v["env"].as_str().unwrap_or_default().to_owned(),
            v["steps_per_s"].as_f64().unwrap_or(f64::NAN),
        ));
    }
    Ok(rows)
}

/// Runs the benchmark and prints its table.
pub fn run(args: &BenchEnvArgs) -> Result<()> {
    let ids: Vec<&'static str> =
        if args.envs.is_empty() {
            KNOWN_IDS.to_vec()
        } else {
            args.envs
                .iter()
                .map(|e| {
                    KNOWN_IDS.iter().copied().find(|k| k == e).ok_or_else(|| {
                        anyhow::anyhow!("unknown environment '{e}'; known ids: {}", KNOWN_IDS.join(", "))
                    })
                })
                .collect::<Result<_>>()?
        };
    let default_py = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.deps/venv/bin/python");
    let python = match args.python.as_deref() {
        Some("none") => None,
        Some(p) => Some(p.to_owned()),
        None => default_py.is_file().then(|| default_py.display().to_string()),
    };
    println!(
        "bench env: {} steps x {} repeats per task, one thread, median steps/s",
        args.steps, args.repeats
    );
    println!(
        "{:<27} {:>11} {:>13} {:>9} {:>11} {:>9}",
        "task", "bc3", "mj_step only", "bc3/bare", "Gymnasium", "bc3/gym"
    );
    for id in ids {
        let (rate, resets) = bench_env(id, args.steps, args.repeats)?;
        let bare = if mujoco_model(id).is_some() {
            Some(bench_physics(id, args.steps, &resets)?)
        } else {
            None
        };
        let gym = match &python {
            Some(py) => bench_gymnasium(py, &[id], args.steps / 2, args.repeats)?
                .first()
                .map(|r| r.1),
            None => None,
        };
        let fmt = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.0}"));
        let ratio = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{:.2}", rate / v));
        println!(
            "{id:<27} {rate:>11.0} {:>13} {:>9} {:>11} {:>9}",
            fmt(bare),
            ratio(bare),
            fmt(gym),
            ratio(gym)
        );
    }
    if python.is_none() {
        println!("(no Gymnasium reference: run scripts/bootstrap.sh --venv, or pass --python)");
    }
    Ok(())
}
