//! `bc3._bc3`, the extension module of the `bc3` Python package (`bc3-py/python/bc3`): bc3-envs'
//! tasks stepped from Python ([`native_env::NativeEnv`]), Python Gymnasium envs driven by bc3's
//! trainer ([`py_env::PyEnv`]), and the agent with its run directory ([`learner::Learner`]).
//! The Python side (`bc3.make`, `bc3.Agent`) holds the Gymnasium and SB3-style API on top.

pub mod callback_hook;
pub mod config;
pub mod learner;
pub mod model_file;
pub mod native_env;
pub mod py_env;

use pyo3::prelude::*;

/// The extension module.
#[pymodule]
fn _bc3(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<native_env::NativeEnv>()?;
    m.add_class::<learner::Learner>()?;
    m.add_function(wrap_pyfunction!(config::resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(native_env::model_file, m)?)?;
    m.add("PRESETS", config::PRESETS.to_vec())?;
    m.add("KNOWN_IDS", bc3_envs::KNOWN_IDS.to_vec())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
