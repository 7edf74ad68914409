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

/// The K-member ensemble (hidden 16, 8) the equivalence tests compare, and each member copied
/// out as a separate MLP.
fn ensemble_and_members(device: &Device) -> (CriticEnsemble, Vec<Vec<Linear>>) {
    let ens = CriticEnsembleConfig::new(K, OBS, ACT)
        .with_hidden(vec![16, 8])
        .init(&mut rng(), device);
    let members = (0..K).map(|k| member(&ens, k, device)).collect();
    (ens, members)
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
        let (ens, members) = ensemble_and_members(&device);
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
        let (ens, members) = ensemble_and_members(&device);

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

/// The gradient with respect to the critics' input, which the actor loss follows back into the
/// policy: per-member batches get each member's own gradient, a shared batch the sum over members.
#[test]
fn input_gradients_match_separate_mlps() {
    for (name, device) in cpu_devices() {
        let (ens, members) = ensemble_and_members(&device);
        let coef = random([K, N], &device);

        // Shared batch: d/d act of sum_k sum_n coef[k, n] Q_k(obs_n, act_n).
        let obs = random([N, OBS], &device);
        let act = random([N, ACT], &device).require_grad();
        let q = ens.forward_shared(obs.clone(), act.clone());
        let grads = (q * coef.clone()).sum().backward();
        let got = vec(act.grad(&grads).unwrap());
        let mut want = vec![0.0f32; N * ACT];
        for (k, layers) in members.iter().enumerate() {
            let a = leaf(act.clone(), &device);
            let qk = mlp(layers, Tensor::cat(vec![obs.clone(), a.clone()], 1)).reshape([N]);
            let ck = coef.clone().narrow(0, k, 1).reshape([N]);
            let g = vec(a.grad(&(qk * ck).sum().backward()).unwrap());
            want.iter_mut().zip(g).for_each(|(w, x)| *w += x);
        }
        assert_close(&got, &want, &format!("{name} shared d/d act"));

        // Per-member batches, the input handed over transposed (strided) to exercise any layout.
        let obs = random([K, OBS, N], &device).swap_dims(1, 2);
        let act = random([K, N, ACT], &device).require_grad();
        let q = ens.forward(obs.clone(), act.clone());
        let grads = (q * coef.clone()).sum().backward();
        let got = vec3(act.grad(&grads).unwrap());
        for (k, layers) in members.iter().enumerate() {
            let o = obs.clone().narrow(0, k, 1).reshape([N, OBS]);
            let a = leaf(act.clone().narrow(0, k, 1).reshape([N, ACT]), &device);
            let qk = mlp(layers, Tensor::cat(vec![o, a.clone()], 1)).reshape([N]);
            let ck = coef.clone().narrow(0, k, 1).reshape([N]);
            let want = vec(a.grad(&(qk * ck).sum().backward()).unwrap());
            assert_close(
                &got[k * N * ACT..(k + 1) * N * ACT],
                &want,
                &format!("{name} per-member d/d act member {k}"),
            );
        }
    }
}

/// The fused layer itself, on a stride pattern the network never produces (both operands
/// transposed views), against burn's own matmul + add.
#[test]
fn fused_affine_matches_matmul_plus_bias_on_strided_operands() {
    bc3_core::kernels::blas::with_mkl(|| fused_affine_case(" (MKL where loaded)"));
    bc3_core::kernels::blas::without_mkl(|| fused_affine_case(" (gemm crate)"));
}

fn fused_affine_case(kernel: &str) {
    for (name, device) in cpu_devices() {
        let name = format!("{name}{kernel}");
        let x = random([K, 7, N], &device).swap_dims(1, 2); // [K, N, 7], strided
        let w = random([K, 5, 7], &device).swap_dims(1, 2).require_grad(); // [K, 7, 5], strided
        let b = random([K, 1, 5], &device).require_grad();
        let got = bc3_core::kernels::ensemble_op::ensemble_affine(x.clone(), w.clone(), b.clone());
        let want = x.clone().matmul(w.clone()) + b.clone();
        assert_close(&vec3(got.clone()), &vec3(want.clone()), &format!("{name} forward"));
        let coef = random([K, N, 5], &device);
        let g1 = (got * coef.clone()).sum().backward();
        let g2 = (want * coef).sum().backward();
        assert_close(
            &vec3(w.grad(&g1).unwrap()),
            &vec3(w.grad(&g2).unwrap()),
            &format!("{name} dW"),
        );
        assert_close(
            &vec3(b.grad(&g1).unwrap()),
            &vec3(b.grad(&g2).unwrap()),
            &format!("{name} db"),
        );
    }
}

/// The actors' `Mlp` runs its layers through the fused operation; it must equal burn's own
/// `Linear` layers in the output, the parameter gradients and the input gradient, for 2-D and
/// 3-D inputs.
#[test]
fn mlp_through_the_fused_layer_matches_burn_linear() {
    use bc3_core::Activation;
    use bc3_core::mlp::Mlp;
    for (name, device) in cpu_devices() {
        let net = Mlp::new(&[OBS, 16, 8, 3], Activation::Relu, &mut rng(), &device);
        let x = random([K, N, OBS], &device).require_grad();
        let coef = random([K, N, 3], &device);
        let y = net.forward(x.clone());
        assert_eq!(y.dims(), [K, N, 3]);
        let g1 = (y.clone() * coef.clone()).sum().backward();

        let xr = leaf(x.clone(), &device);
        let mut h = xr.clone();
        for (i, l) in net.layers.iter().enumerate() {
            h = l.forward(h);
            if i + 1 < net.layers.len() {
                h = relu(h);
            }
        }
        assert_close(&vec3(y), &vec3(h.clone()), &format!("{name} mlp forward"));
        let g2 = (h * coef).sum().backward();
        assert_close(
            &vec3(x.grad(&g1).unwrap()),
            &vec3(xr.grad(&g2).unwrap()),
            &format!("{name} mlp dx"),
        );
        for (i, l) in net.layers.iter().enumerate() {
            // Both passes accumulate into the same parameters' gradients: g1 holds the fused
            // pass's, g2 the composed pass's.
            assert_close(
                &vec(l.weight.grad(&g1).unwrap()),
                &vec(l.weight.grad(&g2).unwrap()),
                &format!("{name} mlp dW layer {i}"),
            );
        }
        let x2 = random([N, OBS], &device);
        let y2 = net.forward(x2.clone());
        let y3 = net.forward(x2.unsqueeze::<3>());
        assert_close(&vec(y2), &vec3(y3).to_vec(), &format!("{name} mlp 2-D"));
    }
}

/// The fused layer split across threads (products large enough to be cut into row ranges,
/// each member's own batch and a shared batch, strided operands): every thread count equals
/// burn's matmul + add, and one thread count always gives the same bits.
#[test]
fn threaded_fused_affine_is_correct_and_deterministic_per_thread_count() {
    threaded_case(false);
    threaded_case(true);
}

/// With `gemm`, the gemm crate, else MKL (where loaded): chosen inside the pool, since the choice is per
/// thread and the pool's workers do the products.
fn threaded_case(gemm: bool) {
    let kernel = if gemm { " (gemm crate)" } else { "" };
    let device = bc3_core::device_by_name("flex").unwrap();
    let (k, n, d_in, d_out) = (3, 130, 64, 48);
    for shared in [false, true] {
        let xb = if shared { 1 } else { k };
        let x = random([xb, d_in, n], &device).swap_dims(1, 2); // [xb, n, in], strided
        let w = random([k, d_in, d_out], &device);
        let b = random([k, 1, d_out], &device);
        let want = vec3(x.clone().matmul(w.clone()) + b.clone());
        let mut by_threads = Vec::new();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let product = || {
                vec3(bc3_core::kernels::ensemble_op::ensemble_affine(
                    x.clone(),
                    w.clone(),
                    b.clone(),
                ))
            };
            let run = || {
                pool.install(|| {
                    if gemm {
                        bc3_core::kernels::blas::without_mkl(product)
                    } else {
                        bc3_core::kernels::blas::with_mkl(product)
                    }
                })
            };
            let got = run();
            let what = format!("{threads} threads, shared batch {shared}{kernel}");
            assert_close(&got, &want, &what);
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                run().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{what}: two runs differ"
            );
            by_threads.push(got);
        }
        // Whether the bits depend on the thread count (documented, not required).
        let same = by_threads.windows(2).all(|p| p[0] == p[1]);
        println!("shared batch {shared}{kernel}: bits equal across 1/2/3 threads: {same}");
    }
}

