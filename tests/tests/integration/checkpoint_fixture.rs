//! Checkpoints written by an earlier bc3 keep loading. `tests/fixtures/checkpoints/` holds small
//! checkpoints committed when their format was current (format 4, 2026-12-15: SAC and BC3 on
//! Hopper-v5 after 300 env steps, 100 of them with updates). Each is loaded by today's code,
//! resumed, and must continue exactly as a run from the same start that never stopped: a format
//! change that does not migrate the previous format, or a change to the training arithmetic,
//! fails here.
//!
//! To add the fixture of a new format (never replace an old one): `BC3_WRITE_FIXTURES=1 cargo
//! test --release --workspace --test checkpoint_fixture`, then commit the new file.

use std::path::PathBuf;

use bc3_agents::{Agent, AgentBuilder, AgentConfig, Checkpoint, Event, MemorySink, Trainer, TrainerConfig};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

/// Env steps in the fixture; the test resumes for [`MORE`] after them.
const AT: u64 = 300;
const MORE: u64 = 60;
const AGENT_SEED: u64 = 5;
const ENV: &str = "Hopper-v5";

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("fixtures/checkpoints/{name}-hopper-format4.bc3"))
}

/// The fixtures' run: small networks so the files stay small, bias states kept (the buffer's
/// simulator states are part of the format).
fn configs(preset: AgentConfig) -> (AgentConfig, TrainerConfig) {
    let agent = AgentConfig {
        hidden: vec![16, 16],
        batch_size: 32,
        ..preset
    };
    let trainer = TrainerConfig {
        total_steps: AT + MORE,
        learning_starts: 200,
        eval_every: 150,
        eval_episodes: 1,
        buffer_capacity: 1_000,
        keep_states: true,
        seed: 4,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    };
    (agent, trainer)
}

fn build(config: &AgentConfig) -> (Box<dyn Agent>, Box<dyn Env>, Box<dyn Env>) {
    let device = device_by_name("flex").unwrap();
    let env = make(ENV, &EnvOptions::default()).unwrap();
    let eval_env = make(ENV, &EnvOptions::default()).unwrap();
    let agent = AgentBuilder::new(config.clone())
        .build(env.observation_space().dim(), env.action_space(), AGENT_SEED, &device)
        .unwrap();
    (agent, env, eval_env)
}

/// Events that describe learning (throughput is wall-clock).
fn learning(sink: MemorySink) -> Vec<Event> {
    sink.events
        .into_iter()
        .filter(|e| !matches!(e, Event::Throughput { .. }))
        .collect()
}

fn check(preset: AgentConfig) {
    let name = preset.name.clone();
    let (agent_config, trainer_config) = configs(preset);
    let path = fixture(&name);
    if std::env::var_os("BC3_WRITE_FIXTURES").is_some() && !path.exists() {
        let (mut a, mut env, mut eval_env) = build(&agent_config);
        let mut t = Trainer::new(trainer_config.clone(), a.as_mut(), env.as_mut(), eval_env.as_mut());
        t.run_until(AT, &mut MemorySink::default()).unwrap();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        t.save(&path).unwrap();
        eprintln!("wrote {}", path.display());
    }
    let checkpoint = Checkpoint::load(&path).unwrap_or_else(|e| {
        panic!("{name}: the committed fixture no longer loads: migrate its format in Checkpoint::load ({e})")
    });
    assert_eq!(
        (checkpoint.state.step, checkpoint.agent.updates),
        (AT, AT - 200),
        "{name}"
    );
    assert_eq!(
        checkpoint.agent.config, agent_config,
        "{name}: the fixture's agent config"
    );

    // The same run, never stopped.
    let (mut a, mut env, mut eval_env) = build(&agent_config);
    let mut straight = MemorySink::default();
    let mut t = Trainer::new(trainer_config, a.as_mut(), env.as_mut(), eval_env.as_mut());
    t.run_until(AT, &mut MemorySink::default()).unwrap();
    t.run_until(AT + MORE, &mut straight).unwrap();
    let straight = learning(straight);

    // The fixture, resumed by today's code into fresh objects.
    let (mut a, mut env, mut eval_env) = build(&agent_config);
    let mut t = Trainer::resume(checkpoint, a.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
    let mut resumed = MemorySink::default();
    t.run_until(AT + MORE, &mut resumed).unwrap();
    let resumed = learning(resumed);

    assert!(straight.len() as u64 >= MORE, "{name}: {} events", straight.len());
    assert_eq!(straight.len(), resumed.len(), "{name}: event counts");
    for (i, (s, r)) in straight.iter().zip(&resumed).enumerate() {
        assert_eq!(
            s, r,
            "{name}: event {i} after the fixture's step differs from the straight run"
        );
    }
}

#[test]
fn the_format_4_sac_fixture_resumes_bit_exactly() {
    check(AgentConfig::sac());
}

#[test]
fn the_format_4_bc3_fixture_resumes_bit_exactly() {
    check(AgentConfig::bc3());
}
