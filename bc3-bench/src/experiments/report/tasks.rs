//! The paper's claims across its sets of tasks, as it states them (Figures 2 and 3): "BC3
//! outperforms other algorithms on high dimensional tasks: Humanoid, HumanoidStandup and Ant ...
//! both in terms of sample efficiency and average rewards" and "performs on par with other
//! algorithms on simple tasks: Hopper, Walker2d, HalfCheetah", judged on the controlled pair
//! (bc3 and the SAC that differs from it only in the critic ensemble) over every task of a set
//! at once: stratified over tasks, so that 3 tasks of 3 seeds a side can reach what one task
//! cannot (the exact rank test's least p falls from 0.1 to 2 / 20^3).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use bc3_core::{bootstrap, stats};

use super::claims::untrained_return;
use super::grouping::{Role, at_step, common_bias_steps, controlled, return_at, role};
use super::verdict::{
    BOOTSTRAP_ONLY, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, fmt_values, improvement, permutation_label, resampling_label,
};
use crate::experiments::plot::{Panel, Series, plot_runs, write_figure};
use crate::experiments::results::{RunResults, env_order};

/// The paper's high-dimensional set.
pub(super) const HIGH_DIM: [&str; 3] = ["Humanoid-v5", "HumanoidStandup-v5", "Ant-v5"];
/// The paper's low-dimensional ("simple") set.
pub(super) const LOW_DIM: [&str; 3] = ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"];
/// The budget the cells of these claims ran (`trainer.total_steps`): the common step.
pub(super) const BUDGET: u64 = 200_000;
/// The sample-efficiency point: the return at half the budget.
pub(super) const EARLY: u64 = 100_000;
/// "On par": the difference of the mean task-normalised returns (BC3 - SAC) lies, with its
/// whole 95% interval, inside this margin either side. Fixed on 2026-12-24, with 2 of the 18
/// low-dimensional cells finished.
pub(super) const ON_PAR_MARGIN: f64 = 0.10;

/// One task's controlled pair: BC3 (the paper preset) and its SAC.
pub(super) struct TaskPair<'a> {
    /// The task.
    pub(super) env: String,
    /// BC3's finished cells.
    pub(super) bc3: Vec<&'a RunResults>,
    /// The controlled SAC's finished cells (its algorithm name).
    pub(super) sac: (String, Vec<&'a RunResults>),
}

impl TaskPair<'_> {
    /// The untrained policy's return on this task: the mean over the pair's cells of their
    /// evaluations up to the first update.
    fn untrained(&self) -> Option<f64> {
        let u: Vec<f64> = self
            .bc3
            .iter()
            .chain(&self.sac.1)
            .filter_map(|r| untrained_return(r))
            .collect();
        (!u.is_empty()).then(|| stats::mean(&u))
    }

    /// `(bc3, sac)` returns at `step`, one per cell that evaluated there.
    fn returns(&self, step: u64) -> (Vec<f64>, Vec<f64>) {
        let at = |rs: &[&RunResults]| rs.iter().filter_map(|r| return_at(r, step)).collect();
        (at(&self.bc3), at(&self.sac.1))
    }

    /// The normalisation of this task at `step`: `(untrained, best)`, the best being the
    /// highest return at `step` of any cell of the pair; `None` where they do not span a range.
    fn scale(&self, step: u64) -> Option<(f64, f64)> {
        let (x, y) = self.returns(step);
        let best = x.iter().chain(&y).copied().fold(f64::NEG_INFINITY, f64::max);
        let untrained = self.untrained()?;
        (best > untrained).then_some((untrained, best))
    }
}

