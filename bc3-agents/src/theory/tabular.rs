//! Tabular agents with the deep agents' rules: K lookup tables learning online from a growing
//! replay buffer, each update's target computed by bc3-core's [`Aggregate`] rules over the K
//! members, exactly as the critic ensembles' targets are.
//!
//! One update draws, per member, a transition `(s, a, r, s')` from the buffer (one draw shared
//! by all members, or a draw each: [`Draws`]), picks the greedy action at `s'` under the actor
//! rule (`a* = argmax_a actor_rule(Q_1..K(s', a))`, the tabular analogue of an actor that
//! maximises the aggregated critic), and moves member k's entry toward
//! `y = r + gamma * target_rule(Q_1..K(s', a*))`. All K members update from the same tables
//! (one simultaneous step, as one gradient step updates every critic). There are no target
//! tables: this is Q-learning's own update, as in the paper's Theorem 5.2.
//!
//! Seeds run in chunks on the rayon pool; every per-seed quantity comes from the seed's own
//! streams, so results do not depend on the chunk size or the thread count.

use bc3_core::aggregate::{Aggregate, AggregateCtx, AggregateRule};
use bc3_core::seeding::{self, Stream};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::mdp::FiniteMdp;

/// Which transitions the K members learn from at one update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draws {
    /// One transition for all members (SAC's clipped double Q; BC3 with random initialisation
    /// only).
    Shared,
    /// A transition per member (BC3's bagging; double Q-learning's independent updates).
    Own,
}

/// An estimator: how many tables, which draws, which rules.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    /// Name in tables and figures (`ddpg`, `sac-shared`, `bc3-k5`, ...).
    pub name: String,
    /// Tables K.
    pub members: usize,
    /// Shared or own draws.
    pub draws: Draws,
    /// The rule whose argmax is the greedy action (the actor's objective).
    pub actor_rule: AggregateRule,
    /// The rule that reduces the K values at the greedy action to the target's value.
    pub target_rule: AggregateRule,
}

impl Estimator {
    /// One table, `max_a Q(s', a)` (DDPG's critic target; Q-learning).
    pub fn ddpg() -> Self {
        Self::new("ddpg", 1, Draws::Shared, AggregateRule::Max)
    }

    /// Two tables and the min, on one shared draw (SAC's clipped double Q).
    pub fn sac_shared() -> Self {
        Self::new("sac-shared", 2, Draws::Shared, AggregateRule::Min)
    }

    /// Two tables and the min, each on its own draw (as double Q-learning updates its tables).
    pub fn sac_own() -> Self {
        Self::new("sac-own", 2, Draws::Own, AggregateRule::Min)
    }

    /// K tables, each on its own draw, the mean of all K at the mean's argmax (BC3).
    pub fn bc3(members: usize) -> Self {
        Self::new(&format!("bc3-k{members}"), members, Draws::Own, AggregateRule::Mean)
    }

    /// BC3 with one shared draw: the members differ only by their initialisation.
    pub fn bc3_random_init(members: usize) -> Self {
        Self::new(
            &format!("bc3-random-init-k{members}"),
            members,
            Draws::Shared,
            AggregateRule::Mean,
        )
    }

    /// An estimator whose actor and target rules are both `rule`.
    pub fn new(name: &str, members: usize, draws: Draws, rule: AggregateRule) -> Self {
        Self {
            name: name.into(),
            members,
            draws,
            actor_rule: rule.clone(),
            target_rule: rule,
        }
    }
}

/// How the tables start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// `Q* + N(0, std^2)`, independently per member and entry: the bias that develops is the
    /// estimator's own.
    NearOptimal {
        /// The noise's std.
        std: f64,
    },
    /// `Q* + U(-range, range)`, independently per member and entry: far from the solution.
    Far {
        /// Half-width of the offset.
        range: f64,
    },
}

/// The step size of member k's update of `(s, a)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    /// A constant (the deep agents' regime: the estimates keep fluctuating).
    Constant(f64),
    /// `(1 + n)^-exponent` with `n` the member's earlier updates of `(s, a)`; for exponents in
    /// (0.5, 1] the sums of Theorem 5.2's condition 6 diverge and converge as it asks.
    Polynomial {
        /// The exponent omega.
        exponent: f64,
    },
}

impl StepSize {
    fn at(self, n: u32) -> f64 {
        match self {
            StepSize::Constant(a) => a,
            StepSize::Polynomial { exponent } => (1.0 + f64::from(n)).powf(-exponent),
        }
    }
}

