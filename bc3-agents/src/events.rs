//! What the trainer reports, as typed events fanned out to sinks (files, Rerun, tests).

use crate::agent::UpdateMetrics;

/// One thing that happened during training.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A gradient update's scalars.
    Update {
        /// Env steps so far.
        step: u64,
        /// Updates so far.
        update: u64,
        /// The scalars.
        metrics: UpdateMetrics,
    },
    /// A training episode ended.
    Episode {
        /// Env steps so far.
        step: u64,
        /// Undiscounted return.
        ret: f64,
        /// Length in steps.
        len: u32,
    },
    /// A deterministic evaluation on the separate env.
    Evaluation {
        /// Env steps so far.
        step: u64,
        /// Mean return.
        mean: f64,
        /// Std of the returns.
        std: f64,
        /// Every episode's return.
        returns: Vec<f64>,
    },
    /// Throughput since the previous report.
    Throughput {
        /// Env steps so far.
        step: u64,
        /// Env steps per wall-clock second.
        steps_per_s: f64,
    },
}

/// Receives events; a sink never stops training.
pub trait EventSink {
    /// Handles one event.
    fn emit(&mut self, event: &Event);
}

/// Keeps every event (tests, small runs).
#[derive(Debug, Default)]
pub struct MemorySink {
    /// Events in order.
    pub events: Vec<Event>,
}

impl EventSink for MemorySink {
    fn emit(&mut self, event: &Event) {
        self.events.push(event.clone());
    }
}

impl MemorySink {
    /// The evaluations' `(step, mean)`.
    pub fn evaluations(&self) -> Vec<(u64, f64)> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Evaluation { step, mean, .. } => Some((*step, *mean)),
                _ => None,
            })
            .collect()
    }
}

/// Fans one event out to several sinks.
impl EventSink for Vec<Box<dyn EventSink>> {
    fn emit(&mut self, event: &Event) {
        for sink in self.iter_mut() {
            sink.emit(event);
        }
    }
}
