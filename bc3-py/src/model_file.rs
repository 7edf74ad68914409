//! `Agent.save(path)` / `Agent.load(path)`: the trained agent without its replay buffer (as
//! SB3's `save` leaves the buffer out): the resolved run config, the spaces it was built for, the
//! agent's state and what produced it (build, kernel code path, CPU), in one checksummed file
//! written atomically. Format 2 added the provenance; a format-1 file is migrated on load (its
//! provenance unknown, its agent state as a format-4 checkpoint's). Unknown fields are refused,
//! as in checkpoints (bc3-agents' `checkpoint` docs).

use std::path::{Path, PathBuf};

use bc3_agents::checkpoint::format4::AgentState4;
use bc3_agents::{AgentState, Provenance, RunConfig, unseal, write_sealed};
use bc3_core::BoxSpace;
use serde::{Deserialize, Serialize};

/// The file's first bytes: bc3 model, format 2.
const MAGIC: &[u8; 8] = b"BC3MODL2";
/// Format 1 (2026-12-21 to 2026-12-24): no provenance.
const MAGIC_1: &[u8; 8] = b"BC3MODL1";

/// A format-1 model file, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedModel1 {
    run: RunConfig,
    obs_dim: usize,
    action_space: BoxSpace,
    agent: AgentState4,
}

/// What a saved model holds.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedModel {
    /// The run config the agent was trained with (env id, agent, trainer schedule and seed).
    pub run: RunConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// The action bounds the policy is squashed into.
    pub action_space: BoxSpace,
    /// Weights, optimiser moments, RNG streams, update count.
    pub agent: AgentState,
    /// The process that saved it (unknown fields for a migrated format-1 file).
    pub provenance: Provenance,
}

/// Why a model file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The OS refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not an intact bc3 model.
    #[error("{path} is not an intact bc3 model file ({reason}); save the agent again")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

impl SavedModel {
    /// Writes the model to `path` atomically (a crash leaves any earlier file intact).
    pub fn save(&self, path: &Path) -> Result<(), ModelFileError> {
        let payload = rmp_serde::to_vec_named(self).map_err(|e| ModelFileError::Corrupt {
            path: path.to_owned(),
            reason: format!("unencodable: {e}"),
        })?;
        write_sealed(path, MAGIC, &payload).map_err(|e| ModelFileError::Io {
            path: e.path,
            source: e.source,
        })
    }

    /// Reads and verifies a model file.
    pub fn load(path: &Path) -> Result<Self, ModelFileError> {
        let bytes = std::fs::read(path).map_err(|source| ModelFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        let corrupt = |reason: String| ModelFileError::Corrupt {
            path: path.to_owned(),
            reason,
        };
        if bytes.starts_with(MAGIC_1) {
            let payload = unseal(&bytes, MAGIC_1).map_err(|e| corrupt(e.to_string()))?;
            let old: SavedModel1 = rmp_serde::from_slice(payload).map_err(|e| corrupt(format!("undecodable: {e}")))?;
            return Ok(Self {
                run: old.run,
                obs_dim: old.obs_dim,
                action_space: old.action_space,
                agent: old.agent.migrate(),
                provenance: Provenance::unknown(None),
            });
        }
        let payload = unseal(&bytes, MAGIC).map_err(|e| corrupt(e.to_string()))?;
        rmp_serde::from_slice(payload).map_err(|e| corrupt(format!("undecodable: {e}")))
    }
}
