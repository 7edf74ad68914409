//! Gymnasium's `Wrapper`: an env around another that changes a few methods and forwards the
//! rest. Implement [`Wrapper::inner`] and [`Wrapper::inner_mut`], override what differs, and
//! the blanket impl makes the type an [`Env`].
//!
//! A type has both traits' methods under the same names: where both traits are imported, call
//! a concrete wrapper's methods through one of them (`Env::reset(&mut w, None)`).

use crate::env::{BodyPose, BoxSpace, Env, EnvError, GeomShape, SimState, Step};

/// An env that forwards every [`Env`] method to `inner` unless it overrides it.
pub trait Wrapper: Send {
    /// The wrapped env's type.
    type Inner: Env + ?Sized;

    /// The wrapped env.
    fn inner(&self) -> &Self::Inner;

    /// The wrapped env, mutably.
    fn inner_mut(&mut self) -> &mut Self::Inner;

    /// See [`Env::id`].
    fn id(&self) -> &str {
        self.inner().id()
    }
    /// See [`Env::observation_space`].
    fn observation_space(&self) -> &BoxSpace {
        self.inner().observation_space()
    }
    /// See [`Env::action_space`].
    fn action_space(&self) -> &BoxSpace {
        self.inner().action_space()
    }
    /// See [`Env::reset`].
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.inner_mut().reset(seed)
    }
    /// See [`Env::step`].
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.inner_mut().step(action)
    }
    /// See [`Env::step_f64`].
    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        self.inner_mut().step_f64(action)
    }
    /// See [`Env::dt`].
    fn dt(&self) -> f64 {
        self.inner().dt()
    }
    /// See [`Env::snapshot`].
    fn snapshot(&self) -> SimState {
        self.inner().snapshot()
    }
    /// See [`Env::restore`].
    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        self.inner_mut().restore(state)
    }
    /// See [`Env::set_qpos_qvel`].
    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner_mut().set_qpos_qvel(qpos, qvel)
    }
    /// See [`Env::restores_state`].
    fn restores_state(&self) -> bool {
        self.inner().restores_state()
    }
    /// See [`Env::max_episode_steps`].
    fn max_episode_steps(&self) -> Option<u32> {
        self.inner().max_episode_steps()
    }
    /// See [`Env::body_poses`].
    fn body_poses(&self) -> Vec<BodyPose> {
        self.inner().body_poses()
    }
    /// See [`Env::body_names`].
    fn body_names(&self) -> Vec<String> {
        self.inner().body_names()
    }
    /// See [`Env::geoms`].
    fn geoms(&self) -> Vec<GeomShape> {
        self.inner().geoms()
    }
}

impl<W: Wrapper> Env for W {
    fn id(&self) -> &str {
        Wrapper::id(self)
    }
    fn observation_space(&self) -> &BoxSpace {
        Wrapper::observation_space(self)
    }
    fn action_space(&self) -> &BoxSpace {
        Wrapper::action_space(self)
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        Wrapper::reset(self, seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        Wrapper::step(self, action)
    }
    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        Wrapper::step_f64(self, action)
    }
    fn dt(&self) -> f64 {
        Wrapper::dt(self)
    }
    fn snapshot(&self) -> SimState {
        Wrapper::snapshot(self)
    }
    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        Wrapper::restore(self, state)
    }
    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        Wrapper::set_qpos_qvel(self, qpos, qvel)
    }
    fn restores_state(&self) -> bool {
        Wrapper::restores_state(self)
    }
    fn max_episode_steps(&self) -> Option<u32> {
        Wrapper::max_episode_steps(self)
    }
    fn body_poses(&self) -> Vec<BodyPose> {
        Wrapper::body_poses(self)
    }
    fn body_names(&self) -> Vec<String> {
        Wrapper::body_names(self)
    }
    fn geoms(&self) -> Vec<GeomShape> {
        Wrapper::geoms(self)
    }
}

/// A boxed env (`Box<dyn Env>`, what `bc3_envs::make` returns) is an env.
impl<E: Env + ?Sized> Wrapper for Box<E> {
    type Inner = E;
    fn inner(&self) -> &E {
        self
    }
    fn inner_mut(&mut self) -> &mut E {
        self
    }
}
