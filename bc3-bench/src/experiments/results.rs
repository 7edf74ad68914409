//! Reading finished (or running) run directories back: which algorithm on which task, its
//! evaluation curve and its bias reports. What `plot` aggregates over seeds.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use bc3_core::stats;

/// One run directory's results.
#[derive(Debug, Clone)]
pub struct RunResults {
    /// Algorithm label (`agent.name` of its config).
    pub algo: String,
    /// Env id.
    pub env: String,
    /// Run seed (`trainer.seed`).
    pub seed: u64,
    /// `(env step, mean evaluation return)`, in step order.
    pub eval: Vec<(u64, f64)>,
    /// Rows of `bias.csv` (empty when the run measured no bias).
    pub bias: Vec<BiasRow>,
    /// `trainer.learning_starts`: the first gradient update comes after this env step.
    pub learning_starts: u64,
    /// The `[agent]` table of its config (to tell which comparisons are controlled).
    pub agent: toml::Table,
    /// The `[trainer]` table of its config.
    pub trainer: toml::Table,
    /// The matrix-product code path that ran it ([`code_path_of`] of its `summary.json`).
    pub code_path: String,
    /// Every code path its parts ran, in order ([`code_paths_of`]): more than one for a cell
    /// resumed on another path.
    pub code_paths: Vec<String>,
    /// Its compute ([`core_hours_of`] its `summary.json`; `None` without one).
    pub cost: Option<CellCost>,
}

/// What a cell cost, as its `summary.json` lets one time it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellCost {
    /// Core-hours (wall-clock seconds times threads, over 3600).
    pub core_hours: f64,
    /// How they were obtained.
    pub basis: CostBasis,
}

/// Where a cell's core-hours come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CostBasis {
    /// Summed over the parts every process that ran it recorded (`summary.json`'s `compute`).
    Metered,
    /// One process ran it start to end, unmetered: that process's wall time.
    OneProcess,
    /// Resumed and unmetered: its env steps at the last process's speed, usually the slower
    /// (longer evaluation episodes), so the figure is high.
    Extrapolated,
}

/// The least share of a cell's steps its last process must have run for that process's speed
/// to time the whole cell: a shorter last part is dominated by its resume and by the final
/// evaluation and bias measurement (a 200k Humanoid cell resumed 3k steps before its end ran at
/// half its real speed), so such a cell is left untimed rather than misstated.
pub const MIN_TIMED_SHARE: f64 = 0.25;

/// A cell's compute from its `summary.json`: the metered `compute` where every process recorded
/// its part; else its env steps at its last invocation's speed (`env_steps_per_s`, bias
/// measurements and evaluation included) times that invocation's threads, `None` when that
/// invocation ran under [`MIN_TIMED_SHARE`] of the steps. Time a process sat stopped counts:
/// wall-clock time, not a CPU meter.
pub fn core_hours_of(summary: Option<&serde_json::Value>) -> Option<CellCost> {
    let summary = summary?;
    if let Some(hours) = summary
        .get("compute")
        .and_then(|c| c.get("core_hours"))
        .and_then(|h| h.as_f64())
        .filter(|h| h.is_finite() && *h >= 0.0)
    {
        return Some(CellCost {
            core_hours: hours,
            basis: CostBasis::Metered,
        });
    }
    let steps = summary.get("steps")?.as_f64()?;
    let speed = summary.get("env_steps_per_s")?.as_f64().filter(|s| *s > 0.0)?;
    let threads = summary.get("threads").and_then(|t| t.as_f64()).unwrap_or(1.0);
    let covered = summary
        .get("wall_seconds")
        .and_then(|w| w.as_f64())
        .map_or(steps, |w| w * speed);
    if covered < MIN_TIMED_SHARE * steps {
        return None;
    }
    Some(CellCost {
        core_hours: steps / speed * threads / 3600.0,
        basis: if covered < steps - 0.5 {
            CostBasis::Extrapolated
        } else {
            CostBasis::OneProcess
        },
    })
}

