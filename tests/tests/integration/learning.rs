//! Learning tests that can fail: every algorithm must solve Pendulum-v1 within 15k env steps —
//! some evaluation (every 5k steps, 10 deterministic episodes) with mean return >= -250, where
//! a random policy scores about -1200 — for 2 seeds,
//! running exactly the quick presets users can run (`configs/quick/<algo>-pendulum.toml`:
//! 2 x 64 networks, batch 128). A seed stops at its first evaluation that clears the bar: the
//! steps after it cannot change the verdict, and skipping them halves the test's time.

use bc3_agents::{AgentBuilder, MemorySink, RunConfig, Trainer};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

/// The bar every algorithm must clear on Pendulum-v1 (a random policy scores about -1200).
const SOLVED: f64 = -250.0;

fn load(algo: &str) -> RunConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/quick/{algo}-pendulum.toml"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The best evaluation of `seed` within the preset's steps, training only until one clears
/// [`SOLVED`].
fn best_return(run: &RunConfig, seed: u64) -> f64 {
    let device = device_by_name("flex").unwrap();
    let mut env = make(&run.env, &EnvOptions::default()).unwrap();
    let mut eval_env = make(&run.env, &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let mut agent = AgentBuilder::new(run.agent.clone())
        .build(env.observation_space().dim(), &space, seed, &device)
        .unwrap();
    let trainer = bc3_agents::TrainerConfig {
        seed,
        ..run.trainer.clone()
    };
    let t0 = std::time::Instant::now();
    let (total, every) = (trainer.total_steps, trainer.eval_every);
    let mut loop_ = Trainer::new(trainer, agent.as_mut(), env.as_mut(), eval_env.as_mut());
    let mut sink = MemorySink::default();
    let mut best = f64::NEG_INFINITY;
    let mut until = 0;
    while until < total && best < SOLVED {
        until = (until + every).min(total);
        loop_.run_until(until, &mut sink).unwrap();
        best = loop_.summary().evaluations.iter().map(|e| e.1).fold(best, f64::max);
    }
    let summary = loop_.summary();
    eprintln!(
        "{} seed {seed}: evaluations {:?} in {:.0} s",
        run.agent.name,
        summary.evaluations,
        t0.elapsed().as_secs_f64()
    );
    best
}

fn check(algo: &str) {
    let run = load(algo);
    assert_eq!(run.trainer.total_steps, 15_000, "the bar is stated for 15k steps");
    for seed in [1, 2] {
        let ret = best_return(&run, seed);
        assert!(
            ret >= SOLVED,
            "{algo} seed {seed}: best evaluation {ret:.1} < {SOLVED} within 15k steps"
        );
    }
}

#[test]
fn sac_solves_pendulum() {
    check("sac");
}

#[test]
fn bc3_solves_pendulum() {
    check("bc3");
}

#[test]
fn td3_solves_pendulum() {
    check("td3");
}

#[test]
fn ddpg_solves_pendulum() {
    check("ddpg");
}
