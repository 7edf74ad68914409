//! `bench update`: one full gradient update (critic loss and step, actor loss and step,
//! temperature, soft target update) for SAC and BC3 at Hopper and Humanoid shapes, batch 256,
//! 2 x 256, with 1 and 2 threads: median updates/s, peak RSS, and (on Flex) the update's counted
//! GFLOP and its rate as a fraction of the kernel's ceiling, timed between the repeats. Each
//! thread count runs in a child process, because the thread pool is sized once per process.

use bc3_core::stats::median;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use bc3_agents::{AgentBuilder, AgentConfig};
use bc3_core::kernels::product_flops;
use bc3_core::{BoxSpace, ReplayBuffer, Transition, device_by_name};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bench::ensemble::CeilingProduct;

/// Arguments of `bench update`.
#[derive(Debug, Args)]
pub struct BenchUpdateArgs {
    /// Backends to measure.
    #[arg(long, value_delimiter = ',', default_value = bc3_core::device::CPU_DEVICES)]
    devices: Vec<String>,
    /// Thread counts (each in its own process, `RAYON_NUM_THREADS`).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Timed updates per repeat.
    #[arg(long, default_value_t = 30)]
    iters: usize,
    /// Repeats; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Untimed updates first (a GPU compiles and autotunes its kernels during these).
    #[arg(long, default_value_t = 5)]
    warmup: usize,
    /// Variants to measure (`sac_k2_min`, `bc3_k5_mean`).
    #[arg(long, value_delimiter = ',', default_value = "sac_k2_min,bc3_k5_mean")]
    variants: Vec<String>,
    /// Shapes to measure (`Hopper`: obs 11, act 3; `Humanoid`: obs 348, act 17).
    #[arg(long, value_delimiter = ',', default_value = "Hopper,Humanoid")]
    shapes: Vec<String>,
    /// Internal: measure in this process and print one line per case.
    #[arg(long, hide = true)]
    child: bool,
}

/// Ceiling products timed after each repeat of updates.
const CEILING_ITERS: usize = 10;

/// (variant, shape name, obs_dim, act_dim).
const CASES: [(&str, &str, usize, usize); 4] = [
    ("sac_k2_min", "Hopper", 11, 3),
    ("bc3_k5_mean", "Hopper", 11, 3),
    ("sac_k2_min", "Humanoid", 348, 17),
    ("bc3_k5_mean", "Humanoid", 348, 17),
];

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).map(|l| l.to_owned()))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|kb| kb.parse::<f64>().ok()))
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A buffer of 100k random transitions (the PyTorch anchor's setup).
fn filled_buffer(obs_dim: usize, act_dim: usize) -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let n = 100_000;
    let mut buf = ReplayBuffer::new(n, obs_dim, act_dim, false);
    for _ in 0..n {
        let obs: Vec<f64> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next: Vec<f64> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let act: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        buf.push(Transition {
            obs: &obs,
            action: &act,
            reward: rng.random_range(-1.0..1.0),
            next_obs: &next,
            terminated: rng.random_bool(0.01),
            state: None,
        });
    }
    buf
}

/// Refuses variant or shape names that no case has, naming the valid ones.
fn check_names(args: &BenchUpdateArgs) -> Result<()> {
    if args.iters == 0 || args.repeats == 0 {
        bail!("--iters and --repeats must be at least 1");
    }
    for d in &args.devices {
        device_by_name(d)?;
    }
    for v in &args.variants {
        if !CASES.iter().any(|c| c.0 == v) {
            bail!("unknown variant '{v}'; valid: sac_k2_min, bc3_k5_mean");
        }
    }
    for s in &args.shapes {
        if !CASES.iter().any(|c| c.1 == s) {
            bail!("unknown shape '{s}'; valid: Hopper, Humanoid");
        }
    }
    Ok(())
}

