//! `bc3._bc3.Learner`: one agent, its run directory and its env (a task of bc3-envs, stepped
//! natively, or a Python Gymnasium env through [`PyEnv`]), trained by bc3's one trainer through
//! [`bc3_bench::session::train_session`], the code `bc3-bench train` runs.
//!
//! `learn` trains on a worker thread detached from the interpreter while the calling thread
//! polls Python's signal handlers every 20 ms: Ctrl-C (or the SIGTERM handler the Python side
//! installs) sets the trainer's stop flag, the trainer writes its checkpoint at the next step
//! boundary, and the handler's exception is raised after that. The session's warnings (a
//! resume on another build) reach Python's `warnings` module on the calling thread, where a
//! notebook shows them; an exception an env raised is raised, even from the run's last reset.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use bc3_agents::{Agent, AgentBuilder, Checkpoint, HookControl, Provenance, RunConfig};
use bc3_bench::session::{
    RerunMode, RunDir, RunLock, SessionOptions, Stopped, panic_message, this_build, train_session, with_threads,
};
use bc3_core::{BoxSpace, Env, NamedTensor, device_by_name, write_atomic};
use bc3_envs::{EnvOptions, make};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyException, PyRuntimeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::callback_hook::{CallbackHook, Exchange, Lent, StepRecord};
use crate::model_file::SavedModel;
use crate::py_env::{ErrorSlot, InfoSlot, PyEnv};

/// Where a learner's transitions come from.
enum EnvSource {
    /// A task of bc3-envs, built natively (no Python in the loop).
    Native {
        /// Directory of the model XMLs.
        assets: PathBuf,
    },
    /// Python Gymnasium envs: one to train on, one to evaluate on.
    Python { env: Py<PyAny>, eval_env: Py<PyAny> },
    /// None (a model loaded without an env): `predict` only.
    Detached,
}

impl EnvSource {
    /// A Python env (evaluated on `eval_env`, else on the same object), else the native task
    /// read from `assets`, else none.
    fn new(env: Option<Py<PyAny>>, eval_env: Option<Py<PyAny>>, assets: Option<PathBuf>) -> Self {
        match (env, eval_env, assets) {
            (Some(env), Some(eval_env), _) => Self::Python { env, eval_env },
            (Some(env), None, _) => {
                let eval_env = Python::attach(|py| env.clone_ref(py));
                Self::Python { env, eval_env }
            }
            (None, _, Some(assets)) => Self::Native { assets },
            (None, _, None) => Self::Detached,
        }
    }
}

/// Everything a learner holds between calls.
struct LearnerState {
    run: RunConfig,
    run_dir: Option<PathBuf>,
    agent: Box<dyn Agent>,
    source: EnvSource,
    device: String,
    threads: usize,
    obs_dim: usize,
    action_space: BoxSpace,
    /// Env steps trained so far (from the run directory's checkpoint or the last `learn`).
    steps: u64,
    /// What produced the model file this learner was loaded from (`None`: not loaded).
    saved_by: Option<Provenance>,
}

/// Issues `message` through Python's `warnings` module (a `UserWarning`), which raises when the
/// user's filters turn warnings into errors.
fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    let text = std::ffi::CString::new(message.replace('\0', " ")).map_err(value_error)?;
    PyErr::warn(py, &py.get_type::<PyUserWarning>(), &text, 1)
}

/// An agent with its run: `learn`, `predict`, `save`, `load`.
#[pyclass(module = "bc3._bc3")]
pub struct Learner {
    state: Mutex<LearnerState>,
    /// The training agent while a `learn`'s callback runs (the state is locked by that `learn`).
    borrowed: Mutex<Option<Borrowed>>,
}

/// What a callback's calls reach while `learn` holds the state: the lent agent and copies of
/// what `save` and `predict` need.
struct Borrowed {
    lent: Lent,
    run: RunConfig,
    obs_dim: usize,
    action_space: BoxSpace,
}

