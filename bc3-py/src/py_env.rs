//! A Gymnasium env written in Python as a [`bc3_core::Env`], so that bc3's one trainer drives
//! it. The interpreter is attached only around the env's own `reset` and `step`; everything
//! else (updates, replay, files) runs detached from it.
//!
//! [`Env`]'s methods cannot carry a Python exception, so a failing call parks it in the shared
//! [`ErrorSlot`] and returns an [`EnvError::External`]; the learner re-raises the parked
//! exception (with its traceback) once the trainer has stopped.

use std::sync::{Arc, Mutex};

use bc3_core::{BoxSpace, Env, EnvError, SimState, Step};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// The first Python exception raised inside a Python env's call, waiting to be re-raised.
#[derive(Clone, Default)]
pub struct ErrorSlot(Arc<Mutex<Option<PyErr>>>);

impl ErrorSlot {
    /// Parks `err` unless an earlier one is waiting (the first cause is the one to report).
    fn park(&self, err: PyErr) {
        let mut slot = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(err);
        }
    }

    /// Whether an exception is waiting.
    fn is_set(&self) -> bool {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).is_some()
    }

    /// The waiting exception, if any, leaving the slot empty.
    pub fn take(&self) -> Option<PyErr> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

/// A Python `gymnasium.Env` with 1-D `Box` observation and action spaces.
pub struct PyEnv {
    /// The Python env object.
    env: Py<PyAny>,
    /// `env.spec.id`, else the class name (what `config.toml` and the CSVs record).
    id: String,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    /// Whether the action space's dtype is float64 (else actions go over as float32).
    act_f64: bool,
    /// Env steps taken, for the error messages.
    steps: u64,
    errors: ErrorSlot,
    /// Receives each step's `info` dict, for the callbacks' `locals["infos"]` (`None`: dropped).
    infos: Option<InfoSlot>,
}

/// The last step's `info` dict of a Python env, shared with the callback hook.
pub type InfoSlot = Arc<Mutex<Option<Py<PyAny>>>>;

impl PyEnv {
    /// Wraps `env` after checking its spaces (1-D bounded `Box` actions, 1-D `Box`
    /// observations); `errors` receives what its calls raise.
    pub fn new(env: &Bound<'_, PyAny>, errors: ErrorSlot) -> PyResult<Self> {
        let id = env_id(env)?;
        let obs = env.getattr("observation_space")?;
        let act = env.getattr("action_space")?;
        let obs_space = box_space(&obs, &id, "observation")?;
        let act_space = box_space(&act, &id, "action")?;
        if !act_space.is_bounded() {
            return Err(PyValueError::new_err(format!(
                "{id}: the action space must have finite bounds (bc3's policies are squashed into them); \
                 wrap the env, e.g. gymnasium.wrappers.RescaleAction(env, -1.0, 1.0), after clipping the bounds"
            )));
        }
        let act_f64 = act.getattr("dtype")?.getattr("name")?.extract::<String>()? == "float64";
        Ok(Self {
            env: env.clone().unbind(),
            id,
            obs_space,
            act_space,
            act_f64,
            steps: 0,
            errors,
            infos: None,
        })
    }

    /// Keeps each step's `info` dict in `slot` from now on.
    pub fn keep_infos(&mut self, slot: InfoSlot) {
        self.infos = Some(slot);
    }

    /// Parks `err` and returns the [`EnvError`] the trainer stops on.
    fn fail(&self, err: PyErr) -> EnvError {
        let message = Python::attach(|py| err.value(py).repr().map(|r| r.to_string()))
            .unwrap_or_else(|_| "a Python exception".into());
        self.errors.park(err);
        EnvError::External {
            env: self.id.clone(),
            message,
        }
    }

    /// `env.reset(seed=seed)`'s observation.
    fn try_reset(&self, seed: Option<u64>) -> PyResult<Vec<f64>> {
        Python::attach(|py| {
            let kwargs = PyDict::new(py);
            kwargs.set_item("seed", seed)?;
            let out = self.env.bind(py).call_method("reset", (), Some(&kwargs))?;
            let tuple = out.cast::<PyTuple>().ok().filter(|t| t.len() == 2).ok_or_else(|| {
                PyTypeError::new_err(format!(
                    "{}: reset() must return (obs, info) (the Gymnasium >= 0.26 API), it returned {}",
                    self.id,
                    describe(&out)
                ))
            })?;
            observation(&tuple.get_item(0)?, &self.obs_space, &self.id, &"reset()")
        })
    }

