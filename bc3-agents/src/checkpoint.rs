//! Full resume state, written atomically: networks, targets, optimiser moments, temperature,
//! replay buffer, every RNG stream, counters, the env's simulator state and the config.
//!
//! File layout: `BC3CKPT5` magic, payload length (u64 LE), CRC-32 of the payload (u32 LE),
//! then the payload: the typed [`Checkpoint`] record as MessagePack (`rmp-serde`, a maintained,
//! self-describing serde format, so configs with tagged enums are stored as themselves), with
//! each network and optimiser as burn's own record bytes (burnpack). A truncated or corrupted
//! file is refused before anything loads; files of earlier formats (1-3: bincode) are refused
//! with a message saying how to go on.
//!
//! Compatibility from format 4 on: a checkpoint written by this version loads in every later
//! one. Every change to the layout gets a new magic and a migration: [`Checkpoint::load`] reads
//! format 4 through its frozen record ([`format4`]) and [`format4::migrate`] turns it into
//! today's, field by field; a file of a newer format is refused naming it. Format 5 (2026-12-24)
//! records every part of a run (each process that ran some of its steps) with its own provenance
//! and compute ([`RunPart`]), where format 4 kept only the last writer's provenance.
//!
//! Unknown fields: one policy for every struct a checkpoint holds (this file's, the configs,
//! [`Provenance`], bc3-core's `ReplayBuffer` and `SimState`): an unknown field is refused, as a
//! sign of a newer writer or a damaged file, never dropped. So a newer writer cannot add a field
//! to an existing format: it writes a new format, which this reader refuses by its magic with the
//! fix (use the newer bc3). A field is never defaulted in the current format: the frozen format-4
//! record defaults the fields its writers added along the way (provenance, compute, rule names),
//! and its migration fills them.
//!
//! `tests/fixtures/checkpoints/*-format4*.bc3` are checkpoints committed when format 4 was
//! current, and the `checkpoint_fixture` test reads them in two kinds of test. The first checks
//! that every field loads as written (against digests recorded in `format4-fields.toml`): no
//! arithmetic runs, so its files and expectations never change, and a change that forgets a
//! migration fails CI. The second resumes each file on the code path that wrote it and checks
//! that the run continues bit for bit as one that never stopped: it depends on the training
//! arithmetic, so an intended change to the arithmetic may replace its files (new ones of the
//! current format, written on each code path), said in the commit with how far results moved;
//! nothing else may.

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
use serde_bytes::ByteBuf;

use crate::config::{AgentConfig, TrainerConfig};
use crate::provenance::Provenance;

pub mod format4;

/// This format's magic: format 5.
const MAGIC: &[u8; 8] = b"BC3CKPT5";
/// Formats 1-3 (bincode 1.3, unmaintained): refused with a message, see [`Checkpoint::load`].
const OLD_MAGICS: [&[u8; 8]; 3] = [b"BC3CKPT1", b"BC3CKPT2", b"BC3CKPT3"];
/// The magics' common stem: a file with it and another number is of another bc3 format.
const MAGIC_STEM: &[u8; 7] = b"BC3CKPT";

/// How far each output file of a run reached at a checkpoint: `file name -> byte length`.
pub type SinkMarks = std::collections::BTreeMap<String, u64>;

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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentState {
    /// The config the agent was built from.
    pub config: AgentConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// burnpack bytes of each module (actor, critic, targets, temperature).
    pub modules: BTreeMap<String, ByteBuf>,
    /// burnpack bytes of each optimiser's state.
    pub optimizers: BTreeMap<String, ByteBuf>,
    /// Every RNG stream.
    pub rngs: BTreeMap<String, ChaCha8Rng>,
    /// Updates done.
    pub updates: u64,
    /// Each aggregation rule's own [`bc3_core::Aggregate::name`] (`target`, `actor`) as the run
    /// used it: a resume whose rule names itself otherwise (another rule under the config's
    /// name, or a rule set on the builder), or whose checkpoint names none, is refused.
    pub rules: BTreeMap<String, String>,
}

