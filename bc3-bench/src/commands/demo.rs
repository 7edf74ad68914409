//! `demo`: random-action episodes of one env, so a fresh checkout can see an env run.

use anyhow::{Context, Result};
use bc3_core::Env;
use bc3_envs::{EnvOptions, make};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Arguments of `demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Environment id.
    #[arg(long, default_value = "Hopper-v5")]
    env: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 5)]
    episodes: u32,
    /// Seed of resets and actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Runs the episodes and prints one line each.
pub fn run(args: &DemoArgs) -> Result<()> {
    let mut env = make(&args.env, &EnvOptions::default()).context("creating the environment")?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let space = env.action_space().clone();
    println!(
        "{}: obs {} dims, action {} dims in [{:?}, {:?}], dt {} s, time limit {:?}",
        env.id(),
        env.observation_space().dim(),
        space.dim(),
        space.low,
        space.high,
        env.dt(),
        env.max_episode_steps()
    );
    for ep in 0..args.episodes {
        env.reset(Some(args.seed + u64::from(ep)));
        let (mut ret, mut len) = (0.0, 0u32);
        let end = loop {
            let a: Vec<f32> = space
                .low
                .iter()
                .zip(&space.high)
                .map(|(l, h)| rng.random_range(*l..=*h) as f32)
                .collect();
            let s = env.step(&a)?;
            ret += s.reward;
            len += 1;
            if s.terminated {
                break "terminated";
            }
            if s.truncated {
                break "truncated";
            }
        };
        println!("episode {ep}: return {ret:.2} over {len} steps ({end})");
    }
    Ok(())
}
