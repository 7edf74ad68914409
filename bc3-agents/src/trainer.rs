//! The ONE off-policy loop every agent shares: warm-up with uniform actions, act, store,
//! update, evaluate, emit events.

use std::time::Instant;

use bc3_core::{Env, EnvError, ReplayBuffer, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use crate::events::{Event, EventSink};

/// The loop's schedule (paper protocol: evaluate every 1000 steps over 10 episodes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainerConfig {
    /// Env steps to train for.
    pub total_steps: u64,
    /// Uniform random actions (and no updates) before this many steps.
    pub learning_starts: u64,
    /// Gradient updates per env step (update-to-data ratio).
    pub gradient_steps: usize,
    /// Evaluate every this many env steps (0: never).
    pub eval_every: u64,
    /// Deterministic episodes per evaluation.
    pub eval_episodes: usize,
    /// Replay capacity in transitions.
    pub buffer_capacity: usize,
    /// Seed of every stream of the run.
    pub seed: u64,
}

impl Default for TrainerConfig {
    fn default() -> Self {
        Self {
            total_steps: 1_000_000,
            learning_starts: 10_000,
            gradient_steps: 1,
            eval_every: 1000,
            eval_episodes: 10,
            buffer_capacity: ReplayBuffer::DEFAULT_CAPACITY,
            seed: 0,
        }
    }
}

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The environment refused a step.
    #[error("environment error at step {step}: {source}")]
    Env {
        /// Env step.
        step: u64,
        /// The env's error.
        source: EnvError,
    },
    /// A loss became NaN or infinite.
    #[error(
        "{name} is {value} at env step {step} (update {update}): training diverged; lower the learning rates or check the rewards"
    )]
    NonFinite {
        /// Env step.
        step: u64,
        /// Update count.
        update: u64,
        /// Which scalar.
        name: &'static str,
        /// Its value.
        value: f64,
    },
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Env steps done.
    pub steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Every evaluation's `(step, mean return)`.
    pub evaluations: Vec<(u64, f64)>,
}

/// Runs `agent` deterministically on `eval_env` for `episodes` episodes: (mean, std, returns).
pub fn evaluate(
    agent: &mut dyn Agent,
    eval_env: &mut dyn Env,
    episodes: usize,
    seed: u64,
) -> Result<(f64, f64, Vec<f64>), EnvError> {
    let mut returns = Vec::with_capacity(episodes);
    for e in 0..episodes {
        let mut obs = eval_env.reset(Some(seed.wrapping_add(e as u64)));
        let mut ret = 0.0;
        loop {
            let a = agent.act(&obs, false);
            let s = eval_env.step(&a)?;
            ret += s.reward;
            if s.done() {
                break;
            }
            obs = s.obs;
        }
        returns.push(ret);
    }
    let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / returns.len().max(1) as f64;
    Ok((mean, var.sqrt(), returns))
}

/// Trains `agent` on `env`, evaluating on `eval_env` (a separate, separately seeded copy).
pub fn train(
    config: &TrainerConfig,
    agent: &mut dyn Agent,
    env: &mut dyn Env,
    eval_env: &mut dyn Env,
    sink: &mut dyn EventSink,
) -> Result<TrainSummary, TrainError> {
    let space = env.action_space().clone();
    let mut buffer = ReplayBuffer::new(
        config.buffer_capacity,
        env.observation_space().dim(),
        space.dim(),
        false,
    );
    let mut warmup_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x3a1);
    let eval_seed = config.seed.wrapping_add(1 << 32);
    let mut obs = env.reset(Some(config.seed));
    let (mut ep_ret, mut ep_len) = (0.0, 0u32);
    let mut evaluations = Vec::new();
    let mut clock = (Instant::now(), 0u64);

    for step in 0..config.total_steps {
        let action: Vec<f32> = if step < config.learning_starts {
            space
                .low
                .iter()
                .zip(&space.high)
                .map(|(l, h)| warmup_rng.random_range(*l..=*h) as f32)
                .collect()
        } else {
            agent.act(&obs, true)
        };
        let s = env.step(&action).map_err(|source| TrainError::Env { step, source })?;
        // Only termination stops bootstrapping: a time-limit truncation stores terminated = false.
        buffer.push(Transition {
            obs: &obs,
            action: &action,
            reward: s.reward,
            next_obs: &s.obs,
            terminated: s.terminated,
            state: None,
        });
        ep_ret += s.reward;
        ep_len += 1;
        if s.done() {
            sink.emit(&Event::Episode {
                step: step + 1,
                ret: ep_ret,
                len: ep_len,
            });
            (ep_ret, ep_len) = (0.0, 0);
            obs = env.reset(None);
        } else {
            obs = s.obs;
        }

        if step >= config.learning_starts {
            for _ in 0..config.gradient_steps {
                let metrics = agent.update(&buffer);
                if let Some((name, value)) = metrics.non_finite() {
                    return Err(TrainError::NonFinite {
                        step: step + 1,
                        update: agent.updates(),
                        name,
                        value,
                    });
                }
                sink.emit(&Event::Update {
                    step: step + 1,
                    update: agent.updates(),
                    metrics,
                });
            }
        }

        if config.eval_every > 0 && (step + 1).is_multiple_of(config.eval_every) {
            let (mean, std, returns) = evaluate(agent, eval_env, config.eval_episodes, eval_seed)
                .map_err(|source| TrainError::Env { step, source })?;
            evaluations.push((step + 1, mean));
            sink.emit(&Event::Evaluation {
                step: step + 1,
                mean,
                std,
                returns,
            });
            let elapsed = clock.0.elapsed().as_secs_f64();
            sink.emit(&Event::Throughput {
                step: step + 1,
                steps_per_s: (step + 1 - clock.1) as f64 / elapsed.max(1e-9),
            });
            clock = (Instant::now(), step + 1);
        }
    }
    Ok(TrainSummary {
        steps: config.total_steps,
        updates: agent.updates(),
        evaluations,
    })
}
