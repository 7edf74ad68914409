//! Reading finished (or running) run directories back: which algorithm on which task, its
//! evaluation curve and its bias reports. What `plot` aggregates over seeds.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// One run directory's results.
#[derive(Debug, Clone)]
pub struct RunResults {
    /// Algorithm label (`agent.name` of its config).
    pub algo: String,
    /// Env id.
    pub env: String,
    /// `(env step, mean evaluation return)`, in step order.
    pub eval: Vec<(u64, f64)>,
    /// Rows of `bias.csv` (empty when the run measured no bias).
    pub bias: Vec<BiasRow>,
}

/// One row of `bias.csv`: a bias measurement at one env step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasRow {
    /// Env step.
    pub step: u64,
    /// Mean critic estimate over the sampled pairs.
    pub estimate: f64,
    /// Mean Monte-Carlo true value.
    pub true_value: f64,
}

/// `bias.csv`'s header; [`crate::sinks::FileSink`] writes it, [`read_run`] reads it.
pub const BIAS_HEADER: &str = "step,pairs,rollouts,estimate,true_value,bias,normalized_bias_mean,normalized_bias_std,\
                               soft_true_value,soft_bias,true_value_sem,seconds";

fn csv_rows(path: &Path) -> Result<Vec<Vec<String>>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect())
}

fn field<T: std::str::FromStr>(row: &[String], i: usize, path: &Path, line: usize) -> Result<T> {
    row.get(i).and_then(|v| v.trim().parse().ok()).with_context(|| {
        format!(
            "{} line {}: column {} is missing or not a number",
            path.display(),
            line + 2,
            i + 1
        )
    })
}

/// Reads one run directory (`config.toml`, `eval.csv`, optional `bias.csv`).
pub fn read_run(dir: &Path) -> Result<RunResults> {
    let config_path = dir.join("config.toml");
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
    let eval_path = dir.join("eval.csv");
    let mut eval = Vec::new();
    if eval_path.is_file() {
        for (i, row) in csv_rows(&eval_path)?.iter().enumerate() {
            eval.push((field(row, 0, &eval_path, i)?, field(row, 1, &eval_path, i)?));
        }
    }
    let bias_path = dir.join("bias.csv");
    let mut bias = Vec::new();
    if bias_path.is_file() {
        for (i, row) in csv_rows(&bias_path)?.iter().enumerate() {
            bias.push(BiasRow {
                step: field(row, 0, &bias_path, i)?,
                estimate: field(row, 3, &bias_path, i)?,
                true_value: field(row, 4, &bias_path, i)?,
            });
        }
    }
    Ok(RunResults { algo, env, eval, bias })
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
    if dir.join("config.toml").is_file() {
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

/// A quantity averaged over seeds at the env steps every seed has: `(step, mean, std)`, std
/// over seeds with ddof 0 (zero for one seed).
pub fn mean_std_over_seeds(curves: &[Vec<(u64, f64)>]) -> Vec<(u64, f64, f64)> {
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for curve in curves {
        for &(step, v) in curve {
            at.entry(step).or_default().push(v);
        }
    }
    at.into_iter()
        .filter(|(_, vs)| vs.len() == curves.len())
        .map(|(step, vs)| {
            let n = vs.len() as f64;
            let mean = vs.iter().sum::<f64>() / n;
            let var = vs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            (step, mean, var.sqrt())
        })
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
