//! Format 4 (`BC3CKPT4`, 2026-12-15 to 2026-12-24), frozen: the record as its writers left it, read
//! only to be migrated ([`migrate`]) into today's [`super::Checkpoint`]. Format 4 kept one
//! provenance, its last writer's, and its writers added three fields along the way (the kernel
//! name, the provenance, the compute parts) and the agent's rule names, all defaulted here: a file
//! from before each reads it as absent. Nothing here changes again; a change to a struct it shares
//! with format 5 (the configs, [`LoopState`], `ReplayBuffer`, `SimState`) must first copy the
//! format-4 shape of that struct into this file.

use std::collections::BTreeMap;
use std::path::Path;

use bc3_core::{Aggregate, ReplayBuffer};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use serde_bytes::ByteBuf;

use super::{AgentState, CheckpointError, ComputePart, LoopState, RunPart, SinkMarks, unseal};
use crate::config::{AgentConfig, TrainerConfig};
use crate::provenance::Provenance;

/// Format 4's magic.
pub const MAGIC: &[u8; 8] = b"BC3CKPT4";

/// Reads a format-4 file as its writer left it, without migrating it (what the fixture test
/// digests; [`super::Checkpoint::load`] reads and migrates).
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    })?;
    decode(&bytes, path)
}

/// The format-4 record in `bytes` (the whole file), verified.
pub(super) fn decode(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.to_owned(),
        reason,
    };
    let payload = unseal(bytes, MAGIC).map_err(|e| corrupt(e.to_string()))?;
    rmp_serde::from_slice(payload).map_err(|e| corrupt(format!("undecodable format-4 payload: {e}")))
}

/// A format-4 checkpoint, field for field as its writers wrote it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Env id.
    pub env: String,
    /// The loop's schedule.
    pub trainer: TrainerConfig,
    /// The agent.
    pub agent: AgentState4,
    /// The loop.
    pub state: LoopState,
    /// The replay buffer.
    pub buffer: ReplayBuffer,
    /// How far each run file reached.
    pub outputs: SinkMarks,
    /// The last writer's kernel name; absent in the first format-4 files.
    #[serde(default)]
    pub kernel: Option<String>,
    /// The last writer's provenance; absent before bc3 recorded it.
    #[serde(default)]
    pub provenance: Option<Provenance>,
    /// Every process's steps and wall time (not their provenance); absent before bc3 metered it.
    #[serde(default)]
    pub compute: Option<Vec<ComputePart>>,
}

/// A format-4 agent state (also what format-1 saved models hold): the rule names are absent in
/// files written before bc3 recorded them.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentState4 {
    /// The config the agent was built from.
    pub config: AgentConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// burnpack bytes of each module.
    pub modules: BTreeMap<String, ByteBuf>,
    /// burnpack bytes of each optimiser's state.
    pub optimizers: BTreeMap<String, ByteBuf>,
    /// Every RNG stream.
    pub rngs: BTreeMap<String, ChaCha8Rng>,
    /// Updates done.
    pub updates: u64,
    /// Each rule's own name (`target`, `actor`); absent in early files.
    #[serde(default)]
    pub rules: BTreeMap<String, String>,
}

impl AgentState4 {
    /// Today's agent state. Files written before bc3 recorded rule names were written by
    /// built-in rules only (user rules came with the names), so a missing name is the config's
    /// rule's own.
    pub fn migrate(self) -> AgentState {
        let mut rules = self.rules;
        for (which, rule) in [("target", &self.config.target_rule), ("actor", &self.config.actor_rule)] {
            rules.entry(which.to_owned()).or_insert_with(|| rule.name());
        }
        AgentState {
            config: self.config,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            modules: self.modules,
            optimizers: self.optimizers,
            rngs: self.rngs,
            updates: self.updates,
            rules,
        }
    }
}

/// Format 4 to format 5: every field carried over as it was; the run's parts from the compute
/// parts, the last one with the file's provenance (its last writer's) and the earlier ones with
/// an unknown one (format 4 did not record it); a file without compute parts becomes one part,
/// unmetered, with the file's provenance.
pub fn migrate(old: Checkpoint) -> super::Checkpoint {
    let written = old
        .provenance
        .clone()
        .unwrap_or_else(|| Provenance::unknown(old.kernel.as_deref()));
    let parts = match old.compute {
        Some(compute) if !compute.is_empty() => {
            let last = compute.len() - 1;
            compute
                .into_iter()
                .enumerate()
                .map(|(i, part)| RunPart {
                    provenance: if i == last {
                        written.clone()
                    } else {
                        Provenance::unknown(None)
                    },
                    compute: Some(part),
                })
                .collect()
        }
        _ => vec![RunPart {
            provenance: written,
            compute: None,
        }],
    };
    super::Checkpoint {
        env: old.env,
        trainer: old.trainer,
        agent: old.agent.migrate(),
        state: old.state,
        buffer: old.buffer,
        outputs: old.outputs,
        parts,
    }
}
