//! `bc3._bc3.NativeEnv`: a task of bc3-envs stepped from Python. `bc3.make` wraps it in a
//! `gymnasium.Env` that draws the reset noise from Gymnasium's `np_random` and hands the start
//! state to [`NativeEnv::set_state`], so that on one seed both envs start from the same state.

use std::path::PathBuf;
use std::sync::Mutex;

use bc3_core::{Env, Step};
use bc3_envs::{EnvOptions, make};
use numpy::{PyArray1, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// One env of bc3-envs with its time limit, as `make(id)` builds it.
#[pyclass(module = "bc3._bc3")]
pub struct NativeEnv {
    /// The env; Python's borrow rules give each call exclusive access (`get_mut`), the mutex
    /// only makes the object shareable between Python threads.
    env: Mutex<Box<dyn Env>>,
}

impl NativeEnv {
    fn env(&self) -> std::sync::MutexGuard<'_, Box<dyn Env>> {
        self.env.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn env_mut(&mut self) -> &mut Box<dyn Env> {
        self.env.get_mut().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl NativeEnv {
    /// Builds task `id` reading the model XMLs from `assets_dir`.
    #[new]
    #[pyo3(signature = (id, assets_dir, max_episode_steps=None))]
    fn new(id: &str, assets_dir: PathBuf, max_episode_steps: Option<u32>) -> PyResult<Self> {
        let options = EnvOptions {
            assets_dir: Some(assets_dir),
            max_episode_steps,
        };
        let env = make(id, &options).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self { env: Mutex::new(env) })
    }

    /// Observation width.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env().observation_space().dim()
    }

    /// Observation bounds `(low, high)`, float64 lists (infinite for the MuJoCo tasks).
    #[getter]
    fn observation_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let env = self.env();
        let s = env.observation_space();
        (s.low.clone(), s.high.clone())
    }

    /// Action bounds `(low, high)`, float64 lists (float32 values, as Gymnasium casts them).
    #[getter]
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let env = self.env();
        let s = env.action_space();
        (s.low.clone(), s.high.clone())
    }

    /// The registered time limit.
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        self.env().max_episode_steps()
    }

    /// Simulated seconds per step.
    #[getter]
    fn dt(&self) -> f64 {
        self.env().dt()
    }

    /// Starts an episode (time-limit counter at 0) at `qpos`, `qvel` and returns the first
    /// observation, `[obs_dim]` float64.
    fn reset_to<'py>(
        &mut self,
        py: Python<'py>,
        qpos: Vec<f64>,
        qvel: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let env = self.env_mut();
        env.reset(Some(0));
        let obs = env
            .set_qpos_qvel(&qpos, &qvel)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyArray1::from_vec(py, obs))
    }

    /// One step with a float32 or float64 action `[act_dim]`, applied at its precision:
    /// `(obs, reward, terminated, truncated, info)` as Gymnasium's `step` returns them.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let step = if let Ok(a) = action.extract::<PyReadonlyArray1<'py, f32>>() {
            let a = contiguous(a.as_slice(), a.len())?;
            let env = self.env_mut();
            py.detach(|| env.step(&a))
        } else if let Ok(a) = action.extract::<PyReadonlyArray1<'py, f64>>() {
            let a = contiguous(a.as_slice(), a.len())?;
            let env = self.env_mut();
            py.detach(|| env.step_f64(&a))
        } else {
            return Err(PyTypeError::new_err(
                "the action must be a 1-D float32 or float64 numpy array (np.asarray(action, dtype=np.float32))",
            ));
        }
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
        step_tuple(py, step)
    }
}

/// A numpy slice as an owned vector (a strided view is copied element by element).
fn contiguous<T: Copy>(slice: Result<&[T], numpy::AsSliceError>, len: usize) -> PyResult<Vec<T>> {
    slice
        .map(<[T]>::to_vec)
        .map_err(|_| PyRuntimeError::new_err(format!("the action array (length {len}) is not contiguous")))
}

/// `(obs, reward, terminated, truncated, info)` with `info` holding the step's named terms.
fn step_tuple<'py>(py: Python<'py>, step: Step) -> PyResult<Bound<'py, PyAny>> {
    let info = PyDict::new(py);
    for (name, value) in &step.info {
        info.set_item(*name, *value)?;
    }
    let obs = PyArray1::from_vec(py, step.obs);
    (obs, step.reward, step.terminated, step.truncated, info)
        .into_pyobject(py)
        .map(|t| t.into_any())
}

/// The model XML of MuJoCo task `id` under the assets directory (`None` for Pendulum-v1):
/// the file whose `qpos0` is Gymnasium's `init_qpos`.
#[pyfunction]
pub fn model_file(id: &str) -> Option<&'static str> {
    bc3_envs::mujoco_model(id).map(|(file, _)| file)
}
