//! The vectorised BC3 target (paper eq. 16, one `[K, K*N]` evaluation) equals the naive
//! definition computed one (member, row) pair at a time in f64:
//! `y_kj = r_kj + gamma (1 - terminated_kj) (rule_i Qbar_i(s'_kj, a'_kj) - alpha log pi(a'_kj | s'_kj))`
//! for every member k, every row j of k's own mini-batch, and the rule over ALL K target critics i.

use bc3_agents::{Alpha, TargetCritics};
use bc3_core::burn::tensor::{Device, Tensor, TensorData};
use bc3_core::{
    Activation, Aggregate, AggregateCtx, AggregateRule, BaggingMode, CriticEnsemble, CriticEnsembleConfig, PolicyShape,
    ReplayBuffer, SquashedGaussianActor, Transition,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const K: usize = 4;
const N: usize = 6;
const OBS: usize = 5;
const ACT: usize = 2;
const GAMMA: f64 = 0.97;
const ALPHA: f64 = 0.3;

/// A user's rule: 0.75 * min + 0.25 * max (asymmetric in the members' order statistics).
struct MinMaxMix;

impl Aggregate for MinMaxMix {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        let min = q.clone().min_dim(0).squeeze_dim::<1>(0);
        let max = q.max_dim(0).squeeze_dim::<1>(0);
        min * 0.75 + max * 0.25
    }
    fn name(&self) -> String {
        "min-max-mix".into()
    }
}

/// The f64 reference of each rule over one column of K estimates.
fn reference_rule(name: &str, q: &[f64]) -> f64 {
    let min = q.iter().copied().fold(f64::INFINITY, f64::min);
    let max = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    match name {
        "mean" => q.iter().sum::<f64>() / q.len() as f64,
        "min" => min,
        "min-max-mix" => 0.75 * min + 0.25 * max,
        other => panic!("no reference for {other}"),
    }
}

/// Member `i` of `ensemble` on one input row, by hand in f64 (ReLU between layers).
fn q_member(ensemble: &CriticEnsemble, i: usize, input: &[f64]) -> f64 {
    let mut h: Vec<f64> = input.to_vec();
    for (l, layer) in ensemble.layers.iter().enumerate() {
        let w: Vec<f64> = layer.weight.val().into_data().iter::<f32>().map(f64::from).collect();
        let b: Vec<f64> = layer.bias.val().into_data().iter::<f32>().map(f64::from).collect();
        let (d_in, d_out) = (layer.d_in(), layer.d_out());
        let x = if l == 0 {
            h.clone()
        } else {
            h.iter().map(|v| v.max(0.0)).collect()
        };
        h = (0..d_out)
            .map(|o| {
                b[i * d_out + o]
                    + (0..d_in)
                        .map(|r| x[r] * w[i * d_in * d_out + r * d_out + o])
                        .sum::<f64>()
            })
            .collect();
    }
    h[0]
}

fn random_buffer(rng: &mut ChaCha8Rng) -> ReplayBuffer {
    let mut buffer = ReplayBuffer::new(200, OBS, ACT, false);
    for t in 0..200 {
        let obs: Vec<f64> = (0..OBS).map(|_| rng.sample::<f64, _>(StandardNormal)).collect();
        let next: Vec<f64> = (0..OBS).map(|_| rng.sample::<f64, _>(StandardNormal)).collect();
        let action: Vec<f32> = (0..ACT).map(|_| rng.random_range(-1.0..1.0)).collect();
        buffer.push(Transition {
            obs: &obs,
            action: &action,
            reward: rng.random_range(-2.0..2.0),
            next_obs: &next,
            // Every third transition terminates, so (1 - terminated) is exercised.
            terminated: t % 3 == 0,
            state: None,
        });
    }
    buffer
}

