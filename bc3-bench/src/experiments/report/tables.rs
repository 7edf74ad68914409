//! One experiment's tables and lines of record: returns, bias, the bias protocol, compute and code paths.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use bc3_core::stats;

use super::grouping::{FINAL_EVALS, at_step, return_at};
use super::verdict::fmt_values;
use crate::experiments::results::{CellCost, CostBasis, RunResults};

pub(super) fn returns_table(md: &mut String, groups: &[(String, Vec<&RunResults>)], step: u64) {
    md.push_str(&format!(
        "| algorithm | seeds | env steps | return at step {step} (mean of the last {FINAL_EVALS} evaluations up to it; mean ± 95% CI over seeds) | per seed |\n|---|---|---|---|---|\n"
    ));
    for (algo, rs) in groups {
        let finals: Vec<f64> = rs.iter().filter_map(|r| return_at(r, step)).collect();
        let steps = step;
        let per_seed: Vec<String> = rs
            .iter()
            .filter_map(|r| return_at(r, step).map(|v| format!("s{}: {v:.0}", r.seed)))
            .collect();
        let _ = writeln!(
            md,
            "| {algo} | {} | {steps} | {} | {} |",
            rs.len(),
            fmt_values(&finals, 1),
            per_seed.join(", ")
        );
    }
    md.push('\n');
}

pub(super) fn bias_table(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
    md.push_str(
        "| algorithm | step | seeds | own estimate (target rule) | mean of all critics | std across critics (ddof 1) | plain return | bias, own (plain) | bias, mean of critics (plain) | soft return | bias, own (soft) | bias, mean of critics (soft) | REDQ normalised bias (own) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (algo, rs) in groups {
        let mut steps: Vec<u64> = rs.iter().flat_map(|r| r.bias.iter().map(|b| b.step)).collect();
        steps.sort_unstable();
        steps.dedup();
        for step in steps {
            let measured: Vec<&RunResults> = rs
                .iter()
                .copied()
                .filter(|r| r.bias.iter().any(|b| b.step == step))
                .collect();
            let v = |f: &dyn Fn(&RunResults, &crate::experiments::results::BiasRow) -> f64, digits| {
                fmt_values(&at_step(&measured, step, f), digits)
            };
            let untrained = measured
                .iter()
                .any(|r| r.bias.iter().any(|b| b.step == step && !r.trained(b)));
            let mark = if untrained {
                " (before the first update: left out of the claims)"
            } else {
                ""
            };
            let _ = writeln!(
                md,
                "| {algo} | {step}{mark} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                measured.len(),
                v(&|_, b| b.estimate, 1),
                v(&|r, b| b.true_value + r.mean_bias(b, false), 1),
                v(&|r, b| member_std_ddof1(r, b), 1),
                v(&|_, b| b.true_value, 1),
                v(&|_, b| b.bias, 1),
                v(&|r, b| r.mean_bias(b, false), 1),
                v(&|_, b| b.soft_true_value, 1),
                v(&|_, b| b.soft_bias, 1),
                v(&|r, b| r.mean_bias(b, true), 1),
                v(&|_, b| b.normalized_bias_mean, 3),
            );
        }
    }
    md.push('\n');
}

/// What the section's bias measurements cost: their M (pairs) x R (rollouts) and the range of
/// wall-clock seconds and env steps one measurement took, over every row of every run.
pub(super) fn bias_protocol_line(groups: &[(String, Vec<&RunResults>)]) -> String {
    let rows: Vec<&crate::experiments::results::BiasRow> = groups
        .iter()
        .flat_map(|(_, rs)| rs.iter().flat_map(|r| r.bias.iter()))
        .collect();
    let mut sizes: Vec<(usize, usize)> = rows.iter().map(|b| (b.pairs, b.rollouts)).collect();
    sizes.sort_unstable();
    sizes.dedup();
    let sizes: Vec<String> = sizes
        .iter()
        .map(|(m, r)| format!("M = {m} pairs x R = {r} rollouts"))
        .collect();
    let range = |v: Vec<f64>| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    // "97 s", or "5-657 s" where the rows differ (as rounded).
    let span = |(lo, hi): (f64, f64)| {
        let (lo, hi) = (format!("{lo:.0}"), format!("{hi:.0}"));
        if lo == hi { lo } else { format!("{lo}-{hi}") }
    };
    let seconds = span(range(rows.iter().map(|b| b.seconds).collect()));
    let env_steps = span(range(rows.iter().map(|b| b.env_steps as f64).collect()));
    let (n, took) = if rows.len() == 1 {
        ("1 row".to_owned(), "it took")
    } else {
        (format!("{} rows", rows.len()), "one took")
    };
    format!(
        "Bias measurements: {n} on {}; {took} {seconds} s of wall-clock time and \
         {env_steps} env steps (a deterministic policy's R rollouts from a pair are one simulation).",
        sizes.join(", ")
    )
}

