//! The GPU path computes what the CPU computes. Built with `--features bc3-core/wgpu` (the
//! README's test command does), these tests run on whatever Vulkan adapter the machine has —
//! Mesa's software driver (lavapipe) in CI — and compare against Flex:
//! - the stacked ensemble's forward pass (per-member, shared and all-pairs) and its gradients:
//!   within 1e-5 relative (f32 sums in another order);
//! - three full SAC and BC3 updates (the presets at 2 x 64, batch 64) from the same seed: every parameter within 1e-4 absolute
//!   and every logged scalar within 1e-3 relative (Adam's first steps move each weight by about
//!   the learning rate whatever the gradient's size, so rounding differences in a near-zero
//!   gradient can show up at that scale).
//!
//! Without the feature they skip (and fail when `BC3_REQUIRE_WGPU=1` says they must run).

use bc3_agents::{AgentBuilder, AgentConfig, UpdateMetrics};
use bc3_core::burn::tensor::{Device, Tensor, TensorData};
use bc3_core::{BoxSpace, CriticEnsembleConfig, ReplayBuffer, Transition, device_by_name};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The GPU device to compare, or `None` (with a note) when this build has none.
fn gpu() -> Option<Device> {
    let found = bc3_core::device::gpu_test_devices().into_iter().next();
    match found {
        Some((name, device)) => {
            eprintln!("comparing {name} with flex");
            Some(device)
        }
        None => {
            assert!(
                std::env::var("BC3_REQUIRE_WGPU").as_deref() != Ok("1"),
                "BC3_REQUIRE_WGPU=1 but this build has no GPU backend: build with `--features bc3-core/wgpu`"
            );
            eprintln!("skipping: this build has no GPU backend (`--features bc3-core/wgpu`)");
            None
        }
    }
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Largest `|a - b| / max(1, |a|)` (relative for large values, absolute for small ones).
fn max_rel(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(1.0))
        .fold(0.0, f32::max)
}

fn random(shape: [usize; 3], seed: u64) -> TensorData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = shape.iter().product();
    TensorData::new(
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>(),
        shape,
    )
}

/// Forward outputs and gradients (inputs and first-layer weights) of one ensemble on `device`.
fn ensemble_pass(device: &Device) -> Vec<(&'static str, Vec<f32>)> {
    let critics = CriticEnsembleConfig::new(5, 11, 3)
        .with_hidden(vec![64, 64])
        .init(&mut ChaCha8Rng::seed_from_u64(7), device);
    let obs = Tensor::<3>::from_data(random([5, 32, 11], 1), device).require_grad();
    let act = Tensor::<3>::from_data(random([5, 32, 3], 2), device).require_grad();
    let q = critics.forward(obs.clone(), act.clone()); // [5, 32]
    let shared = critics.forward_shared(
        obs.clone().narrow(0, 0, 1).squeeze_dim::<2>(0),
        act.clone().narrow(0, 0, 1).squeeze_dim::<2>(0),
    );
    let all = critics.forward_all(obs.clone(), act.clone()); // [5, 5, 32]
    let loss = q.clone().powi_scalar(2).mean() + all.clone().mean() * 0.5 + shared.clone().sum() * 1e-3;
    let grads = loss.backward();
    let grad = |t: &Tensor<3>| values(t.grad(&grads).expect("tracked input"));
    vec![
        ("q", values(q.without_autodiff())),
        ("shared", values(shared.without_autodiff())),
        ("all", values(all.without_autodiff())),
        ("d obs", grad(&obs)),
        ("d act", grad(&act)),
        (
            "d w0",
            values(critics.layers[0].weight.grad(&grads).expect("weight gradient")),
        ),
        (
            "d b2",
            values(critics.layers[2].bias.grad(&grads).expect("bias gradient")),
        ),
    ]
}

#[test]
fn ensemble_forward_and_backward_match_flex() {
    let Some(gpu) = gpu() else { return };
    let cpu = ensemble_pass(&device_by_name("flex").unwrap());
    let dev = ensemble_pass(&gpu);
    for ((name, a), (_, b)) in cpu.iter().zip(&dev) {
        let err = max_rel(a, b);
        assert!(err <= 1e-5, "{name}: GPU differs from flex by {err:e} (relative)");
    }
}

/// A replay buffer of smooth fake transitions for `obs_dim` / `act_dim`.
fn buffer(obs_dim: usize, act_dim: usize) -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut buf = ReplayBuffer::new(2000, obs_dim, act_dim, false);
    for i in 0..2000 {
        let obs: Vec<f64> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next: Vec<f64> = obs.iter().map(|o| o * 0.9).collect();
        let action: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        buf.push(Transition {
            obs: &obs,
            action: &action,
            reward: obs[0] - f64::from(action[0]).powi(2),
            next_obs: &next,
            terminated: i % 97 == 0,
            state: None,
        });
    }
    buf
}

/// Three updates of `config` on `device`: every parameter and the last update's scalars.
fn three_updates(config: &AgentConfig, device: &Device) -> (Vec<bc3_core::NamedTensor>, UpdateMetrics) {
    let space = BoxSpace::new(vec![-1.0; 3], vec![1.0; 3]);
    let mut agent = AgentBuilder::new(config.clone()).build(11, &space, 5, device).unwrap();
    let buf = buffer(11, 3);
    let mut last = None;
    for _ in 0..3 {
        last = Some(agent.update(&buf).resolve());
    }
    (agent.named_tensors(), last.expect("three updates"))
}

fn same_updates(config: AgentConfig) {
    let Some(gpu) = gpu() else { return };
    let (cpu_params, cpu_metrics) = three_updates(&config, &device_by_name("flex").unwrap());
    let (gpu_params, gpu_metrics) = three_updates(&config, &gpu);
    assert_eq!(cpu_params.len(), gpu_params.len());
    for (a, b) in cpu_params.iter().zip(&gpu_params) {
        assert_eq!((&a.name, &a.shape), (&b.name, &b.shape));
        let err = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(
            err <= 1e-4,
            "{}: {} differs by {err:e} after 3 updates",
            config.name,
            a.name
        );
    }
    for ((name, a), (_, b)) in cpu_metrics.scalars().into_iter().zip(gpu_metrics.scalars()) {
        let err = (a - b).abs() / a.abs().max(1e-3);
        assert!(err <= 1e-3, "{}: {name} is {a} on flex, {b} on the GPU", config.name);
    }
    eprintln!("{}: flex {cpu_metrics:?}\n     gpu {gpu_metrics:?}", config.name);
}

/// A preset at test size (2 x 64 networks, batch 64): every part of its update runs, in
/// seconds on a software Vulkan driver.
fn small(preset: AgentConfig) -> AgentConfig {
    AgentConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        ..preset
    }
}

#[test]
fn a_full_sac_update_matches_flex() {
    same_updates(small(AgentConfig::sac()));
}

#[test]
fn a_full_bc3_update_matches_flex() {
    same_updates(small(AgentConfig::bc3()));
}
