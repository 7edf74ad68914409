//! The critic's first layer on (observation, action) given as two column blocks
//! (`ensemble_affine_cat_then`) gives the same bits as joining the blocks first and running the
//! fused layer on the joined input (what bc3 did before): the forward output, and the gradients
//! of w, b and each block that asks for one. Its backward pass computes the input gradient only
//! for the columns the graph needs (the action's, in the actor step), so this is the check that
//! the narrower product keeps a run's bits: on every preset's first-layer shape, at the paper's
//! width and the checkpoint fixtures' width, for both kernels and both CPU backends.

use bc3_core::Activation;
use bc3_core::burn::tensor::{Device, Distribution, Tensor};
use bc3_core::cpu_devices;
use bc3_core::kernels::ensemble_op::{ensemble_affine_cat_then, ensemble_affine_then};

use crate::thread_invariance::{PRESETS, TASKS};

/// A one-action task beside the paper's six (`TASKS`): its block is a single column, which the
/// layer takes from the full product.
const ONE_ACTION: (&str, usize, usize) = ("InvertedPendulum", 4, 1);

/// Which leaves ask for a gradient.
#[derive(Clone, Copy, Debug)]
enum Tracked {
    /// The actor step: the action only (the critics are frozen, observations are data).
    Action,
    /// The critic regression: w and b only.
    Weights,
    /// Everything, both blocks included.
    All,
}

fn bits(t: Tensor<3>) -> Vec<u32> {
    t.into_data().iter::<f32>().map(f32::to_bits).collect()
}

/// The layer's output and the gradients `Tracked` asks for, named, as bits: through the two
/// blocks (`blocks`) or on the input joined beforehand (the reference).
#[allow(clippy::too_many_arguments)]
fn layer(
    blocks: bool,
    [obs, act, w, b]: [&Tensor<3>; 4],
    coef: &Tensor<3>,
    relu: bool,
    tracked: Tracked,
) -> Vec<(&'static str, Vec<u32>)> {
    let leaf = |t: &Tensor<3>, on: bool| if on { t.clone().require_grad() } else { t.clone() };
    let (inputs, weights) = match tracked {
        Tracked::Action => (false, false),
        Tracked::Weights => (false, true),
        Tracked::All => (true, true),
    };
    let obs = leaf(obs, inputs);
    let act = leaf(act, inputs || matches!(tracked, Tracked::Action));
    let (w, b) = (leaf(w, weights), leaf(b, weights));
    let activation = relu.then_some(Activation::Relu);
    let y = if blocks {
        ensemble_affine_cat_then(obs.clone(), act.clone(), w.clone(), b.clone(), activation)
    } else {
        let [bx, n, od] = obs.dims();
        let ad = act.dims()[2];
        let x = Tensor::cat(
            vec![obs.clone().reshape([bx * n, od]), act.clone().reshape([bx * n, ad])],
            1,
        )
        .reshape([bx, n, od + ad]);
        ensemble_affine_then(x, w.clone(), b.clone(), activation)
    };
    let grads = (y.clone() * coef.clone()).sum().backward();
    let mut out = vec![("forward", bits(y))];
    for (name, t) in [("d obs", &obs), ("d act", &act), ("dW", &w), ("db", &b)] {
        if let Some(g) = t.grad(&grads) {
            out.push((name, bits(g)));
        }
    }
    out
}

/// `(hidden width, rows per member)` beyond the paper's `(256, 256)`: the checkpoint fixtures'
/// 16 x 32, odd and tiny batches (products small enough for the gemm crate's dot-product and
/// matrix-vector kernels), and a depth beyond 512 (its depth blocking depends on the shape).
const SMALL_AND_ODD: [(usize, usize); 6] = [(16, 256), (16, 32), (256, 70), (256, 7), (256, 1), (600, 64)];

fn check(device: &Device, backend: &str, kernel: &str, every_shape: bool) -> Vec<String> {
    let random = |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), device);
    let mut failures = Vec::new();
    let mut compared = 0;
    for &(task, obs_dim, act_dim) in TASKS.iter().chain([&ONE_ACTION]) {
        for (preset, k, shared, rows) in PRESETS {
            let mut cases = vec![(256, 256 * rows)];
            if every_shape && rows == 1 {
                cases.extend(SMALL_AND_ODD);
            }
            // burn-ndarray is slow on the target pass's 1280 rows: the other presets cover it.
            if backend == "ndarray" && rows > 1 {
                continue;
            }
            for (hidden, n) in cases {
                let bx = if shared { 1 } else { k };
                let obs = random([bx, n, obs_dim]);
                let act = random([bx, n, act_dim]);
                let w = random([k, obs_dim + act_dim, hidden]);
                let b = random([k, 1, hidden]);
                let coef = random([k, n, hidden]);
                let paper = (hidden, n) == (256, 256 * rows);
                let modes: &[Tracked] = if paper {
                    &[Tracked::Action, Tracked::Weights, Tracked::All]
                } else {
                    &[Tracked::Action]
                };
                for relu in [true, false] {
                    for &tracked in modes {
                        let operands = [&obs, &act, &w, &b];
                        let got = layer(true, operands, &coef, relu, tracked);
                        let expected = layer(false, operands, &coef, relu, tracked);
                        let names = |v: &[(&'static str, Vec<u32>)]| v.iter().map(|(n, _)| *n).collect::<Vec<_>>();
                        assert_eq!(names(&got), names(&expected), "{task} {preset} {tracked:?}");
                        for ((what, g), (_, e)) in got.iter().zip(&expected) {
                            compared += 1;
                            let differ = g.iter().zip(e).filter(|(a, b)| a != b).count();
                            if differ > 0 {
                                failures.push(format!(
                                    "{backend}{kernel}: {task} {preset} hidden {hidden}, {n} rows, relu {relu}, {tracked:?}: {what}: {differ} of {} values differ",
                                    e.len()
                                ));
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(compared > 100, "compared {compared}");
    failures
}

/// On the gemm crate, whose narrower products are what the layer computes, every shape at 1, 2
/// and 3 threads (the thread cuts decide each kernel call's rows); MKL and burn-ndarray, which
/// take the columns from the full product, on the paper's shapes.
#[test]
fn the_first_layer_on_two_blocks_gives_the_bits_of_the_joined_input() {
    let mut failures = Vec::new();
    for (backend, device) in cpu_devices() {
        if backend == "flex" {
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let kernel = format!(" (gemm crate, {threads} threads)");
                failures.extend(
                    pool.install(|| bc3_core::kernels::blas::without_mkl(|| check(&device, backend, &kernel, true))),
                );
            }
            if bc3_core::kernels::blas::mkl().is_some() {
                failures.extend(bc3_core::kernels::blas::with_mkl(|| {
                    check(&device, backend, " (MKL)", false)
                }));
            }
        } else {
            failures.extend(check(&device, backend, "", false));
        }
    }
    assert!(
        failures.is_empty(),
        "{} cases:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
