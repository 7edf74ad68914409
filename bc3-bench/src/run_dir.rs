//! A run directory's layout, named once: every file `train` writes and `eval`, `bias`,
//! `export`, `sweep`, `plot` and `report` read.
//!
//! ```text
//! <run>/config.toml            the run's full config (what `--resume` continues)
//! <run>/checkpoints/last.bc3   the newest checkpoint (atomic; format 4)
//! <run>/metrics.csv            update scalars        <run>/episodes.csv  training episodes
//! <run>/eval.csv               evaluations           <run>/bias.csv, bias-pairs.csv
//! <run>/summary.json           written when the run finishes
//! <run>/run.rrd                the Rerun recording (earlier ones kept as run.1.rrd, ...)
//! ```

use std::path::{Path, PathBuf};

/// A run directory (it need not exist yet).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir(PathBuf);

impl RunDir {
    /// Per-update scalars.
    pub const METRICS: &str = "metrics.csv";
    /// Training episodes.
    pub const EPISODES: &str = "episodes.csv";
    /// Evaluations.
    pub const EVAL: &str = "eval.csv";
    /// Bias measurements, one row each.
    pub const BIAS: &str = "bias.csv";
    /// Every pair of every bias measurement.
    pub const BIAS_PAIRS: &str = "bias-pairs.csv";
    /// Every file the CSV sink appends to (what a checkpoint records the lengths of).
    pub const CSV_FILES: [&str; 5] = [Self::METRICS, Self::EPISODES, Self::EVAL, Self::BIAS, Self::BIAS_PAIRS];

    /// The run directory at `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self(path.into())
    }

    /// The directory itself.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `name` inside the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    /// `config.toml`: the run's full config.
    pub fn config(&self) -> PathBuf {
        self.file("config.toml")
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.file("checkpoints")
    }

    /// `checkpoints/last.bc3`: the newest checkpoint.
    pub fn checkpoint(&self) -> PathBuf {
        self.checkpoints().join("last.bc3")
    }

    /// `summary.json`: written when the run finishes.
    pub fn summary(&self) -> PathBuf {
        self.file("summary.json")
    }

    /// `eval-checkpoint.json`: what `bc3-bench eval` measured.
    pub fn eval_report(&self) -> PathBuf {
        self.file("eval-checkpoint.json")
    }

    /// `policy.safetensors`: `bc3-bench export`'s default output.
    pub fn exported_policy(&self) -> PathBuf {
        self.file("policy.safetensors")
    }

    /// `run.rrd`: the Rerun recording.
    pub fn recording(&self) -> PathBuf {
        self.file("run.rrd")
    }

    /// `.lock`: held while a process trains in the directory.
    pub fn lock(&self) -> PathBuf {
        self.file(".lock")
    }

    /// Whether this is a run directory (it has a `config.toml`).
    pub fn is_run(&self) -> bool {
        self.config().is_file()
    }

    /// Whether the run finished (`summary.json` exists).
    pub fn is_finished(&self) -> bool {
        self.summary().is_file()
    }

    /// Whether the run has a checkpoint to resume from.
    pub fn has_checkpoint(&self) -> bool {
        self.checkpoint().is_file()
    }
}
