//! Finite MDPs with Gaussian reward noise: Sutton and Barto's maximisation-bias example and
//! random MDPs, each with its exact action values by value iteration.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// One successor of taking an action: where it leads, with which probability.
#[derive(Debug, Clone, PartialEq)]
pub struct Successor {
    /// Next state, or `None` for termination (no bootstrap).
    pub next: Option<usize>,
    /// Probability of this outcome.
    pub prob: f64,
}

/// A finite MDP: per state a number of valid actions, per (state, action) successors, a reward
/// mean and a Gaussian reward noise std.
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteMdp {
    /// Name for tables and figures (e.g. `max-bias`, `random-20x5-noise1`).
    pub name: String,
    /// Valid actions per state: actions `0..actions[s]` exist in state `s`.
    pub actions: Vec<usize>,
    /// Outcomes of `(s, a)`, indexed `s * max_actions + a` (empty for invalid actions).
    pub successors: Vec<Vec<Successor>>,
    /// Mean reward of `(s, a)`, same index.
    pub reward_mean: Vec<f64>,
    /// Std of the Gaussian reward noise of `(s, a)`, same index.
    pub reward_std: Vec<f64>,
    /// Discount.
    pub gamma: f64,
    /// Where episodes start: `None` draws a state uniformly.
    pub start: Option<usize>,
    /// Episodes are cut after this many steps (truncation, not termination: learning
    /// bootstraps through it); `0` for none.
    pub horizon: usize,
}

impl FiniteMdp {
    /// Number of states.
    pub fn states(&self) -> usize {
        self.actions.len()
    }

    /// The most actions any state has (the tables' width).
    pub fn max_actions(&self) -> usize {
        self.actions.iter().copied().max().unwrap_or(0)
    }

    /// Flat index of `(s, a)` in tables of width [`FiniteMdp::max_actions`].
    pub fn index(&self, s: usize, a: usize) -> usize {
        s * self.max_actions() + a
    }

    /// Sutton and Barto's Example 6.7: from A, `right` (action 0) terminates with reward 0 and
    /// `left` (action 1) leads to B with reward 0; each of B's `b_actions` actions terminates
    /// with reward N(-0.1, 1). Undiscounted: Q*(A, right) = 0, Q*(A, left) = -0.1, so any
    /// estimator that prefers `left` overestimates.
    pub fn maximisation_bias(b_actions: usize) -> Self {
        let width = b_actions.max(2);
        let mut successors = vec![Vec::new(); 2 * width];
        let (mut reward_mean, mut reward_std) = (vec![0.0; 2 * width], vec![0.0; 2 * width]);
        successors[0] = vec![Successor { next: None, prob: 1.0 }];
        successors[1] = vec![Successor {
            next: Some(1),
            prob: 1.0,
        }];
        for a in 0..b_actions {
            successors[width + a] = vec![Successor { next: None, prob: 1.0 }];
            reward_mean[width + a] = -0.1;
            reward_std[width + a] = 1.0;
        }
        Self {
            name: "max-bias".into(),
            actions: vec![2, b_actions],
            successors,
            reward_mean,
            reward_std,
            gamma: 1.0,
            start: Some(0),
            horizon: 0,
        }
    }

    /// A random continuing MDP from `mdp_seed`: each `(s, a)` leads to `branching` distinct
    /// random states with Dirichlet(1, ..., 1) probabilities, its mean reward is U(-1, 1) and its
    /// noise std is `noise`. Episodes start in a uniform state and are cut after `horizon`
    /// steps, so that every state keeps being visited.
    pub fn random(
        states: usize,
        actions: usize,
        branching: usize,
        noise: f64,
        gamma: f64,
        horizon: usize,
        mdp_seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(mdp_seed);
        let branching = branching.clamp(1, states);
        let mut successors = Vec::with_capacity(states * actions);
        let mut reward_mean = Vec::with_capacity(states * actions);
        for _ in 0..states * actions {
            let next = rand::seq::index::sample(&mut rng, states, branching).into_vec();
            // Dirichlet(1, ..., 1) as normalised exponentials.
            let weights: Vec<f64> = (0..branching).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
            let total: f64 = weights.iter().sum();
            successors.push(
                next.into_iter()
                    .zip(weights)
                    .map(|(s, w)| Successor {
                        next: Some(s),
                        prob: w / total,
                    })
                    .collect(),
            );
            reward_mean.push(rng.random_range(-1.0..1.0));
        }
        Self {
            name: format!("random-{states}x{actions}-noise{noise}"),
            actions: vec![actions; states],
            successors,
            reward_mean,
            reward_std: vec![noise; states * actions],
            gamma,
            start: None,
            horizon,
        }
    }

    /// A deterministic MDP for tests: `next[s][a]` (`None`: terminate) with reward
    /// `reward[s][a]`, no noise.
    pub fn deterministic(name: &str, next: &[Vec<Option<usize>>], reward: &[Vec<f64>], gamma: f64) -> Self {
        let width = next.iter().map(Vec::len).max().unwrap_or(0);
        let mut successors = vec![Vec::new(); next.len() * width];
        let mut reward_mean = vec![0.0; next.len() * width];
        for (s, row) in next.iter().enumerate() {
            for (a, n) in row.iter().enumerate() {
                successors[s * width + a] = vec![Successor { next: *n, prob: 1.0 }];
                reward_mean[s * width + a] = reward[s][a];
            }
        }
        Self {
            name: name.into(),
            actions: next.iter().map(Vec::len).collect(),
            successors,
            reward_std: vec![0.0; reward_mean.len()],
            reward_mean,
            gamma,
            start: None,
            horizon: 0,
        }
    }

