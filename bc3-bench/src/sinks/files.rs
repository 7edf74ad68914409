//! The run directory's CSV files, each row a serde struct written by the `csv` crate:
//! `metrics.csv` ([`UpdateStamp`] then [`bc3_agents::UpdateMetrics`], every `decimate`-th update), `episodes.csv` ([`EpisodeRow`]),
//! `eval.csv` ([`EvalRow`]), and for runs that measure it `bias.csv` (a [`BiasReport`] per
//! measurement) with `bias-pairs.csv` (a [`bc3_agents::PairValue`] per pair).

use std::fs::{self, File, OpenOptions};
use std::path::Path;

use anyhow::{Context, Result};
use bc3_agents::{BiasReport, Event, EventSink};
use serde::{Deserialize, Serialize};

use crate::run_dir::RunDir;

/// The leading columns of a `metrics.csv` row; the update's [`bc3_agents::UpdateMetrics`] follow (empty
/// cells where a family has none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateStamp {
    /// Env step.
    pub step: u64,
    /// Updates done.
    pub update: u64,
}

/// One row of `episodes.csv`: a finished training episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Env step at its end.
    pub step: u64,
    /// Undiscounted return.
    #[serde(rename = "return")]
    pub ret: f64,
    /// Steps.
    pub length: u32,
}

/// One row of `eval.csv`: an evaluation of the deterministic policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Env step.
    pub step: u64,
    /// Mean return over the episodes.
    pub mean: f64,
    /// Their std (ddof 0).
    pub std: f64,
    /// Every episode's return, `;`-separated.
    pub returns: String,
}

/// An appending CSV writer on one run file.
type Rows = csv::Writer<File>;

/// Appends events to the run directory's CSV files (appending, so a resumed run continues
/// them). A write error is reported once on stderr and never stops training.
pub struct FileSink {
    dir: RunDir,
    metrics: Rows,
    episodes: Rows,
    eval: Rows,
    decimate: u64,
    failed: bool,
}

/// Opens `path` for appending rows; the header goes in only when the file is new or empty.
fn open(path: &Path) -> Result<Rows> {
    let fresh = fs::metadata(path).map_or(true, |m| m.len() == 0);
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    Ok(csv::WriterBuilder::new().has_headers(fresh).from_writer(file))
}

impl FileSink {
    /// Opens (or continues) the CSV files of `dir`; update scalars are kept every `decimate`-th update.
    pub fn new(dir: &RunDir, decimate: u64) -> Result<Self> {
        Ok(Self {
            dir: dir.clone(),
            metrics: open(&dir.file(RunDir::METRICS))?,
            episodes: open(&dir.file(RunDir::EPISODES))?,
            eval: open(&dir.file(RunDir::EVAL))?,
            decimate: decimate.max(1),
            failed: false,
        })
    }

    fn write(&mut self, event: &Event) -> csv::Result<()> {
        match event {
            Event::Update {
                step,
                update,
                metrics: m,
            } if update % self.decimate == 0 => {
                let stamp = UpdateStamp {
                    step: *step,
                    update: *update,
                };
                self.metrics.serialize((stamp, m))
            }
            Event::Episode { step, ret, len } => self.episodes.serialize(EpisodeRow {
                step: *step,
                ret: *ret,
                length: *len,
            }),
            Event::Evaluation {
                step,
                mean,
                std,
                returns,
            } => {
                let returns: Vec<String> = returns.iter().map(f64::to_string).collect();
                self.eval.serialize(EvalRow {
                    step: *step,
                    mean: *mean,
                    std: *std,
                    returns: returns.join(";"),
                })?;
                // Evaluations are rare: make everything so far durable.
                Ok(self.flush()?)
            }
            Event::Bias { report, .. } => Ok(append_bias(self.dir.path(), report)?),
            _ => Ok(()),
        }
    }

    /// Flushes every file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.metrics.flush()?;
        self.episodes.flush()?;
        self.eval.flush()
    }
}

/// Cuts the run files in `dir` back to the lengths a checkpoint recorded (a file it does not
/// name did not exist then and is removed), so that appending after a resume reproduces an
/// uninterrupted run's files byte for byte. Refuses a file shorter than its mark: rows the
/// checkpoint counts on are missing, and appending would leave a gap.
pub fn truncate_to_marks(dir: &RunDir, marks: &bc3_agents::SinkMarks) -> Result<()> {
    for name in RunDir::CSV_FILES {
        let path = dir.file(name);
        match (marks.get(name), path.exists()) {
            (Some(&len), true) => {
                let file = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .with_context(|| format!("opening {} to resume", path.display()))?;
                let now = file.metadata()?.len();
                anyhow::ensure!(
                    now >= len,
                    "{} holds {now} bytes but the checkpoint recorded {len}: rows written before the checkpoint \
                     are missing, so the run cannot continue it consistently (start the run again with --force)",
                    path.display()
                );
                file.set_len(len)
                    .with_context(|| format!("truncating {}", path.display()))?;
                file.sync_all()?;
            }
            (Some(&len), false) => anyhow::ensure!(
                len == 0,
                "{} is missing but the checkpoint recorded {len} bytes of it: start the run again with --force",
                path.display()
            ),
            (None, true) => fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?,
            (None, false) => {}
        }
    }
    Ok(())
}

