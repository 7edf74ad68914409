//! Gymnasium's `TimeLimit`: `truncated` (never `terminated`) once `max_episode_steps` elapsed.

use bc3_core::{BodyPose, BoxSpace, Env, EnvError, GeomShape, SimState, Step};

/// Wraps an env and truncates its episodes after `max_episode_steps` steps.
#[derive(Debug)]
pub struct TimeLimit<E> {
    inner: E,
    max_episode_steps: u32,
    elapsed: u32,
}

impl<E: Env> TimeLimit<E> {
    /// Truncates `inner` after `max_episode_steps` steps.
    pub fn new(inner: E, max_episode_steps: u32) -> Self {
        Self {
            inner,
            max_episode_steps,
            elapsed: 0,
        }
    }

    /// Steps since the last reset.
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed
    }

    /// Counts one step, truncating at the limit.
    fn count(&mut self, mut step: Step) -> Step {
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps {
            step.truncated = true;
        }
        step
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }
}

impl<E: Env> Env for TimeLimit<E> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn observation_space(&self) -> &BoxSpace {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &BoxSpace {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.elapsed = 0;
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let step = self.inner.step(action)?;
        Ok(self.count(step))
    }
    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let step = self.inner.step_f64(action)?;
        Ok(self.count(step))
    }
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    fn snapshot(&self) -> SimState {
        SimState {
            elapsed_steps: self.elapsed,
            ..self.inner.snapshot()
        }
    }
    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        self.inner.restore(state)?;
        self.elapsed = state.elapsed_steps;
        Ok(())
    }
    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        self.inner.set_qpos_qvel(qpos, qvel)
    }
    fn max_episode_steps(&self) -> Option<u32> {
        Some(self.max_episode_steps)
    }
    fn body_poses(&self) -> Vec<BodyPose> {
        self.inner.body_poses()
    }
    fn body_names(&self) -> Vec<String> {
        self.inner.body_names()
    }
    fn geoms(&self) -> Vec<GeomShape> {
        self.inner.geoms()
    }
}