impl AgentState {
    /// An empty state for `config` at `updates`, to be filled by the agent's parts.
    pub fn new(config: &AgentConfig, obs_dim: usize, act_dim: usize, updates: u64) -> Self {
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            modules: BTreeMap::new(),
            rules: BTreeMap::new(),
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
                "it holds agent '{}' with another configuration than this run's '{}' ({})",
                self.config.name,
                config.name,
                config_differences(&self.config, config)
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

/// The keys in which two agent configs differ, each with the checkpoint's value and this run's.
fn config_differences(written: &AgentConfig, now: &AgentConfig) -> String {
    let table = |c: &AgentConfig| toml::Table::try_from(c).unwrap_or_default();
    let (a, b) = (table(written), table(now));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let shown = |v: Option<&toml::Value>| v.map_or_else(|| "unset".to_owned(), toml::Value::to_string);
    let differing: Vec<String> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {} in the checkpoint, {} here", shown(a.get(k)), shown(b.get(k))))
        .collect();
    differing.join("; ")
}

/// A module's parameters as bytes.
pub fn module_bytes<M: Module>(module: &M) -> ByteBuf {
    let bytes = module.clone().into_record().into_bytes();
    ByteBuf::from(bytes.expect("an in-memory record serialises").to_vec())
}

/// Loads `bytes` into `module` (matched by parameter path; shapes must agree).
pub fn load_module<M: Module>(module: M, name: &str, state: &AgentState) -> Result<M, CheckpointError> {
    let bytes = state
        .modules
        .get(name)
        .ok_or_else(|| CheckpointError::Incompatible(format!("no module '{name}'")))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| CheckpointError::Incompatible(format!("module '{name}': {e}")))?;
    module
        .try_load_record(record)
        .map_err(|e| CheckpointError::Incompatible(format!("module '{name}': {e}")))
}

/// An optimiser's moments as bytes.
pub fn optimizer_bytes(opt: &ModuleOptimizer) -> ByteBuf {
    ByteBuf::from(
        opt.to_record()
            .into_bytes()
            .expect("an in-memory record serialises")
            .to_vec(),
    )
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
    let record = OptimizerRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| CheckpointError::Incompatible(format!("optimiser '{name}': {e}")))?;
    Ok(opt.load_record(record))
}

/// Where the loop stood: enough to continue the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
    pub outputs: SinkMarks,
    /// Every part of the run so far, oldest first, one per process that ran some of its steps;
    /// the last is the process that wrote this file. Never empty.
    pub parts: Vec<RunPart>,
}

/// One process's part of a run: what ran it and what it cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunPart {
    /// The build, kernel code path and CPU of the process ([`Provenance::unknown`] fields for
    /// the parts a format-4 checkpoint did not record: all but its last writer's).
    pub provenance: Provenance,
    /// Its steps and wall time; `None` for a part run by a bc3 that did not meter it.
    pub compute: Option<ComputePart>,
}

/// One process's share of a run's compute: the env steps it ran and the wall-clock time it took,
/// so that a run resumed over several sessions still says what it cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComputePart {
    /// Env step the process started at.
    pub from_step: u64,
    /// Env step it had reached when this was recorded.
    pub to_step: u64,
    /// Wall-clock seconds from the process's trainer start (after its checkpoint loaded) to `to_step`,
    /// evaluation and bias measurements included. Time after a process's last checkpoint is
    /// lost with a kill -9 and not counted; the steps it redoes are counted in the next part.
    pub seconds: f64,
    /// Worker threads it ran with: its core-hours are `seconds * threads / 3600`.
    pub threads: usize,
}

impl ComputePart {
    /// This part's core-hours (`seconds * threads / 3600`).
    pub fn core_hours(&self) -> f64 {
        self.seconds * self.threads as f64 / 3600.0
    }
}

impl Checkpoint {
    /// The provenance of the process that wrote this checkpoint (its last part's).
    pub fn provenance(&self) -> Provenance {
        self.parts
            .last()
            .map_or_else(|| Provenance::unknown(None), |p| p.provenance.clone())
    }

    /// The run's metered compute, every part's; `None` when a part was not metered (the total
    /// would be an undercount).
    pub fn compute(&self) -> Option<Vec<ComputePart>> {
        self.parts.iter().map(|p| p.compute.clone()).collect()
    }