/// Vectorised targets `[K * N]` (member-major) and the naive f64 ones, for `rule`.
fn targets(rule_name: &str, rule: Box<dyn Aggregate>) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let buffer = random_buffer(&mut rng);
    let target = CriticEnsembleConfig::new(K, OBS, ACT)
        .with_hidden(vec![7, 3])
        .init(&mut ChaCha8Rng::seed_from_u64(4), &device);
    let actor = SquashedGaussianActor::new(
        PolicyShape {
            obs_dim: OBS,
            hidden: &[8],
            low: &[-1.0, -2.0],
            high: &[1.0, 0.5],
            activation: Activation::Relu,
        },
        &mut rng,
        &device,
    );
    let idx = buffer.sample_indices(BaggingMode::Independent, K, N, &mut rng);
    let batch = buffer.gather(&idx, &device);
    let eps: Vec<f32> = (0..K * N * ACT).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
    let eps_t = Tensor::<2>::from_data(TensorData::new(eps.clone(), [K * N, ACT]), &device);
    let mut ctx = AggregateCtx::new(0);
    let alpha = Alpha::Host(ALPHA);
    let mut side = TargetCritics {
        critics: &target,
        rule: rule.as_ref(),
        ctx: &mut ctx,
    };
    let y: Vec<f64> = side
        .soft_target(&actor, &batch, eps_t, &alpha, GAMMA)
        .into_data()
        .iter::<f32>()
        .map(f64::from)
        .collect();

    // Naive: one (member k, row j) at a time; the rule over all K target critics.
    let mut naive = Vec::with_capacity(K * N);
    // The same with the member and batch axes swapped: row (k, j) gets the target computed for
    // member j mod K's row k mod N. A vectorised form with swapped axes would equal this.
    let mut swapped = vec![0.0; K * N];
    for k in 0..K {
        for j in 0..N {
            let row = k * N + j;
            let i = idx.rows[row];
            let next = buffer.next_obs(i);
            let e = &eps[row * ACT..(row + 1) * ACT];
            let s = actor.sample(
                Tensor::from_data(TensorData::new(next.to_vec(), [1, OBS]), &device),
                Tensor::from_data(TensorData::new(e.to_vec(), [1, ACT]), &device),
            );
            let a: Vec<f64> = s.action.into_data().iter::<f32>().map(f64::from).collect();
            let log_pi = f64::from(s.log_prob.into_data().iter::<f32>().next().unwrap());
            let input: Vec<f64> = next.iter().map(|v| f64::from(*v)).chain(a).collect();
            let q: Vec<f64> = (0..K).map(|m| q_member(&target, m, &input)).collect();
            let not_done = if buffer.terminated(i) { 0.0 } else { 1.0 };
            naive.push(
                f64::from(buffer.reward(i)) + GAMMA * not_done * (reference_rule(rule_name, &q) - ALPHA * log_pi),
            );
        }
    }
    for k in 0..K {
        for j in 0..N {
            // Reading the [K, N] grid as [N, K]: flat index k * N + j taken as (j', k') = (.., ..).
            let flat = k * N + j;
            let (jj, kk) = (flat / K, flat % K);
            swapped[flat] = naive[kk * N + jj];
        }
    }
    (y, naive, swapped)
}

fn assert_close(y: &[f64], reference: &[f64], what: &str) {
    for (row, (a, b)) in y.iter().zip(reference).enumerate() {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "{what}: member {} row {}: vectorised {a} vs naive {b}",
            row / N,
            row % N
        );
    }
}

#[test]
fn the_vectorised_bc3_target_equals_the_naive_one_for_mean_min_and_a_user_rule() {
    let rules: [(&str, Box<dyn Aggregate>); 3] = [
        ("mean", Box::new(AggregateRule::Mean)),
        ("min", Box::new(AggregateRule::Min)),
        ("min-max-mix", Box::new(MinMaxMix)),
    ];
    for (name, rule) in rules {
        let (y, naive, swapped) = targets(name, rule);
        assert_eq!(y.len(), K * N);
        assert_close(&y, &naive, name);
        // The check can tell the axes apart: the swapped layout differs from the naive one.
        let differs = y
            .iter()
            .zip(&swapped)
            .filter(|(a, b)| (*a - *b).abs() > 1e-3 * b.abs().max(1.0))
            .count();
        assert!(
            differs > K * N / 2,
            "{name}: the swapped layout matches too ({differs} rows differ)"
        );
    }
}