impl EventSink for FileSink {
    fn emit(&mut self, event: &Event) {
        if let Err(e) = self.write(event)
            && !self.failed
        {
            self.failed = true;
            eprintln!(
                "warning: writing the run's CSV files in {} failed ({e}); training goes on until the next checkpoint",
                self.dir.path().display()
            );
        }
    }

    fn sync(&mut self) -> std::result::Result<bc3_agents::SinkMarks, String> {
        let mut marks = bc3_agents::SinkMarks::new();
        for (name, w) in [
            (RunDir::METRICS, &mut self.metrics),
            (RunDir::EPISODES, &mut self.episodes),
            (RunDir::EVAL, &mut self.eval),
        ] {
            let path = self.dir.file(name);
            let fail = |e: std::io::Error| format!("writing {} failed: {e}", path.display());
            w.flush().map_err(fail)?;
            w.get_ref().sync_data().map_err(fail)?;
            marks.insert(name.to_owned(), w.get_ref().metadata().map_err(fail)?.len());
        }
        // The bias files are written (and synced) whole at each measurement.
        for name in [RunDir::BIAS, RunDir::BIAS_PAIRS] {
            if let Ok(meta) = fs::metadata(self.dir.file(name)) {
                marks.insert(name.to_owned(), meta.len());
            }
        }
        Ok(marks)
    }
}

/// Appends serde `rows` to the CSV file `dir/name` (header only when the file is new) and
/// flushes them to disk. A file begun by an older bc3 with other columns keeps its header: the
/// rows are written in its columns (new ones dropped, missing ones empty), so the file stays one
/// table and append-only, and a resumed run's length marks stay valid.
fn append_rows<T: Serialize>(dir: &Path, name: &str, rows: impl IntoIterator<Item = T>) -> std::io::Result<()> {
    let path = dir.join(name);
    let fresh = !path.exists() || fs::metadata(&path)?.len() == 0;
    let existing = if fresh {
        None
    } else {
        let mut reader = csv::Reader::from_path(&path).map_err(std::io::Error::other)?;
        Some(reader.headers().map_err(std::io::Error::other)?.clone())
    };
    let file = OpenOptions::new().create(true).append(true).open(&path)?;
    let mut w = csv::WriterBuilder::new().has_headers(fresh).from_writer(file);
    for row in rows {
        match &existing {
            None => w.serialize(row).map_err(std::io::Error::other)?,
            Some(header) => w
                .write_record(&in_columns(&row, header)?)
                .map_err(std::io::Error::other)?,
        }
    }
    w.flush()?;
    w.get_ref().sync_data()
}

/// `row`'s fields in the columns of `header` (by name; empty where `row` has no such field).
fn in_columns<T: Serialize>(row: &T, header: &csv::StringRecord) -> std::io::Result<csv::StringRecord> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(row).map_err(std::io::Error::other)?;
    let bytes = w.into_inner().map_err(|e| std::io::Error::other(e.to_string()))?;
    let mut r = csv::Reader::from_reader(bytes.as_slice());
    let names = r.headers().map_err(std::io::Error::other)?.clone();
    let values = r
        .records()
        .next()
        .transpose()
        .map_err(std::io::Error::other)?
        .unwrap_or_default();
    if names == *header {
        return Ok(values);
    }
    Ok(header
        .iter()
        .map(|col| {
            names
                .iter()
                .position(|n| n == col)
                .and_then(|i| values.get(i))
                .unwrap_or("")
        })
        .collect())
}

/// Appends one measurement to `dir/bias.csv` and its pairs to `dir/bias-pairs.csv`, durably.
pub fn append_bias(dir: &Path, r: &BiasReport) -> std::io::Result<()> {
    append_rows(dir, RunDir::BIAS, [r])?;
    append_rows(dir, RunDir::BIAS_PAIRS, &r.per_pair)
}

#[cfg(test)]
mod column_tests {
    use super::*;

    #[derive(Serialize)]
    struct New {
        a: u32,
        b: f64,
        c: &'static str,
    }

    #[test]
    fn rows_follow_an_older_files_columns() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("t.csv"), "c,a,gone\nx,1,9\n").unwrap();
        append_rows(dir.path(), "t.csv", [New { a: 2, b: 0.5, c: "y" }]).unwrap();
        let text = std::fs::read_to_string(dir.path().join("t.csv")).unwrap();
        assert_eq!(text, "c,a,gone\nx,1,9\ny,2,\n");
        // A new file gets this version's header.
        append_rows(dir.path(), "u.csv", [New { a: 3, b: 1.5, c: "z" }]).unwrap();
        let text = std::fs::read_to_string(dir.path().join("u.csv")).unwrap();
        assert_eq!(text, "a,b,c\n3,1.5,z\n");
    }
}
