//! What the trainer reports, as typed events fanned out to sinks (files, Rerun, tests).

use bc3_core::{BodyPose, GeomShape};

use crate::agent::UpdateMetrics;
use crate::bias::BiasReport;
use crate::checkpoint::SinkMarks;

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
    /// One deterministic episode recorded as body poses (every `video_every` env steps).
    Rollout {
        /// Env steps of training so far.
        step: u64,
        /// The recorded episode.
        rollout: Rollout,
    },
    /// A measurement of the critic's estimation bias (every `bias_every` env steps).
    Bias {
        /// Env steps so far.
        step: u64,
        /// What was measured.
        report: BiasReport,
    },
    /// Throughput since the previous report.
    Throughput {
        /// Env steps so far.
        step: u64,
        /// Env steps per wall-clock second.
        steps_per_s: f64,
    },
}

/// A recorded episode of the deterministic policy, for 3-D viewers.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Body names, `[nbody]` (body 0 is the world).
    pub body_names: Vec<String>,
    /// The geoms to draw, attached to bodies.
    pub geoms: Vec<GeomShape>,
    /// World poses, `[T + 1][nbody]`: the reset state, then after every step.
    pub frames: Vec<Vec<BodyPose>>,
    /// Seconds of simulated time per frame.
    pub dt: f64,
    /// Undiscounted return of the episode.
    pub ret: f64,
}

/// Receives events; a sink never stops training.
pub trait EventSink {
    /// Handles one event.
    fn emit(&mut self, event: &Event);

    /// Makes everything emitted so far durable and says how far each of the sink's files
    /// reaches (`file name -> bytes`). The trainer calls it right before each checkpoint and
    /// stores the marks in it, so that a resumed run first cuts the files back to them and its
    /// files then equal an uninterrupted run's. Sinks without files keep the default.
    fn sync(&mut self) -> Result<SinkMarks, String> {
        Ok(SinkMarks::new())
    }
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

/// Fans each event out to several borrowed sinks (files, viewer, progress bar); a sync
/// collects every sink's file marks.
pub struct Fanout<'a>(pub Vec<&'a mut dyn EventSink>);

impl EventSink for Fanout<'_> {
    fn emit(&mut self, event: &Event) {
        for sink in self.0.iter_mut() {
            sink.emit(event);
        }
    }

    fn sync(&mut self) -> Result<SinkMarks, String> {
        let mut marks = SinkMarks::new();
        for sink in self.0.iter_mut() {
            marks.extend(sink.sync()?);
        }
        Ok(marks)
    }
}