/// One experiment's schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// Name (`bias`, `convergence`).
    pub name: String,
    /// Initial tables.
    pub init: Init,
    /// Step sizes.
    pub step_size: StepSize,
    /// Behaviour: with probability epsilon a uniform valid action, else the greedy one under
    /// the actor rule.
    pub epsilon: f64,
    /// Env steps (one update of every member per step).
    pub steps: usize,
    /// Measurements, evenly spaced, after step 0.
    pub snapshots: usize,
}

/// What one seed's tables say at a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Mean over states of `target_rule(Q(s, a*)) - Q*(s, a*)` at the greedy `a*`: the
    /// estimator's bias at the action it would pick.
    pub bias: f64,
    /// Mean over states of `target_rule(Q(s, a*)) - V*(s)`.
    pub bias_vs_v_star: f64,
    /// `max |Q_k(s, a) - Q*(s, a)|` over members and valid pairs.
    pub max_error: f64,
    /// Mean over valid pairs of the across-member std (ddof 1); NaN for K = 1.
    pub member_std: f64,
}

/// Every seed's measurements: `snapshots[t][i]` is seed i at `steps[t]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Curves {
    /// The env step of each measurement (0 first).
    pub steps: Vec<usize>,
    /// Per measurement, per seed.
    pub snapshots: Vec<Vec<Snapshot>>,
}

impl Curves {
    /// One metric over seeds at measurement `t`.
    pub fn metric(&self, t: usize, f: impl Fn(&Snapshot) -> f64) -> Vec<f64> {
        self.snapshots[t].iter().map(f).collect()
    }

    /// Per seed, the mean of a metric over the measurements in the run's second half (after
    /// the bias has settled).
    pub fn late_mean(&self, f: impl Fn(&Snapshot) -> f64) -> Vec<f64> {
        let last = self.steps.last().copied().unwrap_or(0);
        let late: Vec<usize> = (0..self.steps.len()).filter(|&t| 2 * self.steps[t] > last).collect();
        let seeds = self.snapshots.first().map_or(0, Vec::len);
        (0..seeds)
            .map(|i| late.iter().map(|&t| f(&self.snapshots[t][i])).sum::<f64>() / late.len().max(1) as f64)
            .collect()
    }
}

/// A finite MDP with its exact action values: what one seed learns on.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The MDP.
    pub mdp: FiniteMdp,
    /// Q* by value iteration to 1e-12, `[S * W]` (W = `mdp.max_actions()`).
    pub q_star: Vec<f64>,
}

impl World {
    /// The MDP with its Q*.
    pub fn new(mdp: FiniteMdp) -> Self {
        let q_star = mdp.q_star(1e-12);
        Self { mdp, q_star }
    }
}

/// Why a tabular run cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TheoryError {
    /// The estimator or protocol is not usable.
    #[error("invalid tabular experiment: {0}")]
    Invalid(String),
}

/// Runs `estimator` under `protocol` for every seed in `seeds`, in chunks of `chunk` seeds on
/// the rayon pool, aggregating on `device`. Seed `seeds[i]` learns on `worlds[i]`, or every
/// seed on `worlds[0]` where one world is given; the worlds must share their state count and
/// table width (one tensor holds a chunk's tables).
pub fn run(
    worlds: &[World],
    estimator: &Estimator,
    protocol: &Protocol,
    seeds: &[u64],
    chunk: usize,
    device: &Device,
) -> Result<Curves, TheoryError> {
    if estimator.members == 0 {
        return Err(TheoryError::Invalid(format!(
            "{}: members must be >= 1",
            estimator.name
        )));
    }
    for rule in [&estimator.actor_rule, &estimator.target_rule] {
        rule.validate(estimator.members)
            .map_err(|e| TheoryError::Invalid(format!("{}: {e}", estimator.name)))?;
    }
    if protocol.steps == 0 || protocol.snapshots == 0 {
        return Err(TheoryError::Invalid(format!(
            "{}: steps and snapshots must be >= 1",
            protocol.name
        )));
    }
    let Some(first) = worlds.first() else {
        return Err(TheoryError::Invalid("no MDP to learn on".into()));
    };
    if worlds.len() != 1 && worlds.len() != seeds.len() {
        return Err(TheoryError::Invalid(format!(
            "{} MDPs for {} seeds: give one MDP for all seeds or one per seed",
            worlds.len(),
            seeds.len()
        )));
    }
    let (states, width) = (first.mdp.states(), first.mdp.max_actions());
    for w in worlds {
        if w.mdp.states() != states || w.mdp.max_actions() != width {
            return Err(TheoryError::Invalid(format!(
                "{}: {} states x {} actions, where the first MDP has {states} x {width}",
                w.mdp.name,
                w.mdp.states(),
                w.mdp.max_actions()
            )));
        }
        if w.mdp.states() > usize::from(u16::MAX) || w.q_star.len() != states * width {
            return Err(TheoryError::Invalid(format!("{}: tables do not fit", w.mdp.name)));
        }
    }
    let steps: Vec<usize> = std::iter::once(0)
        .chain((1..=protocol.snapshots).map(|t| t * protocol.steps / protocol.snapshots))
        .collect();
    let world_of = |i: usize| if worlds.len() == 1 { &worlds[0] } else { &worlds[i] };
    let indexed: Vec<(u64, &World)> = seeds.iter().enumerate().map(|(i, &s)| (s, world_of(i))).collect();
    let parts: Vec<Vec<Vec<Snapshot>>> = indexed
        .par_chunks(chunk.max(1))
        .map(|part| Chunk::new(estimator, protocol, part).run(&steps, device))
        .collect();
    let snapshots = (0..steps.len())
        .map(|t| parts.iter().flat_map(|p| p[t].iter().copied()).collect())
        .collect();
    Ok(Curves { steps, snapshots })
}

