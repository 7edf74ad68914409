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
    /// Run seed (`trainer.seed`).
    pub seed: u64,
    /// `(env step, mean evaluation return)`, in step order.
    pub eval: Vec<(u64, f64)>,
    /// Rows of `bias.csv` (empty when the run measured no bias).
    pub bias: Vec<BiasRow>,
}

pub use crate::sinks::files::BiasRecord as BiasRow;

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
    let seed = get(&["trainer", "seed"])
        .and_then(|v| v.as_integer())
        .and_then(|v| u64::try_from(v).ok())
        .with_context(|| format!("{}: no trainer.seed", config_path.display()))?;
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
        let mut reader =
            csv::Reader::from_path(&bias_path).with_context(|| format!("reading {}", bias_path.display()))?;
        for (i, row) in reader.deserialize::<BiasRow>().enumerate() {
            bias.push(row.with_context(|| {
                format!(
                    "{} row {}: not a bias.csv row of this bc3 version (columns: the fields of BiasRecord)",
                    bias_path.display(),
                    i + 1
                )
            })?);
        }
    }
    Ok(RunResults {
        algo,
        env,
        seed,
        eval,
        bias,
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
        .map(|(step, vs)| {
            let n = vs.len() as f64;
            let mean = vs.iter().sum::<f64>() / n;
            let var = vs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            (step, mean, var.sqrt())
        })
        .collect()
}

/// Student's t quantile `t_{0.975, df}` (two-sided 95%), for df = 1..30; 1.96 beyond.
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    T.get(df.wrapping_sub(1)).copied().unwrap_or(1.96)
}

/// Half-width of the 95% confidence interval of a mean of `values` (Student's t, ddof 1);
/// 0 for fewer than two values.
pub fn ci95_half_width(values: &[f64]) -> f64 {
    let n = values.len();
    if n < 2 {
        return 0.0;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    t975(n - 1) * (var / n as f64).sqrt()
}

/// A quantity averaged over seeds at the env steps every seed has, with the 95% confidence
/// interval of that mean: `(step, mean, half-width)`.
pub fn mean_ci95_over_seeds(curves: &[Vec<(u64, f64)>]) -> Vec<(u64, f64, f64)> {
    common_steps(curves)
        .into_iter()
        .map(|(step, vs)| (step, vs.iter().sum::<f64>() / vs.len() as f64, ci95_half_width(&vs)))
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
    fn ci95_matches_students_t() {
        // [1, 2, 3]: mean 2, s = 1, t_{0.975, 2} = 4.303: half-width 4.303 / sqrt(3).
        assert!((ci95_half_width(&[1.0, 2.0, 3.0]) - 4.303 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(ci95_half_width(&[5.0]), 0.0);
        let m = mean_ci95_over_seeds(&[vec![(10, 1.0)], vec![(10, 3.0)]]);
        assert_eq!(m.len(), 1);
        assert!((m[0].2 - 12.706 * 1.0).abs() < 1e-9, "{m:?}");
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
