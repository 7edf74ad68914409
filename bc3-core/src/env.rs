//! The environment interface: Gymnasium's `reset`/`step` contract with named reward terms and
//! full simulator snapshots (the bias experiment restarts rollouts from stored states).

use serde::{Deserialize, Serialize};

/// A box-shaped space `low <= x <= high`, element-wise (Gymnasium's `Box`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    /// Lower bounds, one per dimension (may be `-inf`).
    pub low: Vec<f64>,
    /// Upper bounds, one per dimension (may be `+inf`).
    pub high: Vec<f64>,
}

impl BoxSpace {
    /// A space with the given bounds; panics if their lengths differ or `low > high` somewhere,
    /// since that is a bug in the environment definition, not user input.
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Self {
        assert_eq!(low.len(), high.len(), "BoxSpace bounds differ in length");
        assert!(low.iter().zip(&high).all(|(l, h)| l <= h), "BoxSpace has low > high");
        Self { low, high }
    }

    /// An unbounded space of `dim` dimensions (observations of MuJoCo tasks).
    pub fn unbounded(dim: usize) -> Self {
        Self::new(vec![f64::NEG_INFINITY; dim], vec![f64::INFINITY; dim])
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Whether `x` has the right length and lies inside the bounds.
    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (l, h))| *l <= *v && *v <= *h)
    }

    /// Whether every bound is finite (required to sample uniformly or to scale a tanh policy).
    pub fn is_bounded(&self) -> bool {
        self.low.iter().chain(&self.high).all(|v| v.is_finite())
    }
}

/// The named reward terms of one step, in Gymnasium's `info` names (`reward_forward`, ...).
pub type RewardTerms = Vec<(&'static str, f64)>;

/// What one `step` returned.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step, `[obs_dim]`, float64 like Gymnasium's MuJoCo tasks.
    pub obs: Vec<f64>,
    /// Scalar reward of the step.
    pub reward: f64,
    /// The MDP reached a terminal state: do not bootstrap from `obs`.
    pub terminated: bool,
    /// The episode was cut (time limit): `obs` is not terminal, bootstrap through it.
    pub truncated: bool,
    /// The reward terms and other per-step diagnostics, in Gymnasium's `info` names.
    pub info: RewardTerms,
}

impl Step {
    /// Whether the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// The value of a named `info` entry.
    pub fn info(&self, name: &str) -> Option<f64> {
        self.info.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }
}

/// A full snapshot of an environment, enough to restart a rollout bit-exactly.
///
/// For MuJoCo tasks `physics` is `mjSTATE_INTEGRATION` (time, qpos, qvel, act, warm start,
/// controls, ...); `aux` holds the task's cached pre-step quantities (e.g. Humanoid's mass
/// centre, which Gymnasium reads from stale derived arrays); `elapsed_steps` is the time-limit
/// counter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimState {
    /// Simulator integration state.
    pub physics: Vec<f64>,
    /// Task-specific cached values the next step reads.
    pub aux: Vec<f64>,
    /// Steps since the last reset (the time limit's counter).
    pub elapsed_steps: u32,
}

/// Errors an environment reports to its caller.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// An action or state of the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Dimension {
        /// What was passed (`action`, `qpos`, ...).
        what: &'static str,
        /// Length passed.
        got: usize,
        /// Length expected.
        expected: usize,
    },
    /// An environment outside bc3 (a Python one) failed or returned something bc3 cannot use;
    /// the message names what and how to fix it.
    #[error("environment {env}: {message}")]
    External {
        /// Environment id.
        env: String,
        /// What went wrong.
        message: String,
    },
    /// A snapshot that does not belong to this environment.
    #[error("state snapshot does not fit {env}: {reason}")]
    IncompatibleState {
        /// Environment id.
        env: String,
        /// What did not match.
        reason: String,
    },
    /// A float64 action for an env that applies float32 actions only.
    #[error(
        "{env} applies float32 actions only, and action value {value} is not a float32 number: \
         round the actions to float32 first, or use an env that implements `Env::step_f64`"
    )]
    Precision {
        /// Environment id.
        env: String,
        /// The first value that float32 would round.
        value: f64,
    },
    /// The simulator refused an operation.
    #[error("simulator error in {env}: {message}")]
    Simulator {
        /// Environment id.
        env: String,
        /// The simulator's message.
        message: String,
    },
}

/// World pose of one body: position (m) and orientation as a unit quaternion `[w, x, y, z]`
/// (MuJoCo's `xquat` order).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyPose {
    /// Position in world coordinates, metres.
    pub pos: [f64; 3],
    /// Orientation, `[w, x, y, z]`.
    pub quat: [f64; 4],
}

/// The kinds of geometry a viewer can draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GeomKind {
    /// Infinite plane (size: half-extents of the drawn patch).
    Plane,
    /// Sphere (size[0]: radius).
    Sphere,
    /// Capsule along local z (size[0]: radius, size[1]: half-length of the cylinder part).
    Capsule,
    /// Ellipsoid (size: semi-axes).
    Ellipsoid,
    /// Cylinder along local z (size[0]: radius, size[1]: half-length).
    Cylinder,
    /// Box (size: half-extents).
    Box,
    /// Anything else (meshes, height fields): drawn as its bounding box if at all.
    Other,
}

