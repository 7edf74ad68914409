//! The replay buffer: a struct-of-arrays f32 ring buffer with bagged sampling of `[K, N]`
//! index sets, gathered straight into tensors.

use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::{Distribution, Poisson};
use serde::{Deserialize, Serialize};

use crate::env::SimState;

/// How the K critics' mini-batches are drawn for one update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaggingMode {
    /// A fresh mini-batch per member (BC3, Algorithm 1).
    #[default]
    Independent,
    /// One mini-batch for all members (SAC, TD3, and the "random init only" ablation).
    Shared,
    /// One mini-batch, each member weighting each sample by a Poisson(1) count (online
    /// bootstrap).
    Bootstrap,
}

/// One transition as the trainer stores it.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// `s_t`, `[obs_dim]`.
    pub obs: &'a [f64],
    /// `a_t`, `[act_dim]`.
    pub action: &'a [f32],
    /// `r_t`.
    pub reward: f64,
    /// `s_{t+1}`, `[obs_dim]` (the true next observation, also at a time-limit truncation).
    pub next_obs: &'a [f64],
    /// `s_{t+1}` is terminal. A truncation is NOT a termination: the target bootstraps through it.
    pub terminated: bool,
    /// Simulator state at `s_t` (kept only if the buffer was built to keep states).
    pub state: Option<&'a SimState>,
}

/// Indices of one update's mini-batches.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleIndices {
    /// Bagging mode they were drawn with.
    pub mode: BaggingMode,
    /// Number of members K.
    pub members: usize,
    /// Mini-batch size N.
    pub batch: usize,
    /// Row indices: `[K * N]` member-major for `Independent`, `[N]` otherwise.
    pub rows: Vec<usize>,
    /// Per-member sample weights `[K * N]` for `Bootstrap`.
    pub weights: Option<Vec<f32>>,
}

/// A gathered mini-batch. `B = K * N` rows (member-major) for independent bagging, `B = N`
/// rows shared by all members otherwise.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, obs_dim]`.
    pub obs: Tensor<2>,
    /// `[B, act_dim]`.
    pub actions: Tensor<2>,
    /// `[B]`.
    pub rewards: Tensor<1>,
    /// `[B, obs_dim]`.
    pub next_obs: Tensor<2>,
    /// `1 - terminated`, `[B]`.
    pub not_done: Tensor<1>,
    /// Per-member sample weights `[K, N]` (bootstrap only).
    pub weights: Option<Tensor<2>>,
    /// Mode the rows were drawn with.
    pub mode: BaggingMode,
    /// Number of members K.
    pub members: usize,
    /// Mini-batch size N.
    pub batch: usize,
}

impl Batch {
    /// Whether each member has rows of its own (independent batches: member k's N rows are rows
    /// `kN..(k+1)N`), rather than all members reading the one batch.
    pub fn per_member(&self) -> bool {
        self.mode == BaggingMode::Independent
    }

    /// Rows `[K*N, d]` of an independent batch as the members read them, `[K, N, d]`.
    pub fn member_rows(&self, rows: Tensor<2>) -> Tensor<3> {
        let [_, d] = rows.dims();
        rows.reshape([self.members, self.batch, d])
    }

    /// The row-wise targets `[B]` laid out as the critics' estimates `[k, n]`: each member its
    /// own rows (independent), or the one batch's rows for every member (shared, bootstrap).
    pub fn targets_for(&self, y: Tensor<1>, [k, n]: [usize; 2]) -> Tensor<2> {
        if self.per_member() {
            y.reshape([k, n])
        } else {
            y.reshape([1, n]).expand([k, n])
        }
    }

    /// The rows one actor step trains on when it reuses the critic batch, `[N, d]`: member 0's
    /// of an independent batch, the whole batch otherwise.
    pub fn first_member(&self, rows: Tensor<2>) -> Tensor<2> {
        if self.per_member() {
            rows.narrow(0, 0, self.batch)
        } else {
            rows
        }
    }

    /// The Bellman target `r + gamma (1 - terminated) q_next` of every row, `[B]`, without
    /// autodiff (both families' targets end here).
    pub fn bellman(&self, q_next: Tensor<1>, gamma: f64) -> Tensor<1> {
        self.rewards.clone().without_autodiff() + self.not_done.clone().without_autodiff() * q_next * gamma
    }
}