/// The controlled pairs of `runs` on the tasks of `set`: finished cells that ran [`BUDGET`]
/// steps, BC3 being the stochastic K-critic mean-target agent named `bc3` and its SAC the
/// group that differs from it only in the critic ensemble.
pub(super) fn task_pairs<'a>(runs: &[&'a RunResults], set: &[&str]) -> Vec<TaskPair<'a>> {
    let budget = |r: &RunResults| r.trainer.get("total_steps").and_then(|v| v.as_integer()) == Some(BUDGET as i64);
    let mut out = Vec::new();
    for env in set {
        let cells: Vec<&RunResults> = runs
            .iter()
            .copied()
            .filter(|r| r.env == *env && budget(r) && r.code_path != "unfinished")
            .collect();
        let bc3: Vec<&RunResults> = cells
            .iter()
            .copied()
            .filter(|r| r.algo == "bc3" && role(&r.agent) == Role::Bc3)
            .collect();
        let mut sacs: BTreeMap<&str, Vec<&RunResults>> = BTreeMap::new();
        for r in cells.iter().filter(|r| role(&r.agent) == Role::Sac) {
            sacs.entry(r.algo.as_str()).or_default().push(r);
        }
        let sac = sacs
            .into_iter()
            .find(|(_, rs)| bc3.is_empty() || controlled(&bc3, rs))
            .map(|(a, rs)| (a.to_owned(), rs));
        if let Some(sac) = sac {
            out.push(TaskPair {
                env: (*env).to_owned(),
                bc3,
                sac,
            });
        }
    }
    out
}

