//! Shared helpers of the workspace integration tests: the Gymnasium fixtures recorded by
//! `tests/fixtures/record_gymnasium.py`.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;

use serde::Deserialize;

/// One recorded task: episodes replayed from Gymnasium.
#[derive(Debug, Deserialize)]
pub struct Fixture {
    /// Registered id.
    pub env: String,
    /// Gymnasium's `init_qpos` (MuJoCo tasks only).
    #[serde(default)]
    pub init_qpos: Vec<f64>,
    /// Gymnasium's `init_qvel` (MuJoCo tasks only).
    #[serde(default)]
    pub init_qvel: Vec<f64>,
    /// Seconds per step.
    pub dt: f64,
    /// Episodes, each from its own start state.
    pub episodes: Vec<Episode>,
}

/// One recorded episode.
#[derive(Debug, Deserialize)]
pub struct Episode {
    /// State right after Gymnasium's `reset(seed=...)`.
    pub qpos: Vec<f64>,
    /// State right after Gymnasium's `reset(seed=...)`.
    pub qvel: Vec<f64>,
    /// The float32 actions taken, `[T, act_dim]`.
    pub actions: Vec<Vec<f32>>,
    /// What each step returned, `[T]`.
    pub steps: Vec<RecordedStep>,
}

/// What Gymnasium's `step` returned.
#[derive(Debug, Deserialize)]
pub struct RecordedStep {
    /// Observation.
    pub obs: Vec<f64>,
    /// Reward.
    pub reward: f64,
    /// Terminated flag.
    pub terminated: bool,
    /// Truncated flag.
    pub truncated: bool,
    /// Scalar `info` entries.
    pub info: BTreeMap<String, f64>,
}

/// The committed fixture directory.
pub fn fixtures_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// Loads `tests/fixtures/<id>.json.gz`.
pub fn load_fixture(id: &str) -> Fixture {
    let path = fixtures_dir().join(format!("{id}.json.gz"));
    let file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut text = String::new();
    flate2::read::GzDecoder::new(file)
        .read_to_string(&mut text)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `|a - b| <= rtol * |b| + atol`, NumPy's `isclose` (the fixtures keep 10 significant digits).
pub fn close(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= rtol * b.abs() + atol
}
