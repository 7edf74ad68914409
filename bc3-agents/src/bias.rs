//! The estimation-bias experiment (the paper's Figure 1, REDQ's normalised bias) for any agent:
//! sample stored state-action pairs, ask the critic for Q(s, a), and compare with Monte-Carlo
//! returns of the current policy restarted from the stored simulator state.
//!
//! Rollouts run vectorised: each worker thread owns `lanes` env copies stepped in lockstep with
//! one batched actor forward per step, and refills a lane from a shared job counter as soon as
//! its episode ends, so both cores stay busy until the last rollout.
//!
//! Two estimates are measured at every pair, so that algorithms can be compared on one
//! estimator: the agent's own (its target rule: the min of 2 critics for SAC/TD3, the mean of K
//! for BC3, the one critic for DDPG) and the plain mean over all K members (REDQ's estimate),
//! with the across-member std of Q (the ensemble's diversity, the paper's mechanism).
//!
//! True values are discounted returns until termination or the episode's own time limit (the
//! stored state carries the time-limit counter), as in the paper and in REDQ. A critic that
//! bootstraps through truncations therefore looks optimistic on pairs close to the limit.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use bc3_core::seeding::{self, Stream};
use bc3_core::stats::{mean, std};
use bc3_core::{Env, EnvError, ReplayBuffer};

use crate::agent::CriticEstimates;
use rand::seq::index;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::agent::BatchPolicy;
use crate::config::BiasConfig;

/// One sampled pair's numbers: also a row of a run's `bias-pairs.csv` (these field names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairValue {
    /// Env step of the measurement.
    pub step: u64,
    /// Its index in the replay buffer.
    pub index: usize,
    /// The agent's own estimate Q(s, a): its target rule over the K critics.
    pub estimate: f64,
    /// The plain mean of the K critics' Q(s, a) (the same number as `estimate` for a mean rule
    /// or K = 1; NaN in rows written before bc3 measured it).
    #[serde(default = "nan")]
    pub mean_estimate: f64,
    /// Std (ddof 0) of Q(s, a) across the K critics (0 for K = 1; NaN in older rows).
    #[serde(default = "nan")]
    pub member_std: f64,
    /// Mean plain discounted return `G = sum_t gamma^t r_t` over the rollouts (the paper's
    /// Figure 1 "true value").
    pub true_mean: f64,
    /// Std (ddof 0) of the plain returns over the rollouts.
    pub true_std: f64,
    /// Mean entropy-augmented (soft) return `G_soft = r_0 + sum_{t>=1} gamma^t (r_t - alpha
    /// log pi(a_t|s_t))`: what a soft critic estimates (equal to `true_mean` when alpha = 0).
    pub soft_mean: f64,
    /// Std (ddof 0) of the soft returns over the rollouts.
    pub soft_std: f64,
}