    /// The first state of an episode.
    pub fn reset(&self, rng: &mut impl Rng) -> usize {
        self.start.unwrap_or_else(|| rng.random_range(0..self.states()))
    }

    /// Takes `a` in `s`: `(reward, next state or None on termination)`.
    pub fn step(&self, s: usize, a: usize, rng: &mut impl Rng) -> (f64, Option<usize>) {
        let i = self.index(s, a);
        let noise = self.reward_std[i];
        let reward = if noise > 0.0 {
            Normal::new(self.reward_mean[i], noise)
                .expect("a finite, positive std")
                .sample(rng)
        } else {
            self.reward_mean[i]
        };
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let successors = &self.successors[i];
        for o in successors {
            acc += o.prob;
            if u < acc {
                return (reward, o.next);
            }
        }
        (reward, successors.last().and_then(|o| o.next))
    }

    /// Q* by value iteration to `tolerance` (sup norm between sweeps), indexed like the
    /// tables (invalid actions hold 0). Terminates for `gamma < 1`, and for `gamma = 1` where
    /// every policy terminates (the maximisation-bias MDP).
    pub fn q_star(&self, tolerance: f64) -> Vec<f64> {
        let width = self.max_actions();
        let mut q = vec![0.0; self.states() * width];
        for _ in 0..1_000_000 {
            let v: Vec<f64> = (0..self.states())
                .map(|s| {
                    (0..self.actions[s])
                        .map(|a| q[s * width + a])
                        .fold(f64::NEG_INFINITY, f64::max)
                })
                .collect();
            let mut change: f64 = 0.0;
            for s in 0..self.states() {
                for a in 0..self.actions[s] {
                    let i = s * width + a;
                    let future: f64 = self.successors[i]
                        .iter()
                        .map(|o| o.prob * o.next.map_or(0.0, |n| v[n]))
                        .sum();
                    let new = self.reward_mean[i] + self.gamma * future;
                    change = change.max((new - q[i]).abs());
                    q[i] = new;
                }
            }
            if change < tolerance {
                break;
            }
        }
        q
    }

    /// V*(s) = max_a Q*(s, a) over the valid actions.
    pub fn v_star(&self, q_star: &[f64]) -> Vec<f64> {
        let width = self.max_actions();
        (0..self.states())
            .map(|s| {
                (0..self.actions[s])
                    .map(|a| q_star[s * width + a])
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_iteration_solves_a_hand_solved_chain() {
        // s0 -a0-> s1 (r 1), s0 -a1-> end (r 2), s1 -a0-> end (r 3), gamma 0.5:
        // Q*(s1, a0) = 3, Q*(s0, a0) = 1 + 0.5 * 3 = 2.5, Q*(s0, a1) = 2.
        let mdp = FiniteMdp::deterministic(
            "chain",
            &[vec![Some(1), None], vec![None]],
            &[vec![1.0, 2.0], vec![3.0]],
            0.5,
        );
        let q = mdp.q_star(1e-12);
        assert_eq!(mdp.max_actions(), 2);
        assert!(
            (q[0] - 2.5).abs() < 1e-12 && (q[1] - 2.0).abs() < 1e-12 && (q[2] - 3.0).abs() < 1e-12,
            "{q:?}"
        );
        assert_eq!(mdp.v_star(&q), vec![2.5, 3.0]);
    }

    #[test]
    fn value_iteration_solves_a_discounted_loop() {
        // One state, one action looping with reward 1: Q* = 1 / (1 - gamma) = 10.
        let mdp = FiniteMdp::deterministic("loop", &[vec![Some(0)]], &[vec![1.0]], 0.9);
        let q = mdp.q_star(1e-12);
        assert!((q[0] - 10.0).abs() < 1e-9, "{q:?}");
    }

    #[test]
    fn the_maximisation_bias_mdp_has_sutton_and_bartos_values() {
        let mdp = FiniteMdp::maximisation_bias(10);
        let q = mdp.q_star(1e-12);
        let (right, left) = (q[mdp.index(0, 0)], q[mdp.index(0, 1)]);
        assert!(
            right.abs() < 1e-12 && (left + 0.1).abs() < 1e-12,
            "right {right}, left {left}"
        );
        assert!((0..10).all(|a| (q[mdp.index(1, a)] + 0.1).abs() < 1e-12));
    }

    #[test]
    fn random_mdps_are_stochastic_matrices_and_reproducible() {
        let mdp = FiniteMdp::random(20, 5, 3, 1.0, 0.9, 50, 7);
        for o in &mdp.successors {
            let total: f64 = o.iter().map(|x| x.prob).sum();
            assert!((total - 1.0).abs() < 1e-12 && o.len() == 3);
        }
        assert_eq!(mdp, FiniteMdp::random(20, 5, 3, 1.0, 0.9, 50, 7));
        assert_ne!(
            mdp.reward_mean,
            FiniteMdp::random(20, 5, 3, 1.0, 0.9, 50, 8).reward_mean
        );
    }

    #[test]
    fn sampled_steps_follow_the_outcome_probabilities() {
        let mdp = FiniteMdp::random(4, 2, 2, 0.0, 0.9, 0, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let n = 40_000;
        let counts = (0..n).fold(vec![0usize; 4], |mut c, _| {
            c[mdp.step(2, 1, &mut rng).1.expect("continuing")] += 1;
            c
        });
        for o in &mdp.successors[mdp.index(2, 1)] {
            let seen = counts[o.next.expect("continuing")] as f64 / n as f64;
            assert!((seen - o.prob).abs() < 0.01, "{seen} vs {}", o.prob);
        }
    }
}
