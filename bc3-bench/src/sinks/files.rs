//! The run directory's CSV files: `metrics.csv` (per-update scalars, every `decimate`-th
//! update), `episodes.csv`, `eval.csv` (step, mean, std, every episode's return), and for runs
//! that measure it `bias.csv` (one row per measurement) with `bias-pairs.csv` (every pair).

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use bc3_agents::{BiasReport, Event, EventSink, PairValue};

/// Appends events to the run directory's CSV files (appending, so a resumed run continues
/// them). A write error is reported once on stderr and never stops training.
pub struct FileSink {
    dir: std::path::PathBuf,
    metrics: BufWriter<File>,
    episodes: BufWriter<File>,
    eval: BufWriter<File>,
    decimate: u64,
    failed: bool,
}

fn open(dir: &Path, name: &str, header: &str) -> Result<BufWriter<File>> {
    let path = dir.join(name);
    let fresh = !path.exists();
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let mut w = BufWriter::new(file);
    if fresh {
        writeln!(w, "{header}")?;
    }
    Ok(w)
}

impl FileSink {
    /// Opens (or continues) the CSV files in `dir`; update scalars are kept every `decimate`-th update.
    pub fn new(dir: &Path, decimate: u64) -> Result<Self> {
        Ok(Self {
            dir: dir.to_owned(),
            metrics: open(
                dir,
                "metrics.csv",
                "step,update,critic_loss,actor_loss,alpha_loss,alpha,q_mean,entropy",
            )?,
            episodes: open(dir, "episodes.csv", "step,return,length")?,
            eval: open(dir, "eval.csv", "step,mean,std,returns")?,
            decimate: decimate.max(1),
            failed: false,
        })
    }

