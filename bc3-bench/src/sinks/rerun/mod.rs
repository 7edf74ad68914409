//! The Rerun sink: every scalar under `train/...`, `eval/...`, `bias/...` on the timelines
//! `env_step` (and `update` for update scalars), and recorded rollouts as 3-D body poses under
//! `rollout/<body>` on a `rollout_step` timeline, sent column-wise.
//!
//! Every mode writes the run directory's `run.rrd`: a gRPC stream to a dead port accepts every
//! call and loses the data at flush, so the file is the record and the stream only the view.
//! Anything started here binds 127.0.0.1.

mod blueprint;
mod geometry;
mod viewer;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use bc3_agents::{Event, EventSink, Rollout};

use crate::run_dir::RunDir;
use rerun::sink::{FileSink as RrdFileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};

pub use viewer::RerunMode;

/// Streams training events into a Rerun recording; a failing viewer never stops training.
pub struct RerunSink {
    rec: RecordingStream,
    path: PathBuf,
    decimate: u64,
    geoms_logged: bool,
}

impl RerunSink {
    /// Opens the recording: always `dir/run.rrd`, plus the viewer `mode` asks for. Returns
    /// `None` for [`RerunMode::Off`].
    pub fn new(mode: &RerunMode, dir: &RunDir, recording_name: &str, decimate: u64) -> Result<Option<Self>> {
        let path = dir.recording();
        if *mode == RerunMode::Off {
            return Ok(None);
        }
        let stream_to = viewer::stream_target(mode, &path);
        // Appending to an existing recording (a resumed run) is not possible: keep the old one.
        if path.exists() {
            let mut i = 1;
            let old = loop {
                let p = dir.file(&format!("run.{i}.rrd"));
                if !p.exists() {
                    break p;
                }
                i += 1;
            };
            std::fs::rename(&path, &old).with_context(|| format!("keeping {}", path.display()))?;
        }
        let file = RrdFileSink::new(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut sinks: Vec<Box<dyn LogSink>> = vec![Box::new(file)];
        if let Some(uri) = &stream_to {
            sinks.push(Box::new(GrpcSink::new(uri.clone())));
        }
        let rec = RecordingStreamBuilder::new("bc3")
            .recording_name(recording_name)
            .set_sinks(sinks)
            .context("starting the Rerun recording")?;
        if let Some(uri) = &stream_to {
            eprintln!("rerun: streaming to {uri} and recording to {}", path.display());
        }
        blueprint::blueprint()
            .send(&rec, Default::default())
            .context("sending the Rerun blueprint")?;
        rec.log_static("rollout", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(Some(Self {
            rec,
            path,
            decimate: decimate.max(1),
            geoms_logged: false,
        }))
    }

    /// The recording file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn scalar(&self, entity: &str, value: f64) -> Result<()> {
        if value.is_finite() {
            self.rec.log(entity, &rerun::Scalars::single(value))?;
        }
        Ok(())
    }

    fn write(&mut self, event: &Event) -> Result<()> {
        match event {
            Event::Update { step, update, metrics } if update % self.decimate == 0 => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.rec.set_time_sequence("update", *update as i64);
                for (name, value) in metrics.scalars() {
                    self.scalar(&format!("train/{name}"), value)?;
                }
            }
            Event::Episode { step, ret, len } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("train/episode_return", *ret)?;
                self.scalar("train/episode_length", f64::from(*len))?;
            }
            Event::Evaluation { step, mean, std, .. } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("eval/mean_return", *mean)?;
                self.scalar("eval/std_return", *std)?;
            }
            Event::Throughput { step, steps_per_s } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("train/steps_per_s", *steps_per_s)?;
            }
            Event::Bias { step, report } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("bias/estimate", report.estimate)?;
                self.scalar("bias/true_value", report.true_value)?;
                self.scalar("bias/bias", report.bias)?;
                self.scalar("bias/normalized_bias", report.normalized_bias_mean)?;
                self.scalar("bias/soft_true_value", report.soft_true_value)?;
                self.scalar("bias/soft_bias", report.soft_bias)?;
                self.scalar("bias/mean_estimate", report.mean_estimate)?;
                self.scalar("bias/mean_bias", report.mean_bias)?;
                self.scalar("bias/member_std", report.member_std)?;
            }
            Event::Rollout { step, rollout } => self.rollout(*step, rollout)?,
            _ => {}
        }
        Ok(())
    }

    /// Logs the geoms once (static, in body frames) and the episode's body poses as columns.
    fn rollout(&mut self, step: u64, r: &Rollout) -> Result<()> {
        if r.frames.is_empty() {
            return Ok(());
        }
        let name = |b: usize| -> String {
            let n = r.body_names.get(b).cloned().unwrap_or_else(|| format!("body{b}"));
            if n.is_empty() { format!("body{b}") } else { n }
        };
        if !self.geoms_logged {
            self.geoms_logged = true;
            for g in &r.geoms {
                geometry::log_geom(&self.rec, &format!("rollout/{}/{}", name(g.body), g.name), g)?;
            }
        }
        let frames = r.frames.len();
        for b in 0..r.frames[0].len() {
            let entity = format!("rollout/{}", name(b));
            let translations: Vec<[f32; 3]> = r.frames.iter().map(|f| f[b].pos.map(|v| v as f32)).collect();
            let quats: Vec<rerun::Quaternion> = r
                .frames
                .iter()
                .map(|f| rerun::Quaternion::from_wxyz(f[b].quat.map(|v| v as f32)))
                .collect();
            let columns = rerun::Transform3D::update_fields()
                .with_many_translation(translations)
                .with_many_quaternion(quats)
                .columns_of_unit_batches()?;
            self.rec.send_columns(
                entity,
                [
                    TimeColumn::new_sequence("rollout_step", 0..frames as i64),
                    TimeColumn::new_sequence("env_step", std::iter::repeat_n(step as i64, frames)),
                ],
                columns,
            )?;
        }
        self.rec.set_time_sequence("env_step", step as i64);
        self.scalar("eval/rollout_return", r.ret)?;
        Ok(())
    }

    /// Flushes to the file (and the viewer, for at most a few seconds).
    pub fn finish(&self) {
        if let Err(e) = self.rec.flush_with_timeout(Duration::from_secs(10)) {
            eprintln!(
                "rerun: flushing the stream failed ({e}); {} is complete",
                self.path.display()
            );
        }
    }
}

impl Drop for RerunSink {
    fn drop(&mut self) {
        self.finish();
    }
}

impl EventSink for RerunSink {
    fn emit(&mut self, event: &Event) {
        if let Err(e) = self.write(event) {
            eprintln!("rerun: logging failed ({e}); training goes on");
        }
    }
}
