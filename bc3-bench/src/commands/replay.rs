//! `replay`: reset, set a given state as Gymnasium's `set_state` does, replay actions, and write
//! every step's result (stopping after the first terminated or truncated step).

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};
use bc3_core::Env;
use bc3_envs::{EnvOptions, make};
use serde::{Deserialize, Serialize};

/// `state.json`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
}

/// One entry of `traj.json`'s `steps`.
#[derive(Debug, Serialize)]
struct StepRecord {
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    info: BTreeMap<&'static str, f64>,
}

/// `traj.json`.
#[derive(Debug, Serialize)]
struct Trajectory {
    steps: Vec<StepRecord>,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<T> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {what} file {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{what} file {} is not valid: expected {}",
            path.display(),
            match what {
                "state" => r#"{"qpos": [...], "qvel": [...]}"#,
                _ => "[[a0, a1, ...], ...]",
            }
        )
    })
}

/// The precision actions are applied at (Gymnasium computes in the action array's dtype).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Dtype {
    /// Each value rounded to float32 (what `np.asarray(a, dtype=np.float32)` gives), the dtype
    /// of Gymnasium's action spaces.
    Float32,
    /// Each value as written: a float64 action reaches MuJoCo's `ctrl` unrounded and the control
    /// cost is computed in float64, as Gymnasium does for a float64 array.
    Float64,
}

/// Runs the replay.
pub fn run(env_id: &str, state: &Path, actions: &Path, out: &Path, dtype: Dtype) -> Result<()> {
    let state: StateFile = read_json(state, "state")?;
    // serde_json reads decimal numbers to the nearest f64 exactly (feature float_roundtrip).
    let actions: Vec<Vec<f64>> = read_json(actions, "actions")?;
    let mut env = make(env_id, &EnvOptions::default())?;
    let act_dim = env.action_space().dim();
    if let Some((i, a)) = actions.iter().enumerate().find(|(_, a)| a.len() != act_dim) {
        bail!("action {i} has {} values but {env_id} takes {act_dim}", a.len());
    }
    env.reset(Some(0));
    env.set_qpos_qvel(&state.qpos, &state.qvel)
        .context("setting the state from the state file")?;
    let mut steps = Vec::with_capacity(actions.len());
    for a in &actions {
        let s = match dtype {
            Dtype::Float32 => env.step(&a.iter().map(|v| *v as f32).collect::<Vec<f32>>())?,
            Dtype::Float64 => env.step_f64(a)?,
        };
        let done = s.done();
        steps.push(StepRecord {
            obs: s.obs,
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
            info: s.info.into_iter().collect(),
        });
        if done {
            break;
        }
    }
    let n = steps.len();
    bc3_core::write_atomic(out, &serde_json::to_vec_pretty(&Trajectory { steps })?)?;
    println!(
        "{env_id}: {n} of {} actions replayed, written to {}",
        actions.len(),
        out.display()
    );
    Ok(())
}
