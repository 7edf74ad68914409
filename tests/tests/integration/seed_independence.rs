//! Five run seeds are five independent trials: no training reset and no evaluation start state
//! occurs in two runs, and one run evaluates from the same start states every time.
//!
//! (Before `bc3_core::seeding`, resets were seeded `seed + episode`: run seed 1's i-th episode
//! started where run seed 0's (i+1)-th did, and evaluations used `seed + 2^32 + e`, so seeds
//! 0-4 shared most of their evaluation start states. This test fails on that scheme.)

use std::collections::HashMap;

use bc3_agents::{AgentBuilder, AgentConfig, MemorySink, Trainer, TrainerConfig};
use bc3_core::{Env, Wrapper, device_by_name};
use bc3_envs::{EnvOptions, make};

/// Wraps an env and records the observation returned by every reset.
struct RecordResets {
    inner: Box<dyn Env>,
    starts: Vec<Vec<f64>>,
}

impl Wrapper for RecordResets {
    type Inner = dyn Env;
    fn inner(&self) -> &Self::Inner {
        &*self.inner
    }
    fn inner_mut(&mut self) -> &mut Self::Inner {
        &mut *self.inner
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let obs = self.inner_mut().reset(seed);
        self.starts.push(obs.clone());
        obs
    }
}

const EVALS: usize = 3;
const EVAL_EPISODES: usize = 5;

/// (training reset states, evaluation start states) of a warm-up-only Hopper run.
fn starts(seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let device = device_by_name("flex").unwrap();
    let record = |id| RecordResets {
        inner: make(id, &EnvOptions::default()).unwrap(),
        starts: Vec::new(),
    };
    let mut env = record("Hopper-v5");
    let mut eval_env = record("Hopper-v5");
    let space = Env::action_space(&env).clone();
    let agent = AgentConfig {
        hidden: vec![16],
        ..AgentConfig::sac()
    };
    let mut agent = AgentBuilder::new(agent).build(11, &space, seed, &device).unwrap();
    let config = TrainerConfig {
        total_steps: 3000,
        // Uniform actions throughout: Hopper falls within tens of steps, so ~100 resets a run.
        learning_starts: 3000,
        eval_every: 1000,
        eval_episodes: EVAL_EPISODES,
        buffer_capacity: 3000,
        seed,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    };
    let mut trainer = Trainer::new(config, agent.as_mut(), &mut env, &mut eval_env);
    trainer.run_until(3000, &mut MemorySink::default()).unwrap();
    drop(trainer);
    (env.starts, eval_env.starts)
}

/// The bit pattern of a state, for exact comparison.
fn key(obs: &[f64]) -> Vec<u64> {
    obs.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn no_start_state_is_shared_by_two_run_seeds() {
    let mut train_owner: HashMap<Vec<u64>, u64> = HashMap::new();
    let mut eval_owner: HashMap<Vec<u64>, u64> = HashMap::new();
    for seed in 0..5 {
        let (train, eval) = starts(seed);
        assert!(train.len() > 50, "seed {seed}: only {} training resets", train.len());
        assert_eq!(eval.len(), EVALS * EVAL_EPISODES, "seed {seed}: evaluation resets");
        // One run evaluates from the same start states every time: a curve compares like with like.
        for e in 1..EVALS {
            assert_eq!(
                eval[e * EVAL_EPISODES..(e + 1) * EVAL_EPISODES],
                eval[..EVAL_EPISODES],
                "seed {seed}: evaluation {e} starts elsewhere than evaluation 0"
            );
        }
        for obs in &train {
            if let Some(other) = train_owner.insert(key(obs), seed)
                && other != seed
            {
                panic!("a training reset state of seed {seed} also occurs in seed {other}");
            }
        }
        for obs in &eval[..EVAL_EPISODES] {
            let previous = eval_owner.insert(key(obs), seed);
            assert!(
                previous.is_none(),
                "an evaluation start state of seed {seed} also occurs in seed {previous:?}"
            );
        }
    }
    // Training and evaluation streams do not overlap either.
    for k in eval_owner.keys() {
        assert!(
            !train_owner.contains_key(k),
            "an evaluation start state is also a training reset"
        );
    }
}
