//! `bench ensemble`: forward + backward of the critic ensemble, stacked (one batched matmul per
//! layer) against K separate MLPs, at K = 2, 5, 7 with Hopper and Humanoid input widths.

use bc3_core::stats::median;
use std::time::Instant;

use anyhow::Result;
use bc3_core::burn::tensor::{Device, Distribution, Tensor};
use bc3_core::kernels::ensemble_op::ensemble_affine;
use bc3_core::mlp::Mlp;
use bc3_core::{Activation, CriticEnsembleConfig, device_by_name};
use clap::Args;

/// A seeded generator for network initialisation.
fn rng() -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(0)
}

/// Arguments of `bench ensemble`.
#[derive(Debug, Args)]
pub struct BenchEnsembleArgs {
    /// Backends to measure.
    #[arg(long, value_delimiter = ',', default_value = bc3_core::device::CPU_DEVICES)]
    devices: Vec<String>,
    /// Ensemble sizes.
    #[arg(long, value_delimiter = ',', default_value = "2,5,7")]
    members: Vec<usize>,
    /// Mini-batch size per member.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Timed iterations per repeat.
    #[arg(long, default_value_t = 20)]
    iters: usize,
    /// Repeats; the median is reported.
    #[arg(long, default_value_t = 7)]
    repeats: usize,
}

/// (name, obs_dim, act_dim) of the measured shapes.
const SHAPES: [(&str, usize, usize); 2] = [("Hopper", 11, 3), ("Humanoid", 348, 17)];
const HIDDEN: usize = 256;

/// Milliseconds per call of `f`, over `iters` calls.
fn once_ms(iters: usize, f: &mut impl FnMut()) -> f64 {
    let t0 = Instant::now();
    for _ in 0..iters {
        f();
    }
    t0.elapsed().as_secs_f64() * 1e3 / iters as f64
}

/// Median milliseconds of one call of `f`.
fn time_ms(iters: usize, repeats: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    median((0..repeats).map(|_| once_ms(iters, &mut f)).collect())
}

/// Times `a`, `b` and `c` interleaved (a, b, c, a, b, c, ...) so that machine noise hits all
/// alike: median ms of each and the medians of the per-repeat ratios `b / a` and `c / a`.
fn time_three(iters: usize, repeats: usize, mut a: impl FnMut(), mut b: impl FnMut(), mut c: impl FnMut()) -> [f64; 5] {
    for _ in 0..3 {
        a();
        b();
        c();
    }
    let mut t: [Vec<f64>; 5] = Default::default();
    for _ in 0..repeats {
        let x = once_ms(iters, &mut a);
        let y = once_ms(iters, &mut b);
        let z = once_ms(iters, &mut c);
        for (v, s) in t.iter_mut().zip([x, y, z, y / x, z / x]) {
            v.push(s);
        }
    }
    t.map(median)
}

/// Multiply-adds x 2 of one forward pass of K critics on N samples each.
fn forward_flops(k: usize, n: usize, d_in: usize) -> f64 {
    2.0 * (k * n) as f64 * (d_in * HIDDEN + HIDDEN * HIDDEN + HIDDEN) as f64
}

fn random<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

/// The product that sets the kernel's ceiling: `[rows, 256] x [256, 256]` through the fused
/// layer without autodiff (a zero bias, no activation), the shape of a hidden layer of K
/// critics on `rows = K x N` rows. `bench update` times it between its updates.
pub(crate) struct CeilingProduct {
    /// `[1, rows, 256]`.
    x: Tensor<3>,
    /// `[1, 256, 256]`.
    w: Tensor<3>,
    /// `[1, 1, 256]`.
    b: Tensor<3>,
}

impl CeilingProduct {
    /// Random operands on `device`'s inner (non-autodiff) backend.
    pub(crate) fn new(device: &Device, rows: usize) -> Self {
        let device = device.clone().inner();
        Self {
            x: random([1, rows, HIDDEN], &device),
            w: random([1, HIDDEN, HIDDEN], &device),
            b: Tensor::zeros([1, 1, HIDDEN], &device),
        }
    }

    /// One product, waited for.
    pub(crate) fn run(&self) {
        let _ = ensemble_affine(self.x.clone(), self.w.clone(), self.b.clone()).into_data();
    }

    /// Its MFLOP (2 x multiply-adds).
    pub(crate) fn mflop(&self) -> f64 {
        2.0 * (self.x.dims()[1] * HIDDEN * HIDDEN) as f64 / 1e6
    }
}