/// What one measurement found. "Plain" compares the estimate with the discounted return (the
/// paper's Figure 1); "soft" with the entropy-augmented return the soft family's critics learn
/// (the same numbers for the deterministic family, whose alpha is 0). Without `per_pair`, also
/// a row of a run's `bias.csv` (these field names, in this order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BiasReport {
    /// Env step of the measurement (the training step, or the checkpoint's).
    pub step: u64,
    /// Pairs measured (M).
    pub pairs: usize,
    /// Rollouts per pair (R).
    pub rollouts: usize,
    /// The temperature of the soft return (0 for the deterministic family).
    pub alpha: f64,
    /// Gradient updates the agent had made when measured (0: the critic is still its random
    /// initialisation, and no claim may use the row). Empty in rows written before bc3 recorded it.
    #[serde(default)]
    pub updates: Option<u64>,
    /// Critic members K.
    #[serde(default)]
    pub members: Option<usize>,
    /// Mean of the agent's own estimate (its target rule) over the pairs.
    pub estimate: f64,
    /// Mean plain Monte-Carlo return.
    pub true_value: f64,
    /// `estimate - true_value`.
    pub bias: f64,
    /// Mean soft Monte-Carlo return.
    pub soft_true_value: f64,
    /// `estimate - soft_true_value`.
    pub soft_bias: f64,
    /// REDQ's normalised bias as REDQ's code computes it, mean over pairs of
    /// `(Q - G_soft) / max(|G_soft|, 10)` (G_soft = G for the deterministic family).
    pub normalized_bias_mean: f64,
    /// Its std (ddof 0) over pairs.
    pub normalized_bias_std: f64,
    /// The same normalisation against the plain return, `(Q - G) / max(|G|, 10)`.
    pub plain_normalized_bias_mean: f64,
    /// Its std (ddof 0) over pairs.
    pub plain_normalized_bias_std: f64,
    /// Standard error of `true_value` over the M pairs (sample std, ddof 1, of the pair means
    /// over sqrt(M)): a noise-free policy's R rollouts are copies of one, so pairs, not
    /// rollouts, are the independent draws. (The column `true_value_sem` of files written before
    /// 2026-12-15 was the SEM over all M x R returns: another quantity, so another name.)
    #[serde(default = "nan")]
    pub true_value_sem_pairs: f64,
    /// Standard error of `soft_true_value`, likewise over pairs (ddof 1).
    #[serde(default = "nan")]
    pub soft_true_value_sem_pairs: f64,
    /// Mean over pairs of the plain mean of the K critics (REDQ's estimator, one for all
    /// algorithms; equal to `estimate` for BC3 and DDPG). NaN in rows written before.
    #[serde(default = "nan")]
    pub mean_estimate: f64,
    /// `mean_estimate - true_value`.
    #[serde(default = "nan")]
    pub mean_bias: f64,
    /// `mean_estimate - soft_true_value`.
    #[serde(default = "nan")]
    pub mean_soft_bias: f64,
    /// REDQ's normalised bias of the member mean against the soft return (mean over pairs).
    #[serde(default = "nan")]
    pub mean_normalized_bias_mean: f64,
    /// Mean over pairs of the across-member std of Q (the ensemble's diversity; 0 for K = 1).
    #[serde(default = "nan")]
    pub member_std: f64,
    /// Standard error over pairs (ddof 1) of the per-pair bias of `estimate` against the plain
    /// return. (`bias_sem`, in files written before 2026-12-21, used ddof 0.)
    #[serde(default = "nan")]
    pub bias_sem_pairs: f64,
    /// Env steps simulated (a noise-free policy's R rollouts from one pair are identical, so
    /// only one is simulated).
    pub env_steps: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Per-pair values (`bias-pairs.csv`, not a column of `bias.csv`).
    #[serde(skip)]
    pub per_pair: Vec<PairValue>,
}

/// Missing columns of rows written by an older bc3 read as NaN ("not measured").
fn nan() -> f64 {
    f64::NAN
}

/// Why a measurement could not be made.
#[derive(Debug, thiserror::Error)]
pub enum BiasError {
    /// The buffer does not keep simulator states.
    #[error(
        "the replay buffer keeps no simulator states, so stored pairs cannot be restored: train with \
         trainer.bias_every > 0 (or trainer.keep_states = true) to measure bias"
    )]
    NoStates,
    /// Nothing stored yet.
    #[error("the replay buffer is empty: nothing to measure")]
    Empty,
    /// An env copy could not be made.
    #[error("making an env copy for the bias rollouts failed: {0}")]
    MakeEnv(String),
    /// The env refused a restore or a step.
    #[error("bias rollout failed: {0}")]
    Env(#[from] EnvError),
    /// A bad configuration.
    #[error("invalid bias config: {0}")]
    Config(String),
}

/// Makes one env copy for a worker.
pub type EnvFactory<'a> = dyn Fn() -> Result<Box<dyn Env>, String> + Sync + 'a;

/// One rollout in flight in a lane.
struct Lane {
    env: Box<dyn Env>,
    job: usize,
    obs: Vec<f32>,
    discount: f64,
    ret: f64,
    soft: f64,
    steps: usize,
    rng: ChaCha8Rng,
}