/// A geom rigidly attached to a body, for visualisation: its shape and its pose in the body frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeomShape {
    /// Geom name, or `geom<i>` if unnamed.
    pub name: String,
    /// Index of the body it is attached to (`0` is the world).
    pub body: usize,
    /// Shape kind.
    pub kind: GeomKind,
    /// MuJoCo size parameters, metres (meaning depends on `kind`).
    pub size: [f64; 3],
    /// Position in the body frame, metres.
    pub pos: [f64; 3],
    /// Orientation in the body frame, `[w, x, y, z]`.
    pub quat: [f64; 4],
    /// Colour, RGBA in `[0, 1]`.
    pub rgba: [f32; 4],
}

/// An action at the precision it was given (Gymnasium computes in the action array's dtype).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action<'a> {
    /// A float32 action, what the agents produce and Gymnasium's action spaces hold.
    F32(&'a [f32]),
    /// A float64 action (e.g. from a trajectory recorded with float64 arrays).
    F64(&'a [f64]),
}

impl Action<'_> {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Action::F32(a) => a.len(),
            Action::F64(a) => a.len(),
        }
    }

    /// No values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i` widened to f64 (exact for both precisions).
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Action::F32(a) => f64::from(a[i]),
            Action::F64(a) => a[i],
        }
    }
}

/// A reinforcement-learning environment with Gymnasium's semantics.
///
/// `reset` must be called before the first `step` and after every step that returned
/// `terminated` or `truncated`. Actions are float32 like Gymnasium's action spaces; observations
/// are float64.
pub trait Env: Send {
    /// Registered id, e.g. `Hopper-v5`.
    fn id(&self) -> &str;

    /// Shape and bounds of observations.
    fn observation_space(&self) -> &BoxSpace;

    /// Shape and bounds of actions.
    fn action_space(&self) -> &BoxSpace;

    /// Starts a new episode. `Some(seed)` re-seeds the reset-noise generator first (Gymnasium's
    /// `reset(seed=...)`); `None` continues its stream. Returns the first observation.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64>;

    /// Advances one step with `action` (length `action_space().dim()`).
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;

    /// [`Env::step`] with a float64 action applied at that precision, as Gymnasium applies a
    /// float64 array (MuJoCo's `ctrl` is float64; the control cost is then computed in float64
    /// too), so that a float64 Gymnasium trajectory replays bit-identically. The default accepts
    /// only values that are exactly float32 numbers and steps with those; envs whose maths
    /// depends on the precision override it.
    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let narrow: Vec<f32> = action.iter().map(|a| *a as f32).collect();
        if let Some((a, _)) = action.iter().zip(&narrow).find(|(a, n)| f64::from(**n) != **a) {
            return Err(EnvError::Precision {
                env: self.id().to_owned(),
                value: *a,
            });
        }
        self.step(&narrow)
    }

    /// Simulated seconds per `step`.
    fn dt(&self) -> f64;

    /// A snapshot from which [`Env::restore`] restarts the rollout bit-exactly.
    fn snapshot(&self) -> SimState;

    /// Returns to a snapshot taken from an environment of the same id.
    fn restore(&mut self, state: &SimState) -> Result<(), EnvError>;

    /// Sets positions and velocities as Gymnasium's `set_state(qpos, qvel)` does (MuJoCo: then
    /// `mj_forward`); the time-limit counter is left as it is. Returns the observation at the
    /// new state, `[obs_dim]` (what Gymnasium's `reset_model` returns after its `set_state`).
    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError>;

    /// Whether [`Env::snapshot`] and [`Env::restore`] round-trip the full state (every env of
    /// bc3-envs). An env that cannot (one written in Python) returns `false`: a resumed run then
    /// starts a new episode instead of continuing the interrupted one.
    fn restores_state(&self) -> bool {
        true
    }

    /// Steps after which the episode is truncated, if any (1000 for the MuJoCo tasks).
    fn max_episode_steps(&self) -> Option<u32> {
        None
    }

    /// World poses of every body, `[nbody]` (index 0 is the world), for visualisation.
    fn body_poses(&self) -> Vec<BodyPose> {
        Vec::new()
    }

    /// Body names, `[nbody]`, matching [`Env::body_poses`].
    fn body_names(&self) -> Vec<String> {
        Vec::new()
    }

    /// The geoms to draw, attached to bodies of [`Env::body_poses`].
    fn geoms(&self) -> Vec<GeomShape> {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_space_contains_checks_length_and_bounds() {
        let s = BoxSpace::new(vec![-1.0, 0.0], vec![1.0, 2.0]);
        assert!(s.contains(&[0.0, 2.0]));
        assert!(!s.contains(&[0.0, 2.5]));
        assert!(!s.contains(&[0.0]));
        assert!(s.is_bounded());
        assert!(!BoxSpace::unbounded(3).is_bounded());
    }

    #[test]
    #[should_panic(expected = "low > high")]
    fn box_space_rejects_inverted_bounds() {
        BoxSpace::new(vec![1.0], vec![0.0]);
    }
}