/// The code paths a `summary.json` records, in the order its parts ran, consecutive repeats
/// merged: every part's provenance where the writer recorded parts (format-5 bc3: each process
/// that ran some of its steps), else the resumed checkpoint's and this invocation's (an older
/// writer knew only those two); `provenance not recorded` for a summary written before bc3
/// recorded provenance (never read from the older free-text `matrix_products` line), `unfinished`
/// without a summary.
pub fn code_paths_of(summary: Option<&serde_json::Value>) -> Vec<String> {
    let Some(summary) = summary else {
        return vec!["unfinished".into()];
    };
    let recorded = |v: Option<&serde_json::Value>| {
        v.and_then(|p| p.get("kernel_code_path"))
            .and_then(|c| c.as_str())
            .map(str::to_owned)
    };
    let mut paths: Vec<String> = match summary.get("parts").and_then(|p| p.as_array()) {
        Some(parts) => parts
            .iter()
            .map(|p| recorded(p.get("provenance")).unwrap_or_else(|| "unknown".into()))
            .collect(),
        None => [summary.get("resumed_from_provenance"), summary.get("provenance")]
            .into_iter()
            .filter_map(recorded)
            .collect(),
    };
    paths.dedup();
    if paths.is_empty() {
        paths.push("provenance not recorded".into());
    }
    paths
}

/// [`code_paths_of`] as one label: `A, then B` for a cell that changed path on a resume.
pub fn code_path_of(summary: Option<&serde_json::Value>) -> String {
    code_paths_of(summary).join(", then ")
}

impl RunResults {
    /// Whether `row` was measured after the agent's first gradient update (a row before it
    /// measures a randomly initialised critic, and no claim may use it). Rows that do not
    /// record the update count are judged by `learning_starts`.
    pub fn trained(&self, row: &BiasRow) -> bool {
        row.updates.map_or(row.step > self.learning_starts, |u| u > 0)
    }

    /// The agent's bias of the plain mean over all critics (`mean_bias`, or `soft` against the
    /// soft return). Rows written before bc3 measured it have NaN there; for an agent whose own
    /// estimate IS the member mean (one critic, or the mean rule) the own bias is used instead.
    pub fn mean_bias(&self, row: &BiasRow, soft: bool) -> f64 {
        let v = if soft { row.mean_soft_bias } else { row.mean_bias };
        if v.is_finite() {
            return v;
        }
        let members = self.agent.get("members").and_then(|v| v.as_integer());
        let rule = self.agent.get("target_rule").and_then(|v| v.as_str());
        if members == Some(1) || rule == Some("mean") {
            if soft { row.soft_bias } else { row.bias }
        } else {
            f64::NAN
        }
    }
}

use crate::run_dir::RunDir;
use crate::sinks::files::EvalRow;
/// A row of `bias.csv`: a measurement without its pairs.
pub use bc3_agents::BiasReport as BiasRow;

/// Every row of the CSV file `path` as `T` (its header names `T`'s fields), or which row is not.
fn read_rows<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    reader
        .deserialize::<T>()
        .enumerate()
        .map(|(i, row)| {
            row.with_context(|| {
                format!(
                    "{} row {}: not a row of this bc3 version's {} (columns: {})",
                    path.display(),
                    i + 1,
                    path.file_name()
                        .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                    std::any::type_name::<T>().rsplit("::").next().unwrap_or("?")
                )
            })
        })
        .collect()
}