/// `[task][run]` scores of both sides at `step`, normalised per task (`(R - untrained) /
/// (best - untrained)`), over the tasks where both sides have a cell and the scale exists; and
/// those tasks' names.
fn normalised(pairs: &[TaskPair<'_>], step: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<String>) {
    let (mut x, mut y, mut tasks) = (Vec::new(), Vec::new(), Vec::new());
    for p in pairs {
        let (bx, sy) = p.returns(step);
        let Some((u, b)) = p.scale(step) else { continue };
        if bx.is_empty() || sy.is_empty() {
            continue;
        }
        let n = |v: &[f64]| v.iter().map(|r| (r - u) / (b - u)).collect::<Vec<f64>>();
        x.push(n(&bx));
        y.push(n(&sy));
        tasks.push(p.env.clone());
    }
    (x, y, tasks)
}

/// "On par": the difference of mean normalised returns (BC3 - SAC) with its stratified
/// bootstrap interval, and the verdict against ±[`ON_PAR_MARGIN`].
pub(super) fn on_par(x: &[Vec<f64>], y: &[Vec<f64>]) -> (bootstrap::Interval, &'static str) {
    let i = bootstrap::stratified_interval(
        &[x, y],
        &|g| bootstrap::aggregate_mean(&g[0]) - bootstrap::aggregate_mean(&g[1]),
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    let runs = |s: &[Vec<f64>]| s.iter().map(Vec::len).sum::<usize>();
    let v = if runs(x) < 2 || runs(y) < 2 {
        "needs >= 2 seeds"
    } else if i.low > -ON_PAR_MARGIN && i.high < ON_PAR_MARGIN {
        "agrees (the whole interval inside the margin)"
    } else if i.low >= ON_PAR_MARGIN || i.high <= -ON_PAR_MARGIN {
        "disagrees (the whole interval beyond the margin)"
    } else {
        "too short to tell (the interval reaches beyond the margin)"
    };
    (i, v)
}

/// Each task's pair biases (mean of all critics, plain return) at the pair's last common bias
/// step after the first update: `(task, step, bc3's per seed, SAC's per seed)`.
fn task_biases(pairs: &[TaskPair<'_>]) -> Vec<(String, u64, Vec<f64>, Vec<f64>)> {
    pairs
        .iter()
        .filter(|p| !p.bc3.is_empty() && !p.sac.1.is_empty())
        .filter_map(|p| {
            let all: Vec<&RunResults> = p.bc3.iter().chain(&p.sac.1).copied().collect();
            let step = *common_bias_steps(&all).last()?;
            let bias = |rs: &[&RunResults]| at_step(rs, step, |r, b| r.mean_bias(b, false));
            Some((p.env.clone(), step, bias(&p.bc3), bias(&p.sac.1)))
        })
        .collect()
}

/// Welch's 95% half-width of `(1/T) sum_t (mean(a_t) - mean(b_t))`, the tasks' mean difference
/// (Welch-Satterthwaite degrees of freedom over every group); `None` without 2 values a group.
fn welch_over_tasks(tasks: &[(Vec<f64>, Vec<f64>)]) -> Option<f64> {
    let w = 1.0 / tasks.len() as f64;
    let mut terms = Vec::new();
    for (a, b) in tasks {
        for g in [a, b] {
            if g.len() < 2 {
                return None;
            }
            terms.push((w * w * stats::sample_var(g) / g.len() as f64, g.len() as f64 - 1.0));
        }
    }
    let var: f64 = terms.iter().map(|(v, _)| v).sum();
    let df = var * var / terms.iter().map(|(v, n)| v * v / n).sum::<f64>();
    (var > 0.0).then(|| stats::t975(df) * var.sqrt())
}

/// A difference over tasks judged by its stratified bootstrap interval and Welch's t interval
/// around the same estimate: agrees only where both lie above 0, disagrees where both lie below.
fn both_intervals(boot: &bootstrap::Interval, half: Option<f64>) -> (String, &'static str) {
    let Some(h) = half else {
        return ("no interval (fewer than 2 seeds in a group)".into(), "needs >= 2 seeds");
    };
    let (lo, hi) = (boot.estimate - h, boot.estimate + h);
    let text = format!(
        "{} ({}), Welch's t [{lo:+.1}, {hi:+.1}]",
        fmt_signed(boot),
        resampling_label(boot.resampling)
    );
    let v = if boot.low > 0.0 && lo > 0.0 {
        "agrees"
    } else if boot.high < 0.0 && hi < 0.0 {
        "disagrees"
    } else if boot.low > 0.0 || boot.high < 0.0 {
        BOOTSTRAP_ONLY
    } else {
        "too short to tell (the 95% interval includes 0)"
    };
    (text, v)
}

fn fmt_signed(i: &bootstrap::Interval) -> String {
    format!("{:+.1} [{:+.1}, {:+.1}]", i.estimate, i.low, i.high)
}

/// Figure 1's bias claims for the pair over a set's tasks: a table of each task's biases, and
/// "BC3 is closer to the true value" (the tasks' mean of |bias(SAC)| - |bias(BC3)|) and Theorem
/// 3.2's "bias(BC3) >= bias(SAC)" (the tasks' mean of the signed difference).
fn bias_across_tasks(md: &mut String, pairs: &[TaskPair<'_>]) {
    let tasks = task_biases(pairs);
    if tasks.is_empty() {
        md.push_str("- Bias across the set's tasks: no task with bias rows of both sides yet.\n\n");
        return;
    }
    md.push_str(
        "Bias across the set's tasks (mean of all critics, plain return, at each task's last common bias \
         step after the first update; intervals stratified over tasks):\n\n\
         | task | step | bc3 bias | SAC bias |\n|---|---|---|---|\n",
    );
    for (env, step, b, s) in &tasks {
        let _ = writeln!(md, "| {env} | {step} | {} | {} |", fmt_values(b, 1), fmt_values(s, 1));
    }
    md.push('\n');
    let bc3: Vec<Vec<f64>> = tasks.iter().map(|t| t.2.clone()).collect();
    let sac: Vec<Vec<f64>> = tasks.iter().map(|t| t.3.clone()).collect();
    let per_task = |g: &[Vec<Vec<f64>>], f: &dyn Fn(f64, f64) -> f64| {
        let n = g[0].len() as f64;
        g[0].iter()
            .zip(&g[1])
            .map(|(b, s)| f(stats::mean(b), stats::mean(s)))
            .sum::<f64>()
            / n
    };
    let interval = |f: &dyn Fn(f64, f64) -> f64| {
        bootstrap::stratified_interval(&[&bc3, &sac], &|g| per_task(g, f), BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
    };
    let half = welch_over_tasks(&tasks.iter().map(|t| (t.2.clone(), t.3.clone())).collect::<Vec<_>>());
    let names: Vec<&str> = tasks.iter().map(|t| t.0.as_str()).collect();
    let (closer, v) = both_intervals(&interval(&|b, s| s.abs() - b.abs()), half);
    let _ = writeln!(
        md,
        "- \"BC3 is closer to the true value than SAC\" over {} (mean over tasks of |bias(SAC)| - |bias(bc3)|): {closer} → **{v}**",
        names.join(", ")
    );
    let (signed, v) = both_intervals(&interval(&|b, s| b - s), half);
    let _ = writeln!(
        md,
        "- Theorem 3.2, \"bias(bc3) >= bias(SAC)\" over {} (mean over tasks of the signed difference): {signed} → **{v}**\n",
        names.join(", ")
    );
}

/// `IQM [interval] / mean [interval]` of normalised scores.
fn aggregates(scores: &[Vec<f64>]) -> (bootstrap::Interval, bootstrap::Interval) {
    let iqm = bootstrap::stratified_interval(
        &[scores],
        &|g| bootstrap::aggregate_iqm(&g[0]),
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    let mean = bootstrap::stratified_interval(
        &[scores],
        &|g| bootstrap::aggregate_mean(&g[0]),
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    (iqm, mean)
}

fn fmt_interval(i: &bootstrap::Interval) -> String {
    format!("{:.2} [{:.2}, {:.2}]", i.estimate, i.low, i.high)
}

/// The section: for each set, its tasks' pair table, the aggregates and the claims at the
/// sample-efficiency point and the common step, and the figures (the six tasks' learning
/// curves of the pair; each set's IQM and P(BC3 > SAC) over the two steps).
pub(super) fn tasks_section(
    md: &mut String,
    experiments: &[Vec<RunResults>],
    fig_dir: &Path,
    page_dir: &Path,
) -> Result<()> {
    let all: Vec<&RunResults> = experiments.iter().flatten().collect();
    let sets = [("high-dimensional", &HIGH_DIM[..]), ("low-dimensional", &LOW_DIM[..])];
    let pairs: Vec<(&str, Vec<TaskPair<'_>>)> = sets.iter().map(|(n, s)| (*n, task_pairs(&all, s))).collect();
    if pairs.iter().all(|(_, p)| p.is_empty()) {
        return Ok(());
    }
    let rel = |p: &Path| super::section::relative_to(p, page_dir);
    let _ = writeln!(
        md,
        "## Claims across tasks (Figures 2 and 3 as the paper states them)\n\n\
         The controlled pair (bc3, the paper preset, against the SAC that differs from it only in the \
         critic ensemble), every finished cell of any experiment that ran {BUDGET} env steps, judged over \
         each of the paper's sets of tasks at once: high-dimensional {} and low-dimensional {}. Returns are \
         normalised per task, `(R - untrained) / (best - untrained)`, with `untrained` the mean of the \
         pair's evaluations up to their first update and `best` the highest return at that step of any \
         cell of the pair, so 1 is the pair's best run and 0 the untrained policy. P(BC3 > SAC) is the \
         probability that a BC3 run beats a SAC run of the same task, averaged over tasks (stratified \
         bootstrap over seeds within each task); its verdict needs the interval to exclude 0.5 and the \
         exact rank test (relabelling runs within each task) to reach p < 0.05, two-sided. \"On par\" \
         needs the 95% interval of the difference of mean normalised returns (BC3 - SAC) inside ±{ON_PAR_MARGIN} \
         (stated before the low-dimensional cells finished). Sample efficiency is read at {EARLY} env steps, \
         average reward at {BUDGET}.\n",
        HIGH_DIM.join(", "),
        LOW_DIM.join(", ")
    );
    let mut pair_cells: Vec<RunResults> = Vec::new();
    for (set, tasks) in &pairs {
        let names = if *set == "high-dimensional" {
            &HIGH_DIM[..]
        } else {
            &LOW_DIM[..]
        };
        let missing: Vec<&str> = names
            .iter()
            .copied()
            .filter(|t| {
                !tasks
                    .iter()
                    .any(|p| p.env == *t && !p.bc3.is_empty() && !p.sac.1.is_empty())
            })
            .collect();
        let _ = writeln!(md, "### The {set} set\n");
        if !missing.is_empty() {
            let _ = writeln!(
                md,
                "**Incomplete:** no finished cells of both sides yet on {}; the claims below use the other tasks only.\n",
                missing.join(", ")
            );
        }
        md.push_str(
            "| task | SAC | bc3 seeds | SAC seeds | untrained | bc3 at 100k | SAC at 100k | bc3 at 200k | SAC at 200k |\n\
             |---|---|---|---|---|---|---|---|---|\n",
        );
        let mean_or = |v: &[f64]| {
            if v.is_empty() {
                "-".to_owned()
            } else {
                format!("{:.1}", stats::mean(v))
            }
        };
        for p in tasks {
            let (b1, s1) = p.returns(EARLY);
            let (b2, s2) = p.returns(BUDGET);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                p.env,
                p.sac.0,
                p.bc3.len(),
                p.sac.1.len(),
                p.untrained().map_or_else(|| "-".into(), |u| format!("{u:.1}")),
                mean_or(&b1),
                mean_or(&s1),
                mean_or(&b2),
                mean_or(&s2)
            );
            pair_cells.extend(p.bc3.iter().chain(&p.sac.1).map(|r| (*r).clone()));
        }
        md.push('\n');
        // Per series: `(step, estimate, low, high)`.
        let mut curves: [Vec<(f64, f64, f64, f64)>; 3] = Default::default();
        for (what, step) in [("sample efficiency", EARLY), ("average reward", BUDGET)] {
            let (x, y, used) = normalised(tasks, step);
            if used.is_empty() {
                let _ = writeln!(md, "- At step {step} ({what}): no task with cells of both sides yet.");
                continue;
            }
            let (bi, bm) = aggregates(&x);
            let (si, sm) = aggregates(&y);
            let imp = improvement(&x, &y);
            curves[0].push((step as f64, bi.estimate, bi.low, bi.high));
            curves[1].push((step as f64, si.estimate, si.low, si.high));
            curves[2].push((step as f64, imp.interval.estimate, imp.interval.low, imp.interval.high));
            let _ = writeln!(
                md,
                "- At step {step} ({what}; tasks: {}): normalised IQM bc3 {}, SAC {}; normalised mean bc3 {}, SAC {} ({}).",
                used.join(", "),
                fmt_interval(&bi),
                fmt_interval(&si),
                fmt_interval(&bm),
                fmt_interval(&sm),
                resampling_label(bi.resampling)
            );
            let p_line = format!(
                "P(bc3 > SAC) = {} (n = {} and {} runs over {} {}; {})",
                fmt_interval(&imp.interval),
                imp.n.0,
                imp.n.1,
                used.len(),
                if used.len() == 1 { "task" } else { "tasks" },
                permutation_label(&imp.test)
            );
            if *set == "high-dimensional" {
                let _ = writeln!(
                    md,
                    "  - \"BC3 outperforms on high-dimensional tasks\" ({what}): {p_line} → **{}**",
                    imp.verdict
                );
            } else {
                let (d, v) = on_par(&x, &y);
                let _ = writeln!(
                    md,
                    "  - \"BC3 performs on par on simple tasks\" ({what}): difference of normalised means {} \
                     against ±{ON_PAR_MARGIN} → **{v}**; beside it, {p_line}.",
                    fmt_interval(&d)
                );
            }
        }
        md.push('\n');
        bias_across_tasks(md, tasks);
        if curves.iter().any(|c| !c.is_empty()) {
            let stem = fig_dir.join(format!("tasks-{}", set.split('-').next().unwrap_or(set)));
            let series = |label: &str, colour: usize, points: &[(f64, f64, f64, f64)]| Series {
                label: label.to_owned(),
                colour,
                points: points.iter().map(|p| (p.0, p.1, 0.0)).collect(),
                interval: Some(points.iter().map(|p| (p.2, p.3)).collect()),
            };
            write_figure(
                &stem,
                &format!("The {set} set: the controlled pair over its tasks"),
                &[
                    Panel {
                        title: "IQM of normalised returns (95% CI)".into(),
                        series: vec![series("bc3", 0, &curves[0]), series("SAC", 1, &curves[1])],
                    },
                    Panel {
                        title: "P(bc3 > SAC) (95% CI)".into(),
                        series: vec![series("P(bc3 > SAC)", 2, &curves[2])],
                    },
                ],
                "env steps",
                "",
                false,
            )?;
            let _ = writeln!(
                md,
                "![the {set} set's aggregate]({})\n",
                rel(&PathBuf::from(format!("{}.png", stem.display())))
            );
        }
    }
    if !pair_cells.is_empty() {
        pair_cells.sort_by_key(|r| env_order(&r.env));
        let stem = fig_dir.join("tasks-pair");
        plot_runs(
            &pair_cells,
            &stem,
            Some("The controlled pair on the paper's tasks (mean and 95% band over seeds)"),
        )?;
        let _ = writeln!(
            md,
            "![the controlled pair's learning curves on every task]({})\n",
            rel(&PathBuf::from(format!("{}.png", stem.display())))
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::report::verdict::PERMUTATION_GATE;

    /// Three tasks, three seeds a side, BC3 above SAC on every one: the stratified rank test
    /// can reach 2 / 20^3 = 2.5e-4, and does.
    #[test]
    fn three_tasks_of_three_seeds_can_decide_what_one_task_cannot() {
        let x: Vec<Vec<f64>> = (0..3).map(|t| vec![10.0 + t as f64, 11.0, 12.0]).collect();
        let y: Vec<Vec<f64>> = (0..3).map(|t| vec![1.0 + t as f64, 2.0, 3.0]).collect();
        let all = improvement(&x, &y);
        assert_eq!(all.interval.estimate, 1.0);
        assert!((all.test.p_value - 2.0 / 8000.0).abs() < 1e-12, "{}", all.test.p_value);
        assert!((all.test.least_p_value - 2.0 / 8000.0).abs() < 1e-12);
        assert_eq!(all.verdict, "BC3 better: agrees");
        // One task of the same data: the least p is 2 / 20 = 0.1, so no verdict.
        let one = improvement(&x[..1], &y[..1]);
        assert!((one.test.least_p_value - 0.1).abs() < 1e-12);
        assert_eq!(one.verdict, PERMUTATION_GATE);
        // SAC above BC3 everywhere: disagrees.
        assert_eq!(improvement(&y, &x).verdict, "BC3 worse: disagrees");
    }

    #[test]
    fn on_par_needs_the_whole_interval_inside_the_margin() {
        let x: Vec<Vec<f64>> = (0..3).map(|_| vec![0.80, 0.81, 0.82]).collect();
        let close: Vec<Vec<f64>> = (0..3).map(|_| vec![0.79, 0.80, 0.83]).collect();
        let (d, v) = on_par(&x, &close);
        assert!(d.low > -ON_PAR_MARGIN && d.high < ON_PAR_MARGIN, "{d:?}");
        assert!(v.starts_with("agrees"), "{v}");
        let far: Vec<Vec<f64>> = (0..3).map(|_| vec![0.40, 0.45, 0.50]).collect();
        assert!(on_par(&x, &far).1.starts_with("disagrees"));
        let noisy: Vec<Vec<f64>> = (0..3).map(|_| vec![0.2, 0.8, 1.4]).collect();
        assert!(on_par(&x, &noisy).1.starts_with("too short"));
        assert_eq!(on_par(&x[..1], &[vec![0.5]]).1, "needs >= 2 seeds");
    }

    /// Cells of the pair on three tasks (and a cell of another budget, left out): the section
    /// finds the pairs, normalises per task and states its claims.
    #[test]
    fn the_section_reads_the_pair_on_each_task_of_a_set() {
        use crate::experiments::report::fixtures::{BC3, SAC_T1, run};
        let cell = |algo: &str, agent: &str, env: &str, seed: u64, ret: f64| {
            let mut r = run(algo, seed, agent, &[]);
            r.env = env.into();
            r.trainer
                .insert("total_steps".into(), toml::Value::Integer(BUDGET as i64));
            r.learning_starts = 10_000;
            r.eval = vec![(10_000, 0.0), (EARLY, ret / 2.0), (BUDGET, ret)];
            r
        };
        let mut runs = Vec::new();
        for env in HIGH_DIM {
            for s in 0..3 {
                runs.push(cell("bc3", BC3, env, s, 100.0 + s as f64));
                runs.push(cell("sac-table1", SAC_T1, env, s, 50.0 + s as f64));
            }
        }
        let mut short = cell("bc3", BC3, "Hopper-v5", 0, 1.0);
        short.trainer.insert("total_steps".into(), toml::Value::Integer(50_000));
        runs.push(short);
        let refs: Vec<&RunResults> = runs.iter().collect();
        let pairs = task_pairs(&refs, &HIGH_DIM);
        assert_eq!(pairs.len(), 3);
        assert!(
            pairs
                .iter()
                .all(|p| p.bc3.len() == 3 && p.sac.1.len() == 3 && p.sac.0 == "sac-table1")
        );
        assert!(
            task_pairs(&refs, &LOW_DIM).is_empty(),
            "the 50k cell is not of this budget"
        );
        // Normalised: BC3's best cell is 1, the untrained policy 0.
        let (x, _, tasks) = normalised(&pairs, BUDGET);
        assert_eq!(tasks.len(), 3);
        assert!((x[0][2] - 1.0).abs() < 1e-12, "{x:?}");
        let dir = tempfile::tempdir().unwrap();
        let mut md = String::new();
        tasks_section(&mut md, &[runs], dir.path(), dir.path()).unwrap();
        assert!(
            md.contains("\"BC3 outperforms on high-dimensional tasks\" (average reward): P(bc3 > SAC) = 1.00"),
            "{md}"
        );
        assert!(md.contains("p = 0.00025") || md.contains("p = 2.5e-4"), "{md}");
        assert!(md.contains("**BC3 better: agrees**"), "{md}");
        assert!(dir.path().join("tasks-high.png").is_file());
        assert!(dir.path().join("tasks-pair.png").is_file());
        assert!(md.contains("no task with bias rows of both sides yet"), "{md}");
    }

    /// The pair's biases over three tasks: BC3 near 0, SAC at -20, three seeds each. BC3 is
    /// closer on every task and above SAC (Theorem 3.2), by both intervals.
    #[test]
    fn bias_claims_are_judged_over_the_tasks_of_a_set() {
        use crate::experiments::report::fixtures::{BC3, SAC_T1, run};
        let cell = |algo: &str, agent: &str, env: &str, seed: u64, bias: f64| {
            let mut r = run(algo, seed, agent, &[(BUDGET, Some(190_000), bias + 10.0, bias)]);
            r.env = env.into();
            r.trainer
                .insert("total_steps".into(), toml::Value::Integer(BUDGET as i64));
            r.eval = vec![(10_000, 0.0), (BUDGET, 1.0)];
            r
        };
        let mut runs = Vec::new();
        for env in HIGH_DIM {
            for s in 0..3 {
                let x = s as f64 - 1.0;
                runs.push(cell("bc3", BC3, env, s, 0.5 * x));
                runs.push(cell("sac-table1", SAC_T1, env, s, -20.0 + x));
            }
        }
        let refs: Vec<&RunResults> = runs.iter().collect();
        let pairs = task_pairs(&refs, &HIGH_DIM);
        let mut md = String::new();
        bias_across_tasks(&mut md, &pairs);
        let line = |needle: &str| md.lines().find(|l| l.contains(needle)).unwrap_or_default().to_owned();
        assert!(
            line("closer to the true value").starts_with("- \"BC3 is closer"),
            "{md}"
        );
        assert!(line("closer to the true value").contains("+20.0 ["), "{md}");
        assert!(line("closer to the true value").ends_with("**agrees**"), "{md}");
        assert!(line("Theorem 3.2").ends_with("**agrees**"), "{md}");
        // Welch over the 6 groups: var = (1/9) * 3 * (0.25/3 + 1/3), df from the groups.
        assert_eq!(welch_over_tasks(&[(vec![1.0], vec![1.0, 2.0])]), None);
    }
}
