//! The terminal progress bar of `train`: steps, steps/s, last evaluation, ETA (hidden when
//! stderr is not a terminal, off with `--quiet`).

use bc3_agents::{Event, EventSink};
use indicatif::{ProgressBar, ProgressStyle};

/// Drives an indicatif bar from training events.
pub struct ProgressSink {
    bar: ProgressBar,
}

impl ProgressSink {
    /// A bar for a run of `total` env steps that has done `done` already (resume).
    pub fn new(total: u64, done: u64) -> Self {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}")
                .expect("a valid template"),
        );
        bar.set_position(done);
        bar.reset_eta();
        Self { bar }
    }

    /// Leaves the bar in place with its final state.
    pub fn finish(&self) {
        self.bar.finish();
    }
}

impl EventSink for ProgressSink {
    fn emit(&mut self, event: &Event) {
        match event {
            Event::Update { step, .. } | Event::Episode { step, .. } => self.bar.set_position(*step),
            Event::Evaluation { step, mean, .. } => {
                self.bar.set_position(*step);
                self.bar.set_message(format!("last eval {mean:.1}"));
            }
            Event::Bias { step, report } => {
                self.bar.set_position(*step);
                self.bar.println(format!(
                    "step {step}: critic estimate {:.2} (mean of critics {:.2}), true value {:.2}, bias {:+.2} ({:.0} s)",
                    report.estimate, report.mean_estimate, report.true_value, report.bias, report.seconds
                ));
            }
            Event::Throughput { .. } | Event::Rollout { .. } => {}
        }
    }
}
