//! SB3's callbacks over the trainer's step hook. At every env step the training thread hands
//! the step and its agent to the thread that called `learn` and waits; that thread runs the
//! Python callback, holding the interpreter only while it runs, then answers go on or stop.
//! While it runs, the agent is lent ([`Lent`]): `predict`, `save` and `num_timesteps` called
//! from the callback (SB3's `EvalCallback`, `CheckpointCallback`) act on the training agent.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

use bc3_agents::{Agent, HookControl, StepHook, StepInfo};

/// One env step, copied for the calling thread.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// Env steps of the run so far, this one included.
    pub step: u64,
    /// `[act_dim]`.
    pub action: Vec<f32>,
    /// The step's reward.
    pub reward: f64,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut (a time limit).
    pub truncated: bool,
    /// The step's observation (the terminal one at an episode end), `[obs_dim]`.
    pub next_obs: Vec<f64>,
    /// What the agent acts on next (the reset's observation at an episode end), `[obs_dim]`.
    pub obs: Vec<f64>,
    /// The ended episode's return and length.
    pub episode: Option<(f64, u32)>,
    /// A native task's diagnostics in Gymnasium's `info` names.
    pub info: Vec<(&'static str, f64)>,
}

/// The training agent, lent while the training thread waits in [`CallbackHook::after_step`].
///
/// Invariant: a `Lent` exists only between the hook posting a request and the calling thread
/// answering it; the training thread, blocked in the hook, does not touch the agent meanwhile,
/// so the pointer is valid and its only user is whoever holds the `Lent` (behind a mutex).
pub struct Lent {
    agent: *mut (dyn Agent + 'static),
    /// Env steps of the run at the step being shown.
    pub step: u64,
}

// SAFETY: `dyn Agent` is `Send`; the pointer moves to the calling thread and is used there only
// while the training thread waits (the invariant above).
unsafe impl Send for Lent {}

impl Lent {
    /// The lent agent.
    pub fn agent(&mut self) -> &mut dyn Agent {
        // SAFETY: valid and exclusive while the `Lent` exists (the invariant above); `&mut self`
        // ties the borrow to this `Lent`, which the mutex holding it serialises.
        unsafe { &mut *self.agent }
    }
}

/// Where the two threads meet.
enum Slot {
    /// Nothing asked.
    Idle,
    /// The training thread waits on this step.
    Asked(StepRecord, Lent),
    /// The calling thread took the request and runs the callback.
    Running,
    /// The callback's answer, for the training thread.
    Answered(Result<HookControl, String>),
}

/// The meeting point of a `learn` with callbacks.
pub struct Exchange {
    slot: Mutex<Slot>,
    changed: Condvar,
}

impl Default for Exchange {
    fn default() -> Self {
        Self {
            slot: Mutex::new(Slot::Idle),
            changed: Condvar::new(),
        }
    }
}

impl Exchange {
    fn slot(&self) -> MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The step the training thread waits on, if one is asked within `timeout` (the calling
    /// thread then owes an [`Exchange::answer`]).
    pub fn next_request(&self, timeout: Duration) -> Option<(StepRecord, Lent)> {
        let slot = self.slot();
        let (mut slot, _) = self
            .changed
            .wait_timeout_while(slot, timeout, |s| !matches!(s, Slot::Asked(..)))
            .unwrap_or_else(|p| p.into_inner());
        match std::mem::replace(&mut *slot, Slot::Running) {
            Slot::Asked(record, lent) => Some((record, lent)),
            other => {
                *slot = other;
                None
            }
        }
    }

    /// Lets the training thread go on with `answer`. The [`Lent`] of the request must be gone.
    pub fn answer(&self, answer: Result<HookControl, String>) {
        *self.slot() = Slot::Answered(answer);
        self.changed.notify_all();
    }
}

/// The trainer's side: posts each step and waits for the answer.
pub struct CallbackHook {
    exchange: std::sync::Arc<Exchange>,
}

impl CallbackHook {
    /// A hook meeting the calling thread at `exchange`.
    pub fn new(exchange: std::sync::Arc<Exchange>) -> Self {
        Self { exchange }
    }
}

impl StepHook for CallbackHook {
    fn after_step(&mut self, info: &StepInfo<'_>, agent: &mut dyn Agent) -> Result<HookControl, String> {
        let record = StepRecord {
            step: info.step,
            action: info.action.to_vec(),
            reward: info.reward,
            terminated: info.terminated,
            truncated: info.truncated,
            next_obs: info.next_obs.to_vec(),
            obs: info.obs.to_vec(),
            episode: info.episode,
            info: info.info.to_vec(),
        };
        let agent: *mut (dyn Agent + '_) = agent;
        // SAFETY: only the trait object's lifetime bound is erased (same pointer, same vtable).
        // The pointer outlives this call in the `Lent` alone, and the calling thread drops that
        // before it answers, which this call waits for below.
        let agent = unsafe { std::mem::transmute::<*mut (dyn Agent + '_), *mut (dyn Agent + 'static)>(agent) };
        let lent = Lent { agent, step: info.step };
        let mut slot = self.exchange.slot();
        *slot = Slot::Asked(record, lent);
        self.exchange.changed.notify_all();
        let mut slot = self
            .exchange
            .changed
            .wait_while(slot, |s| !matches!(s, Slot::Answered(_)))
            .unwrap_or_else(|p| p.into_inner());
        match std::mem::replace(&mut *slot, Slot::Idle) {
            Slot::Answered(answer) => answer,
            _ => unreachable!("wait_while returns on an answer only"),
        }
    }
}