/// Reads one run directory (`config.toml`, `eval.csv`, optional `bias.csv`).
pub fn read_run(dir: &Path) -> Result<RunResults> {
    let run_dir = RunDir::new(dir);
    let config_path = run_dir.config();
    let text = fs::read_to_string(&config_path)
        .with_context(|| format!("{} is not a run directory (no readable config.toml)", dir.display()))?;
    let config: toml::Table = toml::from_str(&text).with_context(|| format!("invalid {}", config_path.display()))?;
    let get = |path: &[&str]| -> Option<&toml::Value> {
        let mut v = config.get(path[0])?;
        for p in &path[1..] {
            v = v.get(p)?;
        }
        Some(v)
    };
    let env = get(&["env"])
        .and_then(|v| v.as_str())
        .with_context(|| format!("{}: no env", config_path.display()))?
        .to_owned();
    let algo = get(&["agent", "name"])
        .and_then(|v| v.as_str())
        .with_context(|| format!("{}: no agent.name", config_path.display()))?
        .to_owned();
    let seed = get(&["trainer", "seed"])
        .and_then(|v| v.as_integer())
        .and_then(|v| u64::try_from(v).ok())
        .with_context(|| format!("{}: no trainer.seed", config_path.display()))?;
    let eval_path = run_dir.file(RunDir::EVAL);
    let eval = if eval_path.is_file() {
        read_rows::<EvalRow>(&eval_path)?
            .into_iter()
            .map(|r| (r.step, r.mean))
            .collect()
    } else {
        Vec::new()
    };
    let bias_path = run_dir.file(RunDir::BIAS);
    let bias = if bias_path.is_file() {
        read_rows::<BiasRow>(&bias_path)?
    } else {
        Vec::new()
    };
    let table = |name: &str| config.get(name).and_then(|v| v.as_table()).cloned().unwrap_or_default();
    let learning_starts = get(&["trainer", "learning_starts"])
        .and_then(|v| v.as_integer())
        .and_then(|v| u64::try_from(v).ok())
        .unwrap_or(0);
    let summary = fs::read_to_string(run_dir.summary())
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    Ok(RunResults {
        algo,
        env,
        seed,
        eval,
        bias,
        learning_starts,
        agent: table("agent"),
        trainer: table("trainer"),
        code_path: code_path_of(summary.as_ref()),
        code_paths: code_paths_of(summary.as_ref()),
        cost: core_hours_of(summary.as_ref()),
    })
}