/// `[K*N, 256] x [256, 256]` GFLOP/s without autodiff, through burn's own matmul and through
/// the fused layer's kernel: the ceilings of this size on this machine.
fn matmul_ceilings(device: &Device, rows: usize, iters: usize, repeats: usize) -> (f64, f64) {
    let fused = CeilingProduct::new(device, rows);
    let (a, b) = (fused.x.clone().squeeze_dim::<2>(0), fused.w.clone().squeeze_dim::<2>(0));
    let burn_ms = time_ms(iters, repeats, || {
        let c = a.clone().matmul(b.clone());
        let _ = c.into_data();
    });
    let fused_ms = time_ms(iters, repeats, || fused.run());
    (fused.mflop() / burn_ms, fused.mflop() / fused_ms)
}

/// Runs the benchmark and prints its table.
pub fn run(args: &BenchEnsembleArgs) -> Result<()> {
    // On a worker of a pool sized by RAYON_NUM_THREADS (default: all cores), as `train` runs.
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(0);
    crate::session::with_threads(threads, || measure(args))
}

fn measure(args: &BenchEnsembleArgs) -> Result<()> {
    println!(
        "bench ensemble: forward + backward, batch {} per member, hidden 2 x {HIDDEN}, {} iters x {} repeats (median)",
        args.batch, args.iters, args.repeats
    );
    println!("matrix products: {}", bc3_core::kernels::blas::describe());
    println!("separate = K MLPs through the same fused kernel; burn Linear = K MLPs of plain burn `Linear`s");
    println!(
        "{:<8} {:<9} {:>2} {:>11} {:>12} {:>8} {:>10} {:>8} {:>13} {:>11} {:>11}",
        "device",
        "shape",
        "K",
        "stacked ms",
        "separate ms",
        "speedup",
        "Linear ms",
        "speedup",
        "stacked GF/s",
        "fused ceil",
        "burn ceil"
    );
    for name in &args.devices {
        let device = device_by_name(name)?;
        for (shape, obs_dim, act_dim) in SHAPES {
            for &k in &args.members {
                let n = args.batch;
                let obs = random([k, n, obs_dim], &device);
                let act = random([k, n, act_dim], &device);
                let stacked = CriticEnsembleConfig::new(k, obs_dim, act_dim).init(&mut rng(), &device);
                let separate: Vec<Mlp> = (0..k)
                    .map(|_| {
                        Mlp::new(
                            &[obs_dim + act_dim, HIDDEN, HIDDEN, 1],
                            Activation::Relu,
                            &mut rng(),
                            &device,
                        )
                    })
                    .collect();
                let obs_k: Vec<Tensor<2>> = (0..k)
                    .map(|i| obs.clone().narrow(0, i, 1).reshape([n, obs_dim]))
                    .collect();
                let act_k: Vec<Tensor<2>> = (0..k)
                    .map(|i| act.clone().narrow(0, i, 1).reshape([n, act_dim]))
                    .collect();
                let separate_pass = |linear: bool| {
                    let qs: Vec<Tensor<2>> = separate
                        .iter()
                        .zip(obs_k.iter().zip(&act_k))
                        .map(|(m, (o, a))| {
                            let x = Tensor::cat(vec![o.clone(), a.clone()], 1);
                            if linear { m.forward_linear(x) } else { m.forward(x) }
                        })
                        .collect();
                    let _grads = Tensor::cat(qs, 0).mean().backward();
                };
                let [stacked_ms, separate_ms, linear_ms, sep_ratio, lin_ratio] = time_three(
                    args.iters,
                    args.repeats,
                    || {
                        let q = stacked.forward(obs.clone(), act.clone());
                        let _grads = q.mean().backward();
                    },
                    || separate_pass(false),
                    || separate_pass(true),
                );
                // Backward is about twice the forward's work (weight and input gradients).
                let gflops = 3.0 * forward_flops(k, n, obs_dim + act_dim) / stacked_ms / 1e6;
                let (burn_ceil, fused_ceil) = matmul_ceilings(&device, k * n, args.iters, args.repeats);
                println!(
                    "{name:<8} {shape:<9} {k:>2} {stacked_ms:>11.3} {separate_ms:>12.3} {sep_ratio:>7.2}x {linear_ms:>10.3} {lin_ratio:>7.2}x {gflops:>13.1} {fused_ceil:>6.1} GF/s {burn_ceil:>6.1} GF/s"
                );
            }
        }
    }
    Ok(())
}