/// What the finished cells cost, in core-hours: the total and each algorithm's mean per cell,
/// from [`RunResults::cost`] (metered, one process's wall time, or extrapolated: see
/// `core_hours_of`); `None` when no cell can be timed.
pub(super) fn compute_line(groups: &[(String, Vec<&RunResults>)]) -> Option<String> {
    let plural = |n: usize| if n == 1 { "cell" } else { "cells" };
    let per_algo: Vec<(String, Vec<CellCost>)> = groups
        .iter()
        .map(|(name, rs)| (name.clone(), rs.iter().filter_map(|r| r.cost).collect()))
        .filter(|(_, costs): &(String, Vec<CellCost>)| !costs.is_empty())
        .collect();
    if per_algo.is_empty() {
        return None;
    }
    let costs: Vec<CellCost> = per_algo.iter().flat_map(|(_, c)| c.iter().copied()).collect();
    let finished: usize = groups.iter().map(|(_, rs)| rs.len()).sum();
    let which = if costs.len() == finished {
        format!("the {finished} finished {}", plural(finished))
    } else {
        format!(
            "the {} of {finished} finished cells whose `summary.json` times them (the others are unmetered and \
             their last invocation ran too few of their steps, or records no speed)",
            costs.len()
        )
    };
    let total: f64 = costs.iter().map(|c| c.core_hours).sum();
    let parts: Vec<String> = per_algo
        .iter()
        .map(|(name, c)| {
            let hours: Vec<f64> = c.iter().map(|c| c.core_hours).collect();
            format!("{name} {:.1} ({} {})", stats::mean(&hours), c.len(), plural(c.len()))
        })
        .collect();
    let extrapolated = costs.iter().filter(|c| c.basis == CostBasis::Extrapolated).count();
    // Metered and one-process figures are wall-clock measurements; only extrapolation estimates.
    let how = match extrapolated {
        0 => "measured",
        n if n == costs.len() => "estimated",
        _ => "measured and estimated",
    };
    let resumed = if extrapolated > 0 {
        format!(
            " {extrapolated} of the {} {} resumed unmetered: {} earlier parts are counted at the last part's speed, \
             which makes the figure high where the later part is the slower.",
            costs.len(),
            if extrapolated == 1 { "was" } else { "were" },
            if extrapolated == 1 { "its" } else { "their" }
        )
    } else {
        String::new()
    };
    Some(format!(
        "Compute ({how}, see above): about **{total:.1} core-hours** for {which}; \
         per cell, by algorithm: {}.{resumed}",
        parts.join(", ")
    ))
}

/// The across-critic std, as bias.csv's `member_std` holds it: the sample std (ddof 1) over
/// the K critics at each pair, mean over pairs, so that K = 2 and K = 5 compare; NaN for one
/// critic (`docs/guide.md`).
pub(super) fn member_std_ddof1(_: &RunResults, b: &crate::experiments::results::BiasRow) -> f64 {
    b.member_std
}

/// What [`crate::experiments::results::code_paths_of`] says of a summary without provenance.
const NOT_RECORDED: &str = "provenance not recorded";