/// A finished rollout: (job, return, soft return, steps).
type Done = (usize, f64, f64, usize);

/// What starting a job gave: a running lane, or the env back when the stored step ended it.
enum Started {
    Running(Box<Lane>),
    Ended(Box<dyn Env>, Done),
}

/// The critic estimates being measured: `(obs [n, obs_dim], actions [n, act_dim], n)` -> the
/// agent's own `[n]` and the members' `[K, n]`.
pub type Estimator<'a> = dyn Fn(&[f32], &[f32], usize) -> CriticEstimates + 'a;

/// Restores pair `i`'s state in `env` and applies its stored action: the lane of job `job`, or
/// the env back with the finished rollout when that first step ended the episode.
fn start_lane(run: &Rollouts<'_>, mut env: Box<dyn Env>, i: usize, job: usize) -> Result<Started, BiasError> {
    let state = run.buffer.state(i).ok_or(BiasError::NoStates)?;
    env.restore(state)?;
    let s = env.step(run.buffer.action(i))?;
    if s.done() || run.max_steps <= 1 {
        return Ok(Started::Ended(env, (job, s.reward, s.reward, 1)));
    }
    Ok(Started::Running(Box::new(Lane {
        env,
        job,
        obs: s.obs.iter().map(|v| *v as f32).collect(),
        discount: run.gamma,
        ret: s.reward,
        soft: s.reward,
        steps: 1,
        // Each rollout has its own noise stream: results do not depend on lanes or threads.
        rng: seeding::rng(run.seed, Stream::BiasRollout, job as u64),
    })))
}

/// What every worker of one measurement shares: the task, the sampled pairs and the job counter.
struct Rollouts<'a> {
    /// The transitions the pairs restart from.
    buffer: &'a ReplayBuffer,
    /// Lanes per worker.
    lanes: usize,
    /// Env copies.
    make_env: &'a EnvFactory<'a>,
    /// Discount and temperature of the returns.
    gamma: f64,
    alpha: f64,
    /// Seed of the rollouts' noise streams.
    seed: u64,
    /// Buffer rows of the sampled pairs.
    pairs: Vec<usize>,
    /// Rollouts simulated per pair (1 for a noise-free policy, else R).
    per_pair: usize,
    /// Step cap of one rollout (`usize::MAX`: only the env's own limit).
    max_steps: usize,
    /// The next job to start; job `j` is rollout `j % per_pair` of pair `j / per_pair`.
    next_job: AtomicUsize,
}

