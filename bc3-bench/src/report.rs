//! `report RESULTS_DIR --out docs/results.md`: the results page, regenerated from the committed
//! small run files (`results/<experiment>/<run>/{config.toml, eval.csv, bias.csv, ...}`): one
//! section per experiment with its figures (PNG + SVG beside the page), a returns table, the
//! bias tables, and for each of the paper's claims a verdict computed from the numbers:
//! "agrees" or "disagrees" when the 95% confidence interval over seeds lies on one side of the
//! line, "too short to tell" when it straddles it. Nothing here is tuned or entered by hand.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::plot::plot_runs;
use bc3_core::stats;
use bc3_core::write_atomic;

use crate::results::{RunResults, algo_order, find_runs};

/// Arguments of `report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Directory of experiments, each a directory of run directories (the repository's `results/`).
    #[arg(default_value = "results")]
    results: PathBuf,
    /// The Markdown page; figures go to `<its directory>/results/`.
    #[arg(long, default_value = "docs/results.md")]
    out: PathBuf,
}

/// Evaluations averaged per seed at the end of a run ("final return"): the last 5, which
/// lowers the noise of a single 10-episode evaluation without reaching far back.
const FINAL_EVALS: usize = 5;

/// `(mean, 95% CI half-width)` of `values` over seeds (Student's t).
fn ci(values: &[f64]) -> (f64, f64) {
    (stats::mean(values), stats::ci95_half_width(values))
}

fn fmt_ci((m, h): (f64, f64), digits: usize) -> String {
    format!("{m:.digits$} ± {h:.digits$}")
}

/// Per-seed final return: the mean of the last [`FINAL_EVALS`] evaluations.
fn final_return(r: &RunResults) -> Option<f64> {
    let tail = &r.eval[r.eval.len().saturating_sub(FINAL_EVALS)..];
    let tail: Vec<f64> = tail.iter().map(|e| e.1).collect();
    (!tail.is_empty()).then(|| stats::mean(&tail))
}

/// Welch's 95% CI of `mean(a) - mean(b)`: `(difference, half-width)`.
fn diff_ci(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    // (mean, squared standard error, n)
    let moments = |v: &[f64]| (stats::mean(v), stats::sample_var(v) / v.len() as f64, v.len() as f64);
    let ((ma, sa, na), (mb, sb, nb)) = (moments(a), moments(b));
    let se2 = sa + sb;
    // Welch-Satterthwaite degrees of freedom, rounded down (conservative).
    let df = se2.powi(2) / (sa.powi(2) / (na - 1.0) + sb.powi(2) / (nb - 1.0)).max(1e-300);
    Some((ma - mb, stats::t975(df.floor().max(1.0) as usize) * se2.sqrt()))
}

/// The verdict on "x > 0" (or "x < 0" with `positive = false`) from a 95% CI.
fn verdict((m, h): (f64, f64), positive: bool) -> &'static str {
    let (lo, hi) = (m - h, m + h);
    match (positive, lo > 0.0, hi < 0.0) {
        (true, true, _) | (false, _, true) => "agrees",
        (true, _, true) | (false, true, _) => "disagrees",
        _ => "too short to tell (the 95% CI includes 0)",
    }
}

/// Runs of one experiment grouped by algorithm, BC3 first.
fn by_algo(runs: &[RunResults]) -> Vec<(String, Vec<&RunResults>)> {
    let mut groups: BTreeMap<(usize, String), Vec<&RunResults>> = BTreeMap::new();
    for r in runs {
        groups.entry(algo_order(&r.algo)).or_default().push(r);
    }
    groups.into_iter().map(|((_, a), rs)| (a, rs)).collect()
}

/// The steps every run of `rs` measured bias at.
fn common_bias_steps(rs: &[&RunResults]) -> Vec<u64> {
    let mut steps: Vec<u64> = rs
        .first()
        .map(|r| r.bias.iter().map(|b| b.step).collect())
        .unwrap_or_default();
    steps.retain(|s| rs.iter().all(|r| r.bias.iter().any(|b| b.step == *s)));
    steps
}

/// Per-seed values of `f` at bias step `step`.
fn at_step(rs: &[&RunResults], step: u64, f: impl Fn(&crate::results::BiasRow) -> f64) -> Vec<f64> {
    rs.iter()
        .filter_map(|r| r.bias.iter().find(|b| b.step == step).map(&f))
        .collect()
}

