//! The bias measurement against values known in closed form, its independence from how rollouts
//! are spread over lanes and threads, the restored states reproducing the stored transitions,
//! and the measurement running inside training for a real agent.

use bc3_agents::{
    AgentBuilder, AgentConfig, BatchPolicy, BiasConfig, BiasTask, CriticEstimates, Event, MemorySink, Trainer,
    TrainerConfig, measure_bias,
};
use bc3_core::{BoxSpace, Env, EnvError, ReplayBuffer, SimState, Step, Transition, device_by_name};
use bc3_envs::{EnvOptions, make};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const H: u32 = 40;
const GAMMA: f64 = 0.97;

/// A chain with a fixed horizon: reward `1 + a`, obs `[t / H]`, truncated after `H` steps.
/// Under a policy with E[a] = 0 the value of (s_t, a) is `(1 + a) + sum_{k=1}^{H-t-1} gamma^k`.
struct Chain {
    t: u32,
    obs_space: BoxSpace,
    act_space: BoxSpace,
}

impl Chain {
    fn new() -> Self {
        Self {
            t: 0,
            obs_space: BoxSpace::new(vec![0.0], vec![1.0]),
            act_space: BoxSpace::new(vec![-1.0], vec![1.0]),
        }
    }
}

impl Env for Chain {
    fn id(&self) -> &str {
        "Chain"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }
    fn reset(&mut self, _seed: Option<u64>) -> Vec<f64> {
        self.t = 0;
        vec![0.0]
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.t += 1;
        Ok(Step {
            obs: vec![f64::from(self.t) / f64::from(H)],
            reward: 1.0 + f64::from(action[0]),
            terminated: false,
            truncated: self.t >= H,
            info: Default::default(),
        })
    }
    fn dt(&self) -> f64 {
        1.0
    }
    fn snapshot(&self) -> SimState {
        SimState {
            physics: vec![f64::from(self.t)],
            aux: vec![],
            elapsed_steps: self.t,
        }
    }
    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        self.t = state.elapsed_steps;
        Ok(())
    }
    fn set_qpos_qvel(&mut self, _: &[f64], _: &[f64]) -> Result<Vec<f64>, EnvError> {
        Ok(vec![f64::from(self.t) / f64::from(H)])
    }
}

/// Uniform actions on [-1, 1] from the given normal noise (Phi(z) is uniform): log pi = -ln 2.
#[derive(Clone)]
struct Uniform;

fn std_normal_cdf(z: f64) -> f64 {
    // Abramowitz-Stegun 7.1.26 on erf (|error| < 1.5e-7), enough for a uniform draw.
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly =
        t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    0.5 * (1.0 + erf.copysign(z))
}

impl BatchPolicy for Uniform {
    fn noise_dim(&self) -> usize {
        1
    }
    fn act(&mut self, _obs: &[f32], n: usize, noise: &[f32]) -> (Vec<f32>, Vec<f64>) {
        let a = noise
            .iter()
            .map(|z| (2.0 * std_normal_cdf(f64::from(*z)) - 1.0) as f32)
            .collect();
        (a, vec![-(2.0f64.ln()); n])
    }
    fn boxed_clone(&self) -> Box<dyn BatchPolicy> {
        Box::new(self.clone())
    }
}

/// Always the same action.
#[derive(Clone)]
struct Constant(f32);

impl BatchPolicy for Constant {
    fn noise_dim(&self) -> usize {
        0
    }
    fn act(&mut self, _obs: &[f32], n: usize, _noise: &[f32]) -> (Vec<f32>, Vec<f64>) {
        (vec![self.0; n], vec![0.0; n])
    }
    fn boxed_clone(&self) -> Box<dyn BatchPolicy> {
        Box::new(self.clone())
    }
}

/// A buffer of chain transitions with random actions, keeping the pre-step states.
fn chain_buffer(episodes: usize) -> ReplayBuffer {
    let mut env = Chain::new();
    let mut buffer = ReplayBuffer::new(10_000, 1, 1, true);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..episodes {
        let mut obs = env.reset(None);
        loop {
            let state = env.snapshot();
            let a = [rng.random_range(-1.0f32..=1.0)];
            let s = env.step(&a).unwrap();
            buffer.push(Transition {
                obs: &obs,
                action: &a,
                reward: s.reward,
                next_obs: &s.obs,
                terminated: s.terminated,
                state: Some(&state),
            });
            if s.done() {
                break;
            }
            obs = s.obs;
        }
    }
    buffer
}