fn child(args: &BenchUpdateArgs) -> Result<()> {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    let selected = CASES
        .into_iter()
        .filter(|c| args.variants.iter().any(|v| v == c.0) && args.shapes.iter().any(|s| s == c.1));
    for name in &args.devices {
        let device = device_by_name(name)?;
        for (variant, shape, obs_dim, act_dim) in selected.clone() {
            let config = match variant {
                "sac_k2_min" => AgentConfig {
                    actor_lr: 3e-4,
                    ..AgentConfig::sac()
                },
                _ => AgentConfig::bc3(),
            };
            // K x N: the rows of a hidden layer of the K critics, the ceiling product's rows.
            let critic_rows = config.members * config.batch_size;
            let space = BoxSpace::new(vec![-1.0; act_dim], vec![1.0; act_dim]);
            let mut agent = AgentBuilder::new(config).build(obs_dim, &space, 0, &device)?;
            let buf = filled_buffer(obs_dim, act_dim);
            // Warm-up (and, on a GPU, kernel compilation and autotuning), then wait for it.
            for _ in 0..args.warmup {
                agent.update(&buf);
            }
            agent.update(&buf).resolve();
            // One update's products, as the fused kernel counts them (none off the Flex backend).
            let _ = product_flops::take();
            agent.update(&buf).resolve();
            let gflop = product_flops::take() as f64 / 1e9;
            // The kernel's ceiling at this variant's K x N hidden-layer product, timed between
            // the repeats so that the machine's drift hits both alike.
            let ceiling = (gflop > 0.0).then(|| CeilingProduct::new(&device, critic_rows));
            let mut rates = Vec::with_capacity(args.repeats);
            let mut fractions = Vec::with_capacity(args.repeats);
            let mut ceilings = Vec::with_capacity(args.repeats);
            for _ in 0..args.repeats {
                let t0 = Instant::now();
                for _ in 1..args.iters {
                    agent.update(&buf);
                }
                // Reading the last update's scalars waits until the device has done them all.
                agent.update(&buf).resolve();
                let rate = args.iters as f64 / t0.elapsed().as_secs_f64();
                rates.push(rate);
                if let Some(product) = &ceiling {
                    product.run();
                    let t0 = Instant::now();
                    for _ in 0..CEILING_ITERS {
                        product.run();
                    }
                    let ceil = product.mflop() * CEILING_ITERS as f64 / 1e3 / t0.elapsed().as_secs_f64();
                    ceilings.push(ceil);
                    fractions.push(gflop * rate / ceil);
                }
            }
            let median_rate = median(rates);
            // Off the Flex backend nothing is counted: dashes, not zeros.
            let flop_columns = if ceiling.is_some() {
                format!(
                    "{gflop:>7.3} {:>8.1} {:>10.1} {:>7.1}",
                    gflop * median_rate,
                    median(ceilings),
                    100.0 * median(fractions)
                )
            } else {
                format!("{:>7} {:>8} {:>10} {:>7}", "-", "-", "-", "-")
            };
            println!(
                "{name:<8} {threads:>7} {variant:<12} {shape:<9} {median_rate:>10.1} {:>10.2} {:>10.0} {flop_columns}",
                1e3 / median_rate,
                peak_rss_mib(),
            );
        }
    }
    Ok(())
}

/// Runs the benchmark and prints its table.
pub fn run(args: &BenchUpdateArgs) -> Result<()> {
    check_names(args)?;
    if args.child {
        // Measure ON a worker of a pool of that size, as `train` runs: a product split from
        // outside the pool would pay a cross-thread hand-off per call.
        let threads = std::env::var("RAYON_NUM_THREADS")
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(0);
        return crate::session::with_threads(threads, || child(args));
    }
    println!(
        "bench update: one full SAC/BC3 update, batch 256, 2 x 256, {} updates x {} repeats (median)",
        args.iters, args.repeats
    );
    println!("matrix products: {}", bc3_core::kernels::blas::describe());
    println!(
        "{:<8} {:>7} {:<12} {:<9} {:>10} {:>10} {:>10} {:>7} {:>8} {:>10} {:>7}",
        "device",
        "threads",
        "variant",
        "shape",
        "updates/s",
        "ms/update",
        "peak MiB",
        "GFLOP",
        "GF/s",
        "ceil GF/s",
        "% ceil"
    );
    println!(
        "GFLOP: one update's products as the fused kernel counts them; ceil: the kernel on [K*N, 256] x [256, 256] \
         (bench ensemble's `fused ceil`), timed after each repeat; % ceil: the median of the repeats' GF/s over it"
    );
    let exe = std::env::current_exe().context("locating the bc3-bench binary")?;
    for t in &args.threads {
        let status = Command::new(&exe)
            .args([
                "bench",
                "update",
                "--child",
                "--iters",
                &args.iters.to_string(),
                "--repeats",
                &args.repeats.to_string(),
                "--warmup",
                &args.warmup.to_string(),
            ])
            .arg("--devices")
            .arg(args.devices.join(","))
            .arg("--variants")
            .arg(args.variants.join(","))
            .arg("--shapes")
            .arg(args.shapes.join(","))
            .env("RAYON_NUM_THREADS", t.to_string())
            .env("MATMUL_NUM_THREADS", t.to_string())
            .status()
            .context("running the measuring child process")?;
        if !status.success() {
            bail!("the measuring process for {t} thread(s) failed");
        }
    }
    Ok(())
}