fn returns_table(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
    md.push_str(&format!(
        "| algorithm | seeds | env steps | final return (mean of the last {FINAL_EVALS} evaluations; mean ± 95% CI over seeds) | per seed |\n|---|---|---|---|---|\n"
    ));
    for (algo, rs) in groups {
        let finals: Vec<f64> = rs.iter().filter_map(|r| final_return(r)).collect();
        let steps = rs.iter().filter_map(|r| r.eval.last().map(|e| e.0)).min().unwrap_or(0);
        let per_seed: Vec<String> = rs
            .iter()
            .filter_map(|r| final_return(r).map(|v| format!("s{}: {v:.0}", r.seed)))
            .collect();
        let _ = writeln!(
            md,
            "| {algo} | {} | {steps} | {} | {} |",
            rs.len(),
            fmt_ci(ci(&finals), 1),
            per_seed.join(", ")
        );
    }
    md.push('\n');
}

fn bias_table(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
    md.push_str(
        "| algorithm | step | seeds | critic estimate | plain return | bias (plain) | soft return | bias (soft) | REDQ normalised bias |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for (algo, rs) in groups {
        for step in common_bias_steps(rs) {
            let v = |f: fn(&crate::results::BiasRow) -> f64| fmt_ci(ci(&at_step(rs, step, f)), 1);
            let norm = ci(&at_step(rs, step, |b| b.normalized_bias_mean));
            let _ = writeln!(
                md,
                "| {algo} | {step} | {} | {} | {} | {} | {} | {} | {} |",
                rs.len(),
                v(|b| b.estimate),
                v(|b| b.true_value),
                v(|b| b.bias),
                v(|b| b.soft_true_value),
                v(|b| b.soft_bias),
                fmt_ci(norm, 3)
            );
        }
    }
    md.push('\n');
}

/// Figure 1's claims: DDPG over-, SAC under-estimates, BC3 is closest, at the last bias step
/// common to the runs involved, for the plain and the soft return. A claim whose algorithms have
/// no runs yet says so.
fn bias_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
    type Row = crate::results::BiasRow;
    let find = |name: &str| groups.iter().find(|(a, _)| a == name).map(|(_, rs)| rs.as_slice());
    let last_step = |sets: &[&[&RunResults]]| {
        let all: Vec<&RunResults> = sets.iter().flat_map(|s| s.iter().copied()).collect();
        common_bias_steps(&all).last().copied()
    };
    let abs = |v: &[f64]| v.iter().map(|x| x.abs()).collect::<Vec<f64>>();
    for (which, f) in [
        ("plain return", (|b: &Row| b.bias) as fn(&Row) -> f64),
        ("soft return", |b: &Row| b.soft_bias),
    ] {
        let _ = writeln!(md, "- Against the {which}:");
        for (algo, claim, over) in [
            ("ddpg", "DDPG overestimates", true),
            ("sac", "SAC underestimates", false),
        ] {
            match find(algo).and_then(|rs| last_step(&[rs]).map(|s| (rs, s))) {
                Some((rs, step)) => {
                    let b = ci(&at_step(rs, step, f));
                    let _ = writeln!(
                        md,
                        "  - \"{claim}\": bias at step {step} {} (n = {}) → **{}**;",
                        fmt_ci(b, 1),
                        rs.len(),
                        verdict(b, over)
                    );
                }
                None => {
                    let _ = writeln!(md, "  - \"{claim}\": no {algo} bias measurements yet;");
                }
            }
        }
        let bc3 = find("bc3");
        for other in ["sac", "ddpg"] {
            let line = match (bc3, find(other)) {
                (Some(b), Some(o)) => match last_step(&[b, o]) {
                    Some(step) => {
                        let (bb, oo) = (abs(&at_step(b, step, f)), abs(&at_step(o, step, f)));
                        let v =
                            diff_ci(&oo, &bb).map_or("too short to tell (needs 2 seeds of each)", |c| verdict(c, true));
                        format!(
                            "|bias| at step {step}: BC3 {} (n = {}) vs {other} {} (n = {}) → **{v}** (Welch 95% CI of the difference)",
                            fmt_ci(ci(&bb), 1),
                            bb.len(),
                            fmt_ci(ci(&oo), 1),
                            oo.len()
                        )
                    }
                    None => "no bias step common to both yet".into(),
                },
                (None, _) => "no bc3 runs yet".into(),
                (_, None) => format!("no {other} runs yet"),
            };
            let _ = writeln!(
                md,
                "  - \"BC3 is closer to the true value than {}\": {line};",
                other.to_uppercase()
            );
        }
    }
    md.push('\n');
}