/// Which matrix-product code path ran each cell, flagged where the experiment's cells differ:
/// runs on different code paths round differently, so they are not one run at another seed.
pub(super) fn provenance_line(runs: &[RunResults]) -> String {
    let mut paths: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for r in runs {
        paths
            .entry(r.code_path.as_str())
            .or_default()
            .push(format!("{}-s{}", r.algo, r.seed));
    }
    let list = |cells: &[String]| cells.join(", ");
    // Cells whose own parts ran on more than one path (resumed on another machine).
    let mixed: Vec<String> = runs
        .iter()
        .filter(|r| r.code_paths.len() > 1)
        .map(|r| format!("{}-s{} ({})", r.algo, r.seed, r.code_path))
        .collect();
    let within = if mixed.is_empty() {
        String::new()
    } else {
        format!(
            " **{} {} changed code path on a resume** (its parts round differently, so it is neither run): {}.",
            mixed.len(),
            if mixed.len() == 1 { "cell" } else { "cells" },
            mixed.join(", ")
        )
    };
    let line = match paths.len() {
        0 => String::new(),
        1 if paths.contains_key(NOT_RECORDED) => format!(
            "Code path: **provenance not recorded** for {} (their `summary.json` predates bc3's provenance \
             record, so nothing says which kernel and code path ran {}).",
            if runs.len() == 1 {
                "its one cell".to_owned()
            } else {
                format!("all {} cells", runs.len())
            },
            if runs.len() == 1 { "it" } else { "them" }
        ),
        1 => format!(
            "Code path: every cell ran on **{}** ({} {}).",
            paths.keys().next().copied().unwrap_or(""),
            runs.len(),
            if runs.len() == 1 { "cell" } else { "cells" }
        ),
        _ => {
            let parts: Vec<String> = paths
                .iter()
                .map(|(path, cells)| format!("**{path}**: {}", list(cells)))
                .collect();
            format!(
                "**Code paths differ between this experiment's cells** (their products round differently, so \
                 cells on different paths are different runs, not one run at another seed): {}.",
                parts.join("; ")
            )
        }
    };
    line + &within
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::report::fixtures::{DDPG, run};
    use crate::experiments::report::grouping::by_algo;

    #[test]
    fn cells_on_different_code_paths_are_flagged() {
        let agent = "members = 1\ntarget_rule = \"min\"";
        let same = vec![run("sac", 0, agent, &[]), run("sac", 1, agent, &[])];
        assert!(provenance_line(&same).starts_with("Code path: every cell ran on **gemm AVX-512**"));
        let mut mixed = same.clone();
        mixed[1].code_path = "MKL (branch not recorded)".into();
        let line = provenance_line(&mixed);
        assert!(
            line.contains("differ") && line.contains("**MKL (branch not recorded)**: sac-s1"),
            "{line}"
        );
        assert!(!line.contains("changed code path"), "{line}");
        let mut unrecorded = same.clone();
        for r in &mut unrecorded {
            r.code_path = NOT_RECORDED.into();
            r.code_paths = vec![NOT_RECORDED.into()];
        }
        assert!(
            provenance_line(&unrecorded).starts_with("Code path: **provenance not recorded** for all 2 cells"),
            "{}",
            provenance_line(&unrecorded)
        );
        // Every cell alike, but each ran AVX2 and then AVX-512 parts: flagged all the same.
        let mut resumed = same.clone();
        for r in &mut resumed {
            r.code_paths = vec!["gemm AVX2/FMA".into(), "gemm AVX-512".into()];
            r.code_path = r.code_paths.join(", then ");
        }
        let line = provenance_line(&resumed);
        assert!(
            line.contains("**2 cells changed code path on a resume**")
                && line.contains("sac-s0 (gemm AVX2/FMA, then gemm AVX-512)"),
            "{line}"
        );
    }

    #[test]
    fn the_compute_line_sums_core_hours_from_each_summary() {
        use crate::experiments::results::core_hours_of;
        let summary = |steps: u64, speed: f64, threads: u64, wall: f64| serde_json::json!({"steps": steps, "env_steps_per_s": speed, "threads": threads, "wall_seconds": wall});
        // 200k steps at 25 steps/s on 1 thread: 8000 s = 2.222 core-hours; on 2 threads twice that.
        let whole = core_hours_of(Some(&summary(200_000, 25.0, 1, 8000.0))).unwrap();
        assert!((whole.core_hours - 8000.0 / 3600.0).abs() < 1e-12, "{whole:?}");
        assert_eq!(whole.basis, CostBasis::OneProcess);
        let two = core_hours_of(Some(&summary(200_000, 25.0, 2, 8000.0))).unwrap();
        assert!((two.core_hours - 2.0 * whole.core_hours).abs() < 1e-12);
        // Resumed at 150k: the last invocation ran 50k steps in 2000 s, a quarter: extrapolated.
        let resumed = core_hours_of(Some(&summary(200_000, 25.0, 1, 2000.0))).unwrap();
        assert!(resumed.basis == CostBasis::Extrapolated && (resumed.core_hours - whole.core_hours).abs() < 1e-12);
        // Resumed 3k steps before the end (the Humanoid bc3 cells): too short to time the cell.
        assert_eq!(core_hours_of(Some(&summary(200_000, 6.1, 1, 453.0))), None);
        assert_eq!(core_hours_of(Some(&summary(1, 0.0, 1, 1.0))), None);
        assert_eq!(core_hours_of(None), None);
        // A metered summary is read as recorded, whatever its last invocation's speed says.
        let mut metered = summary(200_000, 6.1, 1, 453.0);
        metered["compute"] = serde_json::json!({"core_hours": 4.25, "seconds": 15300.0, "parts": []});
        assert_eq!(
            core_hours_of(Some(&metered)),
            Some(CellCost {
                core_hours: 4.25,
                basis: CostBasis::Metered
            })
        );
        // `null`: an earlier part ran unmetered, so the estimate applies.
        metered["compute"] = serde_json::Value::Null;
        assert_eq!(core_hours_of(Some(&metered)), None);

        let agent = "members = 2\ntarget_rule = \"min\"";
        let mut a = run("sac", 0, agent, &[]);
        let mut b = run("sac", 1, agent, &[]);
        let mut c = run("td3", 0, agent, &[]);
        let cost = |h: f64, basis: CostBasis| Some(CellCost { core_hours: h, basis });
        (a.cost, b.cost, c.cost) = (
            cost(1.0, CostBasis::OneProcess),
            cost(2.0, CostBasis::Extrapolated),
            cost(4.0, CostBasis::Metered),
        );
        let line = compute_line(&by_algo(&[a.clone(), b.clone(), c.clone()])).unwrap();
        assert!(
            line.starts_with(
                "Compute (measured and estimated, see above): about **7.0 core-hours** for the 3 finished cells"
            ),
            "{line}"
        );
        assert!(
            line.contains("sac 1.5 (2 cells)") && line.contains("td3 4.0 (1 cell)"),
            "{line}"
        );
        assert!(
            line.contains("1 of the 3 was resumed unmetered: its earlier parts"),
            "{line}"
        );
        assert!(
            compute_line(&by_algo(&[b]))
                .unwrap()
                .starts_with("Compute (estimated, see above)")
        );
        a.cost = None;
        let partial = compute_line(&by_algo(&[a.clone(), c.clone()])).unwrap();
        assert!(
            partial.starts_with("Compute (measured, see above)")
                && partial.contains("for the 1 of 2 finished cells whose"),
            "{partial}"
        );
        assert!(!partial.contains("resumed"), "{partial}");
        assert!(
            compute_line(&by_algo(&[c]))
                .unwrap()
                .contains("for the 1 finished cell;")
        );
        assert_eq!(compute_line(&by_algo(&[a])), None);
    }

    #[test]
    fn the_bias_protocol_line_states_m_r_and_the_cost_range() {
        let mut a = run("ddpg", 0, DDPG, &[(100, Some(0), 1.0, 1.0), (200, Some(100), 1.0, 1.0)]);
        (
            a.bias[0].pairs,
            a.bias[0].rollouts,
            a.bias[0].seconds,
            a.bias[0].env_steps,
        ) = (500, 10, 10.4, 18516);
        (
            a.bias[1].pairs,
            a.bias[1].rollouts,
            a.bias[1].seconds,
            a.bias[1].env_steps,
        ) = (500, 10, 612.6, 300000);
        let line = bias_protocol_line(&by_algo(&[a.clone()]));
        assert_eq!(
            line,
            "Bias measurements: 2 rows on M = 500 pairs x R = 10 rollouts; one took 10-613 s of wall-clock time \
             and 18516-300000 env steps (a deterministic policy's R rollouts from a pair are one simulation)."
        );
        // One row: one figure each, not a range of one.
        a.bias.truncate(1);
        assert_eq!(
            bias_protocol_line(&by_algo(&[a])),
            "Bias measurements: 1 row on M = 500 pairs x R = 10 rollouts; it took 10 s of wall-clock time \
             and 18516 env steps (a deterministic policy's R rollouts from a pair are one simulation)."
        );
    }
}