/// The learner's state, or the agent lent to a running callback.
enum Access<'l> {
    /// No `learn` runs: the state itself.
    Own(MutexGuard<'l, LearnerState>),
    /// A `learn`'s callback runs: the lent agent (the guard holds `Some`).
    Lent(MutexGuard<'l, Option<Borrowed>>),
}

impl Access<'_> {
    fn borrowed(&mut self) -> &mut Borrowed {
        match self {
            Access::Lent(guard) => guard.as_mut().expect("Access::Lent holds Some"),
            Access::Own(_) => unreachable!("borrowed() on Access::Own"),
        }
    }

    fn agent(&mut self) -> &mut dyn Agent {
        match self {
            Access::Own(state) => state.agent.as_mut(),
            Access::Lent(_) => self.borrowed().lent.agent(),
        }
    }

    fn steps(&mut self) -> u64 {
        match self {
            Access::Own(state) => state.steps,
            Access::Lent(_) => self.borrowed().lent.step,
        }
    }

    fn obs_dim(&mut self) -> usize {
        match self {
            Access::Own(state) => state.obs_dim,
            Access::Lent(_) => self.borrowed().obs_dim,
        }
    }

    fn action_space(&mut self) -> BoxSpace {
        match self {
            Access::Own(state) => state.action_space.clone(),
            Access::Lent(_) => self.borrowed().action_space.clone(),
        }
    }

    fn run(&mut self) -> RunConfig {
        match self {
            Access::Own(state) => state.run.clone(),
            Access::Lent(_) => self.borrowed().run.clone(),
        }
    }
}

/// A Python `ValueError` from any displayable error.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A Python `RuntimeError` from an error chain.
fn runtime_error(e: &anyhow::Error) -> PyErr {
    PyRuntimeError::new_err(format!("{e:#}"))
}

impl Learner {
    /// The learner's state, or a `RuntimeError` while another Python thread holds it (a `learn`
    /// in progress): waiting for it with the interpreter attached would stall that `learn`,
    /// whose env calls need the interpreter.
    fn lock(&self) -> PyResult<MutexGuard<'_, LearnerState>> {
        match self.state.try_lock() {
            Ok(guard) => Ok(guard),
            Err(std::sync::TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => Err(PyRuntimeError::new_err(
                "this agent is busy in another thread (learn is running): call it again after learn returns",
            )),
        }
    }

    /// [`Learner::lock`], or while a `learn`'s callback runs, the agent it lends (from any
    /// Python thread; a second caller meanwhile gets the busy error, never a second borrow).
    fn access(&self) -> PyResult<Access<'_>> {
        match self.state.try_lock() {
            Ok(guard) => Ok(Access::Own(guard)),
            Err(std::sync::TryLockError::Poisoned(p)) => Ok(Access::Own(p.into_inner())),
            Err(std::sync::TryLockError::WouldBlock) => match self.borrowed.try_lock() {
                Ok(guard) if guard.is_some() => Ok(Access::Lent(guard)),
                _ => Err(PyRuntimeError::new_err(
                    "this agent is busy in another thread (learn is running, or another call uses \
                     the agent its callback lends): call it again after learn returns",
                )),
            },
        }
    }
}

/// The env's dimensions and id, checking a Python env's spaces.
fn dimensions(source: &EnvSource, run: &RunConfig) -> PyResult<(usize, BoxSpace, Option<String>)> {
    Python::attach(|py| match source {
        EnvSource::Native { assets } => {
            let env = make(&run.env, &native_options(assets)).map_err(value_error)?;
            Ok((env.observation_space().dim(), env.action_space().clone(), None))
        }
        EnvSource::Python { env, .. } => {
            let env = PyEnv::new(env.bind(py), ErrorSlot::default())?;
            Ok((
                env.observation_space().dim(),
                env.action_space().clone(),
                Some(env.id().to_owned()),
            ))
        }
        EnvSource::Detached => Err(PyValueError::new_err("no env")),
    })
}

