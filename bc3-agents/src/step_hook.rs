//! A per-step hook into the trainer: code outside the loop (a Python callback, a test) sees each
//! env step with the agent lent to it, and can stop the run there, as Stable-Baselines3's
//! `BaseCallback.on_step` can.

use crate::agent::Agent;

/// What one env step did, as a [`StepHook`] sees it (after the transition is stored and, at an
/// episode end, after the env was reset).
#[derive(Debug, Clone, Copy)]
pub struct StepInfo<'s> {
    /// Env steps of the run so far, this one included.
    pub step: u64,
    /// The action taken, `[act_dim]`.
    pub action: &'s [f32],
    /// The step's reward.
    pub reward: f64,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut (a time limit).
    pub truncated: bool,
    /// The step's observation, `[obs_dim]` (the terminal one at an episode end).
    pub next_obs: &'s [f64],
    /// The observation the agent acts on next, `[obs_dim]`: `next_obs`, or the reset's at an
    /// episode end.
    pub obs: &'s [f64],
    /// The ended episode's return and length, at an episode end.
    pub episode: Option<(f64, u32)>,
    /// The env's per-step diagnostics in Gymnasium's `info` names (empty for a Python env,
    /// whose `info` dict the bridge keeps itself).
    pub info: &'s [(&'static str, f64)],
}

impl StepInfo<'_> {
    /// The episode ended (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Whether training goes on after a hook.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HookControl {
    /// Go on.
    Continue,
    /// Stop before this step's updates: the trainer writes its checkpoint and returns
    /// [`crate::TrainError::StoppedByHook`].
    Stop,
}

/// Called by the trainer after every env step, with the agent lent to it (to act, save or read
/// its state; what it changes is what the run continues with).
pub trait StepHook: Send {
    /// Sees one step. An `Err` ends training at once with [`crate::TrainError::Hook`], no
    /// checkpoint written (the last one stays as it was).
    fn after_step(&mut self, info: &StepInfo<'_>, agent: &mut dyn Agent) -> Result<HookControl, String>;
}

impl<F> StepHook for F
where
    F: FnMut(&StepInfo<'_>, &mut dyn Agent) -> Result<HookControl, String> + Send,
{
    fn after_step(&mut self, info: &StepInfo<'_>, agent: &mut dyn Agent) -> Result<HookControl, String> {
        self(info, agent)
    }
}