/// The hidden layer with its ReLU fused into the product equals the product followed by burn's
/// own `relu`, BIT FOR BIT: the output, and the gradients of x, w and b (through the layer and a
/// second one after it), for per-member and shared batches, with either kernel and at 1 and 2
/// threads (products large enough to be cut into row ranges). The pre-activations include
/// exact zeros (a zero bias on a zero input row), so the mask's edge is exercised.
#[test]
fn fused_relu_layer_is_bit_identical_to_the_separate_relu() {
    for gemm in [false, true] {
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                if gemm {
                    bc3_core::kernels::blas::without_mkl(|| fused_relu_case(threads, " (gemm crate)"));
                } else {
                    bc3_core::kernels::blas::with_mkl(|| fused_relu_case(threads, " (MKL where loaded)"));
                }
            });
        }
    }
}

fn bits3(t: Tensor<3>) -> Vec<u32> {
    vec3(t).iter().map(|v| v.to_bits()).collect()
}

fn fused_relu_case(threads: usize, kernel: &str) {
    use bc3_core::kernels::ensemble_op::{ensemble_affine, ensemble_affine_relu};
    let (k, n, d_in, d_hid) = (3, 300, 40, 64);
    for (name, device) in cpu_devices() {
        for shared in [false, true] {
            let what = format!("{name}, {threads} threads, shared batch {shared}{kernel}");
            let xb = if shared { 1 } else { k };
            // Row 0 of every batch is zero and member 0's bias is zero in its first half, so
            // some pre-activations are exactly 0.0.
            let x = random([xb, n, d_in], &device)
                .slice_assign([0..xb, 0..1, 0..d_in], Tensor::zeros([xb, 1, d_in], &device));
            let b = random([k, 1, d_hid], &device)
                .slice_assign([0..1, 0..1, 0..d_hid / 2], Tensor::zeros([1, 1, d_hid / 2], &device));
            let w = random([k, d_in, d_hid], &device);
            let w2 = random([k, d_hid, 5], &device);
            let b2 = random([k, 1, 5], &device);
            let coef = random([k, n, 5], &device);
            let run = |fused: bool| {
                let (x, w, b) = (
                    leaf(x.clone(), &device),
                    leaf(w.clone(), &device),
                    leaf(b.clone(), &device),
                );
                let h = if fused {
                    ensemble_affine_relu(x.clone(), w.clone(), b.clone())
                } else {
                    relu(ensemble_affine(x.clone(), w.clone(), b.clone()))
                };
                let y = ensemble_affine(h.clone(), w2.clone(), b2.clone());
                let g = (y * coef.clone()).sum().backward();
                [
                    bits3(h),
                    bits3(x.grad(&g).unwrap()),
                    bits3(w.grad(&g).unwrap()),
                    bits3(b.grad(&g).unwrap()),
                ]
            };
            let (fused, separate) = (run(true), run(false));
            // The edge is a pre-activation of exactly zero (either sign), not a zero output: any
            // negative pre-activation gives a +0 output.
            let pre = vec3(ensemble_affine(
                x.clone().without_autodiff(),
                w.clone().without_autodiff(),
                b.clone().without_autodiff(),
            ));
            let zeros = pre.iter().filter(|v| **v == 0.0).count();
            assert!(
                zeros >= d_hid / 2,
                "{what}: {zeros} pre-activations are exactly 0, so the case tests no edge"
            );
            for (part, (a, b)) in ["output", "dx", "dw", "db"].iter().zip(fused.iter().zip(&separate)) {
                assert_eq!(a, b, "{what}: {part} differs from relu(affine)");
            }
            // Without autodiff (the target critics' path) too.
            let plain = ensemble_affine_relu(
                x.clone().without_autodiff(),
                w.clone().without_autodiff(),
                b.clone().without_autodiff(),
            );
            assert_eq!(bits3(plain), separate[0], "{what}: no-autodiff output");
        }
    }
}