/// Runs `callback` on one step record (see [`Learner::learn`]): its truthiness, or its exception.
fn call_callback(py: Python<'_>, callback: &Py<PyAny>, record: &StepRecord, infos: &InfoSlot) -> PyResult<bool> {
    let info = match infos.lock().unwrap_or_else(|p| p.into_inner()).take() {
        Some(info) => info.into_bound(py),
        None => {
            let dict = PyDict::new(py);
            for (name, value) in &record.info {
                dict.set_item(name, value)?;
            }
            dict.into_any()
        }
    };
    let args = (
        record.step,
        PyArray1::from_slice(py, &record.action),
        record.reward,
        record.terminated,
        record.truncated,
        PyArray1::from_slice(py, &record.next_obs),
        PyArray1::from_slice(py, &record.obs),
        record.episode,
        info,
    );
    callback.bind(py).call1(args)?.is_truthy()
}

fn native_options(assets: &Path) -> EnvOptions {
    EnvOptions {
        assets_dir: Some(assets.to_owned()),
        max_episode_steps: None,
    }
}

/// Refuses what a Python env cannot do.
fn check_python_env_config(run: &RunConfig) -> PyResult<()> {
    if run.trainer.bias_every > 0 || run.trainer.keep_states {
        return Err(PyValueError::new_err(
            "trainer.bias_every / trainer.keep_states need simulator snapshots, which a Python env cannot give: \
             measure the bias on a task of bc3-envs (pass its name as env), or set trainer.bias_every = 0",
        ));
    }
    Ok(())
}

#[pymethods]
impl Learner {
    /// A learner for the resolved config `config_toml`, writing into `run_dir`. `env` is a
    /// Python Gymnasium env (with `eval_env` to evaluate on), or `None` for the config's task,
    /// built natively from `assets_dir`. A run directory holding a checkpoint is picked up:
    /// the agent starts from it, and `learn` continues it.
    #[new]
    #[pyo3(signature = (config_toml, run_dir, env=None, eval_env=None, assets_dir=None, device="flex", threads=0))]
    fn new(
        config_toml: &str,
        run_dir: PathBuf,
        env: Option<Py<PyAny>>,
        eval_env: Option<Py<PyAny>>,
        assets_dir: Option<PathBuf>,
        device: &str,
        threads: usize,
    ) -> PyResult<Self> {
        let mut run: RunConfig = toml::from_str(config_toml).map_err(value_error)?;
        let source = EnvSource::new(env, eval_env, assets_dir);
        if matches!(source, EnvSource::Detached) {
            return Err(PyValueError::new_err("give env, or assets_dir for a native task"));
        }
        let (obs_dim, action_space, python_id) = dimensions(&source, &run)?;
        if let Some(id) = python_id {
            run.env = id;
            check_python_env_config(&run)?;
        }
        // Its warnings are about `total_steps`, which `learn` sets: `learn` issues them.
        run.validate().map_err(PyValueError::new_err)?;
        let dev = device_by_name(device).map_err(value_error)?;
        let mut agent = AgentBuilder::new(run.agent.clone())
            .build(obs_dim, &action_space, run.trainer.seed, &dev)
            .map_err(value_error)?;
        let dir = RunDir::new(&run_dir);
        let mut steps = 0;
        if dir.has_checkpoint() {
            let checkpoint = Checkpoint::load(&dir.checkpoint()).map_err(value_error)?;
            agent.load_state(&checkpoint.agent).map_err(|e| {
                PyValueError::new_err(format!(
                    "{} holds another run ({e}): pass another out= or name=, or delete it",
                    run_dir.display()
                ))
            })?;
            steps = checkpoint.state.step;
        }
        Ok(Self {
            state: Mutex::new(LearnerState {
                run,
                run_dir: Some(run_dir),
                agent,
                source,
                device: device.to_owned(),
                threads,
                obs_dim,
                action_space,
                steps,
                saved_by: None,
            }),
            borrowed: Mutex::new(None),
        })
    }