    /// `env.step(action)` as a [`Step`].
    fn try_step(&self, action: &[f32]) -> PyResult<Step> {
        Python::attach(|py| {
            let array = if self.act_f64 {
                PyArray1::from_vec(py, action.iter().map(|a| f64::from(*a)).collect()).into_any()
            } else {
                PyArray1::from_slice(py, action).into_any()
            };
            let out = self.env.bind(py).call_method1("step", (array,))?;
            let at = StepAt(self.steps);
            let tuple = out.cast::<PyTuple>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "{}: {at} must return (obs, reward, terminated, truncated, info), it returned {}",
                    self.id,
                    describe(&out)
                ))
            })?;
            if tuple.len() == 4 {
                return Err(PyTypeError::new_err(format!(
                    "{}: {at} returned the old 4-tuple (obs, reward, done, info) of gym < 0.26; \
                     bc3 needs Gymnasium's 5-tuple (obs, reward, terminated, truncated, info): \
                     update the env, or wrap it with gymnasium.wrappers.EnvCompatibility / shimmy",
                    self.id
                )));
            }
            if tuple.len() != 5 {
                return Err(PyTypeError::new_err(format!(
                    "{}: {at} must return a 5-tuple (obs, reward, terminated, truncated, info), it returned {} items",
                    self.id,
                    tuple.len()
                )));
            }
            let obs = observation(&tuple.get_item(0)?, &self.obs_space, &self.id, &at)?;
            let reward_item = tuple.get_item(1)?;
            let reward: f64 = reward_item.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "{}: {at} returned reward {}, which is not a number",
                    self.id,
                    describe(&reward_item)
                ))
            })?;
            if !reward.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "{}: {at} returned reward {reward}: rewards must be finite (check the env's reward for \
                     divisions by zero or overflows)",
                    self.id
                )));
            }
            if let Some(slot) = &self.infos {
                *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(tuple.get_item(4)?.unbind());
            }
            Ok(Step {
                obs,
                reward,
                terminated: tuple.get_item(2)?.is_truthy()?,
                truncated: tuple.get_item(3)?.is_truthy()?,
                info: Vec::new(),
            })
        })
    }
}

impl Env for PyEnv {
    fn id(&self) -> &str {
        &self.id
    }

    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        match self.try_reset(seed) {
            Ok(obs) => obs,
            Err(err) => {
                // `reset` cannot fail in the trait: park the error; the next `step` reports it.
                let _ = self.fail(err);
                vec![0.0; self.obs_space.dim()]
            }
        }
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if self.errors.is_set() {
            return Err(EnvError::External {
                env: self.id.clone(),
                message: "an earlier call (reset) raised".into(),
            });
        }
        let step = self.try_step(action).map_err(|e| self.fail(e));
        self.steps += 1;
        step
    }

    fn dt(&self) -> f64 {
        Python::attach(|py| {
            self.env
                .bind(py)
                .getattr("dt")
                .and_then(|d| d.extract::<f64>())
                .unwrap_or(0.0)
        })
    }

    fn snapshot(&self) -> SimState {
        SimState {
            physics: Vec::new(),
            aux: Vec::new(),
            elapsed_steps: 0,
        }
    }

    fn restore(&mut self, _state: &SimState) -> Result<(), EnvError> {
        Err(EnvError::External {
            env: self.id.clone(),
            message: "a Python env's state cannot be restored".into(),
        })
    }

    fn set_qpos_qvel(&mut self, _qpos: &[f64], _qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        Err(EnvError::External {
            env: self.id.clone(),
            message: "a Python env's state cannot be set".into(),
        })
    }

    fn restores_state(&self) -> bool {
        false
    }
}

/// `env.spec.id` when the env was made by `gymnasium.make`, else its class name.
fn env_id(env: &Bound<'_, PyAny>) -> PyResult<String> {
    let unwrapped = env.getattr("unwrapped").unwrap_or_else(|_| env.clone());
    if let Ok(spec) = env.getattr("spec")
        && !spec.is_none()
        && let Ok(id) = spec.getattr("id").and_then(|i| i.extract::<String>())
    {
        return Ok(id);
    }
    unwrapped.get_type().name().map(|n| n.to_string())
}

