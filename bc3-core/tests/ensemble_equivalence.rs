//! The stacked ensemble equals K separate burn `Linear` MLPs holding the same weights, in the
//! forward pass and in every parameter gradient, on both CPU backends.

use bc3_core::burn::module::Param;
use bc3_core::burn::nn::Linear;
use bc3_core::burn::tensor::activation::relu;
use bc3_core::burn::tensor::{Device, Distribution, Tensor, TensorData};
use bc3_core::{CriticEnsemble, CriticEnsembleConfig, cpu_devices};

/// A seeded generator for network initialisation.
fn rng() -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(0)
}

const K: usize = 3;
const N: usize = 9;
const OBS: usize = 4;
const ACT: usize = 2;

fn vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn vec3(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn assert_close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{what}[{i}]: {x} vs {y}");
    }
}

/// A fresh leaf tensor holding the same values (no graph link to the ensemble).
fn leaf<const D: usize>(t: Tensor<D>, device: &Device) -> Tensor<D> {
    Tensor::from_data(t.into_data(), device).require_grad()
}

/// Member k of the ensemble as three separate `Linear`s.
fn member(ens: &CriticEnsemble, k: usize, device: &Device) -> Vec<Linear> {
    ens.layers
        .iter()
        .map(|l| {
            let [_, i, o] = l.weight.dims();
            let w = l.weight.val().narrow(0, k, 1).reshape([i, o]);
            let b = l.bias.val().narrow(0, k, 1).reshape([o]);
            Linear {
                weight: Param::from_tensor(leaf(w, device)),
                bias: Some(Param::from_tensor(leaf(b, device))),
            }
        })
        .collect()
}

fn mlp(layers: &[Linear], x: Tensor<2>) -> Tensor<2> {
    let mut h = layers[0].forward(x);
    for l in &layers[1..] {
        h = l.forward(relu(h));
    }
    h
}

fn random<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

#[test]
fn per_member_forward_and_gradients_match_separate_mlps() {
    for (name, device) in cpu_devices() {
        let ens = CriticEnsembleConfig::new(K, OBS, ACT)
            .with_hidden(vec![16, 8])
            .init(&mut rng(), &device);
        let members: Vec<Vec<Linear>> = (0..K).map(|k| member(&ens, k, &device)).collect();
        let obs = random([K, N, OBS], &device);
        let act = random([K, N, ACT], &device);
        let coef = random([K, N], &device);

        let q = ens.forward(obs.clone(), act.clone());
        assert_eq!(q.dims(), [K, N]);
        let grads = (q.clone() * coef.clone()).sum().backward();

        for (k, layers) in members.iter().enumerate() {
            let x = Tensor::cat(
                vec![
                    obs.clone().narrow(0, k, 1).reshape([N, OBS]),
                    act.clone().narrow(0, k, 1).reshape([N, ACT]),
                ],
                1,
            );
            let qk = mlp(layers, x).reshape([N]);
            assert_close(
                &q.clone()
                    .narrow(0, k, 1)
                    .reshape([N])
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap(),
                &qk.clone().into_data().try_to_vec::<f32>().unwrap(),
                &format!("{name} forward member {k}"),
            );
            let ck = coef.clone().narrow(0, k, 1).reshape([N]);
            let gk = (qk * ck).sum().backward();
            for (l, (stacked, single)) in ens.layers.iter().zip(layers).enumerate() {
                let [_, i, o] = stacked.weight.dims();
                let gw = stacked.weight.grad(&grads).unwrap().narrow(0, k, 1).reshape([i, o]);
                let gb = stacked.bias.grad(&grads).unwrap().narrow(0, k, 1).reshape([1, o]);
                assert_close(
                    &vec(gw),
                    &vec(single.weight.grad(&gk).unwrap()),
                    &format!("{name} dW layer {l} member {k}"),
                );
                let gb_single = single.bias.as_ref().unwrap().grad(&gk).unwrap().reshape([1, o]);
                assert_close(&vec(gb), &vec(gb_single), &format!("{name} db layer {l} member {k}"));
            }
        }
    }
}