    fn write(&mut self, event: &Event) -> std::io::Result<()> {
        let opt = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
        match event {
            Event::Update {
                step,
                update,
                metrics: m,
            } if update % self.decimate == 0 => writeln!(
                self.metrics,
                "{step},{update},{},{},{},{},{},{}",
                m.critic_loss,
                opt(m.actor_loss),
                opt(m.alpha_loss),
                opt(m.alpha),
                m.q_mean,
                opt(m.entropy)
            ),
            Event::Episode { step, ret, len } => writeln!(self.episodes, "{step},{ret},{len}"),
            Event::Evaluation {
                step,
                mean,
                std,
                returns,
            } => {
                let all: Vec<String> = returns.iter().map(f64::to_string).collect();
                writeln!(self.eval, "{step},{mean},{std},{}", all.join(";"))?;
                // Evaluations are rare: make everything so far durable.
                self.flush()
            }
            Event::Bias { step, report } => append_bias(&self.dir, *step, report),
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

/// Every file the sink writes, in the order [`truncate_to_marks`] handles them.
pub const RUN_FILES: [&str; 5] = ["metrics.csv", "episodes.csv", "eval.csv", "bias.csv", "bias-pairs.csv"];

/// Cuts the run files in `dir` back to the lengths a checkpoint recorded (a file it does not
/// name did not exist then and is removed), so that appending after a resume reproduces an
/// uninterrupted run's files byte for byte. Refuses a file shorter than its mark: rows the
/// checkpoint counts on are missing, and appending would leave a gap.
pub fn truncate_to_marks(dir: &Path, marks: &bc3_agents::SinkMarks) -> Result<()> {
    for name in RUN_FILES {
        let path = dir.join(name);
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
                self.dir.display()
            );
        }
    }

    fn sync(&mut self) -> std::result::Result<bc3_agents::SinkMarks, String> {
        let mut marks = bc3_agents::SinkMarks::new();
        for (name, w) in [
            ("metrics.csv", &mut self.metrics),
            ("episodes.csv", &mut self.episodes),
            ("eval.csv", &mut self.eval),
        ] {
            let path = self.dir.join(name);
            let fail = |e: std::io::Error| format!("writing {} failed: {e}", path.display());
            w.flush().map_err(fail)?;
            w.get_ref().sync_data().map_err(fail)?;
            marks.insert(name.to_owned(), w.get_ref().metadata().map_err(fail)?.len());
        }
        // The bias files are written (and synced) whole at each measurement.
        for name in ["bias.csv", "bias-pairs.csv"] {
            if let Ok(meta) = fs::metadata(self.dir.join(name)) {
                marks.insert(name.to_owned(), meta.len());
            }
        }
        Ok(marks)
    }
}

/// One row of `bias.csv`: one measurement (see [`BiasReport`] for each field's meaning). The
/// header is these field names, in this order; [`crate::results`] reads the file back by them.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BiasRecord {
    /// Env step of the measurement.
    pub step: u64,
    /// M.
    pub pairs: usize,
    /// R.
    pub rollouts: usize,
    /// Temperature of the soft return (0: deterministic family).
    pub alpha: f64,
    /// Mean critic estimate.
    pub estimate: f64,
    /// Mean plain discounted return.
    pub true_value: f64,
    /// `estimate - true_value`.
    pub bias: f64,
    /// Mean entropy-augmented return.
    pub soft_true_value: f64,
    /// `estimate - soft_true_value`.
    pub soft_bias: f64,
    /// REDQ's normalised bias (against the soft return), mean over pairs.
    pub normalized_bias_mean: f64,
    /// Its std over pairs.
    pub normalized_bias_std: f64,
    /// Normalised against the plain return, mean over pairs.
    pub plain_normalized_bias_mean: f64,
    /// Its std over pairs.
    pub plain_normalized_bias_std: f64,
    /// Standard error of `true_value`.
    pub true_value_sem: f64,
    /// Standard error of `soft_true_value`.
    pub soft_true_value_sem: f64,
    /// Env steps simulated.
    pub env_steps: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl BiasRecord {
    /// The row of measurement `r` at env step `step`.
    pub fn new(step: u64, r: &BiasReport) -> Self {
        Self {
            step,
            pairs: r.pairs,
            rollouts: r.rollouts,
            alpha: r.alpha,
            estimate: r.estimate,
            true_value: r.true_value,
            bias: r.bias,
            soft_true_value: r.soft_true_value,
            soft_bias: r.soft_bias,
            normalized_bias_mean: r.normalized_bias_mean,
            normalized_bias_std: r.normalized_bias_std,
            plain_normalized_bias_mean: r.plain_normalized_bias_mean,
            plain_normalized_bias_std: r.plain_normalized_bias_std,
            true_value_sem: r.true_value_sem,
            soft_true_value_sem: r.soft_true_value_sem,
            env_steps: r.env_steps,
            seconds: r.seconds,
        }
    }
}

/// One row of `bias-pairs.csv`: one pair of one measurement (fields as [`PairValue`]'s).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BiasPairRecord {
    /// Env step of the measurement.
    pub step: u64,
    /// Replay index of the pair.
    pub index: usize,
    /// Critic estimate.
    pub estimate: f64,
    /// Mean plain return over R rollouts.
    pub true_mean: f64,
    /// Its std.
    pub true_std: f64,
    /// Mean soft return over R rollouts.
    pub soft_mean: f64,
    /// Its std.
    pub soft_std: f64,
}

impl BiasPairRecord {
    /// The row of pair `p` measured at env step `step`.
    pub fn new(step: u64, p: &PairValue) -> Self {
        Self {
            step,
            index: p.index,
            estimate: p.estimate,
            true_mean: p.true_mean,
            true_std: p.true_std,
            soft_mean: p.soft_mean,
            soft_std: p.soft_std,
        }
    }
}

/// Appends serde `rows` to the CSV file `dir/name` (header only when the file is new) and
/// flushes them to disk.
fn append_rows<T: serde::Serialize>(dir: &Path, name: &str, rows: impl IntoIterator<Item = T>) -> std::io::Result<()> {
    let path = dir.join(name);
    let fresh = !path.exists() || fs::metadata(&path)?.len() == 0;
    let file = OpenOptions::new().create(true).append(true).open(&path)?;
    let mut w = csv::WriterBuilder::new().has_headers(fresh).from_writer(file);
    for row in rows {
        w.serialize(row).map_err(std::io::Error::other)?;
    }
    w.flush()?;
    w.get_ref().sync_data()
}

/// Appends one measurement to `dir/bias.csv` and its pairs to `dir/bias-pairs.csv`, durably.
pub fn append_bias(dir: &Path, step: u64, r: &BiasReport) -> std::io::Result<()> {
    append_rows(dir, "bias.csv", [BiasRecord::new(step, r)])?;
    append_rows(
        dir,
        "bias-pairs.csv",
        r.per_pair.iter().map(|p| BiasPairRecord::new(step, p)),
    )
}