    /// Trains until the run has `total_steps` env steps (a run directory holding a checkpoint
    /// continues from it). Returns `{steps, updates, final_eval, run_dir}`.
    ///
    /// `callback(step, action, reward, terminated, truncated, next_obs, obs, episode, info)`,
    /// if given, runs on this thread after every env step while training waits (`episode` is
    /// `(return, length)` at an episode end, else `None`; `info` the env's dict); the agent's
    /// methods work from inside it. A false return stops training there (`stopped_by_callback`
    /// in the result), an exception stops it and is raised, the last checkpoint left as it was;
    /// a signal's exception (KeyboardInterrupt) from inside it stops with a checkpoint first,
    /// as Ctrl-C between callbacks does.
    #[pyo3(signature = (total_steps, progress_bar=true, rerun="save", callback=None))]
    fn learn<'py>(
        &self,
        py: Python<'py>,
        total_steps: u64,
        progress_bar: bool,
        rerun: &str,
        callback: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mut guard = self.lock()?;
        let state = &mut *guard;
        let run_dir = state
            .run_dir
            .clone()
            .ok_or_else(|| PyValueError::new_err("this agent has no run directory"))?;
        let rerun: RerunMode = rerun.parse().map_err(PyValueError::new_err)?;
        let mut run = state.run.clone();
        run.trainer.total_steps = total_steps;
        for warning in run.validate().map_err(PyValueError::new_err)? {
            warn(py, &warning)?;
        }
        std::fs::create_dir_all(run_dir.join("checkpoints"))
            .map_err(|e| PyRuntimeError::new_err(format!("creating {}: {e}", run_dir.display())))?;
        let _lock = RunLock::acquire(&run_dir).map_err(|e| runtime_error(&e))?;
        let dir = RunDir::new(&run_dir);
        let resume = dir.has_checkpoint();
        if !resume {
            // A resumed run's config is written by the session once the checkpoint's settings won.
            let toml = toml::to_string_pretty(&run).map_err(value_error)?;
            write_atomic(&dir.config(), toml.as_bytes()).map_err(value_error)?;
        }
        let device = device_by_name(&state.device).map_err(value_error)?;
        let errors = ErrorSlot::default();
        let infos = InfoSlot::default();
        let exchange = callback.as_ref().map(|_| Arc::new(Exchange::default()));
        let (mut env, mut eval_env): (Box<dyn Env>, Box<dyn Env>) = match &state.source {
            EnvSource::Native { assets } => {
                let options = native_options(assets);
                (
                    make(&run.env, &options).map_err(value_error)?,
                    make(&run.env, &options).map_err(value_error)?,
                )
            }
            EnvSource::Python { env, eval_env } => {
                let mut env = PyEnv::new(env.bind(py), errors.clone())?;
                if callback.is_some() {
                    env.keep_infos(Arc::clone(&infos));
                }
                (Box::new(env), Box::new(PyEnv::new(eval_env.bind(py), errors.clone())?))
            }
            EnvSource::Detached => {
                return Err(PyValueError::new_err(
                    "this agent was loaded without an env: pass env= to bc3.Agent.load to train it",
                ));
            }
        };
        let env_factory: Option<bc3_bench::session::EnvFactory> = match &state.source {
            EnvSource::Native { assets } => {
                let (id, options) = (run.env.clone(), native_options(assets));
                Some(Box::new(move || make(&id, &options).map_err(|e| e.to_string())))
            }
            _ => None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        // Warnings from the training thread, issued on this one (which holds the interpreter).
        let warnings: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = Arc::clone(&warnings);
        let options = SessionOptions {
            resume,
            rerun,
            progress: progress_bar,
            metrics_every: bc3_agents::Trainer::default_metrics_every(&device),
            stop: Arc::clone(&stop),
            env_factory,
            warn: Some(Box::new(move |w| {
                sink.lock().unwrap_or_else(|p| p.into_inner()).push(w)
            })),
            step_hook: exchange
                .as_ref()
                .map(|e| Box::new(CallbackHook::new(Arc::clone(e))) as Box<dyn bc3_agents::StepHook>),
        };
        // What a callback's calls see while this learn holds the state.
        let lend = |lent: Lent| Borrowed {
            lent,
            run: run.clone(),
            obs_dim: state.obs_dim,
            action_space: state.action_space.clone(),
        };
        // The callback's own exception, raised in place of the trainer's error.
        let mut callback_error: Option<PyErr> = None;
        let threads = state.threads;
        let agent = state.agent.as_mut();
        let (outcome, signal) = std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                with_threads(threads, || {
                    // The training thread keeps one Python thread state for the whole session
                    // (attached once, then detached): each env call then only takes the GIL,
                    // instead of creating and destroying a thread state per call (~20 us).
                    Python::attach(|py| {
                        py.detach(|| train_session(&dir, &run, agent, env.as_mut(), eval_env.as_mut(), options))
                    })
                })
            });
            let mut signal: Option<PyErr> = None;
            let issue_warnings = |py: Python<'_>, signal: &mut Option<PyErr>| {
                let pending = std::mem::take(&mut *warnings.lock().unwrap_or_else(|p| p.into_inner()));
                for w in pending {
                    // A filter that makes warnings errors stops the run like a signal does.
                    if let Err(e) = warn(py, &w)
                        && signal.is_none()
                    {
                        stop.store(true, Ordering::SeqCst);
                        *signal = Some(e);
                    }
                }
            };
            while !worker.is_finished() {
                let poll = Duration::from_millis(20);
                let request = match &exchange {
                    Some(exchange) => py.detach(|| exchange.next_request(poll)),
                    None => {
                        py.detach(|| std::thread::sleep(poll));
                        None
                    }
                };
                if let (Some((record, lent)), Some(exchange), Some(callback)) = (request, &exchange, &callback) {
                    // A signal that came since the last poll stops the run at this step, with
                    // its checkpoint, as without callbacks; the callback does not run then.
                    if signal.is_none()
                        && let Err(e) = py.check_signals()
                    {
                        stop.store(true, Ordering::SeqCst);
                        signal = Some(e);
                    }
                    let answer = if signal.is_some() {
                        Ok(HookControl::Continue)
                    } else {
                        let borrowed = lend(lent);
                        py.detach(|| *self.borrowed.lock().unwrap_or_else(|p| p.into_inner()) = Some(borrowed));
                        // A panic in the callback's calls (PyO3 resumes it here) must not leave
                        // the training thread waiting: it is caught, answered, and raised.
                        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            call_callback(py, callback, &record, &infos)
                        }));
                        // The lent agent is given back (waiting, detached, for a predict in
                        // flight on another thread) before the training thread goes on.
                        py.detach(|| *self.borrowed.lock().unwrap_or_else(|p| p.into_inner()) = None);
                        match result {
                            Ok(Ok(true)) => Ok(HookControl::Continue),
                            Ok(Ok(false)) => Ok(HookControl::Stop),
                            // KeyboardInterrupt, SystemExit, the SIGTERM handler's exception: a
                            // signal's handler ran inside the callback; stop with a checkpoint.
                            Ok(Err(e)) if !e.is_instance_of::<PyException>(py) => {
                                stop.store(true, Ordering::SeqCst);
                                signal = Some(e);
                                Ok(HookControl::Continue)
                            }
                            Ok(Err(e)) => {
                                let message = e.to_string();
                                callback_error = Some(e);
                                Err(format!("the callback raised {message}"))
                            }
                            Err(payload) => {
                                let message = format!("the callback panicked: {}", panic_message(payload.as_ref()));
                                callback_error = Some(PyRuntimeError::new_err(message.clone()));
                                Err(message)
                            }
                        }
                    };
                    exchange.answer(answer);
                }
                issue_warnings(py, &mut signal);
                if signal.is_none()
                    && let Err(e) = py.check_signals()
                {
                    stop.store(true, Ordering::SeqCst);
                    signal = Some(e);
                }
            }
            let outcome = worker.join().unwrap_or_else(|payload| {
                Err(anyhow::anyhow!(
                    "the training thread panicked: {}",
                    panic_message(payload.as_ref())
                ))
            });
            issue_warnings(py, &mut signal);
            (outcome, signal)
        });
        drop(env);
        drop(eval_env);
        let outcome = match outcome {
            Ok(outcome) => outcome,
            Err(e) => {
                // The callback's or the env's own exception first (with its traceback), then a
                // signal's.
                if let Some(err) = callback_error {
                    state.steps = Checkpoint::load(&dir.checkpoint()).map_or(state.steps, |c| c.state.step);
                    return Err(err);
                }
                if let Some(err) = errors.take() {
                    return Err(err);
                }
                if e.downcast_ref::<Stopped>().is_some()
                    && let Some(signal) = signal
                {
                    state.steps = Checkpoint::load(&dir.checkpoint()).map_or(state.steps, |c| c.state.step);
                    return Err(signal);
                }
                return Err(runtime_error(&e));
            }
        };
        // An env's exception after its last step (the final reset, parked by the env since
        // `reset` cannot fail in the trait): the run's files are written; raise it all the same.
        if let Some(err) = errors.take() {
            state.run = run;
            state.steps = outcome.summary.steps;
            return Err(err);
        }
        // A signal that came after the last step: the run is complete, raise it anyway.
        if let Some(signal) = signal {
            return Err(signal);
        }
        state.run = run;
        state.steps = outcome.summary.steps;
        let out = PyDict::new(py);
        out.set_item("steps", outcome.summary.steps)?;
        out.set_item("updates", outcome.summary.updates)?;
        out.set_item("final_eval", outcome.final_eval)?;
        out.set_item("evaluations", outcome.summary.evaluations.clone())?;
        out.set_item("run_dir", run_dir)?;
        out.set_item("recording", outcome.recording)?;
        out.set_item("stopped_by_callback", outcome.stopped_by_hook)?;
        Ok(out)
    }

    /// Actions for `obs`, `[n, obs_dim]` float64 -> `[n, act_dim]` float32, within the action
    /// bounds: the policy's mean (`deterministic`) or a sample from it.
    #[pyo3(signature = (obs, deterministic=true))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f64>,
        deterministic: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut access = self.access()?;
        let shape = obs.shape().to_vec();
        let obs_dim = access.obs_dim();
        if shape[1] != obs_dim {
            return Err(PyValueError::new_err(format!(
                "predict: observations have {} values, the agent was trained on {obs_dim}",
                shape[1]
            )));
        }
        let rows: Vec<Vec<f64>> = obs.as_array().rows().into_iter().map(|r| r.to_vec()).collect();
        if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!("predict: the observation holds {v}")));
        }
        let act_dim = access.action_space().dim();
        // The policy runs detached from the interpreter.
        let agent = access.agent();
        let actions: Vec<f32> = py.detach(|| rows.iter().flat_map(|row| agent.act(row, !deterministic)).collect());
        Ok(PyArray1::from_vec(py, actions).reshape([shape[0], act_dim])?.into_any())
    }

    /// Writes the agent (config, spaces, weights, optimiser and RNG state; no replay buffer)
    /// to `path` atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let mut access = self.access()?;
        SavedModel {
            run: access.run(),
            obs_dim: access.obs_dim(),
            action_space: access.action_space(),
            agent: access.agent().save_state(),
            provenance: Provenance::current(&this_build()),
        }
        .save(&path)
        .map_err(value_error)
    }

    /// A learner from a file [`Learner::save`] wrote. With an env (Python, or `None` with
    /// `assets_dir` for the saved task) it can train again, into `run_dir`.
    #[staticmethod]
    #[pyo3(signature = (path, run_dir=None, env=None, eval_env=None, assets_dir=None, device="flex", threads=0))]
    fn load(
        path: PathBuf,
        run_dir: Option<PathBuf>,
        env: Option<Py<PyAny>>,
        eval_env: Option<Py<PyAny>>,
        assets_dir: Option<PathBuf>,
        device: &str,
        threads: usize,
    ) -> PyResult<Self> {
        let model = SavedModel::load(&path).map_err(value_error)?;
        let mut run = model.run;
        let source = EnvSource::new(env, eval_env, assets_dir);
        if !matches!(source, EnvSource::Detached) {
            let (obs_dim, space, python_id) = dimensions(&source, &run)?;
            if obs_dim != model.obs_dim || space != model.action_space {
                return Err(PyValueError::new_err(format!(
                    "{}: the model was trained on observations of {} values and actions in {:?}..{:?}; \
                     this env has {obs_dim} and {:?}..{:?}",
                    path.display(),
                    model.obs_dim,
                    model.action_space.low,
                    model.action_space.high,
                    space.low,
                    space.high
                )));
            }
            if let Some(id) = python_id {
                run.env = id;
                check_python_env_config(&run)?;
            }
        }
        let dev = device_by_name(device).map_err(value_error)?;
        let mut agent = AgentBuilder::new(run.agent.clone())
            .build(model.obs_dim, &model.action_space, run.trainer.seed, &dev)
            .map_err(value_error)?;
        agent
            .load_state(&model.agent)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        Ok(Self {
            state: Mutex::new(LearnerState {
                run,
                run_dir,
                agent,
                source,
                device: device.to_owned(),
                threads,
                obs_dim: model.obs_dim,
                action_space: model.action_space,
                steps: 0,
                saved_by: Some(model.provenance),
            }),
            borrowed: Mutex::new(None),
        })
    }

    /// The actor's (`actor.*`) and online critics' (`critic.*`) parameters: name -> float32
    /// array of the parameter's shape (burn's `Linear` weights are `[in, out]`).
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let tensors = self.access()?.agent().named_tensors();
        let out = PyDict::new(py);
        for t in tensors {
            out.set_item(&t.name, PyArray1::from_vec(py, t.data).reshape(t.shape)?)?;
        }
        Ok(out)
    }

    /// Sets the parameters given as `(name, shape, values)` (names and shapes as `parameters`
    /// gives them); the others, the target networks and the optimisers' moments stay. A refused
    /// call (an unknown name, a wrong shape, a non-finite value) changes nothing.
    fn set_parameters(&self, tensors: Vec<(String, Vec<usize>, PyReadonlyArray1<'_, f32>)>) -> PyResult<()> {
        let tensors: Vec<NamedTensor> = tensors
            .into_iter()
            .map(|(name, shape, values)| NamedTensor {
                name,
                shape,
                data: values.as_array().to_vec(),
            })
            .collect();
        self.access()?
            .agent()
            .load_named_tensors(&tensors)
            .map_err(|e| PyValueError::new_err(format!("set_parameters: {e}")))
    }

    /// Env steps trained so far.
    #[getter]
    fn num_timesteps(&self) -> PyResult<u64> {
        Ok(self.access()?.steps())
    }

    /// The resolved run config, as TOML.
    #[getter]
    fn config_toml(&self) -> PyResult<String> {
        toml::to_string_pretty(&self.lock()?.run).map_err(value_error)
    }

    /// What produced the model file this learner was loaded from, as TOML (build commit,
    /// kernel code path, CPU; `unknown` fields for a format-1 file); `None` when not loaded.
    #[getter]
    fn saved_by_toml(&self) -> PyResult<Option<String>> {
        let state = self.lock()?;
        state
            .saved_by
            .as_ref()
            .map(|p| toml::to_string(p).map_err(value_error))
            .transpose()
    }

    /// The run directory, if any.
    #[getter]
    fn run_dir(&self) -> PyResult<Option<PathBuf>> {
        Ok(self.lock()?.run_dir.clone())
    }

    /// Gradient updates done.
    #[getter]
    fn updates(&self) -> PyResult<u64> {
        Ok(self.access()?.agent().updates())
    }
}
