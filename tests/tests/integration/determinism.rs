//! Same seed and thread count, same run: every update's scalars and every evaluation identical.
//! A diverging run stops with an error naming the step and the loss.

use bc3_agents::{AgentBuilder, AgentConfig, Checkpoint, Event, MemorySink, TrainError, Trainer, TrainerConfig, train};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

fn short_run(agent: AgentConfig, seed: u64) -> Result<Vec<Event>, TrainError> {
    run_with(agent, seed, (vec![32, 32], 64), 700)
}

/// A Pendulum run of `steps` env steps (300 random ones first) with the given widths and batch.
fn run_with(
    agent: AgentConfig,
    seed: u64,
    (hidden, batch_size): (Vec<usize>, usize),
    steps: u64,
) -> Result<Vec<Event>, TrainError> {
    let device = device_by_name("flex").unwrap();
    let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let agent = AgentConfig {
        hidden,
        batch_size,
        ..agent
    };
    let mut agent = AgentBuilder::new(agent).build(3, &space, seed, &device).unwrap();
    let trainer = TrainerConfig {
        total_steps: steps,
        learning_starts: 300,
        gradient_steps: 1,
        eval_every: steps / 2,
        eval_episodes: 2,
        buffer_capacity: 10_000,
        seed,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    };
    let mut sink = MemorySink::default();
    train(&trainer, agent.as_mut(), env.as_mut(), eval_env.as_mut(), &mut sink)?;
    Ok(sink
        .events
        .into_iter()
        .filter(|e| !matches!(e, Event::Throughput { .. }))
        .collect())
}

#[test]
fn same_seed_same_run_for_every_family() {
    for agent in [AgentConfig::bc3(), AgentConfig::sac(), AgentConfig::td3()] {
        let name = agent.name.clone();
        let a = short_run(agent.clone(), 7).unwrap();
        let b = short_run(agent.clone(), 7).unwrap();
        assert!(
            a.iter().filter(|e| matches!(e, Event::Update { .. })).count() == 400,
            "{name}: updates"
        );
        assert_eq!(a, b, "{name}: two runs with seed 7 differ");
        let c = short_run(agent, 8).unwrap();
        assert_ne!(a, c, "{name}: seeds 7 and 8 gave the same run");
    }
}

/// Layers wide enough that products, Adam and Polyak are split across threads: each thread
/// count repeats itself, and (with MKL in strict reproducible mode and with the `gemm`
/// crate alike) 1, 2 and 3 threads give the same run, because every output element is computed
/// by the same sequential kernel whatever rows its thread got.
#[test]
fn thread_counts_give_the_same_run() {
    for agent in [AgentConfig::bc3(), AgentConfig::sac()] {
        let name = agent.name.clone();
        // The kernel is chosen per thread, so `without_mkl`/`with_mkl` go INSIDE the pool (outside it,
        // the pool's workers would still use MKL and the gemm crate would go untested).
        let run = |threads: usize, gemm: bool| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let go = || run_with(agent.clone(), 3, (vec![128, 128], 128), 420).unwrap();
                if gemm {
                    bc3_core::kernels::blas::without_mkl(go)
                } else {
                    bc3_core::kernels::blas::with_mkl(go)
                }
            })
        };
        for kernel in ["MKL", "gemm crate"] {
            let run = |threads| run(threads, kernel != "MKL");
            let one = run(1);
            assert_eq!(one.iter().filter(|e| matches!(e, Event::Update { .. })).count(), 120);
            for threads in [2, 3] {
                let many = run(threads);
                assert_eq!(
                    many,
                    run(threads),
                    "{name} ({kernel}): two runs on {threads} threads differ"
                );
                assert_eq!(one, many, "{name} ({kernel}): 1 and {threads} threads differ");
            }
        }
    }
}

#[test]
fn a_diverging_loss_stops_the_run_with_its_step_and_name_after_saving_the_last_good_state() {
    let device = device_by_name("flex").unwrap();
    let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let agent = AgentConfig {
        hidden: vec![32, 32],
        batch_size: 64,
        critic_lr: 1e30,
        actor_lr: 1e30,
        ..AgentConfig::td3()
    };
    let mut agent = AgentBuilder::new(agent).build(3, &space, 1, &device).unwrap();
    let config = TrainerConfig {
        total_steps: 2000,
        learning_starts: 300,
        gradient_steps: 1,
        eval_every: 0,
        eval_episodes: 1,
        buffer_capacity: 10_000,
        seed: 1,
        checkpoint_every: 300,
        ..TrainerConfig::default()
    };
    let dir = std::env::temp_dir().join(format!("bc3-diverge-{}", std::process::id()));
    let path = dir.join("checkpoint.bc3");
    let mut trainer = Trainer::new(config, agent.as_mut(), env.as_mut(), eval_env.as_mut());
    let err = trainer
        .run_with_checkpoints(&path, &mut MemorySink::default())
        .unwrap_err();
    match &err {
        TrainError::NonFinite {
            step, name, last_good, ..
        } => {
            assert!(*step > 300, "diverged before learning started? step {step}");
            assert!(!name.is_empty());
            assert_eq!(last_good.as_ref().map(|(s, _)| *s), Some(300));
        }
        other => panic!("expected NonFinite, got {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("at env step") && msg.contains("diverged") && msg.contains("checkpoint of step 300"),
        "{msg}"
    );
    // The last good state is intact and loadable.
    let checkpoint = Checkpoint::load(&path).unwrap();
    assert_eq!(checkpoint.state.step, 300);
    std::fs::remove_dir_all(dir).ok();
}
