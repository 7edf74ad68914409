//! Full resume state, written atomically: networks, targets, optimiser moments, temperature,
//! replay buffer, every RNG stream, counters, the env's simulator state and the config.
//!
//! File layout: `BC3CKPT3` magic, payload length (u64 LE), CRC-32 of the payload (u32 LE),
//! then the bincode payload. A truncated or corrupted file is refused before anything loads.

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use bc3_core::{ReplayBuffer, SimState};
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::optim::OptimizerRecord;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::AgentConfig;
use crate::trainer::TrainerConfig;

const MAGIC: &[u8; 8] = b"BC3CKPT3";
/// Format 2: today's seeding, but no record of the run files' lengths ([`Checkpoint::outputs`]);
/// it still loads, with no marks (a resume from it does not cut the files back).
const MAGIC_V2: &[u8; 8] = b"BC3CKPT2";
/// The format before every stream was derived through `bc3_core::seeding`: refused, because
/// its saved RNG states and the new reset seeds would mix two seeding schemes in one run.
const MAGIC_V1: &[u8; 8] = b"BC3CKPT1";

/// Why a checkpoint could not be written or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file system refused.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// File involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not an intact bc3 checkpoint.
    #[error(
        "checkpoint {path} is corrupted or not a bc3 checkpoint ({reason}); resume from an earlier checkpoint or start a new run"
    )]
    Corrupt {
        /// File involved.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// The checkpoint belongs to another run (algorithm, env or dimensions).
    #[error("checkpoint does not fit this run: {0}")]
    Incompatible(String),
}

/// An agent's learnable and random state, backend-independent.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AgentState {
    /// The config the agent was built from (stored as JSON: its tagged enums need a
    /// self-describing format, bincode is not one).
    #[serde(with = "json_string")]
    pub config: AgentConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// burnpack bytes of each module (actor, critic, targets, temperature).
    pub modules: BTreeMap<String, Vec<u8>>,
    /// burnpack bytes of each optimiser's state.
    pub optimizers: BTreeMap<String, Vec<u8>>,
    /// Every RNG stream.
    pub rngs: BTreeMap<String, ChaCha8Rng>,
    /// Updates done.
    pub updates: u64,
}

impl AgentState {
    /// An empty state for `config` at `updates`, to be filled by the agent's parts.
    pub fn new(config: &AgentConfig, obs_dim: usize, act_dim: usize, updates: u64) -> Self {
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            modules: BTreeMap::new(),
            optimizers: BTreeMap::new(),
            rngs: BTreeMap::new(),
            updates,
        }
    }

    /// Refuses a state taken from another algorithm or other dimensions.
    pub fn check_fits(&self, config: &AgentConfig, obs_dim: usize, act_dim: usize) -> Result<(), CheckpointError> {
        if self.obs_dim != obs_dim || self.act_dim != act_dim {
            return Err(CheckpointError::Incompatible(format!(
                "it was written for obs {} / action {} dimensions, this env has {obs_dim} / {act_dim}",
                self.obs_dim, self.act_dim
            )));
        }
        if &self.config != config {
            return Err(CheckpointError::Incompatible(format!(
                "it holds agent '{}' with another configuration than this run's '{}'",
                self.config.name, config.name
            )));
        }
        Ok(())
    }

    /// The RNG stream called `name`.
    pub fn rng(&self, name: &str) -> Result<ChaCha8Rng, CheckpointError> {
        self.rngs
            .get(name)
            .cloned()
            .ok_or_else(|| CheckpointError::Incompatible(format!("no RNG stream '{name}'")))
    }
}

/// Serialises a value as a JSON string inside a non-self-describing format.
mod json_string {
    use serde::de::{DeserializeOwned, Error as _};
    use serde::ser::Error as _;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<T: Serialize, S: Serializer>(value: &T, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(value).map_err(S::Error::custom)?)
    }

    pub fn deserialize<'de, T: DeserializeOwned, D: Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        serde_json::from_str(&String::deserialize(d)?).map_err(D::Error::custom)
    }
}

/// A module's parameters as bytes.
pub fn module_bytes<M: Module>(module: &M) -> Vec<u8> {
    module
        .clone()
        .into_record()
        .into_bytes()
        .expect("an in-memory record serialises")
        .to_vec()
}

/// Loads `bytes` into `module` (matched by parameter path; shapes must agree).
pub fn load_module<M: Module>(module: M, name: &str, state: &AgentState) -> Result<M, CheckpointError> {
    let bytes = state
        .modules
        .get(name)
        .ok_or_else(|| CheckpointError::Incompatible(format!("no module '{name}'")))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.clone()))
        .map_err(|e| CheckpointError::Incompatible(format!("module '{name}': {e}")))?;
    module
        .try_load_record(record)
        .map_err(|e| CheckpointError::Incompatible(format!("module '{name}': {e}")))
}