/// "BC3 learns at least as well": BC3's final return against every other algorithm's.
fn return_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)], claim: &str) {
    let Some((_, bc3)) = groups.iter().find(|(a, _)| a.starts_with("bc3")) else {
        let _ = writeln!(md, "- \"{claim}\": no BC3 runs yet.\n");
        return;
    };
    let b: Vec<f64> = bc3.iter().filter_map(|r| final_return(r)).collect();
    let _ = writeln!(
        md,
        "- \"{claim}\" (final return of BC3 minus the other's, Welch 95% CI):"
    );
    for (algo, rs) in groups.iter().filter(|(a, rs)| !a.starts_with("bc3") && !rs.is_empty()) {
        let o: Vec<f64> = rs.iter().filter_map(|r| final_return(r)).collect();
        let text = match diff_ci(&b, &o) {
            Some(c) => {
                let v = match verdict(c, true) {
                    "agrees" => "BC3 better: agrees",
                    "disagrees" => "BC3 worse: disagrees",
                    _ => "no detectable difference at this budget and seed count: too short to tell",
                };
                format!("{} → **{v}**", fmt_ci(c, 1))
            }
            None => "needs 2 seeds each".into(),
        };
        let _ = writeln!(md, "  - vs {algo}: {text};");
    }
    md.push('\n');
}

/// The cells of `configs/sweeps/results/NAME.toml` with no finished run here, if that sweep
/// file exists (run from the checkout's root).
fn missing_cells(name: &str, runs: &[RunResults]) -> Option<String> {
    let path = Path::new("configs/sweeps/results").join(format!("{name}.toml"));
    let sweep: toml::Table = toml::from_str(&std::fs::read_to_string(&path).ok()?).ok()?;
    let seeds: Vec<u64> = sweep
        .get("seeds")?
        .as_array()?
        .iter()
        .filter_map(|v| v.as_integer().and_then(|i| u64::try_from(i).ok()))
        .collect();
    let mut missing = Vec::new();
    let mut expected = 0;
    for config in sweep.get("configs")?.as_array()? {
        let config: toml::Table =
            toml::from_str(&std::fs::read_to_string(path.parent()?.join(config.as_str()?)).ok()?).ok()?;
        let algo = config.get("agent")?.get("name")?.as_str()?.to_owned();
        let env = config.get("env")?.as_str()?.to_owned();
        for &seed in &seeds {
            expected += 1;
            if !runs.iter().any(|r| r.algo == algo && r.env == env && r.seed == seed) {
                missing.push(format!("{algo}-{env}-s{seed}"));
            }
        }
    }
    Some(if missing.is_empty() {
        format!("All {expected} cells of `{}` are in.", path.display())
    } else {
        format!(
            "**Incomplete:** {} of the {expected} cells of `{}` have finished; not yet run or cut off: {}. \
             Verdicts below use only the finished cells.",
            expected - missing.len(),
            path.display(),
            missing.join(", ")
        )
    })
}

/// One experiment's section.
fn section(md: &mut String, name: &str, runs: &[RunResults], fig_dir: &Path, page_dir: &Path) -> Result<()> {
    let stem = fig_dir.join(name);
    plot_runs(
        runs,
        &stem,
        Some(&format!("{name}: evaluation return (mean ± 1 std over seeds)")),
    )?;
    let rel = |suffix: &str| {
        let p = PathBuf::from(format!("{}{suffix}.png", stem.display()));
        p.strip_prefix(page_dir).unwrap_or(&p).display().to_string()
    };
    let groups = by_algo(runs);
    let envs: Vec<&str> = {
        let mut e: Vec<&str> = runs.iter().map(|r| r.env.as_str()).collect();
        e.sort();
        e.dedup();
        e
    };
    let _ = writeln!(md, "## {name} ({})\n", envs.join(", "));
    if let Some(missing) = missing_cells(name, runs) {
        let _ = writeln!(md, "{missing}\n");
    }
    let _ = writeln!(md, "![{name} learning curves]({})\n", rel(""));
    returns_table(md, &groups);
    if runs.iter().any(|r| !r.bias.is_empty()) {
        let _ = writeln!(md, "![{name} estimated vs true value]({})\n", rel("-bias"));
        if runs.iter().any(|r| r.bias.iter().any(|b| b.alpha > 0.0)) {
            let _ = writeln!(md, "![{name} estimated vs true soft value]({})\n", rel("-bias-soft"));
        }
        bias_table(md, &groups);
        md.push_str("Claims of the paper's Figure 1:\n\n");
        bias_claims(md, &groups);
    }
    let claim = if envs.iter().any(|e| e.starts_with("Humanoid") || e.starts_with("Ant")) {
        "BC3 learns better on high-dimensional tasks"
    } else {
        "BC3 learns at least as well on low-dimensional tasks"
    };
    md.push_str("Claims about returns:\n\n");
    return_claims(md, &groups, claim);
    Ok(())
}