/// `sum_{k=1}^{m} gamma^k`.
fn geometric(m: u32) -> f64 {
    (1..=m).map(|k| GAMMA.powi(k as i32)).sum()
}

fn chain_factory() -> Result<Box<dyn Env>, String> {
    Ok(Box::new(Chain::new()))
}

/// Analytic Q and the per-rollout variance of the return under [`Uniform`] for a stored pair.
fn analytic(buffer: &ReplayBuffer, i: usize) -> (f64, f64, f64) {
    let t = buffer.state(i).unwrap().elapsed_steps;
    let rest = H - t - 1; // policy steps after the stored action
    let q = 1.0 + f64::from(buffer.action(i)[0]) + geometric(rest);
    let var: f64 = (1..=rest).map(|k| GAMMA.powi(2 * k as i32) / 3.0).sum();
    (q, var, geometric(rest))
}

#[test]
fn monte_carlo_values_match_the_analytic_chain_within_their_confidence_interval() {
    let buffer = chain_buffer(30);
    let config = BiasConfig {
        pairs: 300,
        rollouts: 8,
        lanes: 32,
        threads: 2,
        max_steps: 0,
    };
    let alpha = 0.3;
    // The "critic" reports the analytic value plus 1: the bias must come out as +1.
    let estimate = |obs: &[f32], act: &[f32], n: usize| -> CriticEstimates {
        CriticEstimates::single(
            (0..n)
                .map(|j| {
                    let t = (obs[j] * H as f32).round() as u32;
                    1.0 + f64::from(act[j]) + geometric(H - t - 1) + 1.0
                })
                .collect(),
        )
    };
    let r = measure_bias(&BiasTask {
        buffer: &buffer,
        estimate: &estimate,
        policy: &Uniform,
        make_env: &chain_factory,
        gamma: GAMMA,
        alpha,
        config: &config,
        step: 0,
        updates: None,
        seed: 9,
    })
    .unwrap();
    assert_eq!((r.pairs, r.rollouts, r.per_pair.len()), (300, 8, 300));

    let (mut diff, mut var, mut analytic_mean) = (0.0, 0.0, 0.0);
    for p in &r.per_pair {
        let (q, v, soft_extra) = analytic(&buffer, p.index);
        diff += p.true_mean - q;
        var += v / 8.0;
        analytic_mean += q / 300.0;
        // Under the uniform policy log pi is the constant -ln 2: the soft return adds exactly
        // alpha ln 2 per policy step.
        assert!(
            (p.soft_mean - p.true_mean - alpha * 2f64.ln() * soft_extra).abs() < 1e-9,
            "soft return of pair {}",
            p.index
        );
        assert!((p.estimate - q - 1.0).abs() < 1e-4, "estimate of pair {}", p.index);
    }
    let z = diff / var.sqrt();
    assert!(
        z.abs() < 4.5,
        "MC mean is {z:.2} standard errors from the analytic value"
    );
    assert!(
        (r.true_value - analytic_mean).abs() < 4.5 * r.true_value_sem_pairs.max(1e-9),
        "true value {} vs analytic {analytic_mean} (s.e. {})",
        r.true_value,
        r.true_value_sem_pairs
    );
    assert!(
        (r.bias - 1.0).abs() < 4.5 * r.true_value_sem_pairs + 1e-6,
        "bias {}",
        r.bias
    );
    // REDQ's normalisation divides by the SOFT return per pair (what REDQ's code does for its
    // soft critics); the plain variant by the plain return. Recomputed from the per-pair values.
    let norm = |g: fn(&bc3_agents::PairValue) -> f64| -> (f64, f64) {
        let v: Vec<f64> = r
            .per_pair
            .iter()
            .map(|p| (p.estimate - g(p)) / g(p).abs().max(10.0))
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (
            m,
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt(),
        )
    };
    let (soft_m, soft_s) = norm(|p| p.soft_mean);
    let (plain_m, plain_s) = norm(|p| p.true_mean);
    assert!((r.normalized_bias_mean - soft_m).abs() < 1e-12);
    assert!((r.normalized_bias_std - soft_s).abs() < 1e-12);
    assert!((r.plain_normalized_bias_mean - plain_m).abs() < 1e-12);
    assert!((r.plain_normalized_bias_std - plain_s).abs() < 1e-12);
    // With alpha > 0 the two differ: the soft return is larger by alpha ln 2 per policy step.
    assert!(r.soft_true_value > r.true_value + 1e-6);
    assert_eq!(r.alpha, alpha);
    assert!((r.soft_bias - (r.estimate - r.soft_true_value)).abs() < 1e-12);
}