/// An optimiser's moments as bytes.
pub fn optimizer_bytes(opt: &ModuleOptimizer) -> Vec<u8> {
    opt.to_record()
        .into_bytes()
        .expect("an in-memory record serialises")
        .to_vec()
}

/// Loads an optimiser's moments (keyed by the parameter ids the modules were loaded with).
pub fn load_optimizer(
    opt: ModuleOptimizer,
    name: &str,
    state: &AgentState,
) -> Result<ModuleOptimizer, CheckpointError> {
    let bytes = state
        .optimizers
        .get(name)
        .ok_or_else(|| CheckpointError::Incompatible(format!("no optimiser '{name}'")))?;
    let record = OptimizerRecord::from_bytes(Bytes::from_bytes_vec(bytes.clone()))
        .map_err(|e| CheckpointError::Incompatible(format!("optimiser '{name}': {e}")))?;
    Ok(opt.load_record(record))
}

/// Where the loop stood: enough to continue the same run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoopState {
    /// Env steps done.
    pub step: u64,
    /// Training episodes started (the next reset is stream `(seed, TrainReset, episodes)`).
    pub episodes: u64,
    /// Return of the running episode so far.
    pub episode_return: f64,
    /// Length of the running episode so far.
    pub episode_len: u32,
    /// Current observation.
    pub obs: Vec<f64>,
    /// The training env's simulator state.
    pub env: SimState,
    /// Stream of the warm-up's uniform actions.
    pub warmup_rng: ChaCha8Rng,
    /// Evaluations so far, `(step, mean)`.
    pub evaluations: Vec<(u64, f64)>,
}

/// Everything a resumed run needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Env id.
    pub env: String,
    /// The loop's schedule.
    pub trainer: TrainerConfig,
    /// The agent.
    pub agent: AgentState,
    /// The loop.
    pub state: LoopState,
    /// The replay buffer.
    pub buffer: ReplayBuffer,
    /// How far each run file reached when this checkpoint was written ([`crate::EventSink::sync`]):
    /// a resume cuts the files back to these lengths before appending.
    pub outputs: crate::events::SinkMarks,
}

/// The payload of format 2: [`Checkpoint`] without `outputs`.
#[derive(Deserialize)]
struct CheckpointV2 {
    env: String,
    trainer: TrainerConfig,
    agent: AgentState,
    state: LoopState,
    buffer: ReplayBuffer,
}

impl Checkpoint {
    /// Writes the checkpoint to `path` atomically: a temporary file in the same directory,
    /// flushed to disk, then renamed over `path`. A crash leaves the previous file intact.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_owned(),
            source,
        };
        let payload = bincode::serialize(self).map_err(|e| CheckpointError::Corrupt {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        fs::create_dir_all(dir).map_err(io)?;
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("checkpoint");
        let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
        let written = (|| {
            let mut f = fs::File::create(&tmp)?;
            f.write_all(MAGIC)?;
            f.write_all(&(payload.len() as u64).to_le_bytes())?;
            f.write_all(&crc32fast::hash(&payload).to_le_bytes())?;
            f.write_all(&payload)?;
            f.sync_all()?;
            fs::rename(&tmp, path)
        })();
        if written.is_err() {
            // A failed write (full disk, size limit) leaves no partial temporary behind.
            fs::remove_file(&tmp).ok();
        }
        written.map_err(io)
    }

    /// Reads and verifies a checkpoint.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_owned(),
            source,
        })?;
        let corrupt = |reason: String| CheckpointError::Corrupt {
            path: path.to_owned(),
            reason,
        };
        if bytes.len() >= 8 && &bytes[..8] == MAGIC_V1 {
            return Err(CheckpointError::Incompatible(format!(
                "{} was written by an earlier bc3 (checkpoint format 1, before independent seed streams); \
                 its run cannot continue with this version's seeding: start the run again, or finish it \
                 with the bc3 version that wrote it",
                path.display()
            )));
        }
        let v2 = bytes.len() >= 8 && &bytes[..8] == MAGIC_V2;
        if bytes.len() < 20 || (&bytes[..8] != MAGIC && !v2) {
            return Err(corrupt("no bc3 checkpoint header".into()));
        }
        let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
        let crc = u32::from_le_bytes(bytes[16..20].try_into().expect("4 bytes"));
        let payload = &bytes[20..];
        if payload.len() != len {
            return Err(corrupt(format!(
                "{} payload bytes, header says {len} (truncated?)",
                payload.len()
            )));
        }
        if crc32fast::hash(payload) != crc {
            return Err(corrupt("checksum mismatch".into()));
        }
        if v2 {
            let old: CheckpointV2 =
                bincode::deserialize(payload).map_err(|e| corrupt(format!("undecodable payload: {e}")))?;
            return Ok(Checkpoint {
                env: old.env,
                trainer: old.trainer,
                agent: old.agent,
                state: old.state,
                buffer: old.buffer,
                outputs: Default::default(),
            });
        }
        bincode::deserialize(payload).map_err(|e| corrupt(format!("undecodable payload: {e}")))
    }
}
