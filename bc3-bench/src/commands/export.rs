//! `export RUN_DIR --out policy.safetensors`: a run's last checkpoint as a safetensors file
//! that any framework reads (numpy, PyTorch, JAX): the actor and the online critics, f32, with
//! a metadata header that says how to run them. `scripts/exported_policy.py` is a 20-line numpy
//! reader; the tests check it reproduces bc3's deterministic actions.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use bc3_agents::{ActorKind, AgentBuilder, Checkpoint};
use bc3_core::device_by_name;
use bc3_envs::{EnvOptions, make};
use clap::Args;
use safetensors::tensor::{Dtype, TensorView};

use crate::run_config::load_config;
use crate::run_dir::RunDir;
use bc3_core::write_atomic;

/// The metadata's `format` value; bump it when the layout changes.
pub const FORMAT: &str = "bc3-policy/1";

/// How the tensors are laid out and used, stored in the file itself.
const LAYOUT: &str = "actor.layers.{i}.weight is [in, out] and .bias [out]: y = x @ W + b, the activation \
between layers, none after the last. squashed_gaussian: the last layer gives [mean | log_std] \
(act_dim each); deterministic action = scale * tanh(mean) + offset. deterministic: action = scale * \
tanh(output) + offset. scale = (high - low) / 2, offset = (high + low) / 2 (f32). \
critic.layers.{i}.weight is [K, in, out] and .bias [K, 1, out]: K members, input [obs, action], \
one output per member.";

/// Arguments of `export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A run directory written by `train`.
    run_dir: PathBuf,
    /// Output file (default: RUN_DIR/policy.safetensors).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: &ExportArgs) -> Result<()> {
    let dir = RunDir::new(&args.run_dir);
    let run = load_config(&dir.config(), &[])?;
    let path = dir.checkpoint();
    if !path.is_file() {
        bail!(
            "{} has no checkpoint ({}): train it first, or give a run directory written by `train`",
            args.run_dir.display(),
            path.display()
        );
    }
    let checkpoint = Checkpoint::load(&path)?;
    let device = device_by_name("flex")?;
    let env = make(&run.env, &EnvOptions::default())?;
    let space = env.action_space().clone();
    let obs_dim = env.observation_space().dim();
    let mut agent = AgentBuilder::new(run.agent.clone()).build(obs_dim, &space, 0, &device)?;
    agent.load_state(&checkpoint.agent)?;

    // Module paths, with the actor's MLP body flattened (`actor.net.layers.0` -> `actor.layers.0`).
    let mut tensors = agent.named_tensors();
    for t in &mut tensors {
        if let Some(rest) = t.name.strip_prefix("actor.net.") {
            t.name = format!("actor.{rest}");
        }
    }
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|t| t.data.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views = tensors
        .iter()
        .zip(&bytes)
        .map(|(t, b)| Ok((t.name.clone(), TensorView::new(Dtype::F32, t.shape.clone(), b)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let actor = match run.agent.actor {
        ActorKind::Stochastic => "squashed_gaussian",
        ActorKind::Deterministic => "deterministic",
    };
    let actor_layers = tensors
        .iter()
        .filter(|t| t.name.starts_with("actor.") && t.name.ends_with(".weight"))
        .count();
    let metadata: HashMap<String, String> = [
        ("format", FORMAT.to_owned()),
        ("algorithm", run.agent.name.clone()),
        ("env", run.env.clone()),
        ("step", checkpoint.state.step.to_string()),
        ("actor", actor.to_owned()),
        ("obs_dim", obs_dim.to_string()),
        ("act_dim", space.dim().to_string()),
        ("action_low", json(&space.low)),
        ("action_high", json(&space.high)),
        ("hidden", json(&run.agent.hidden)),
        ("activation", json(&run.agent.activation).trim_matches('"').to_owned()),
        ("actor_layers", actor_layers.to_string()),
        ("critic_members", run.agent.members.to_string()),
        ("layout", LAYOUT.to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    let file = safetensors::serialize(views, Some(metadata)).context("encoding the safetensors file")?;
    let out = args.out.clone().unwrap_or_else(|| dir.exported_policy());
    write_atomic(&out, &file)?;
    println!(
        "wrote {} ({} tensors, {actor} actor of {actor_layers} layers, {} critics) from step {}",
        out.display(),
        tensors.len(),
        run.agent.members,
        checkpoint.state.step
    );
    Ok(())
}

/// A metadata value as JSON text (numbers and arrays of them cannot fail to encode).
fn json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("plain data encodes as JSON")
}