/// Fixed-capacity ring buffer of transitions, stored column-wise in f32. Refuses unknown fields
/// when read back (the checkpoint format's one policy, see bc3-agents' `checkpoint`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
    states: Option<Vec<SimState>>,
    len: usize,
    next: usize,
}

impl ReplayBuffer {
    /// The paper's capacity, 1e6 transitions.
    pub const DEFAULT_CAPACITY: usize = 1_000_000;

    /// An empty buffer; `keep_states` also stores each transition's simulator state (the bias
    /// experiment restores them). Memory is reserved lazily as transitions arrive.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize, keep_states: bool) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            states: keep_states.then(Vec::new),
            len: 0,
            next: 0,
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum transitions held; the oldest is overwritten beyond it.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Appends a transition, overwriting the oldest when full.
    pub fn push(&mut self, t: Transition<'_>) {
        assert_eq!(t.obs.len(), self.obs_dim, "obs width");
        assert_eq!(t.next_obs.len(), self.obs_dim, "next_obs width");
        assert_eq!(t.action.len(), self.act_dim, "action width");
        let (o, a, i) = (self.obs_dim, self.act_dim, self.next);
        let obs = t.obs.iter().map(|v| *v as f32);
        let next_obs = t.next_obs.iter().map(|v| *v as f32);
        if self.len < self.capacity && i == self.obs.len() / o.max(1) && self.rewards.len() == i {
            self.obs.extend(obs);
            self.actions.extend_from_slice(t.action);
            self.rewards.push(t.reward as f32);
            self.next_obs.extend(next_obs);
            self.terminated.push(if t.terminated { 1.0 } else { 0.0 });
            if let Some(states) = &mut self.states {
                states.push(t.state.cloned().expect("this buffer keeps simulator states"));
            }
        } else {
            for (dst, v) in self.obs[i * o..(i + 1) * o].iter_mut().zip(obs) {
                *dst = v;
            }
            self.actions[i * a..(i + 1) * a].copy_from_slice(t.action);
            self.rewards[i] = t.reward as f32;
            for (dst, v) in self.next_obs[i * o..(i + 1) * o].iter_mut().zip(next_obs) {
                *dst = v;
            }
            self.terminated[i] = if t.terminated { 1.0 } else { 0.0 };
            if let Some(states) = &mut self.states {
                states[i] = t.state.cloned().expect("this buffer keeps simulator states");
            }
        }
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Row `i`'s terminated flag.
    pub fn terminated(&self, i: usize) -> bool {
        self.terminated[i] != 0.0
    }

    /// Row `i`'s reward.
    pub fn reward(&self, i: usize) -> f32 {
        self.rewards[i]
    }

    /// Row `i`'s next observation.
    pub fn next_obs(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Row `i`'s observation.
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Row `i`'s action.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// Whether each transition's simulator state is kept (the bias experiment needs it).
    pub fn keeps_states(&self) -> bool {
        self.states.is_some()
    }

    /// Row `i`'s simulator state, if the buffer keeps them.
    pub fn state(&self, i: usize) -> Option<&SimState> {
        self.states.as_ref().map(|s| &s[i])
    }

    /// Draws one update's index sets: `members` mini-batches of `batch` rows, uniform over the
    /// stored transitions with replacement.
    pub fn sample_indices<R: Rng>(
        &self,
        mode: BaggingMode,
        members: usize,
        batch: usize,
        rng: &mut R,
    ) -> SampleIndices {
        assert!(!self.is_empty(), "cannot sample from an empty replay buffer");
        let rows_needed = match mode {
            BaggingMode::Independent => members * batch,
            BaggingMode::Shared | BaggingMode::Bootstrap => batch,
        };
        let rows = (0..rows_needed).map(|_| rng.random_range(0..self.len)).collect();
        let weights = (mode == BaggingMode::Bootstrap).then(|| {
            let poisson = Poisson::new(1.0).expect("valid rate");
            (0..members * batch).map(|_| poisson.sample(rng) as f32).collect()
        });
        SampleIndices {
            mode,
            members,
            batch,
            rows,
            weights,
        }
    }

    /// Gathers the rows straight into tensors on `device`: one host-to-device transfer on a
    /// GPU (every column packed in one buffer, split on the device), a tensor per column on
    /// CPU, where a transfer is a move.
    pub fn gather(&self, idx: &SampleIndices, device: &Device) -> Batch {
        if !crate::device::is_cpu(device) {
            return self.gather_packed(idx, device);
        }
        let (o, a, b) = (self.obs_dim, self.act_dim, idx.rows.len());
        let mut obs = Vec::with_capacity(b * o);
        let mut next_obs = Vec::with_capacity(b * o);
        let mut actions = Vec::with_capacity(b * a);
        let mut rewards = Vec::with_capacity(b);
        let mut not_done = Vec::with_capacity(b);
        for &i in &idx.rows {
            obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            next_obs.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            actions.extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            rewards.push(self.rewards[i]);
            not_done.push(1.0 - self.terminated[i]);
        }
        Batch {
            obs: Tensor::from_data(TensorData::new(obs, [b, o]), device),
            actions: Tensor::from_data(TensorData::new(actions, [b, a]), device),
            rewards: Tensor::from_data(TensorData::new(rewards, [b]), device),
            next_obs: Tensor::from_data(TensorData::new(next_obs, [b, o]), device),
            not_done: Tensor::from_data(TensorData::new(not_done, [b]), device),
            weights: idx
                .weights
                .as_ref()
                .map(|w| Tensor::from_data(TensorData::new(w.clone(), [idx.members, idx.batch]), device)),
            mode: idx.mode,
            members: idx.members,
            batch: idx.batch,
        }
    }

    /// [`ReplayBuffer::gather`] for accelerators: `[obs | next_obs | actions | rewards |
    /// not_done | weights]` in one flat host buffer, one transfer, views on the device.
    fn gather_packed(&self, idx: &SampleIndices, device: &Device) -> Batch {
        let (o, a, b) = (self.obs_dim, self.act_dim, idx.rows.len());
        let weights = idx.weights.as_deref().unwrap_or(&[]);
        let mut packed = Vec::with_capacity(b * (2 * o + a + 2) + weights.len());
        for &i in &idx.rows {
            packed.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
        }
        for &i in &idx.rows {
            packed.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
        }
        for &i in &idx.rows {
            packed.extend_from_slice(&self.actions[i * a..(i + 1) * a]);
        }
        packed.extend(idx.rows.iter().map(|&i| self.rewards[i]));
        packed.extend(idx.rows.iter().map(|&i| 1.0 - self.terminated[i]));
        packed.extend_from_slice(weights);
        let len = packed.len();
        let all: Tensor<1> = Tensor::from_data(TensorData::new(packed, [len]), device);
        let mut at = 0;
        let mut take = |n: usize| {
            let part = all.clone().slice(at..at + n);
            at += n;
            part
        };
        Batch {
            obs: take(b * o).reshape([b, o]),
            next_obs: take(b * o).reshape([b, o]),
            actions: take(b * a).reshape([b, a]),
            rewards: take(b),
            not_done: take(b),
            weights: idx
                .weights
                .as_ref()
                .map(|w| take(w.len()).reshape([idx.members, idx.batch])),
            mode: idx.mode,
            members: idx.members,
            batch: idx.batch,
        }
    }

    /// `sample_indices` then `gather`.
    pub fn sample<R: Rng>(
        &self,
        mode: BaggingMode,
        members: usize,
        batch: usize,
        rng: &mut R,
        device: &Device,
    ) -> Batch {
        let idx = self.sample_indices(mode, members, batch, rng);
        self.gather(&idx, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn fill(buf: &mut ReplayBuffer, n: usize) {
        for i in 0..n {
            let v = i as f64;
            buf.push(Transition {
                obs: &[v, -v],
                action: &[v as f32],
                reward: v,
                next_obs: &[v + 0.5, -v],
                terminated: i % 7 == 3,
                state: None,
            });
        }
    }

    #[test]
    fn stores_columns_and_wraps_around() {
        let mut buf = ReplayBuffer::new(10, 2, 1, false);
        fill(&mut buf, 25);
        assert_eq!(buf.len(), 10);
        // Rows hold transitions 20..24 at 0..4 and 15..19 at 5..9.
        for row in 0..10 {
            let t = if row < 5 { 20 + row } else { 10 + row };
            assert_eq!(buf.obs(row), &[t as f32, -(t as f32)], "row {row}");
            assert_eq!(buf.reward(row), t as f32);
            assert_eq!(buf.terminated(row), t % 7 == 3, "terminated flag of transition {t}");
        }
    }

    #[test]
    fn sampled_indices_are_uniform_chi_square() {
        let mut buf = ReplayBuffer::new(100, 2, 1, false);
        fill(&mut buf, 50);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut counts = [0usize; 50];
        for _ in 0..200 {
            for i in buf.sample_indices(BaggingMode::Independent, 5, 100, &mut rng).rows {
                counts[i] += 1;
            }
        }
        let expected = 100_000.0 / 50.0;
        let chi2: f64 = counts.iter().map(|c| (*c as f64 - expected).powi(2) / expected).sum();
        // 49 degrees of freedom: P(chi2 > 85.4) = 0.001.
        assert!(chi2 < 85.4, "chi-square {chi2} too large: not uniform ({counts:?})");
        assert!(counts.iter().all(|c| *c > 0), "never sampled beyond len? {counts:?}");
    }

    #[test]
    fn members_get_independent_batches_or_one_shared() {
        let mut buf = ReplayBuffer::new(1000, 2, 1, false);
        fill(&mut buf, 1000);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let idx = buf.sample_indices(BaggingMode::Independent, 4, 256, &mut rng);
        assert_eq!(idx.rows.len(), 4 * 256);
        // Two independent uniform draws coincide with probability 1/1000.
        let same: usize = (0..256).filter(|j| idx.rows[*j] == idx.rows[256 + j]).count();
        assert!(same <= 5, "members 0 and 1 coincide on {same} of 256 rows");
        let shared = buf.sample_indices(BaggingMode::Shared, 4, 256, &mut rng);
        assert_eq!(shared.rows.len(), 256);
        let boot = buf.sample_indices(BaggingMode::Bootstrap, 4, 256, &mut rng);
        let w = boot.weights.unwrap();
        let mean = w.iter().sum::<f32>() / w.len() as f32;
        assert!((mean - 1.0).abs() < 0.1, "Poisson(1) weights have mean {mean}");
        assert!(w.contains(&0.0) && w.iter().any(|x| *x >= 2.0));
    }

    #[test]
    fn sampling_is_reproducible_and_gathers_rows() {
        let mut buf = ReplayBuffer::new(100, 2, 1, false);
        fill(&mut buf, 30);
        let draw = |seed| buf.sample_indices(BaggingMode::Independent, 3, 8, &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        let idx = draw(1);
        let batch = buf.gather(&idx, &Device::flex());
        assert_eq!(batch.obs.dims(), [24, 2]);
        let obs = batch.obs.into_data().try_to_vec::<f32>().unwrap();
        let nd = batch.not_done.into_data().try_to_vec::<f32>().unwrap();
        for (r, &i) in idx.rows.iter().enumerate() {
            assert_eq!(obs[2 * r], i as f32);
            assert_eq!(nd[r], if i % 7 == 3 { 0.0 } else { 1.0 });
        }
    }

    #[test]
    fn the_one_transfer_gather_holds_the_same_rows() {
        let mut buf = ReplayBuffer::new(100, 2, 1, false);
        fill(&mut buf, 40);
        let flat = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        let flat1 = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap();
        for mode in [BaggingMode::Independent, BaggingMode::Shared, BaggingMode::Bootstrap] {
            let idx = buf.sample_indices(mode, 3, 8, &mut ChaCha8Rng::seed_from_u64(4));
            let (a, b) = (
                buf.gather(&idx, &Device::flex()),
                buf.gather_packed(&idx, &Device::flex()),
            );
            assert_eq!(flat(a.obs.clone()), flat(b.obs.clone()), "{mode:?}");
            assert_eq!(b.obs.dims(), a.obs.dims());
            assert_eq!(flat(a.next_obs), flat(b.next_obs));
            assert_eq!(flat(a.actions), flat(b.actions));
            assert_eq!(flat1(a.rewards), flat1(b.rewards));
            assert_eq!(flat1(a.not_done), flat1(b.not_done));
            assert_eq!(a.weights.map(flat), b.weights.map(flat), "{mode:?}");
        }
    }
}
