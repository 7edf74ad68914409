//! Gymnasium's `TimeLimit`: `truncated` (never `terminated`) once `max_episode_steps` elapsed.

use bc3_core::{Env, EnvError, SimState, Step, Wrapper};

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
}

impl<E: Env> Wrapper for TimeLimit<E> {
    type Inner = E;
    fn inner(&self) -> &E {
        &self.inner
    }
    fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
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
    fn max_episode_steps(&self) -> Option<u32> {
        Some(self.max_episode_steps)
    }
}