/// Marks a terminal next state in the buffer.
const TERMINAL: u16 = u16::MAX;

/// A chunk of seeds learning side by side, so that each aggregation is one tensor call.
struct Chunk<'a> {
    estimator: &'a Estimator,
    protocol: &'a Protocol,
    /// Per seed, the MDP it learns on (all of one shape: `states` x `width`).
    worlds: Vec<&'a World>,
    /// States S and table width W of every world.
    states: usize,
    width: usize,
    /// `[seeds, K, S * W]`.
    tables: Vec<f64>,
    /// Updates so far of each entry, same layout.
    counts: Vec<u32>,
    /// Per seed: its stream, current state and steps into the episode.
    rngs: Vec<ChaCha8Rng>,
    state: Vec<usize>,
    episode_len: Vec<usize>,
    /// Per seed, the replay buffer. One record per transition, so a draw touches one cache
    /// line (the draws are random over buffers far larger than the caches).
    buffers: Vec<Vec<Stored>>,
    /// `alpha(n)` for every update count a run can reach (the powers are the costly part).
    alphas: Vec<f64>,
    /// Per seed, the aggregation rules' own stream (a randomised rule, such as REDQ's subset
    /// min, draws from its seed's context alone, so results do not depend on the chunking).
    ctxs: Vec<AggregateCtx>,
    /// Whether both rules are deterministic, so that one call can serve every seed's rows.
    batched: bool,
}

/// A stored transition: `(s, a, r, s' or TERMINAL)`.
#[derive(Debug, Clone, Copy)]
struct Stored {
    reward: f64,
    state: u16,
    action: u16,
    next: u16,
}