#[test]
fn both_estimators_and_the_member_spread_are_measured_with_pair_level_errors() {
    let buffer = chain_buffer(10);
    let config = BiasConfig {
        pairs: 50,
        rollouts: 4,
        lanes: 8,
        threads: 1,
        max_steps: 0,
    };
    // Three "critics" at analytic + {0, 3, 9}: own rule = the min (+0), mean = +4, sample std
    // (ddof 1) across members = sqrt(((0-4)^2 + (3-4)^2 + (9-4)^2) / 2) = sqrt(21).
    let estimate = |obs: &[f32], act: &[f32], n: usize| -> CriticEstimates {
        let truth: Vec<f64> = (0..n)
            .map(|j| {
                let t = (obs[j] * H as f32).round() as u32;
                1.0 + f64::from(act[j]) + 1.5 * geometric(H - t - 1)
            })
            .collect();
        let members: Vec<f64> = [0.0, 3.0, 9.0]
            .iter()
            .flat_map(|off| truth.iter().map(move |q| q + off))
            .collect();
        CriticEstimates { own: truth, members }
    };
    // One task, with the estimator as the variable.
    let measure_with = |estimate: &bc3_agents::bias::Estimator<'_>| {
        measure_bias(&BiasTask {
            buffer: &buffer,
            estimate,
            policy: &Constant(0.5),
            make_env: &chain_factory,
            gamma: GAMMA,
            alpha: 0.0,
            config: &config,
            step: 7,
            updates: Some(3),
            seed: 2,
        })
    };
    let r = measure_with(&estimate).unwrap();
    assert_eq!((r.members, r.updates), (Some(3), Some(3)));
    assert!(r.bias.abs() < 1e-6, "own estimate is exact: {}", r.bias);
    assert!((r.mean_bias - 4.0).abs() < 1e-6, "member mean is +4: {}", r.mean_bias);
    assert!((r.member_std - 21f64.sqrt()).abs() < 1e-9, "{}", r.member_std);
    for p in &r.per_pair {
        assert!((p.mean_estimate - p.estimate - 4.0).abs() < 1e-6);
    }
    // A noise-free policy's R rollouts are copies: the standard error is over the M pairs
    // (sample std, ddof 1, of the pair means / sqrt(M)), not over M x R returns (which would
    // be sqrt(R) smaller).
    let means: Vec<f64> = r.per_pair.iter().map(|p| p.true_mean).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let sd = (means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64).sqrt();
    assert!(
        (r.true_value_sem_pairs - sd / 50f64.sqrt()).abs() < 1e-12,
        "{} vs {}",
        r.true_value_sem_pairs,
        sd / 50f64.sqrt()
    );
    assert!(
        r.bias_sem_pairs < 1e-6,
        "the own estimate's per-pair bias is 0 everywhere"
    );
    // A malformed estimator is refused, not measured.
    let short = |_: &[f32], _: &[f32], n: usize| CriticEstimates::single(vec![0.0; n - 1]);
    assert!(measure_with(&short).is_err());
    // An estimator that returns no member values has no member mean: refused, not read as 0.
    let memberless = |_: &[f32], _: &[f32], n: usize| CriticEstimates {
        own: vec![0.0; n],
        members: Vec::new(),
    };
    let err = measure_with(&memberless).expect_err("no member values");
    assert!(err.to_string().contains("no member values"), "{err}");
}

