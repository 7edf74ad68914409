//! The few-run statistics of one experiment: IQM and mean with their intervals, P(BC3 > X), the performance profile.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use bc3_core::bootstrap;

use super::claims::no_other_algorithm;
use super::grouping::{Role, bc3_label, controlled, return_at, with_role};
use super::verdict::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Improvement, improvement, permutation_label, resampling_label,
};
use crate::experiments::results::RunResults;

/// Scores of a group at `step`: `[task][run]`, tasks the experiment's envs in order.
fn scores_at(rs: &[&RunResults], envs: &[String], step: u64) -> Vec<Vec<f64>> {
    envs.iter()
        .map(|env| {
            rs.iter()
                .filter(|r| &r.env == env)
                .filter_map(|r| return_at(r, step))
                .collect()
        })
        .collect()
}

/// The few-run statistics of Agarwal et al. 2021 (rliable) at the common step: IQM and mean
/// with stratified bootstrap 95% intervals, P(BC3 > X) with its interval, and a performance
/// profile figure. Every interval prints its seed count; a verdict only where it excludes the
/// line (0.5 for P(BC3 > X)) and the rank test agrees ([`PERMUTATION_GATE`]).
pub(super) fn few_run_statistics(
    md: &mut String,
    groups: &[(String, Vec<&RunResults>)],
    step: u64,
    stem: &Path,
) -> Result<()> {
    let mut envs: Vec<String> = groups
        .iter()
        .flat_map(|(_, rs)| rs.iter().map(|r| r.env.clone()))
        .collect();
    envs.sort();
    envs.dedup();
    if groups.is_empty() || step == 0 {
        return Ok(());
    }
    let pooled = if envs.len() > 1 {
        " Tasks are pooled on raw returns (no normalisation)."
    } else {
        ""
    };
    let _ = writeln!(
        md,
        "Few-run statistics at step {step} (Agarwal et al. 2021, as rliable computes them: stratified \
         bootstrap over seeds, exact where there are few; IQM cuts a quarter of the runs at each end, \
         none of 3).{pooled} A verdict on P(BC3 > X) needs its 95% interval to exclude 0.5 and the exact \
         rank test of the same statistic (Mann-Whitney's, by relabelling runs within each task) to reach \
         p < 0.05, two-sided: at 2 or 3 seeds a side no data can (the least p is printed), so those say \
         \"too short to tell\".\n\n| algorithm | seeds | IQM [95% CI] | mean [95% CI] | resampling |\n|---|---|---|---|---|"
    );
    let scores: Vec<(String, Vec<Vec<f64>>)> = groups
        .iter()
        .map(|(a, rs)| (a.clone(), scores_at(rs, &envs, step)))
        .collect();
    for (algo, sc) in &scores {
        let seeds: usize = sc.iter().map(Vec::len).sum();
        if seeds == 0 {
            continue;
        }
        let iqm = bootstrap::stratified_interval(
            &[sc],
            &|g| bootstrap::aggregate_iqm(&g[0]),
            BOOTSTRAP_RESAMPLES,
            BOOTSTRAP_SEED,
        );
        let mean = bootstrap::stratified_interval(
            &[sc],
            &|g| bootstrap::aggregate_mean(&g[0]),
            BOOTSTRAP_RESAMPLES,
            BOOTSTRAP_SEED,
        );
        if seeds < 2 {
            // One run per task has nothing to resample: its value, not a zero-width interval.
            let _ = writeln!(
                md,
                "| {algo} | {seeds} | {:.1} (1 seed: no interval) | {:.1} (1 seed: no interval) | none |",
                iqm.estimate, mean.estimate
            );
            continue;
        }
        let _ = writeln!(
            md,
            "| {algo} | {seeds} | {:.1} [{:.1}, {:.1}] | {:.1} [{:.1}, {:.1}] | {} |",
            iqm.estimate,
            iqm.low,
            iqm.high,
            mean.estimate,
            mean.low,
            mean.high,
            resampling_label(iqm.resampling)
        );
    }
    md.push('\n');
    let bc3s = with_role(groups, Role::Bc3);
    let is_bc3 = |name: &str| bc3s.iter().any(|(n, _)| *n == name);
    if !bc3s.is_empty() && scores.iter().all(|(a, _)| is_bc3(a)) {
        let _ = writeln!(md, "- P(BC3 > X): {}", no_other_algorithm(bc3s.len()));
    }
    let runs_of = |name: &str| {
        groups
            .iter()
            .find(|(a, _)| a == name)
            .map_or(&[][..], |(_, rs)| rs.as_slice())
    };
    for &(bc3_name, bc3_runs) in &bc3s {
        let Some((_, x)) = scores.iter().find(|(a, _)| a == bc3_name) else {
            continue;
        };
        // Against the other algorithms only, as the return claims.
        for (other, y) in scores.iter().filter(|(a, _)| !is_bc3(a)) {
            let kind = if controlled(bc3_runs, runs_of(other)) {
                "controlled"
            } else {
                "not controlled"
            };
            let Improvement {
                interval: p,
                test: t,
                n: (nx, ny),
                verdict: v,
            } = improvement(x, y);
            let _ = writeln!(
                md,
                "- P({} > {other}) = {:.2} [{:.2}, {:.2}] (n = {nx} and {ny} seeds; {}; {}; {kind}) → **{v}**",
                bc3_label(bc3_name),
                p.estimate,
                p.low,
                p.high,
                resampling_label(p.resampling),
                permutation_label(&t)
            );
        }
    }
    // The performance profile: fraction of runs above each return.
    let all: Vec<f64> = scores.iter().flat_map(|(_, sc)| sc.concat()).collect();
    let (lo, hi) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    if lo.is_finite() && hi > lo {
        let taus: Vec<f64> = (0..=100).map(|i| lo + (hi - lo) * f64::from(i) / 100.0).collect();
        let series = scores
            .iter()
            .enumerate()
            .map(|(colour, (algo, sc))| crate::experiments::plot::Series {
                label: algo.clone(),
                colour,
                points: taus
                    .iter()
                    .zip(bootstrap::performance_profile(sc, &taus))
                    .map(|(&t, f)| (t, f, 0.0))
                    .collect(),
                interval: None,
            })
            .collect();
        let profile = PathBuf::from(format!("{}-profile", stem.display()));
        crate::experiments::plot::write_figure(
            &profile,
            &format!("Performance profile at step {step}: fraction of runs with return > tau"),
            &[crate::experiments::plot::Panel {
                title: envs.join(", "),
                series,
            }],
            "return tau",
            "fraction of runs",
            false,
        )?;
        let name = profile
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let _ = writeln!(md, "\n![performance profile](results/{name}.png)");
    }
    md.push('\n');
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::experiments::report::fixtures::ablation_run;
    use crate::experiments::report::section::section;
    use crate::experiments::report::verdict::PERMUTATION_GATE;

    #[test]
    fn a_probability_of_improvement_verdict_needs_the_permutation_test_as_well() {
        let dir = tempfile::tempdir().unwrap();
        let p_line = |seeds: u64| {
            let mut runs = Vec::new();
            for s in 0..seeds {
                let x = s as f64;
                runs.push(ablation_run("bc3", s, 5, "independent", 100_000, 300.0 + x, 3.0));
                let mut r = ablation_run("sac", s, 2, "shared", 100_000, 200.0 + x, 1.0);
                r.agent.insert("target_rule".into(), "min".into());
                runs.push(r);
            }
            let mut md = String::new();
            section(&mut md, "p", &runs, dir.path(), dir.path(), dir.path()).unwrap();
            md.lines().find(|l| l.starts_with("- P(BC3 > sac)")).unwrap().to_owned()
        };
        // 5 seeds wholly above 5 others: the interval excludes 0.5 and p = 2 / 252.
        let five = p_line(5);
        assert!(five.contains("= 1.00 [1.00, 1.00] (n = 5 and 5 seeds"), "{five}");
        assert!(
            five.contains("rank test p = 0.008, exact over all 252 relabellings"),
            "{five}"
        );
        assert!(five.ends_with("**BC3 better: agrees**"), "{five}");
        // The same at 2 seeds a side: p = 2 / 6, the interval alone would have said "better".
        let two = p_line(2);
        assert!(two.contains("= 1.00 [1.00, 1.00] (n = 2 and 2 seeds"), "{two}");
        assert!(two.contains("rank test p = 0.333"), "{two}");
        assert!(two.ends_with(&format!("**{PERMUTATION_GATE}**")), "{two}");
    }
}