/// Runs jobs from the shared counter until none are left.
fn worker(run: &Rollouts<'_>, mut policy: Box<dyn BatchPolicy>) -> Result<Vec<Done>, BiasError> {
    let (lanes_per_worker, gamma, alpha) = (run.lanes, run.gamma, run.alpha);
    let jobs = run.pairs.len() * run.per_pair;
    let obs_dim = run.buffer.obs_dim();
    let noise_dim = policy.noise_dim();
    let max_steps = run.max_steps;
    let mut done = Vec::new();
    let mut lanes: Vec<Lane> = Vec::with_capacity(lanes_per_worker);
    let mut spare: Vec<Box<dyn Env>> = Vec::new();
    let mut obs_batch: Vec<f32> = Vec::with_capacity(lanes_per_worker * obs_dim);
    let mut noise: Vec<f32> = Vec::with_capacity(lanes_per_worker * noise_dim);
    let mut finished: Vec<usize> = Vec::new();
    loop {
        // Fill free lanes from the shared job counter.
        while lanes.len() < lanes_per_worker {
            let job = run.next_job.fetch_add(1, Ordering::Relaxed);
            if job >= jobs {
                break;
            }
            let env = match spare.pop() {
                Some(env) => env,
                None => (run.make_env)().map_err(BiasError::MakeEnv)?,
            };
            let i = run.pairs[job / run.per_pair];
            match start_lane(run, env, i, job)? {
                Started::Running(lane) => lanes.push(*lane),
                Started::Ended(env, result) => {
                    done.push(result);
                    spare.push(env);
                }
            }
        }
        if lanes.is_empty() {
            break;
        }
        // One batched actor forward for every lane, then one env step each.
        obs_batch.clear();
        noise.clear();
        for lane in &mut lanes {
            obs_batch.extend_from_slice(&lane.obs);
            noise.extend(
                (0..noise_dim)
                    .map(|_| <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut lane.rng) as f32),
            );
        }
        let n = lanes.len();
        let (actions, log_probs) = policy.act(&obs_batch, n, &noise);
        let act_dim = actions.len() / n;
        finished.clear();
        for (row, lane) in lanes.iter_mut().enumerate() {
            let s = lane.env.step(&actions[row * act_dim..(row + 1) * act_dim])?;
            lane.ret += lane.discount * s.reward;
            lane.soft += lane.discount * (s.reward - alpha * log_probs[row]);
            lane.discount *= gamma;
            lane.steps += 1;
            if s.done() || lane.steps >= max_steps {
                finished.push(row);
            } else {
                lane.obs.clear();
                lane.obs.extend(s.obs.iter().map(|v| *v as f32));
            }
        }
        // Highest row first, so that swap_remove only moves lanes that are still running.
        for &row in finished.iter().rev() {
            let lane = lanes.swap_remove(row);
            done.push((lane.job, lane.ret, lane.soft, lane.steps));
            spare.push(lane.env);
        }
    }
    Ok(done)
}

/// One bias measurement's ingredients: what is measured (the critic's `estimate`) against what
/// (discounted returns of `policy`, restarted from the buffer's stored states in envs from
/// `make_env`).
pub struct BiasTask<'a> {
    /// The transitions, with simulator states (`keep_states`).
    pub buffer: &'a ReplayBuffer,
    /// The critics: own estimate `[n]` and members `[K, n]` at `(obs [n, obs_dim], actions [n, act_dim])`.
    pub estimate: &'a Estimator<'a>,
    /// The policy whose Q-function the critic learns.
    pub policy: &'a dyn BatchPolicy,
    /// Env copies for the rollouts.
    pub make_env: &'a EnvFactory<'a>,
    /// Discount gamma of the returns.
    pub gamma: f64,
    /// Entropy temperature of the soft returns (0: plain returns only).
    pub alpha: f64,
    /// Pairs, rollouts, lanes, threads.
    pub config: &'a BiasConfig,
    /// Env step the measurement is labelled with.
    pub step: u64,
    /// Gradient updates the agent had made (recorded in the report; `None` when unknown).
    pub updates: Option<u64>,
    /// Seed of the pair sample and of every rollout's noise.
    pub seed: u64,
}

