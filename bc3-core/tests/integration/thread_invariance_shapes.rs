//! The fused ensemble layer gives the same bits at every thread count at every shape, not only
//! at the presets' (see `thread_invariance`): a property test over member counts 1-8, batch
//! sizes 1-1024, layer widths 1-1024 and 2-64 threads against 1 thread, forward and the three
//! gradients, for the gemm crate and MKL. Every batch of 64q + 1 rows up to 1024 is checked
//! too: a thread cut at a multiple of 64 rows into such a member left a 1-row piece, which the
//! gemm crate computes with its matrix-vector kernel, in another order than the blocked one the
//! whole member takes on one thread.

use bc3_core::burn::tensor::{Distribution, Tensor};
use bc3_core::kernels::ensemble_op::ensemble_affine;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

use crate::thread_invariance::{mkl_loaded_or_skip, on_pool};

/// One layer's shape and the thread count it is checked at.
#[derive(Clone, Copy, Debug)]
struct Case {
    members: usize,
    /// Whether the members share one input batch (`[1, N, in]`) or each has its own.
    shared: bool,
    batch: usize,
    d_in: usize,
    d_out: usize,
    threads: usize,
}

fn bits(t: Tensor<3>) -> Vec<u32> {
    t.into_data().iter::<f32>().map(f32::to_bits).collect()
}

/// A layer's operands: input, weights, bias and the output's gradient coefficients.
type Operands = [Tensor<3>; 4];

/// Normal operands of `case`'s shapes.
fn operands(case: Case) -> Operands {
    let device = bc3_core::device_by_name("flex").expect("flex");
    let random = |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), &device);
    let Case {
        members,
        shared,
        batch,
        d_in,
        d_out,
        ..
    } = case;
    [
        random([if shared { 1 } else { members }, batch, d_in]),
        random([members, d_in, d_out]),
        random([members, 1, d_out]),
        random([members, batch, d_out]),
    ]
}

/// The layer's output and its input, weight and bias gradients, as bits, on a pool of
/// `threads`.
fn run(operands: &Operands, threads: usize, gemm: bool) -> [Vec<u32>; 4] {
    on_pool(threads, gemm, || {
        let [x, w, b, coef] = operands.clone();
        let (x, w, b) = (x.require_grad(), w.require_grad(), b.require_grad());
        let y = ensemble_affine(x.clone(), w.clone(), b.clone());
        let grads = (y.clone() * coef).sum().backward();
        [
            bits(y),
            bits(x.grad(&grads).expect("dx")),
            bits(w.grad(&grads).expect("dW")),
            bits(b.grad(&grads).expect("db")),
        ]
    })
}

/// `Err` naming what differs where `case` at its thread count differs from 1 thread.
fn compare(case: Case, gemm: bool) -> Result<(), String> {
    let operands = operands(case);
    let reference = run(&operands, 1, gemm);
    let got = run(&operands, case.threads, gemm);
    let differ: Vec<String> = ["forward", "dx", "dW", "db"]
        .iter()
        .zip(got.iter().zip(&reference))
        .filter(|(_, (g, r))| g != r)
        .map(|(what, (g, r))| {
            let n = g.iter().zip(r.iter()).filter(|(a, b)| a != b).count();
            format!("{what}: {n} of {} values", r.len())
        })
        .collect();
    if differ.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{case:?} ({}) differs from 1 thread: {}",
            if gemm { "gemm crate" } else { "MKL" },
            differ.join(", ")
        ))
    }
}

/// Widths of a layer: narrow ones (a critic's output, an action), up to a Humanoid input, and
/// hidden layers up to 1024 units.
fn width() -> impl Strategy<Value = usize> {
    prop_oneof![1..=20usize, 21..=400usize, 401..=1024usize]
}

fn cases() -> impl Strategy<Value = Case> {
    // Up to 64 threads (`--threads 0` on a cluster node; oversubscribed here, which changes
    // only the timing: the split is by the pool's size, not by the cores).
    (1..=8usize, any::<bool>(), 1..=1024usize, width(), width(), 2..=64usize).prop_map(
        |(members, shared, batch, d_in, d_out, threads)| Case {
            members,
            shared,
            batch,
            d_in,
            d_out,
            threads,
        },
    )
}

fn check(gemm: bool) {
    // 200 random shapes from a fixed seed (the same shapes on every run), shrunk to a smallest
    // failing one if any fails.
    let config = Config {
        cases: 200,
        failure_persistence: None,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let result = runner.run(&cases(), |case| compare(case, gemm).map_err(TestCaseError::fail));
    if let Err(e) = result {
        panic!("{e}");
    }
    // Every member of 64q + 1 rows, with widths where the rows are cut across threads.
    let mut failures = Vec::new();
    for q in 0..16 {
        for (members, shared, d_in, d_out) in [(1, true, 256, 256), (2, true, 365, 256), (5, false, 256, 64)] {
            let case = Case {
                members,
                shared,
                batch: 64 * q + 1,
                d_in,
                d_out,
                threads: [2, 3, 5, 8, 16, 32, 48, 64][q % 8],
            };
            if let Err(e) = compare(case, gemm) {
                failures.push(e);
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} shapes:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_shape_gives_the_same_bits_at_1_to_64_threads_with_the_gemm_crate() {
    check(true);
}

#[test]
fn every_shape_gives_the_same_bits_at_1_to_64_threads_with_mkl() {
    if mkl_loaded_or_skip() {
        check(false);
    }
}