/// A 1-D `gymnasium.spaces.Box` as a [`BoxSpace`]; anything else is refused with the fix.
fn box_space(space: &Bound<'_, PyAny>, id: &str, what: &str) -> PyResult<BoxSpace> {
    let py = space.py();
    let box_type = py.import("gymnasium.spaces")?.getattr("Box")?;
    if !space.is_instance(&box_type)? {
        let kind = space.get_type().name()?.to_string();
        let fix = if what == "action" {
            "bc3 trains continuous-control agents: it needs a Box action space"
        } else {
            "flatten it first, e.g. gymnasium.wrappers.FlattenObservation(env)"
        };
        return Err(PyTypeError::new_err(format!(
            "{id}: the {what} space is {kind}, bc3 needs a gymnasium.spaces.Box; {fix}"
        )));
    }
    let shape: Vec<usize> = space.getattr("shape")?.extract()?;
    if shape.len() != 1 {
        return Err(PyValueError::new_err(format!(
            "{id}: the {what} space has shape {shape:?}, bc3 needs a 1-D Box; flatten it first, e.g. \
             gymnasium.wrappers.FlattenObservation(env)"
        )));
    }
    let bounds = |name: &str| -> PyResult<Vec<f64>> {
        space
            .getattr(name)?
            .call_method1("astype", ("float64",))?
            .call_method0("tolist")?
            .extract()
    };
    let (low, high) = (bounds("low")?, bounds("high")?);
    if low.iter().zip(&high).any(|(l, h)| l > h || l.is_nan() || h.is_nan()) {
        return Err(PyValueError::new_err(format!(
            "{id}: the {what} space has low > high (or NaN bounds)"
        )));
    }
    Ok(BoxSpace::new(low, high))
}

/// An observation as float64 values, refusing a wrong shape or dtype and NaN or inf.
fn observation(obs: &Bound<'_, PyAny>, space: &BoxSpace, id: &str, at: &dyn std::fmt::Display) -> PyResult<Vec<f64>> {
    let values: Vec<f64> = if let Ok(a) = obs.cast::<PyArray1<f64>>() {
        let a = a.readonly();
        match a.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => a.as_array().to_vec(),
        }
    } else if let Ok(a) = obs.cast::<PyArray1<f32>>() {
        let a = a.readonly();
        a.as_array().iter().map(|v| f64::from(*v)).collect()
    } else {
        let np = obs.py().import("numpy")?;
        let array = np.call_method1("asarray", (obs,))?;
        let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
        if kind != "f" {
            let dtype = array.getattr("dtype")?.str()?.to_string();
            return Err(PyTypeError::new_err(format!(
                "{id}: {at} returned an observation of dtype {dtype}; bc3 needs floating-point observations \
                 (float32 or float64, as the observation space declares): return np.asarray(obs, dtype=np.float32)"
            )));
        }
        let shape: Vec<usize> = array.getattr("shape")?.extract()?;
        if shape != [space.dim()] {
            return Err(shape_error(id, at, &shape, space.dim()));
        }
        array
            .call_method1("astype", ("float64",))?
            .call_method0("tolist")?
            .extract()?
    };
    if let Ok(a) = obs.cast::<numpy::PyUntypedArray>()
        && a.shape() != [space.dim()]
    {
        return Err(shape_error(id, at, a.shape(), space.dim()));
    }
    if values.len() != space.dim() {
        return Err(shape_error(id, at, &[values.len()], space.dim()));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{id}: {at} returned an observation with {v} at index {i}: observations must be finite \
             (check the env's dynamics, or clip the observation)"
        )));
    }
    Ok(values)
}

/// The error for an observation of the wrong shape.
fn shape_error(id: &str, at: &dyn std::fmt::Display, got: &[usize], dim: usize) -> PyErr {
    PyValueError::new_err(format!(
        "{id}: {at} returned an observation of shape {got:?}, the observation space says ({dim},)"
    ))
}

/// "step() at env step N" for error messages, formatted only when one is raised.
struct StepAt(u64);

impl std::fmt::Display for StepAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "step() at env step {}", self.0)
    }
}

/// A short description of a returned value for error messages: its type and repr.
fn describe(value: &Bound<'_, PyAny>) -> String {
    let kind = value.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string());
    let repr = value.repr().map_or_else(|_| "?".into(), |r| r.to_string());
    let repr: String = repr.chars().take(80).collect();
    format!("a {kind} ({repr})")
}
