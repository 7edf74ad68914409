//! Where a training step's time goes: wall-clock timers around the loop's phases that cost one
//! thread-local flag read when off (the default).
//!
//! The trainer and the agents wrap each phase in [`time`]; `bc3-bench bench train` turns the
//! timers on for its thread ([`enable`]), runs, and reads the totals ([`take`]). The phases do
//! not nest, so their sum is the time the loop spent in them. Timers are per thread: parallel
//! tests never see each other's totals. On asynchronous (GPU) backends a phase's time is the
//! time to enqueue its work unless it reads a value back.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

/// One part of a training step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Choosing the action to take in the env (policy forward, exploration noise).
    Act,
    /// The simulator's step (and reset at episode ends).
    EnvStep,
    /// Storing the transition.
    BufferPush,
    /// Drawing the mini-batches (indices and gathering rows into tensors).
    BufferSample,
    /// The Bellman target: next actions and the target critics, without autodiff.
    TargetValues,
    /// The critics' forward pass, loss and backward pass.
    CriticForwardBackward,
    /// The actor's loss (through the frozen critics) and backward pass.
    ActorForwardBackward,
    /// The entropy temperature's loss and backward pass.
    Temperature,
    /// Every Adam step (critics, actor, temperature).
    Optimiser,
    /// Polyak averaging of the target networks (and the actor's no-autodiff copy).
    TargetUpdate,
    /// Periodic evaluation episodes.
    Evaluation,
    /// Writing events to the sinks (files, Rerun).
    Sinks,
    /// Everything else periodic: bias measurements, rollout videos.
    Periodic,
}

impl Phase {
    /// Every phase, in the order of a step.
    pub const ALL: [Phase; 13] = [
        Phase::Act,
        Phase::EnvStep,
        Phase::BufferPush,
        Phase::BufferSample,
        Phase::TargetValues,
        Phase::CriticForwardBackward,
        Phase::ActorForwardBackward,
        Phase::Temperature,
        Phase::Optimiser,
        Phase::TargetUpdate,
        Phase::Evaluation,
        Phase::Sinks,
        Phase::Periodic,
    ];

    /// A short snake_case name (table and CSV column).
    pub fn name(self) -> &'static str {
        match self {
            Phase::Act => "act",
            Phase::EnvStep => "env_step",
            Phase::BufferPush => "buffer_push",
            Phase::BufferSample => "buffer_sample",
            Phase::TargetValues => "target_values",
            Phase::CriticForwardBackward => "critic_fwd_bwd",
            Phase::ActorForwardBackward => "actor_fwd_bwd",
            Phase::Temperature => "temperature",
            Phase::Optimiser => "optimiser",
            Phase::TargetUpdate => "target_update",
            Phase::Evaluation => "evaluation",
            Phase::Sinks => "sinks",
            Phase::Periodic => "periodic",
        }
    }

    fn index(self) -> usize {
        Phase::ALL.iter().position(|p| *p == self).expect("listed")
    }
}

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(false) };
    static TOTALS: RefCell<[Duration; Phase::ALL.len()]> = const { RefCell::new([Duration::ZERO; Phase::ALL.len()]) };
}

/// Turns this thread's timers on or off (off by default).
pub fn enable(on: bool) {
    ENABLED.with(|e| e.set(on));
}

/// This thread's totals per phase since the last [`take`], which resets them.
pub fn take() -> Vec<(Phase, Duration)> {
    TOTALS.with(|t| {
        let totals = std::mem::take(&mut *t.borrow_mut());
        Phase::ALL.iter().copied().zip(totals).collect()
    })
}

/// Times the rest of the scope as `phase` (when this thread's timers are on).
#[must_use = "the phase is timed until the guard is dropped"]
pub struct PhaseGuard(Option<(Phase, Instant)>);

impl Drop for PhaseGuard {
    fn drop(&mut self) {
        if let Some((phase, start)) = self.0.take() {
            let elapsed = start.elapsed();
            TOTALS.with(|t| t.borrow_mut()[phase.index()] += elapsed);
        }
    }
}

/// Starts timing `phase` until the returned guard is dropped: `let _t = phase::time(Phase::Act);`.
#[inline]
pub fn time(phase: Phase) -> PhaseGuard {
    PhaseGuard(ENABLED.with(Cell::get).then(|| (phase, Instant::now())))
}

/// Runs `f` timed as `phase`.
#[inline]
pub fn timed<T>(phase: Phase, f: impl FnOnce() -> T) -> T {
    let _guard = time(phase);
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timers_count_only_when_enabled_and_only_on_their_thread() {
        let _ = take();
        timed(Phase::Act, || std::thread::sleep(Duration::from_millis(5)));
        assert!(take().iter().all(|(_, d)| d.is_zero()), "off by default");
        enable(true);
        timed(Phase::EnvStep, || std::thread::sleep(Duration::from_millis(20)));
        {
            let _t = time(Phase::Optimiser);
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::spawn(|| {
            enable(true);
            timed(Phase::EnvStep, || std::thread::sleep(Duration::from_millis(50)));
        })
        .join()
        .unwrap();
        let totals = take();
        enable(false);
        let get = |p: Phase| totals.iter().find(|(q, _)| *q == p).unwrap().1;
        assert!(get(Phase::EnvStep) >= Duration::from_millis(20));
        assert!(
            get(Phase::EnvStep) < Duration::from_millis(50),
            "another thread's time leaked in"
        );
        assert!(get(Phase::Optimiser) >= Duration::from_millis(5));
        assert!(get(Phase::Act).is_zero());
        assert!(take().iter().all(|(_, d)| d.is_zero()), "take resets");
    }
}
