//! Learning tests that can fail: every algorithm must solve Pendulum-v1 (mean deterministic
//! return >= -250 over 10 evaluation episodes) within 15k env steps, for 2 seeds, with the
//! quick presets of `configs/quick/` (2 x 64 networks, batch 128).

use bc3_agents::{AgentBuilder, AgentConfig, MemorySink, TrainerConfig, train};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

/// The bar every algorithm must clear on Pendulum-v1.
const SOLVED: f64 = -250.0;

pub fn quick(mut agent: AgentConfig) -> AgentConfig {
    agent.hidden = vec![64, 64];
    agent.batch_size = 128;
    agent
}

fn trainer(seed: u64) -> TrainerConfig {
    TrainerConfig {
        total_steps: 15_000,
        learning_starts: 1_000,
        gradient_steps: 1,
        eval_every: 5_000,
        eval_episodes: 10,
        buffer_capacity: 100_000,
        seed,
    }
}

fn final_return(agent: AgentConfig, seed: u64) -> f64 {
    let device = device_by_name("flex").unwrap();
    let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut agent = AgentBuilder::new(agent)
        .build(
            env.observation_space().dim(),
            &env.action_space().clone(),
            seed,
            &device,
        )
        .unwrap();
    let mut sink = MemorySink::default();
    let t0 = std::time::Instant::now();
    let summary = train(
        &trainer(seed),
        agent.as_mut(),
        env.as_mut(),
        eval_env.as_mut(),
        &mut sink,
    )
    .unwrap();
    let last = summary.evaluations.last().unwrap().1;
    eprintln!(
        "{} seed {seed}: evaluations {:?} in {:.0} s",
        agent.name(),
        summary.evaluations,
        t0.elapsed().as_secs_f64()
    );
    last
}

fn check(agent: AgentConfig) {
    for seed in [1, 2] {
        let ret = final_return(quick(agent.clone()), seed);
        assert!(
            ret >= SOLVED,
            "{} seed {seed}: final mean return {ret:.1} < {SOLVED}",
            agent.name
        );
    }
}

#[test]
fn sac_solves_pendulum() {
    check(AgentConfig::sac());
}

#[test]
fn bc3_solves_pendulum() {
    // Table 1's learning rate (1e-4) needs more than 15k steps; the quick preset uses 3e-4.
    check(AgentConfig {
        actor_lr: 3e-4,
        critic_lr: 3e-4,
        ..AgentConfig::bc3_text_alpha()
    });
}

#[test]
fn td3_solves_pendulum() {
    check(AgentConfig::td3());
}

#[test]
fn ddpg_solves_pendulum() {
    check(AgentConfig::ddpg());
}