/// Runs the command.
pub fn run(args: &ReportArgs) -> Result<()> {
    let mut experiments: Vec<PathBuf> = std::fs::read_dir(&args.results)
        .with_context(|| format!("listing {} (the results directory)", args.results.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    experiments.sort();
    if experiments.is_empty() {
        bail!(
            "{} holds no experiment directories: copy finished runs there with scripts/collect_results.sh",
            args.results.display()
        );
    }
    let page_dir = args
        .out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_owned();
    let fig_dir = page_dir.join("results");
    std::fs::create_dir_all(&fig_dir).with_context(|| format!("creating {}", fig_dir.display()))?;
    let mut md = String::from(
        "# Results: reduced-budget runs of the paper's experiments\n\n\
         Generated by `cargo run --release -p bc3-bench -- report results --out docs/results.md` from the\n\
         small files committed under `results/` (one directory per experiment, one per run: `config.toml`,\n\
         `eval.csv`, `episodes.csv`, `bias.csv`, `bias-pairs.csv`, `summary.json`); do not edit by hand.\n\n\
         Read with care:\n\n\
         - These are short runs (see each table's env steps) on Gymnasium's **v5** tasks; the paper ran 1M\n  \
           steps on **v2** (Humanoid observations 376 vs 348 here, different contact costs), so absolute\n  \
           returns are not comparable with the paper's figures, only orderings at equal budgets.\n\
         - Verdicts are computed, not chosen: a claim \"agrees\" or \"disagrees\" only when the 95% confidence\n  \
           interval over seeds (Student's t; Welch's for differences) lies on one side; otherwise it is\n  \
           \"too short to tell\". With 3 seeds the intervals are wide.\n\
         - Bias: the critic's estimate Q(s, a) of M stored pairs against the Monte-Carlo return of R\n  \
           rollouts of the current policy restarted from each pair's simulator state. \"Plain\" is the\n  \
           discounted return (the paper's Figure 1); \"soft\" adds the entropy bonus a soft critic learns,\n  \
           `G_soft = r_0 + sum_{t>=1} gamma^t (r_t - alpha log pi(a_t|s_t))`; REDQ's normalised bias is\n  \
           `mean over pairs of (Q - G_soft) / max(|G_soft|, 10)` (G_soft = G for DDPG/TD3).\n\
         - Published returns (the TD3 paper's Table 1, CleanRL, rl-zoo, Tianshou) are final values after\n  \
           1M steps; none reports returns at these short\n  \
           budgets, so no equal-step comparison with them is possible from these runs.\n\n",
    );
    for dir in &experiments {
        let name = dir
            .file_name()
            .map_or_else(|| "experiment".into(), |n| n.to_string_lossy().into_owned());
        let runs = find_runs(std::slice::from_ref(dir))?;
        section(&mut md, &name, &runs, &fig_dir, &page_dir)?;
    }
    write_atomic(&args.out, md.as_bytes())?;
    println!("wrote {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_follow_the_confidence_interval() {
        assert_eq!(verdict((5.0, 1.0), true), "agrees");
        assert_eq!(verdict((-5.0, 1.0), true), "disagrees");
        assert_eq!(verdict((-5.0, 1.0), false), "agrees");
        assert!(verdict((0.5, 1.0), true).starts_with("too short"));
    }

    #[test]
    fn welch_interval_of_a_difference() {
        // Equal variances and sizes: df = 2n - 2 = 4, t = 2.776, se = sqrt(2 * s^2 / n).
        let (d, h) = diff_ci(&[1.0, 2.0, 3.0], &[0.0, 1.0, 2.0]).unwrap();
        assert!((d - 1.0).abs() < 1e-12);
        assert!((h - 2.776 * (2.0f64 / 3.0).sqrt()).abs() < 1e-9, "{h}");
        assert!(diff_ci(&[1.0], &[2.0, 3.0]).is_none());
    }
}