#[test]
fn a_deterministic_policy_gives_the_exact_value() {
    let buffer = chain_buffer(10);
    let config = BiasConfig {
        pairs: 100,
        rollouts: 3,
        lanes: 16,
        threads: 1,
        max_steps: 0,
    };
    let zero = |_: &[f32], _: &[f32], n: usize| CriticEstimates::single(vec![0.0; n]);
    let r = measure_bias(&BiasTask {
        buffer: &buffer,
        estimate: &zero,
        policy: &Constant(0.5),
        make_env: &chain_factory,
        gamma: GAMMA,
        alpha: 0.0,
        config: &config,
        step: 0,
        updates: None,
        seed: 1,
    })
    .unwrap();
    for p in &r.per_pair {
        let t = buffer.state(p.index).unwrap().elapsed_steps;
        let q = 1.0 + f64::from(buffer.action(p.index)[0]) + 1.5 * geometric(H - t - 1);
        assert!(
            (p.true_mean - q).abs() < 1e-9,
            "pair {}: {} vs {q}",
            p.index,
            p.true_mean
        );
        assert!(p.true_std < 1e-12, "pair {}: std {}", p.index, p.true_std);
    }
    // Every rollout runs to the horizon, and a noise-free policy's R rollouts are identical, so
    // one per pair is simulated: steps = sum over pairs of (H - t).
    let steps: u64 = r
        .per_pair
        .iter()
        .map(|p| u64::from(H - buffer.state(p.index).unwrap().elapsed_steps))
        .sum();
    assert_eq!(r.env_steps, steps);
    assert_eq!(r.rollouts, 3);
}

#[test]
fn results_do_not_depend_on_lanes_or_threads() {
    let buffer = chain_buffer(10);
    let zero = |_: &[f32], _: &[f32], n: usize| CriticEstimates::single(vec![0.0; n]);
    let run = |lanes, threads| {
        let config = BiasConfig {
            pairs: 60,
            rollouts: 4,
            lanes,
            threads,
            max_steps: 0,
        };
        measure_bias(&BiasTask {
            buffer: &buffer,
            estimate: &zero,
            policy: &Uniform,
            make_env: &chain_factory,
            gamma: GAMMA,
            alpha: 0.1,
            config: &config,
            step: 0,
            updates: None,
            seed: 3,
        })
        .unwrap()
        .per_pair
    };
    // Compared as printed (every f64 to its last digit): one critic's member_std is NaN (no
    // spread to estimate), which no two values equal.
    let a = format!("{:?}", run(5, 1));
    assert_eq!(a, format!("{:?}", run(64, 2)));
    assert_eq!(a, format!("{:?}", run(1, 2)));
}

/// The message `measure_bias` refuses `buffer` under `config` with.
fn refusal(buffer: &ReplayBuffer, config: &BiasConfig) -> String {
    let zero = |_: &[f32], _: &[f32], n: usize| CriticEstimates::single(vec![0.0; n]);
    measure_bias(&BiasTask {
        buffer,
        estimate: &zero,
        policy: &Constant(0.0),
        make_env: &chain_factory,
        gamma: GAMMA,
        alpha: 0.0,
        config,
        step: 0,
        updates: None,
        seed: 0,
    })
    .unwrap_err()
    .to_string()
}

#[test]
fn errors_name_the_problem() {
    let err = refusal(&ReplayBuffer::new(10, 1, 1, false), &BiasConfig::default());
    assert!(err.contains("empty"), "{err}");
    let mut buffer = ReplayBuffer::new(10, 1, 1, false);
    buffer.push(Transition {
        obs: &[0.0],
        action: &[0.0],
        reward: 1.0,
        next_obs: &[0.1],
        terminated: false,
        state: None,
    });
    let err = refusal(&buffer, &BiasConfig::default());
    assert!(err.contains("keep_states") && err.contains("bias_every"), "{err}");
    let bad = BiasConfig {
        rollouts: 0,
        ..BiasConfig::default()
    };
    let err = refusal(&chain_buffer(1), &bad);
    assert!(err.contains("rollouts (0)"), "{err}");
}

fn small(config: AgentConfig) -> AgentConfig {
    AgentConfig {
        hidden: vec![32, 32],
        batch_size: 32,
        ..config
    }
}