#[test]
fn shared_and_all_pairs_entry_points_match_separate_mlps() {
    for (name, device) in cpu_devices() {
        let ens = CriticEnsembleConfig::new(K, OBS, ACT)
            .with_hidden(vec![16, 8])
            .init(&mut rng(), &device);
        let members: Vec<Vec<Linear>> = (0..K).map(|k| member(&ens, k, &device)).collect();

        // (b) one shared batch, gradients too.
        let obs = random([N, OBS], &device);
        let act = random([N, ACT], &device);
        let q = ens.forward_shared(obs.clone(), act.clone());
        assert_eq!(q.dims(), [K, N]);
        let grads = q.clone().sum().backward();
        for (k, layers) in members.iter().enumerate() {
            let qk = mlp(layers, Tensor::cat(vec![obs.clone(), act.clone()], 1)).reshape([N]);
            assert_close(
                &q.clone()
                    .narrow(0, k, 1)
                    .reshape([N])
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap(),
                &qk.clone().into_data().try_to_vec::<f32>().unwrap(),
                &format!("{name} shared member {k}"),
            );
            let gk = qk.sum().backward();
            let [_, i, o] = ens.layers[0].weight.dims();
            let gw = ens.layers[0]
                .weight
                .grad(&grads)
                .unwrap()
                .narrow(0, k, 1)
                .reshape([i, o]);
            assert_close(
                &vec(gw),
                &vec(layers[0].weight.grad(&gk).unwrap()),
                &format!("{name} shared dW0 member {k}"),
            );
        }

        // (c) every member on every member's batch: [K, B, N].
        let obs = random([K, N, OBS], &device);
        let act = random([K, N, ACT], &device);
        let all = ens.forward_all(obs.clone(), act.clone());
        assert_eq!(all.dims(), [K, K, N]);
        let all = vec3(all);
        for (k, layers) in members.iter().enumerate() {
            for b in 0..K {
                let x = Tensor::cat(
                    vec![
                        obs.clone().narrow(0, b, 1).reshape([N, OBS]),
                        act.clone().narrow(0, b, 1).reshape([N, ACT]),
                    ],
                    1,
                );
                let want = mlp(layers, x).reshape([N]).into_data().try_to_vec::<f32>().unwrap();
                assert_close(
                    &all[(k * K + b) * N..(k * K + b + 1) * N],
                    &want,
                    &format!("{name} all member {k} batch {b}"),
                );
            }
        }
    }
}

#[test]
fn members_are_initialised_independently_like_torch_linear() {
    let device = Device::flex();
    let ens = CriticEnsembleConfig::new(5, 11, 3).init(&mut rng(), &device);
    let w = ens.layers[0].weight.val().into_data().try_to_vec::<f32>().unwrap();
    let per = 14 * 256;
    let bound = 1.0 / 14f32.sqrt();
    assert!(w.iter().all(|v| v.abs() <= bound), "weights beyond U(+-1/sqrt(in))");
    for k in 1..5 {
        assert_ne!(&w[..per], &w[k * per..(k + 1) * per], "member {k} equals member 0");
    }
    // U(-b, b) has variance b^2 / 3.
    let var = w.iter().map(|v| v * v).sum::<f32>() / w.len() as f32;
    assert!(
        (var / (bound * bound / 3.0) - 1.0).abs() < 0.05,
        "weight variance {var}"
    );
}

#[test]
fn a_single_member_ensemble_works_for_ddpg() {
    for (_, device) in cpu_devices() {
        let ens = CriticEnsembleConfig::new(1, OBS, ACT).init(&mut rng(), &device);
        assert_eq!(ens.members(), 1);
        let q = ens.forward_shared(random([N, OBS], &device), random([N, ACT], &device));
        assert_eq!(q.dims(), [1, N]);
        let q = ens.forward(random([1, N, OBS], &device), random([1, N, ACT], &device));
        assert_eq!(q.dims(), [1, N]);
    }
}

#[test]
fn from_tensors_rejects_mismatched_bias() {
    let device = Device::flex();
    let w = Tensor::<3>::zeros([2, 3, 4], &device);
    let b = Tensor::<3>::from_data(TensorData::new(vec![0f32; 8], [2, 4, 1]), &device);
    let r = std::panic::catch_unwind(|| bc3_core::EnsembleLinear::from_tensors(w, b));
    assert!(r.is_err());
}
