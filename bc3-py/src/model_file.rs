//! `Agent.save(path)` / `Agent.load(path)`: the trained agent without its replay buffer (as
//! SB3's `save` leaves the buffer out): the resolved run config, the spaces it was built for and
//! the agent's state, in one checksummed file written atomically.

use std::path::{Path, PathBuf};

use bc3_agents::{AgentState, RunConfig, unseal, write_sealed};
use bc3_core::BoxSpace;
use serde::{Deserialize, Serialize};

/// The file's first bytes: bc3 model, format 1.
const MAGIC: &[u8; 8] = b"BC3MODL1";

/// What a saved model holds.
#[derive(Debug, Serialize, Deserialize)]
pub struct SavedModel {
    /// The run config the agent was trained with (env id, agent, trainer schedule and seed).
    pub run: RunConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// The action bounds the policy is squashed into.
    pub action_space: BoxSpace,
    /// Weights, optimiser moments, RNG streams, update count.
    pub agent: AgentState,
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
        let payload = unseal(&bytes, MAGIC).map_err(|e| corrupt(e.to_string()))?;
        rmp_serde::from_slice(payload).map_err(|e| corrupt(format!("undecodable: {e}")))
    }
}