#[test]
fn stored_states_reproduce_the_stored_transitions_exactly() {
    // Random warm-up on Hopper through the trainer, keeping states; then every sampled
    // transition is replayed from its restored state in a fresh env copy.
    let device = device_by_name("flex").unwrap();
    let mut env = make("Hopper-v5", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Hopper-v5", &EnvOptions::default()).unwrap();
    let mut agent = AgentBuilder::new(small(AgentConfig::sac()))
        .build(11, env.action_space(), 0, &device)
        .unwrap();
    let config = TrainerConfig {
        total_steps: 3000,
        learning_starts: 10_000,
        eval_every: 0,
        buffer_capacity: 10_000,
        keep_states: true,
        ..TrainerConfig::default()
    };
    let mut trainer = Trainer::new(config, agent.as_mut(), env.as_mut(), eval_env.as_mut());
    trainer.run_until(3000, &mut MemorySink::default()).unwrap();
    let buffer = trainer.buffer();
    assert!(buffer.keeps_states());
    let mut fresh = make("Hopper-v5", &EnvOptions::default()).unwrap();
    fresh.reset(Some(99));
    let mut terminations = 0;
    for i in (0..buffer.len()).step_by(7) {
        fresh.restore(buffer.state(i).unwrap()).unwrap();
        let s = fresh.step(buffer.action(i)).unwrap();
        assert_eq!(s.reward as f32, buffer.reward(i), "reward of transition {i}");
        let next: Vec<f32> = s.obs.iter().map(|v| *v as f32).collect();
        assert_eq!(next, buffer.next_obs(i), "next obs of transition {i}");
        assert_eq!(s.terminated, buffer.terminated(i), "termination of transition {i}");
        terminations += usize::from(s.terminated);
    }
    assert!(terminations > 0, "random Hopper episodes should end by falling");
}

#[test]
fn training_measures_bias_every_bias_every_steps() {
    let device = device_by_name("flex").unwrap();
    for preset in [AgentConfig::sac(), AgentConfig::ddpg()] {
        let mut env = make("Hopper-v5", &EnvOptions::default()).unwrap();
        let mut eval_env = make("Hopper-v5", &EnvOptions::default()).unwrap();
        let mut agent = AgentBuilder::new(small(preset.clone()))
            .build(11, env.action_space(), 0, &device)
            .unwrap();
        let config = TrainerConfig {
            total_steps: 1200,
            learning_starts: 500,
            eval_every: 0,
            buffer_capacity: 10_000,
            bias_every: 600,
            bias: BiasConfig {
                pairs: 40,
                rollouts: 2,
                lanes: 16,
                threads: 2,
                max_steps: 0,
            },
            ..TrainerConfig::default()
        };
        let mut trainer = Trainer::new(config, agent.as_mut(), env.as_mut(), eval_env.as_mut());
        trainer.set_env_factory(Box::new(|| {
            make("Hopper-v5", &EnvOptions::default()).map_err(|e| e.to_string())
        }));
        let mut sink = MemorySink::default();
        trainer.run_until(1200, &mut sink).unwrap();
        let reports: Vec<_> = sink
            .events
            .iter()
            .filter_map(|e| match e {
                Event::Bias { step, report } => Some((*step, report.clone())),
                _ => None,
            })
            .collect();
        assert_eq!(
            reports.iter().map(|r| r.0).collect::<Vec<_>>(),
            vec![600, 1200],
            "{}",
            preset.name
        );
        for (_, r) in &reports {
            assert_eq!(r.per_pair.len(), 40);
            assert!(r.estimate.is_finite() && r.true_value.is_finite() && r.true_value_sem_pairs > 0.0);
            // Hopper's returns over at most 1000 steps of rewards of order 1.
            assert!(r.true_value.abs() < 1000.0, "{}: {}", preset.name, r.true_value);
            assert!(
                r.env_steps >= 80,
                "{}: every rollout takes at least its stored step",
                preset.name
            );
            if preset.name == "ddpg" {
                assert_eq!(r.soft_true_value, r.true_value);
            } else {
                assert_ne!(r.soft_true_value, r.true_value);
            }
            // Both estimators: SAC's own is the min of its 2 critics, so it lies below their
            // mean at every pair by exactly the half-distance (= the sample std of two values
            // over sqrt 2); DDPG's one critic is its own mean, with no spread to estimate.
            assert_eq!(r.members, Some(preset.members));
            // One update per env step after learning_starts (500).
            assert_eq!(r.updates, Some(r.step - 500));
            for p in &r.per_pair {
                if preset.name == "ddpg" {
                    assert_eq!(p.mean_estimate, p.estimate);
                    assert!(p.member_std.is_nan(), "one critic: {}", p.member_std);
                } else {
                    assert!(
                        p.estimate <= p.mean_estimate + 1e-9,
                        "min above mean at pair {}",
                        p.index
                    );
                    let gap = p.mean_estimate - p.estimate;
                    assert!(
                        (gap * std::f64::consts::SQRT_2 - p.member_std).abs() < 1e-4 * (1.0 + gap),
                        "{gap} vs {}",
                        p.member_std
                    );
                }
            }
            assert!((r.mean_bias - (r.mean_estimate - r.true_value)).abs() < 1e-9);
        }
    }
}