/// Measures the bias of `task.estimate` against Monte-Carlo returns of `task.policy`.
pub fn measure_bias(task: &BiasTask<'_>) -> Result<BiasReport, BiasError> {
    let (buffer, config, policy) = (task.buffer, task.config, task.policy);
    if config.pairs == 0 || config.rollouts == 0 || config.lanes == 0 {
        return Err(BiasError::Config(format!(
            "pairs ({}), rollouts ({}) and lanes ({}) must be positive",
            config.pairs, config.rollouts, config.lanes
        )));
    }
    if buffer.is_empty() {
        return Err(BiasError::Empty);
    }
    if buffer.state(0).is_none() {
        return Err(BiasError::NoStates);
    }
    let started = Instant::now();
    let mut rng = seeding::rng(task.seed, Stream::BiasPairs, 0);
    let pairs: Vec<usize> = if buffer.len() >= config.pairs {
        index::sample(&mut rng, buffer.len(), config.pairs).into_vec()
    } else {
        (0..config.pairs)
            .map(|_| rand::Rng::random_range(&mut rng, 0..buffer.len()))
            .collect()
    };
    // The critic's estimate at the stored (s, a).
    let (o, a) = (buffer.obs_dim(), buffer.act_dim());
    let mut obs = Vec::with_capacity(pairs.len() * o);
    let mut act = Vec::with_capacity(pairs.len() * a);
    for &i in &pairs {
        obs.extend_from_slice(buffer.obs(i));
        act.extend_from_slice(buffer.action(i));
    }
    let estimates = (task.estimate)(&obs, &act, pairs.len());
    if estimates.members.is_empty() && !pairs.is_empty() {
        return Err(BiasError::Config(
            "the estimator returned no member values (CriticEstimates::members): the member mean and \
             the across-member std need at least one member's values per pair (CriticEstimates::single for one critic)"
                .into(),
        ));
    }
    if estimates.len() != pairs.len() || !estimates.members.len().is_multiple_of(pairs.len().max(1)) {
        return Err(BiasError::Config(format!(
            "the estimator returned {} own and {} member values for {} pairs",
            estimates.len(),
            estimates.members.len(),
            pairs.len()
        )));
    }

    let threads = if config.threads == 0 {
        rayon::current_num_threads()
    } else {
        config.threads
    };
    // A noise-free policy in a deterministic simulator repeats its rollout exactly from a
    // restored state: simulate one per pair and count it R times (same numbers, R x fewer steps).
    let per_pair = if policy.noise_dim() == 0 { 1 } else { config.rollouts };
    let jobs = pairs.len() * per_pair;
    let workers = threads.min(jobs.div_ceil(config.lanes)).max(1);
    let policies: Vec<Box<dyn BatchPolicy>> = (0..workers).map(|_| policy.boxed_clone()).collect();
    let max_steps = if config.max_steps == 0 {
        usize::MAX
    } else {
        config.max_steps
    };
    let shared = Rollouts {
        buffer,
        lanes: config.lanes,
        make_env: task.make_env,
        gamma: task.gamma,
        alpha: task.alpha,
        seed: task.seed,
        pairs,
        per_pair,
        max_steps,
        next_job: AtomicUsize::new(0),
    };
    let run =
        || -> Result<Vec<Vec<Done>>, BiasError> { policies.into_par_iter().map(|p| worker(&shared, p)).collect() };
    let results = if config.threads == 0 {
        run()?
    } else {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| BiasError::Config(e.to_string()))?
            .install(run)?
    };
    let (pairs, r) = (shared.pairs, config.rollouts);
    let mut ret = vec![0.0; pairs.len() * r];
    let mut soft = vec![0.0; pairs.len() * r];
    let mut env_steps = 0u64;
    for (job, g, s, steps) in results.into_iter().flatten() {
        let slots = if per_pair == r {
            job..job + 1
        } else {
            (job / per_pair) * r..(job / per_pair + 1) * r
        };
        for k in slots {
            (ret[k], soft[k]) = (g, s);
        }
        env_steps += steps as u64;
    }
    let raw = Raw {
        step: task.step,
        pairs: &pairs,
        estimates: &estimates,
        ret: &ret,
        soft: &soft,
        rollouts: r,
        alpha: task.alpha,
        env_steps,
        updates: task.updates,
    };
    Ok(report(&raw, started))
}

/// One measurement's raw numbers: per pair its estimate, per rollout `[pairs * R]` (pair-major)
/// its discounted return and soft return.
struct Raw<'a> {
    step: u64,
    pairs: &'a [usize],
    estimates: &'a CriticEstimates,
    ret: &'a [f64],
    soft: &'a [f64],
    rollouts: usize,
    alpha: f64,
    env_steps: u64,
    updates: Option<u64>,
}

/// REDQ's normalisation per pair, `(Q - G) / max(|G|, 10)` for estimate `q` and return `g`:
/// (mean, std) over pairs.
fn normalized_bias(pairs: &[PairValue], q: impl Fn(&PairValue) -> f64, g: impl Fn(&PairValue) -> f64) -> (f64, f64) {
    let v: Vec<f64> = pairs.iter().map(|p| (q(p) - g(p)) / g(p).abs().max(10.0)).collect();
    (mean(&v), std(&v))
}