impl<'a> Chunk<'a> {
    fn new(estimator: &'a Estimator, protocol: &'a Protocol, seeds: &[(u64, &'a World)]) -> Self {
        let first = seeds.first().map(|p| p.1);
        let (states, width) = first.map_or((0, 0), |w| (w.mdp.states(), w.mdp.max_actions()));
        let (k, sw) = (estimator.members, states * width);
        let mut tables = Vec::with_capacity(seeds.len() * k * sw);
        let mut rngs = Vec::with_capacity(seeds.len());
        let mut state = Vec::with_capacity(seeds.len());
        for &(seed, world) in seeds {
            // The initial tables from their own stream, so that every estimator with K members
            // starts member k from the same table at the same seed.
            let mut init = seeding::rng(seed, Stream::Theory, 0);
            for _ in 0..k {
                for &q in &world.q_star {
                    tables.push(
                        q + match protocol.init {
                            Init::NearOptimal { std } => Normal::new(0.0, std).expect("a finite std").sample(&mut init),
                            Init::Far { range } => init.random_range(-range..=range),
                        },
                    );
                }
            }
            let mut rng = seeding::rng(seed, Stream::Theory, 1);
            state.push(world.mdp.reset(&mut rng));
            rngs.push(rng);
        }
        let n = seeds.len();
        let cap = protocol.steps;
        Self {
            estimator,
            protocol,
            worlds: seeds.iter().map(|p| p.1).collect(),
            states,
            width,
            counts: vec![0; tables.len()],
            tables,
            rngs,
            state,
            episode_len: vec![0; n],
            buffers: (0..n).map(|_| Vec::with_capacity(cap)).collect(),
            alphas: (0..=cap as u32).map(|c| protocol.step_size.at(c)).collect(),
            ctxs: seeds
                .iter()
                .map(|&(seed, _)| AggregateCtx {
                    rng: seeding::rng(seed, Stream::Theory, 2),
                })
                .collect(),
            batched: estimator.actor_rule.is_deterministic() && estimator.target_rule.is_deterministic(),
        }
    }

    fn seeds(&self) -> usize {
        self.rngs.len()
    }

    fn run(mut self, steps: &[usize], device: &Device) -> Vec<Vec<Snapshot>> {
        let mut out = Vec::with_capacity(steps.len());
        let mut done = 0;
        for &until in steps {
            while done < until {
                self.step(device);
                done += 1;
            }
            out.push(self.measure(device));
        }
        out
    }

    /// Both rules at every action of the given states: `(actor, target)` values, each
    /// `[rows, W]` flattened, where row r is seed `seed_of(r)` at state `states[r]`. Rows of
    /// one seed are contiguous. Deterministic rules reduce every row in one call; any other
    /// rule is called once per seed, on that seed's rows with that seed's context.
    fn aggregated(
        &mut self,
        states: &[usize],
        seed_of: &dyn Fn(usize) -> usize,
        device: &Device,
    ) -> (Vec<f32>, Vec<f32>) {
        if self.batched {
            return self.reduce(states, 0, seed_of, 0, device);
        }
        let (mut actor, mut target) = (Vec::new(), Vec::new());
        let mut start = 0;
        while start < states.len() {
            let seed = seed_of(start);
            let mut end = start + 1;
            while end < states.len() && seed_of(end) == seed {
                end += 1;
            }
            let (a, t) = self.reduce(&states[start..end], start, seed_of, seed, device);
            actor.extend(a);
            target.extend(t);
            start = end;
        }
        (actor, target)
    }

    /// [`Chunk::aggregated`] on the rows `offset..offset + states.len()`, with seed `ctx`'s
    /// aggregation context.
    fn reduce(
        &mut self,
        states: &[usize],
        offset: usize,
        seed_of: &dyn Fn(usize) -> usize,
        ctx: usize,
        device: &Device,
    ) -> (Vec<f32>, Vec<f32>) {
        let (k, w, sw) = (self.estimator.members, self.width, self.states * self.width);
        let m = states.len() * w;
        let mut values = vec![0f32; k * m];
        for (r, &s) in states.iter().enumerate() {
            let seed = seed_of(offset + r);
            for j in 0..k {
                let table = &self.tables[(seed * k + j) * sw..][..sw];
                for a in 0..w {
                    values[j * m + r * w + a] = table[s * w + a] as f32;
                }
            }
        }
        let q = Tensor::<2>::from_data(TensorData::new(values, [k, m]), device);
        let read = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().expect("f32 aggregates");
        let ctx = &mut self.ctxs[ctx];
        let actor = read(self.estimator.actor_rule.aggregate(q.clone(), ctx));
        let target = if self.estimator.target_rule == self.estimator.actor_rule {
            actor.clone()
        } else {
            read(self.estimator.target_rule.aggregate(q, ctx))
        };
        (actor, target)
    }

    /// The greedy action of row `r` (seed `seed`, at `state`) under `actor` values, over the
    /// seed's valid actions.
    fn greedy(&self, actor: &[f32], r: usize, seed: usize, state: usize) -> usize {
        let w = self.width;
        let row = &actor[r * w..][..self.worlds[seed].mdp.actions[state]];
        // First maximum: ties go to the lowest action, deterministically.
        let mut best = 0;
        for (a, &v) in row.iter().enumerate() {
            if v > row[best] {
                best = a;
            }
        }
        best
    }

    fn step(&mut self, device: &Device) {
        let n = self.seeds();
        // Act.
        let greedy: Vec<usize> = if self.protocol.epsilon < 1.0 {
            let states = self.state.clone();
            let (actor, _) = self.aggregated(&states, &|r| r, device);
            (0..n).map(|i| self.greedy(&actor, i, i, states[i])).collect()
        } else {
            vec![0; n]
        };
        for (i, &greedy) in greedy.iter().enumerate() {
            let mdp = &self.worlds[i].mdp;
            let rng = &mut self.rngs[i];
            let s = self.state[i];
            let a = if rng.random::<f64>() < self.protocol.epsilon {
                rng.random_range(0..mdp.actions[s])
            } else {
                greedy
            };
            let (r, next) = mdp.step(s, a, rng);
            self.buffers[i].push(Stored {
                reward: r,
                state: s as u16,
                action: a as u16,
                next: next.map_or(TERMINAL, |x| x as u16),
            });
            self.episode_len[i] += 1;
            let truncated = mdp.horizon > 0 && self.episode_len[i] >= mdp.horizon;
            match next {
                Some(x) if !truncated => self.state[i] = x,
                _ => {
                    self.state[i] = mdp.reset(rng);
                    self.episode_len[i] = 0;
                }
            }
        }
        self.update(device);
    }

    /// One update of every member of every seed.
    fn update(&mut self, device: &Device) {
        let (n, k, w, sw) = (
            self.seeds(),
            self.estimator.members,
            self.width,
            self.states * self.width,
        );
        let draws = match self.estimator.draws {
            Draws::Shared => 1,
            Draws::Own => k,
        };
        // Draw (i, d) -> buffer index.
        let mut picks = Vec::with_capacity(n * draws);
        for i in 0..n {
            let len = self.buffers[i].len();
            for _ in 0..draws {
                picks.push(self.buffers[i][self.rngs[i].random_range(0..len)]);
            }
        }
        let next: Vec<u16> = picks.iter().map(|t| t.next).collect();
        let states: Vec<usize> = next
            .iter()
            .map(|&x| if x == TERMINAL { 0 } else { usize::from(x) })
            .collect();
        let (actor, target) = self.aggregated(&states, &|r| r / draws, device);
        let mut targets = Vec::with_capacity(picks.len());
        for (row, t) in picks.iter().enumerate() {
            let r = t.reward;
            let y = if next[row] == TERMINAL {
                r
            } else {
                let seed = row / draws;
                let a_star = self.greedy(&actor, row, seed, states[row]);
                r + self.worlds[seed].mdp.gamma * f64::from(target[row * w + a_star])
            };
            targets.push(y);
        }
        for i in 0..n {
            for j in 0..k {
                let d = if draws == 1 { 0 } else { j };
                let (row, t) = (i * draws + d, picks[i * draws + d]);
                let (s, a) = (usize::from(t.state), usize::from(t.action));
                let at = (i * k + j) * sw + s * w + a;
                let alpha = self
                    .alphas
                    .get(self.counts[at] as usize)
                    .copied()
                    .unwrap_or_else(|| self.protocol.step_size.at(self.counts[at]));
                self.counts[at] += 1;
                self.tables[at] += alpha * (targets[row] - self.tables[at]);
            }
        }
    }

    fn measure(&mut self, device: &Device) -> Vec<Snapshot> {
        let (n, k, w, sw) = (
            self.seeds(),
            self.estimator.members,
            self.width,
            self.states * self.width,
        );
        let s_count = self.states;
        let states: Vec<usize> = (0..n * s_count).map(|r| r % s_count).collect();
        let (actor, target) = self.aggregated(&states, &|r| r / s_count, device);
        (0..n)
            .map(|i| {
                let world = self.worlds[i];
                let v_star = world.mdp.v_star(&world.q_star);
                let (mut bias, mut bias_v) = (0.0, 0.0);
                for (s, v) in v_star.iter().enumerate() {
                    let row = i * s_count + s;
                    let a = self.greedy(&actor, row, i, s);
                    let t = f64::from(target[row * w + a]);
                    bias += t - world.q_star[s * w + a];
                    bias_v += t - v;
                }
                let (mut max_error, mut std_sum, mut pairs) = (0.0f64, 0.0, 0usize);
                for s in 0..s_count {
                    for a in 0..world.mdp.actions[s] {
                        let e = s * w + a;
                        let member = |j: usize| self.tables[(i * k + j) * sw + e];
                        for j in 0..k {
                            max_error = max_error.max((member(j) - world.q_star[e]).abs());
                        }
                        if k > 1 {
                            let values: Vec<f64> = (0..k).map(member).collect();
                            std_sum += bc3_core::stats::sample_var(&values).sqrt();
                        }
                        pairs += 1;
                    }
                }
                Snapshot {
                    bias: bias / s_count as f64,
                    bias_vs_v_star: bias_v / s_count as f64,
                    max_error,
                    member_std: if k > 1 { std_sum / pairs as f64 } else { f64::NAN },
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