/// Every run directory at or below each of `roots` (a directory with a `config.toml`).
pub fn find_runs(roots: &[PathBuf]) -> Result<Vec<RunResults>> {
    let mut dirs = Vec::new();
    for root in roots {
        if !root.is_dir() {
            bail!("{} is not a directory", root.display());
        }
        collect_dirs(root, &mut dirs, 0)?;
    }
    dirs.sort();
    dirs.dedup();
    if dirs.is_empty() {
        bail!(
            "no run directories (with a config.toml) under {}",
            roots
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    dirs.iter().map(|d| read_run(d)).collect()
}

fn collect_dirs(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> Result<()> {
    if RunDir::new(dir).is_run() {
        out.push(dir.to_owned());
        return Ok(());
    }
    if depth >= 4 {
        return Ok(());
    }
    for entry in fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry?.path();
        if path.is_dir() {
            collect_dirs(&path, out, depth + 1)?;
        }
    }
    Ok(())
}

/// Every seed's value at each env step that every seed has, in step order.
fn common_steps(curves: &[Vec<(u64, f64)>]) -> Vec<(u64, Vec<f64>)> {
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for curve in curves {
        for &(step, v) in curve {
            at.entry(step).or_default().push(v);
        }
    }
    at.into_iter().filter(|(_, vs)| vs.len() == curves.len()).collect()
}

/// A quantity averaged over seeds at the env steps every seed has: `(step, mean, std)`, std
/// over seeds with ddof 0 (zero for one seed).
pub fn mean_std_over_seeds(curves: &[Vec<(u64, f64)>]) -> Vec<(u64, f64, f64)> {
    common_steps(curves)
        .into_iter()
        .map(|(step, vs)| (step, stats::mean(&vs), stats::std(&vs)))
        .collect()
}

/// A quantity averaged over seeds at the env steps every seed has, with the 95% confidence
/// interval of that mean: `(step, mean, half-width)`.
pub fn mean_ci95_over_seeds(curves: &[Vec<(u64, f64)>]) -> Vec<(u64, f64, f64)> {
    common_steps(curves)
        .into_iter()
        .map(|(step, vs)| (step, stats::mean(&vs), stats::ci95_half_width(&vs)))
        .collect()
}

/// Paper order of the tasks, then others by name.
pub fn env_order(env: &str) -> (usize, String) {
    const ORDER: [&str; 6] = [
        "Hopper",
        "Walker2d",
        "HalfCheetah",
        "Ant",
        "Humanoid-",
        "HumanoidStandup",
    ];
    let i = ORDER.iter().position(|p| env.starts_with(p)).unwrap_or(ORDER.len());
    (i, env.to_owned())
}

/// BC3 first, then the baselines, then anything else by name.
pub fn algo_order(algo: &str) -> (usize, String) {
    const ORDER: [&str; 4] = ["bc3", "sac", "td3", "ddpg"];
    let i = ORDER.iter().position(|p| *p == algo).unwrap_or(ORDER.len());
    (i, algo.to_owned())
}

#[cfg(test)]
mod code_path_tests {
    use super::{code_path_of, code_paths_of};
    use serde_json::json;

    #[test]
    fn the_code_path_lists_every_part_in_order() {
        assert_eq!(code_path_of(None), "unfinished");
        let new = json!({"provenance": {"kernel_code_path": "gemm AVX-512"}, "resumed_from_provenance": null});
        assert_eq!(code_path_of(Some(&new)), "gemm AVX-512");
        let resumed = json!({"provenance": {"kernel_code_path": "gemm AVX-512"},
                             "resumed_from_provenance": {"kernel_code_path": "MKL AVX-512"}});
        assert_eq!(code_path_of(Some(&resumed)), "MKL AVX-512, then gemm AVX-512");
        // Three parts: AVX2, then AVX-512 twice (format 4 reported this as plain AVX-512).
        let part = |path: &str| json!({"provenance": {"kernel_code_path": path}, "compute": null});
        let three = json!({"provenance": {"kernel_code_path": "gemm AVX-512"},
                           "resumed_from_provenance": {"kernel_code_path": "gemm AVX-512"},
                           "parts": [part("gemm AVX2/FMA"), part("gemm AVX-512"), part("gemm AVX-512")]});
        assert_eq!(code_path_of(Some(&three)), "gemm AVX2/FMA, then gemm AVX-512");
        assert_eq!(code_paths_of(Some(&three)).len(), 2);
        let migrated = json!({"parts": [{"provenance": {"kernel_code_path": "unknown"}}, part("gemm AVX-512")]});
        assert_eq!(code_path_of(Some(&migrated)), "unknown, then gemm AVX-512");
        // The older free-text line is not provenance.
        let mkl = json!({"matrix_products": "MKL (Intel(R) oneAPI Math Kernel Library Version 2026.2)"});
        assert_eq!(code_path_of(Some(&mkl)), "provenance not recorded");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_uses_common_steps_only() {
        let a = vec![(1000, 1.0), (2000, 3.0), (3000, 5.0)];
        let b = vec![(1000, 3.0), (2000, 5.0)];
        let m = mean_std_over_seeds(&[a, b]);
        assert_eq!(m, vec![(1000, 2.0, 1.0), (2000, 4.0, 1.0)]);
    }

    #[test]
    fn ci95_matches_students_t() {
        // [1, 2, 3]: mean 2, s = 1, t_{0.975, 2} = 4.303: half-width 4.303 / sqrt(3).
        let m = mean_ci95_over_seeds(&[vec![(10, 1.0)], vec![(10, 3.0)]]);
        assert_eq!(m.len(), 1);
        assert!((m[0].2 - 12.706_204_736_174_694).abs() < 1e-6, "{m:?}");
    }

    #[test]
    fn orders_follow_the_paper() {
        let mut envs = vec![
            "Ant-v5",
            "Humanoid-v5",
            "Hopper-v5",
            "HumanoidStandup-v5",
            "Pendulum-v1",
        ];
        envs.sort_by_key(|e| env_order(e));
        assert_eq!(
            envs,
            [
                "Hopper-v5",
                "Ant-v5",
                "Humanoid-v5",
                "HumanoidStandup-v5",
                "Pendulum-v1"
            ]
        );
        let mut algos = vec!["ddpg", "bc3-k7", "sac", "bc3"];
        algos.sort_by_key(|a| algo_order(a));
        assert_eq!(algos, ["bc3", "sac", "ddpg", "bc3-k7"]);
    }
}