/// Standard error of the mean of `v`: the sample std (ddof 1) over `sqrt(n)`, as scipy's
/// `sem`; NaN for fewer than two values (no spread to estimate it from).
fn sem(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    (bc3_core::stats::sample_var(v) / v.len() as f64).sqrt()
}

/// The summary statistics of `raw`.
fn report(raw: &Raw<'_>, started: Instant) -> BiasReport {
    let Raw {
        step,
        pairs,
        estimates,
        ret,
        soft,
        rollouts: r,
        alpha,
        env_steps,
        updates,
    } = *raw;
    let (member_mean, member_std) = (estimates.member_mean(), estimates.member_std());
    let per_pair: Vec<PairValue> = pairs
        .iter()
        .enumerate()
        .map(|(p, &index)| {
            let (g, gs) = (&ret[p * r..(p + 1) * r], &soft[p * r..(p + 1) * r]);
            PairValue {
                step,
                index,
                estimate: estimates.own[p],
                mean_estimate: member_mean[p],
                member_std: member_std[p],
                true_mean: mean(g),
                true_std: std(g),
                soft_mean: mean(gs),
                soft_std: std(gs),
            }
        })
        .collect();
    let (normalized_bias_mean, normalized_bias_std) = normalized_bias(&per_pair, |p| p.estimate, |p| p.soft_mean);
    let (plain_normalized_bias_mean, plain_normalized_bias_std) =
        normalized_bias(&per_pair, |p| p.estimate, |p| p.true_mean);
    let (mean_normalized_bias_mean, _) = normalized_bias(&per_pair, |p| p.mean_estimate, |p| p.soft_mean);
    let estimate = mean(&estimates.own);
    let mean_estimate = mean(&member_mean);
    let true_value = mean(ret);
    let soft_true_value = mean(soft);
    // Standard errors over pairs: the R rollouts of one pair share its start (and are copies of
    // one rollout for a noise-free policy), so pairs, not rollouts, are the independent draws.
    let of_pairs = |f: &dyn Fn(&PairValue) -> f64| -> Vec<f64> { per_pair.iter().map(f).collect() };
    BiasReport {
        step,
        pairs: pairs.len(),
        rollouts: r,
        alpha,
        updates,
        members: Some(estimates.k()),
        estimate,
        true_value,
        bias: estimate - true_value,
        soft_true_value,
        soft_bias: estimate - soft_true_value,
        normalized_bias_mean,
        normalized_bias_std,
        plain_normalized_bias_mean,
        plain_normalized_bias_std,
        true_value_sem_pairs: sem(&of_pairs(&|p| p.true_mean)),
        soft_true_value_sem_pairs: sem(&of_pairs(&|p| p.soft_mean)),
        mean_estimate,
        mean_bias: mean_estimate - true_value,
        mean_soft_bias: mean_estimate - soft_true_value,
        mean_normalized_bias_mean,
        member_std: mean(&member_std),
        bias_sem_pairs: sem(&of_pairs(&|p| p.estimate - p.true_mean)),
        env_steps,
        seconds: started.elapsed().as_secs_f64(),
        per_pair,
    }
}

/// [`measure_bias`] for an agent: its target-rule and member estimates, its rollout policy,
/// its gamma, temperature and update count.
pub fn measure_agent_bias(
    agent: &dyn crate::agent::Agent,
    buffer: &ReplayBuffer,
    make_env: &EnvFactory<'_>,
    config: &BiasConfig,
    step: u64,
    seed: u64,
) -> Result<BiasReport, BiasError> {
    let policy = agent.rollout_policy();
    let estimate = |o: &[f32], a: &[f32], n: usize| agent.critic_estimates(o, a, n);
    measure_bias(&BiasTask {
        buffer,
        estimate: &estimate,
        policy: policy.as_ref(),
        make_env,
        gamma: agent.gamma(),
        alpha: agent.entropy_coef(),
        config,
        step,
        updates: Some(agent.updates()),
        seed,
    })
}
