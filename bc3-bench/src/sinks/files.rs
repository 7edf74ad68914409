//! The run directory's CSV files: `metrics.csv` (per-update scalars, every `decimate`-th
//! update), `episodes.csv`, `eval.csv` (step, mean, std, every episode's return), and for runs
//! that measure it `bias.csv` (one row per measurement) with `bias-pairs.csv` (every pair).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use bc3_agents::{BiasReport, Event, EventSink};

use crate::results::BIAS_HEADER;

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

impl EventSink for FileSink {
    fn emit(&mut self, event: &Event) {
        if let Err(e) = self.write(event)
            && !self.failed
        {
            self.failed = true;
            eprintln!("warning: writing the run's CSV files failed ({e}); training goes on");
        }
    }
}

/// Appends one measurement to `dir/bias.csv` and its pairs to `dir/bias-pairs.csv`, durably.
pub fn append_bias(dir: &Path, step: u64, r: &BiasReport) -> std::io::Result<()> {
    let mut w = open_io(dir, "bias.csv", BIAS_HEADER)?;
    writeln!(
        w,
        "{step},{},{},{},{},{},{},{},{},{},{},{}",
        r.pairs,
        r.rollouts,
        r.estimate,
        r.true_value,
        r.bias,
        r.normalized_bias_mean,
        r.normalized_bias_std,
        r.soft_true_value,
        r.soft_bias,
        r.true_value_sem,
        r.seconds
    )?;
    w.flush()?;
    let mut w = open_io(
        dir,
        "bias-pairs.csv",
        "step,index,estimate,true_mean,true_std,soft_mean",
    )?;
    for p in &r.per_pair {
        writeln!(
            w,
            "{step},{},{},{},{},{}",
            p.index, p.estimate, p.true_mean, p.true_std, p.soft_mean
        )?;
    }
    w.flush()
}

fn open_io(dir: &Path, name: &str, header: &str) -> std::io::Result<BufWriter<File>> {
    open(dir, name, header).map_err(std::io::Error::other)
}
