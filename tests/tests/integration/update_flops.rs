//! One update's matrix-product FLOPs, as the fused kernel counts them ([`product_flops`]),
//! equal the closed-form cost of the update's algorithm, for every preset at Hopper and
//! Humanoid shapes, on both CPU kernels. A product computed twice, a gradient computed that no
//! parameter needs (the critics' weights in the actor step, the observations' columns of the
//! first layer), a wider target evaluation than the bagging mode asks for, or a product that
//! silently leaves the fused kernel for burn's own matmul: each changes the count and fails
//! this. It is also what `bench update` divides by its time to compare with the kernel ceiling.

use bc3_agents::{ActorKind, AgentBuilder, AgentConfig};
use bc3_core::burn::tensor::Device;
use bc3_core::kernels::blas::{self, Kernel};
use bc3_core::kernels::product_flops;
use bc3_core::{AggregateRule, BaggingMode, BoxSpace, ReplayBuffer, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Multiply-adds of one row through a stack of dense layers of these widths.
fn macs(widths: &[usize]) -> usize {
    widths.windows(2).map(|w| w[0] * w[1]).sum()
}

/// The FLOPs (2 x multiply-adds) that `updates` updates of `config` must take:
/// - the Bellman target: the target actor on the R distinct next observations (K x N with
///   independent batches, N with a shared one), then every target critic on all R rows;
/// - the critic regression: K x N rows forward, every weight's gradient, and the input gradient
///   of every layer but the first (the inputs are data);
/// - every `policy_delay`-th update, the actor step: the actor on N rows, the critics its rule
///   reads on them (all K; TD3's Q_1 alone), those critics' input gradients (the first layer's
///   only for the action's columns where the kernel computes them alone, `narrow_first_layer`,
///   else for all its columns), and the actor's weight gradients and input gradients but the
///   first layer's.
fn expected_flops(config: &AgentConfig, obs: usize, act: usize, updates: usize, narrow_first_layer: bool) -> u64 {
    let (k, n, h) = (config.members, config.batch_size, &config.hidden);
    let heads = match config.actor {
        ActorKind::Stochastic => 2 * act, // mean and log-std
        ActorKind::Deterministic => act,
    };
    let critic: Vec<usize> = [obs + act].iter().chain(h).chain(&[1]).copied().collect();
    let actor: Vec<usize> = [obs].iter().chain(h).chain(&[heads]).copied().collect();
    let (c, a) = (macs(&critic), macs(&actor));
    let (c_first, a_first) = (critic[0] * critic[1], actor[0] * actor[1]);
    let next_rows = match config.bagging {
        BaggingMode::Independent => k * n,
        _ => n,
    };
    let target = next_rows * a + k * next_rows * c;
    let regression = k * n * (c + c + (c - c_first));
    let first_layer_dx = if narrow_first_layer { act * critic[1] } else { c_first };
    // TD3's actor objective is Q_1 alone: one member, not K.
    let ka = if config.actor_rule == AggregateRule::First {
        1
    } else {
        k
    };
    let actor_step = n * a + ka * n * c + ka * n * (c - c_first + first_layer_dx) + n * (a + (a - a_first));
    // The update count is advanced before the check, as in the TD3 authors' code: the actor
    // steps on the `policy_delay`-th update, the `2 policy_delay`-th, ...
    let actor_steps = updates / config.policy_delay;
    2 * (updates * (target + regression) + actor_steps * actor_step) as u64
}

fn buffer(obs: usize, act: usize) -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut buf = ReplayBuffer::new(2000, obs, act, false);
    for t in 0..2000 {
        let o: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next: Vec<f64> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..act).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        buf.push(Transition {
            obs: &o,
            action: &a,
            reward: rng.random_range(-1.0..1.0),
            next_obs: &next,
            terminated: t % 50 == 0,
            state: None,
        });
    }
    buf
}

/// The counted FLOPs of a new agent's first `updates` updates, on one thread of `kernel`.
fn counted_flops(config: &AgentConfig, obs: usize, act: usize, updates: usize, kernel: Kernel) -> u64 {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    pool.install(|| {
        blas::with_kernel(kernel, || {
            let device = Device::flex().autodiff();
            let space = BoxSpace::new(vec![-1.0; act], vec![1.0; act]);
            let mut agent = AgentBuilder::new(config.clone())
                .build(obs, &space, 0, &device)
                .expect("a preset builds");
            let buf = buffer(obs, act);
            let _ = product_flops::take();
            for _ in 0..updates {
                agent.update(&buf).resolve();
            }
            product_flops::take()
        })
    })
}

#[test]
fn an_updates_products_are_exactly_its_algorithms() {
    let mkl = blas::mkl().is_some();
    if !mkl && std::env::var_os("BC3_REQUIRE_MKL").is_some() {
        panic!(
            "BC3_REQUIRE_MKL is set but MKL did not load: {:?}",
            blas::missing_mkl_warning()
        );
    }
    for preset in ["sac", "bc3", "td3", "ddpg"] {
        let config = AgentConfig::preset(preset).expect("a preset");
        for (shape, obs, act) in [("Hopper", 11, 3), ("Humanoid", 348, 17)] {
            // Three updates: TD3's policy delay of 2 gives one actor step (on the second).
            let updates = 3;
            // The gemm crate computes the action's columns of the first layer's input gradient
            // alone at these shapes on one thread; MKL computes them from the full product.
            let mut kernels = vec![(Kernel::Gemm, true)];
            if mkl {
                kernels.push((Kernel::Mkl, false));
            }
            for (kernel, narrow) in kernels {
                let got = counted_flops(&config, obs, act, updates, kernel);
                let want = expected_flops(&config, obs, act, updates, narrow);
                assert_eq!(
                    got,
                    want,
                    "{preset} {shape} on {}: {got} FLOPs counted in {updates} updates, the algorithm takes {want} \
                     ({:+.2}%)",
                    kernel.name(),
                    100.0 * (got as f64 / want as f64 - 1.0)
                );
            }
        }
    }
}

#[test]
fn bc3_at_hopper_shapes_is_two_gflop_per_update() {
    // The figure issue 22 derives by hand (2.06 GFLOP before the first layer's action-only
    // input gradient), here from the closed form: a cross-check of `expected_flops` itself.
    let gflop = expected_flops(&AgentConfig::bc3(), 11, 3, 1, true) as f64 / 1e9;
    assert!((2.03..2.06).contains(&gflop), "{gflop} GFLOP");
    let full = expected_flops(&AgentConfig::bc3(), 11, 3, 1, false) as f64 / 1e9;
    assert!((full - gflop - 2.0 * 1280.0 * 11.0 * 256.0 / 1e9).abs() < 1e-9);
}
