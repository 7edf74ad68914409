//! The actors: the squashed Gaussian's log-density against an independent f64 computation,
//! samples inside the bounds, gradients through the reparameterised sample; the deterministic
//! actor inside its bounds.

use bc3_core::burn::tensor::{Device, Distribution, Tensor, TensorData};
use bc3_core::{Activation, DeterministicActor, PolicyShape, SquashedGaussianActor, cpu_devices};

/// A seeded generator for network initialisation.
fn rng() -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(0)
}

const N: usize = 64;

/// A ReLU policy of the given widths and bounds.
fn shape<'a>(obs_dim: usize, hidden: &'a [usize], low: &'a [f64], high: &'a [f64]) -> PolicyShape<'a> {
    PolicyShape {
        obs_dim,
        hidden,
        low,
        high,
        activation: Activation::Relu,
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn log_prob_matches_an_independent_f64_computation() {
    for (name, device) in cpu_devices() {
        let low = [-0.4, 0.0, -2.0];
        let high = [0.4, 2.0, 2.0];
        let actor = SquashedGaussianActor::new(shape(5, &[32, 32], &low, &high), &mut rng(), &device);
        let obs = Tensor::<2>::random([N, 5], Distribution::Normal(0.0, 3.0), &device);
        // Wide noise drives |u| well past 5, where the naive log(1 - tanh^2) in f32 is -inf.
        let eps = Tensor::<2>::random([N, 3], Distribution::Normal(0.0, 4.0), &device);
        let (mean, log_std) = actor.distribution(obs.clone());
        let sample = actor.sample(obs, eps.clone());
        let (mean, log_std, eps) = (to_vec(mean), to_vec(log_std), to_vec(eps));
        let log_prob = to_vec(sample.log_prob);
        let action = to_vec(sample.action);
        for (n, got) in log_prob.iter().enumerate() {
            let mut want = 0.0f64;
            for j in 0..3 {
                let i = n * 3 + j;
                let (m, ls, e) = (f64::from(mean[i]), f64::from(log_std[i]), f64::from(eps[i]));
                assert!((-20.0..=2.0).contains(&ls), "log-std {ls} not clamped");
                let u = m + ls.exp() * e;
                // Gaussian density of u, then the change of variables y = tanh(u):
                // log(1 - tanh(u)^2) = -2 log cosh(u), evaluated stably in f64.
                let log_cosh = u.abs() + (-2.0 * u.abs()).exp().ln_1p() - std::f64::consts::LN_2;
                want += -0.5 * e * e - ls - 0.5 * (2.0 * std::f64::consts::PI).ln() + 2.0 * log_cosh;
                let scale = (high[j] - low[j]) / 2.0;
                let offset = (high[j] + low[j]) / 2.0;
                let a = f64::from(action[i]);
                assert!(
                    a >= low[j] - 1e-6 && a <= high[j] + 1e-6,
                    "{name}: action {a} outside [{}, {}]",
                    low[j],
                    high[j]
                );
                assert!((a - (scale * u.tanh() + offset)).abs() < 1e-5, "{name}: action {a}");
            }
            let got = f64::from(*got);
            assert!(got.is_finite(), "{name}: log-prob not finite for sample {n}");
            assert!(
                (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                "{name}: log-prob {got} vs {want} (sample {n})"
            );
        }
    }
}

#[test]
fn gradients_flow_through_the_reparameterised_sample() {
    for (name, device) in cpu_devices() {
        let actor = SquashedGaussianActor::new(shape(4, &[16], &[-1.0, -1.0], &[1.0, 1.0]), &mut rng(), &device);
        let obs = Tensor::<2>::random([N, 4], Distribution::Normal(0.0, 1.0), &device);
        let eps = Tensor::<2>::random([N, 2], Distribution::Normal(0.0, 1.0), &device);
        let s = actor.sample(obs, eps);
        let grads = (s.action.sum() + s.log_prob.sum() * 0.1).backward();
        for (l, layer) in actor.net.layers.iter().enumerate() {
            let g = to_vec(
                layer
                    .weight
                    .grad(&grads)
                    .unwrap_or_else(|| panic!("{name}: no gradient in layer {l}")),
            );
            assert!(g.iter().any(|v| *v != 0.0), "{name}: zero gradient in layer {l}");
        }
    }
}

#[test]
fn deterministic_modes_stay_inside_the_bounds() {
    let device = Device::flex();
    let (low, high) = ([-0.4, 1.0], [0.4, 3.0]);
    let obs = Tensor::<2>::random([N, 3], Distribution::Normal(0.0, 50.0), &device);
    let stochastic = SquashedGaussianActor::new(shape(3, &[8], &low, &high), &mut rng(), &device);
    let deterministic = DeterministicActor::new(shape(3, &[8], &low, &high), &mut rng(), &device);
    for a in [
        to_vec(stochastic.deterministic(obs.clone())),
        to_vec(deterministic.forward(obs)),
    ] {
        for (i, v) in a.iter().enumerate() {
            let j = i % 2;
            assert!(
                f64::from(*v) >= low[j] - 1e-6 && f64::from(*v) <= high[j] + 1e-6,
                "{v} outside bounds {j}"
            );
        }
    }
    // The deterministic mode of the squashed Gaussian is scale * tanh(mean) + offset.
    let obs = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -0.2, 0.9], [1, 3]), &device);
    let (mean, _) = stochastic.distribution(obs.clone());
    let m = to_vec(mean);
    let a = to_vec(stochastic.deterministic(obs));
    assert!((f64::from(a[0]) - 0.4 * f64::from(m[0]).tanh()).abs() < 1e-6);
    assert!((f64::from(a[1]) - (1.0 * f64::from(m[1]).tanh() + 2.0)).abs() < 1e-6);
}