    /// Writes the checkpoint to `path` atomically ([`bc3_core::write_atomic_with`]): a crash
    /// leaves the previous file intact.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let payload = rmp_serde::to_vec_named(self).map_err(|e| CheckpointError::Corrupt {
            path: path.to_owned(),
            reason: format!("unencodable state: {e}"),
        })?;
        write_sealed(path, MAGIC, &payload).map_err(|e| CheckpointError::Io {
            path: e.path,
            source: e.source,
        })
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
        if let Some(old) = OLD_MAGICS.iter().position(|m| bytes.starts_with(*m)) {
            return Err(CheckpointError::Incompatible(format!(
                "{} is checkpoint format {} (bincode, written by bc3 before 2026-12-15); this bc3 reads \
                 formats 4 and 5 only: finish that run with the bc3 version that wrote it, or start it again \
                 (its CSV files stay as they are)",
                path.display(),
                old + 1
            )));
        }
        if bytes.starts_with(format4::MAGIC) {
            return format4::decode(&bytes, path).map(format4::migrate);
        }
        if bytes.starts_with(MAGIC_STEM) && !bytes.starts_with(MAGIC) {
            let format = String::from_utf8_lossy(&bytes[MAGIC_STEM.len()..(MAGIC_STEM.len() + 1).min(bytes.len())]);
            return Err(CheckpointError::Incompatible(format!(
                "{} is checkpoint format {format}, written by a newer bc3; this bc3 reads formats 4 and 5: \
                 resume it with the bc3 version that wrote it (or a later one)",
                path.display()
            )));
        }
        let payload = unseal(&bytes, MAGIC).map_err(|e| match e {
            SealError::Header => corrupt("no bc3 checkpoint header".into()),
            other => corrupt(other.to_string()),
        })?;
        let checkpoint: Self =
            rmp_serde::from_slice(payload).map_err(|e| corrupt(format!("undecodable payload: {e}")))?;
        if checkpoint.parts.is_empty() {
            return Err(corrupt("it records no part of its run".into()));
        }
        Ok(checkpoint)
    }
}

/// Why [`unseal`] refused a file's bytes.
#[derive(Debug, thiserror::Error)]
pub enum SealError {
    /// Not the expected magic (another kind of file) or shorter than the header.
    #[error("no bc3 header of this kind")]
    Header,
    /// The payload is not as long as the header says.
    #[error("{got} payload bytes, header says {want} (truncated?)")]
    Length {
        /// Bytes found after the header.
        got: usize,
        /// Bytes the header announces.
        want: usize,
    },
    /// The payload's CRC-32 differs from the header's.
    #[error("checksum mismatch")]
    Checksum,
}

/// Writes `magic` (8 bytes), the payload's length (u64 LE) and CRC-32 (u32 LE), then the
/// payload, atomically ([`bc3_core::write_atomic_with`]): the framing of checkpoints and of the
/// Python package's saved models, so that a truncated or damaged file is recognised.
pub fn write_sealed(path: &Path, magic: &[u8; 8], payload: &[u8]) -> Result<(), bc3_core::WriteError> {
    bc3_core::write_atomic_with(path, |f| {
        f.write_all(magic)?;
        f.write_all(&(payload.len() as u64).to_le_bytes())?;
        f.write_all(&crc32fast::hash(payload).to_le_bytes())?;
        f.write_all(payload)
    })
}

/// The payload of bytes [`write_sealed`] wrote with `magic`, verified.
pub fn unseal<'a>(bytes: &'a [u8], magic: &[u8; 8]) -> Result<&'a [u8], SealError> {
    if bytes.len() < 20 || &bytes[..8] != magic {
        return Err(SealError::Header);
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[8..16]);
    let mut crc = [0u8; 4];
    crc.copy_from_slice(&bytes[16..20]);
    let (want, payload) = (u64::from_le_bytes(len) as usize, &bytes[20..]);
    if payload.len() != want {
        return Err(SealError::Length {
            got: payload.len(),
            want,
        });
    }
    if crc32fast::hash(payload) != u32::from_le_bytes(crc) {
        return Err(SealError::Checksum);
    }
    Ok(payload)
}
