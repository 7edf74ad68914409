//! `make("Hopper-v5", &options)`: builds a registered env with Gymnasium's defaults and its
//! time limit.

use std::path::PathBuf;

use bc3_core::{Env, EnvError};

use crate::classic::Pendulum;
use crate::mujoco::{
    Ant, HalfCheetah, Hopper, Humanoid, HumanoidStandup, InvertedDoublePendulum, InvertedPendulum, MujocoEnv,
    MujocoSim, Task, Walker2d,
};
use crate::time_limit::TimeLimit;

/// Every id [`make`] knows, in the order the docs list them.
pub const KNOWN_IDS: &[&str] = &[
    "Hopper-v5",
    "Walker2d-v5",
    "HalfCheetah-v5",
    "Ant-v5",
    "Humanoid-v5",
    "HumanoidStandup-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
    "Pendulum-v1",
];

/// Run-time environment variable naming the directory of Gymnasium's MuJoCo XMLs.
pub const ASSETS_ENV_VAR: &str = "BC3_MUJOCO_ASSETS";

/// How [`make`] builds an env.
#[derive(Debug, Clone, Default)]
pub struct EnvOptions {
    /// Directory holding Gymnasium's model XMLs; default: `$BC3_MUJOCO_ASSETS`, else the
    /// checkout's `.deps/gymnasium/assets` (made by `scripts/bootstrap.sh`).
    pub assets_dir: Option<PathBuf>,
    /// Overrides the registered time limit (1000 for MuJoCo tasks, 200 for Pendulum-v1).
    pub max_episode_steps: Option<u32>,
}

/// Why [`make`] failed.
#[derive(Debug, thiserror::Error)]
pub enum MakeError {
    /// The id is not registered.
    #[error("unknown environment '{id}'{hint}; known ids: {}", KNOWN_IDS.join(", "))]
    UnknownEnv {
        /// The id asked for.
        id: String,
        /// ` (did you mean 'X'?)` or empty.
        hint: String,
    },
    /// The model XML is not where it should be.
    #[error(
        "MuJoCo model file {path} not found: run scripts/bootstrap.sh to fetch Gymnasium's assets, \
         or point {ASSETS_ENV_VAR} at a directory holding them"
    )]
    MissingAssets {
        /// The file looked for.
        path: PathBuf,
    },
    /// MuJoCo could not load the model.
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// The directory the XMLs are read from for `options`.
pub fn assets_dir(options: &EnvOptions) -> PathBuf {
    if let Some(dir) = &options.assets_dir {
        return dir.clone();
    }
    if let Some(dir) = std::env::var_os(ASSETS_ENV_VAR) {
        return PathBuf::from(dir);
    }
    PathBuf::from(option_env!("BC3_MUJOCO_ASSETS_DEFAULT").unwrap_or(".deps/gymnasium/assets"))
}

/// Model file and frame skip of a registered MuJoCo task (`None` for other ids).
pub fn mujoco_model(id: &str) -> Option<(&'static str, usize)> {
    Some(match id {
        "Hopper-v5" => ("hopper.xml", 4),
        "Walker2d-v5" => ("walker2d_v5.xml", 4),
        "HalfCheetah-v5" => ("half_cheetah.xml", 5),
        "Ant-v5" => ("ant.xml", 5),
        "Humanoid-v5" => ("humanoid.xml", 5),
        "HumanoidStandup-v5" => ("humanoidstandup.xml", 5),
        "InvertedPendulum-v5" => ("inverted_pendulum.xml", 2),
        "InvertedDoublePendulum-v5" => ("inverted_double_pendulum.xml", 5),
        _ => return None,
    })
}

/// Loads the bare simulation of a registered MuJoCo task (benchmarks compare against it).
pub fn load_sim(id: &'static str, options: &EnvOptions) -> Result<MujocoSim, MakeError> {
    let Some((xml, frame_skip)) = mujoco_model(id) else {
        return Err(MakeError::UnknownEnv {
            id: id.to_owned(),
            hint: suggest(id),
        });
    };
    let path = assets_dir(options).join(xml);
    if !path.is_file() {
        return Err(MakeError::MissingAssets { path });
    }
    Ok(MujocoSim::load(id, &path, frame_skip)?)
}

fn mujoco<T: Task + 'static>(task: T, options: &EnvOptions) -> Result<Box<dyn Env>, MakeError> {
    let sim = load_sim(task.id(), options)?;
    let limit = options.max_episode_steps.unwrap_or(1000);
    Ok(Box::new(TimeLimit::new(MujocoEnv::new(sim, task), limit)))
}

/// Builds the env registered as `id`, wrapped in its time limit.
pub fn make(id: &str, options: &EnvOptions) -> Result<Box<dyn Env>, MakeError> {
    match id {
        "Hopper-v5" => mujoco(Hopper::default(), options),
        "Walker2d-v5" => mujoco(Walker2d::default(), options),
        "HalfCheetah-v5" => mujoco(HalfCheetah::default(), options),
        "Ant-v5" => mujoco(Ant::default(), options),
        "Humanoid-v5" => mujoco(Humanoid::default(), options),
        "HumanoidStandup-v5" => mujoco(HumanoidStandup::default(), options),
        "InvertedPendulum-v5" => mujoco(InvertedPendulum::default(), options),
        "InvertedDoublePendulum-v5" => mujoco(InvertedDoublePendulum::default(), options),
        "Pendulum-v1" => Ok(Box::new(TimeLimit::new(
            Pendulum::new(),
            options.max_episode_steps.unwrap_or(200),
        ))),
        _ => Err(MakeError::UnknownEnv {
            id: id.to_owned(),
            hint: suggest(id),
        }),
    }
}

/// ` (did you mean 'X'?)` for the known id closest to `id` ignoring case and version.
fn suggest(id: &str) -> String {
    let stem = |s: &str| {
        s.split("-v")
            .next()
            .unwrap_or(s)
            .to_ascii_lowercase()
            .replace(['_', '-'], "")
    };
    let want = stem(id);
    KNOWN_IDS
        .iter()
        .find(|k| stem(k) == want)
        .map(|k| format!(" (did you mean '{k}'?)"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_id_lists_known_ids_and_suggests() {
        let err = make("hopper-v4", &EnvOptions::default()).err().expect("must fail");
        let msg = err.to_string();
        assert!(msg.contains("unknown environment 'hopper-v4'"), "{msg}");
        assert!(msg.contains("did you mean 'Hopper-v5'"), "{msg}");
        assert!(msg.contains("Walker2d-v5") && msg.contains("Pendulum-v1"), "{msg}");
    }

    #[test]
    fn missing_assets_name_the_file_and_the_fix() {
        let options = EnvOptions {
            assets_dir: Some("/nonexistent/bc3".into()),
            ..Default::default()
        };
        let msg = make("Ant-v5", &options).err().expect("must fail").to_string();
        assert!(
            msg.contains("/nonexistent/bc3/ant.xml") && msg.contains("scripts/bootstrap.sh"),
            "{msg}"
        );
    }

    #[test]
    fn pendulum_truncates_at_200() {
        let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
        env.reset(Some(1));
        for i in 1..=200 {
            let s = env.step(&[0.0]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == 200, "step {i}");
        }
    }
}
