//! The fused ensemble layer gives the same bits at every thread count, on every layer shape the
//! presets train (forward, and the input, weight and bias gradients of the backward pass), for
//! MKL and the gemm crate alike. The row ranges a product is cut into per thread can leave a
//! member's product with a single row (e.g. Walker2d BC3's first-layer weight gradient, 5 x 23
//! rows, at 8 threads), which a BLAS may route to a matrix-vector kernel that sums in another
//! order; a run must not change with `--threads`. The first layer also runs as the actor step
//! runs it: on (observation, action) as two blocks, with the action's gradient alone, a product
//! only `act_dim` columns wide.

use bc3_core::Activation;
use bc3_core::burn::tensor::{Distribution, Tensor};
use bc3_core::kernels::ensemble_op::{ensemble_affine, ensemble_affine_cat_then};

/// `(observation, action)` widths of the six paper tasks (Gymnasium v5).
pub(crate) const TASKS: [(&str, usize, usize); 6] = [
    ("Hopper", 11, 3),
    ("Walker2d", 17, 6),
    ("HalfCheetah", 17, 6),
    ("Ant", 105, 8),
    ("Humanoid", 348, 17),
    ("HumanoidStandup", 348, 17),
];

/// `(name, K, shared batch)`: DDPG (1 critic), SAC/TD3 (2 on one batch), BC3 (5 on their own
/// batches); BC3's target pass evaluates all 5 critics on all 5 batches (`K * N` shared rows).
pub(crate) const PRESETS: [(&str, usize, bool, usize); 4] = [
    ("ddpg", 1, true, 1),
    ("sac", 2, true, 1),
    ("bc3", 5, false, 1),
    ("bc3-target", 5, true, 5),
];

const BATCH: usize = 256;
const HIDDEN: usize = 256;

fn bits3(t: Tensor<3>) -> Vec<u32> {
    t.into_data().iter::<f32>().map(f32::to_bits).collect()
}

/// Forward output and the three gradients of one layer, as bits.
fn layer(x: &Tensor<3>, w: &Tensor<3>, b: &Tensor<3>, coef: &Tensor<3>) -> [Vec<u32>; 4] {
    let (x, w, b) = (
        x.clone().require_grad(),
        w.clone().require_grad(),
        b.clone().require_grad(),
    );
    let y = ensemble_affine(x.clone(), w.clone(), b.clone());
    let grads = (y.clone() * coef.clone()).sum().backward();
    [
        bits3(y),
        bits3(x.grad(&grads).expect("dx")),
        bits3(w.grad(&grads).expect("dW")),
        bits3(b.grad(&grads).expect("db")),
    ]
}

/// The first layer as the actor step runs it, on `obs` (data) and `act` (tracked) as two blocks
/// with frozen weights: its output and the action's gradient, as bits.
fn actor_step_first_layer(
    obs: &Tensor<3>,
    act: &Tensor<3>,
    w: &Tensor<3>,
    b: &Tensor<3>,
    coef: &Tensor<3>,
) -> [Vec<u32>; 2] {
    let act = act.clone().require_grad();
    let y = ensemble_affine_cat_then(obs.clone(), act.clone(), w.clone(), b.clone(), Some(Activation::Relu));
    let grads = (y.clone() * coef.clone()).sum().backward();
    [bits3(y), bits3(act.grad(&grads).expect("d act"))]
}

/// Whether MKL loaded, so that its test runs; where it did not, the test skips with a note (and
/// fails under `BC3_REQUIRE_MKL`, which CI sets).
pub(crate) fn mkl_loaded_or_skip() -> bool {
    if bc3_core::kernels::blas::mkl().is_some() {
        return true;
    }
    assert!(
        std::env::var("BC3_REQUIRE_MKL").is_err(),
        "BC3_REQUIRE_MKL is set but MKL did not load"
    );
    eprintln!("MKL not present: skipped");
    false
}

/// `f` on a pool of `threads`, with the gemm crate where `gemm`, else MKL (the kernel
/// choice is per thread, so it is made inside the pool).
pub(crate) fn on_pool<T: Send>(threads: usize, gemm: bool, f: impl FnOnce() -> T + Send) -> T {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        if gemm {
            bc3_core::kernels::blas::without_mkl(f)
        } else {
            bc3_core::kernels::blas::with_mkl(f)
        }
    })
}

fn check(gemm: bool) {
    let kernel = if gemm { " (gemm crate)" } else { " (MKL)" };
    let device = bc3_core::device_by_name("flex").unwrap();
    let random = |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), &device);
    let mut failures = Vec::new();
    for (task, obs, act) in TASKS {
        for (preset, k, shared, rows_factor) in PRESETS {
            let n = BATCH * rows_factor;
            for (layer_no, (d_in, d_out)) in [(obs + act, HIDDEN), (HIDDEN, HIDDEN), (HIDDEN, 1)]
                .into_iter()
                .enumerate()
            {
                let x = random([if shared { 1 } else { k }, n, d_in]);
                let w = random([k, d_in, d_out]);
                let b = random([k, 1, d_out]);
                let coef = random([k, n, d_out]);
                if layer_no == 0 {
                    let xb = x.dims()[0];
                    let (obs_x, act_x) = (random([xb, n, obs]), random([xb, n, act]));
                    let reference = on_pool(1, gemm, || actor_step_first_layer(&obs_x, &act_x, &w, &b, &coef));
                    for threads in 2..=8 {
                        let got = on_pool(threads, gemm, || actor_step_first_layer(&obs_x, &act_x, &w, &b, &coef));
                        for (what, (g, r)) in ["forward", "d act"].iter().zip(got.iter().zip(&reference)) {
                            if g != r {
                                let differ = g.iter().zip(r).filter(|(a, b)| a != b).count();
                                failures.push(format!(
                                    "{task} {preset} first layer on (obs, act) {what} at {threads} threads{kernel}: {differ} of {} values differ from 1 thread",
                                    r.len()
                                ));
                            }
                        }
                    }
                }
                let reference = on_pool(1, gemm, || layer(&x, &w, &b, &coef));
                for threads in 2..=8 {
                    let got = on_pool(threads, gemm, || layer(&x, &w, &b, &coef));
                    for (what, (g, r)) in ["forward", "dx", "dW", "db"].iter().zip(got.iter().zip(&reference)) {
                        if g != r {
                            let differ = g.iter().zip(r).filter(|(a, b)| a != b).count();
                            failures.push(format!(
                                "{task} {preset} layer {layer_no} ({d_in}x{d_out}) {what} at {threads} threads{kernel}: {differ} of {} values differ from 1 thread",
                                r.len()
                            ));
                        }
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} cases:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_preset_layer_gives_the_same_bits_at_1_to_8_threads_with_mkl() {
    if mkl_loaded_or_skip() {
        check(false);
    }
}

#[test]
fn every_preset_layer_gives_the_same_bits_at_1_to_8_threads_with_the_gemm_crate() {
    check(true);
}
