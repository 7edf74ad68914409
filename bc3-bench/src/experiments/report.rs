//! `report RESULTS_DIR --out docs/results.md`: the results page, regenerated from the committed
//! small run files (`results/<experiment>/<run>/{config.toml, eval.csv, bias.csv, ...}`): one
//! section per experiment with its figures (PNG + SVG beside the page), a returns table, the
//! bias tables, and for each of the paper's claims a verdict computed from the numbers:
//! "agrees" or "disagrees" when the 95% confidence interval over seeds lies on one side of the
//! line, "too short to tell" when it straddles it. P(BC3 > X)'s verdict also needs the exact
//! rank test of the same statistic to reach 5%, which no 2- or 3-seed comparison can. Nothing
//! here is tuned or entered by hand.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::experiments::plot::plot_runs;
use bc3_core::write_atomic;
use bc3_core::{bootstrap, permutation, stats};

use crate::experiments::results::{CellCost, CostBasis, RunResults, algo_order, find_runs};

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

/// `(mean, 95% CI half-width)` of `values` over seeds (Student's t); no half-width for fewer
/// than two seeds.
fn ci(values: &[f64]) -> (f64, Option<f64>) {
    (stats::mean(values), stats::ci95(values))
}

/// [`fmt_ci`] of per-seed values, saying so when there are none.
fn fmt_values(values: &[f64], digits: usize) -> String {
    if values.is_empty() {
        "no seeds".into()
    } else {
        fmt_ci(ci(values), digits)
    }
}

fn fmt_ci((m, h): (f64, Option<f64>), digits: usize) -> String {
    match h {
        _ if m.is_nan() => "not measured".into(),
        Some(h) => format!("{m:.digits$} ± {h:.digits$}"),
        None => format!("{m:.digits$} (1 seed: no interval)"),
    }
}

/// A run's return at env step `step`: the mean of its last [`FINAL_EVALS`] evaluations at or
/// before `step`; `None` for a run that has not evaluated at `step` itself (cut off earlier).
fn return_at(r: &RunResults, step: u64) -> Option<f64> {
    let upto: Vec<f64> = r.eval.iter().filter(|e| e.0 <= step).map(|e| e.1).collect();
    let reached = r.eval.iter().any(|e| e.0 == step);
    (reached && !upto.is_empty()).then(|| stats::mean(&upto[upto.len().saturating_sub(FINAL_EVALS)..]))
}

/// The step every finished run of `groups` has evaluated at, the latest such: return claims
/// compare all cells there, so a longer run is not compared at its own later end.
fn common_eval_step(groups: &[(String, Vec<&RunResults>)]) -> Option<u64> {
    let runs: Vec<&RunResults> = groups.iter().flat_map(|(_, rs)| rs.iter().copied()).collect();
    let first = runs.first()?;
    first
        .eval
        .iter()
        .rev()
        .map(|e| e.0)
        .find(|&s| runs.iter().all(|r| r.eval.iter().any(|e| e.0 == s)))
}

/// Welch's 95% CI of `mean(a) - mean(b)`: `(difference, half-width)`; `None` without 2
/// values in each.
fn diff_ci(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    stats::welch_ci95(a, b)
}

/// What fewer than two seeds in a group allow.
const NEEDS_SEEDS: &str = "needs >= 2 seeds";

/// What a zero-width interval (zero variance over seeds) allows.
const ZERO_VARIANCE: &str = "no verdict (zero variance over seeds)";

/// The verdict on "x > 0" (or "x < 0" with `positive = false`) from a 95% CI; none from a
/// zero-width interval.
fn verdict((m, h): (f64, f64), positive: bool) -> &'static str {
    if h <= 0.0 || !h.is_finite() {
        return ZERO_VARIANCE;
    }
    let (lo, hi) = (m - h, m + h);
    match (positive, lo > 0.0, hi < 0.0) {
        (true, true, _) | (false, _, true) => "agrees",
        (true, _, true) | (false, true, _) => "disagrees",
        _ => "too short to tell (the 95% CI includes 0)",
    }
}

/// The verdict on the sign of the mean of `values` over seeds (see [`verdict`]): none from
/// fewer than two seeds, or from values that were not measured.
fn sign_verdict(values: &[f64], positive: bool) -> &'static str {
    if values.iter().any(|v| v.is_nan()) {
        return "not measured by these runs";
    }
    match stats::ci95(values) {
        Some(h) => verdict((stats::mean(values), h), positive),
        None => NEEDS_SEEDS,
    }
}

/// The verdict on "mean(a) > mean(b)" from Welch's interval of the difference.
fn diff_verdict(a: &[f64], b: &[f64]) -> &'static str {
    if a.iter().chain(b).any(|v| v.is_nan()) {
        return "not measured by these runs";
    }
    diff_ci(a, b).map_or(NEEDS_SEEDS, |c| verdict(c, true))
}

/// Runs of one experiment grouped by algorithm, BC3 first.
fn by_algo(runs: &[RunResults]) -> Vec<(String, Vec<&RunResults>)> {
    let mut groups: BTreeMap<(usize, String), Vec<&RunResults>> = BTreeMap::new();
    for r in runs {
        groups.entry(algo_order(&r.algo)).or_default().push(r);
    }
    groups.into_iter().map(|((_, a), rs)| (a, rs)).collect()
}

/// The steps every run of `rs` measured bias at after its first gradient update (the only
/// rows claims use).
fn common_bias_steps(rs: &[&RunResults]) -> Vec<u64> {
    let mut steps: Vec<u64> = rs
        .first()
        .map(|r| r.bias.iter().filter(|b| r.trained(b)).map(|b| b.step).collect())
        .unwrap_or_default();
    steps.retain(|s| rs.iter().all(|r| r.bias.iter().any(|b| b.step == *s && r.trained(b))));
    steps
}

/// Per-seed values of `f` at bias step `step`.
fn at_step(
    rs: &[&RunResults],
    step: u64,
    f: impl Fn(&RunResults, &crate::experiments::results::BiasRow) -> f64,
) -> Vec<f64> {
    rs.iter()
        .filter_map(|r| r.bias.iter().find(|b| b.step == step).map(|b| f(r, b)))
        .collect()
}

fn returns_table(md: &mut String, groups: &[(String, Vec<&RunResults>)], step: u64) {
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

fn bias_table(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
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
fn bias_protocol_line(groups: &[(String, Vec<&RunResults>)]) -> String {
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
fn compute_line(groups: &[(String, Vec<&RunResults>)]) -> Option<String> {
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

/// The across-critic std with ddof 1 (bias.csv's `member_std` is ddof 0 over the K critics,
/// mean over pairs: scaling each pair's std by `sqrt(K / (K - 1))` scales the mean), so that
/// K = 2 and K = 5 compare; NaN for one critic.
fn member_std_ddof1(r: &RunResults, b: &crate::experiments::results::BiasRow) -> f64 {
    let k = b
        .members
        .or_else(|| {
            r.agent
                .get("members")
                .and_then(|v| v.as_integer())
                .and_then(|k| usize::try_from(k).ok())
        })
        .unwrap_or(0);
    if k < 2 {
        f64::NAN
    } else {
        b.member_std * (k as f64 / (k - 1) as f64).sqrt()
    }
}

/// What an algorithm is by its config, not by its name: the groups a claim compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    /// A stochastic actor over K >= 2 critics with the mean target (BC3 and its ablations).
    Bc3,
    /// A stochastic actor over 2 critics with the min target (SAC).
    Sac,
    /// A deterministic actor over 2 or more critics with the min target (TD3).
    Td3,
    /// A deterministic actor over one critic (DDPG).
    Ddpg,
    /// Anything else (a user's rule).
    Other,
}

/// The role of a run's `[agent]` table.
pub(crate) fn role(agent: &toml::Table) -> Role {
    let actor = agent.get("actor").and_then(|v| v.as_str()).unwrap_or("");
    let members = agent.get("members").and_then(|v| v.as_integer()).unwrap_or(0);
    let rule = agent.get("target_rule").and_then(|v| v.as_str()).unwrap_or("");
    match (actor, members, rule) {
        ("deterministic", 1, _) => Role::Ddpg,
        ("deterministic", k, "min") if k >= 2 => Role::Td3,
        ("stochastic", 2, "min") => Role::Sac,
        ("stochastic", k, "mean") if k >= 2 => Role::Bc3,
        _ => Role::Other,
    }
}

/// The groups of `groups` in `role`.
fn with_role<'a>(groups: &'a [(String, Vec<&'a RunResults>)], wanted: Role) -> Vec<(&'a str, &'a [&'a RunResults])> {
    groups
        .iter()
        .filter(|(_, rs)| rs.first().is_some_and(|r| role(&r.agent) == wanted))
        .map(|(a, rs)| (a.as_str(), rs.as_slice()))
        .collect()
}

/// What a BC3 claim against other methods says in an experiment of BC3 variants only.
const NO_OTHER_ALGORITHM: &str = "no algorithm other than BC3 variants in this experiment (variants of bc3 that \
     differ only in the critic ensemble are compared with it in \"Figures 4 and 5 across experiments\").";

/// What a BC3 claim against other methods says when nothing else has finished:
/// [`NO_OTHER_ALGORITHM`] for an experiment of several BC3 variants, else that none has yet.
fn no_other_algorithm(bc3_groups: usize) -> &'static str {
    if bc3_groups >= 2 {
        NO_OTHER_ALGORITHM
    } else {
        "no finished run of another algorithm in this experiment yet."
    }
}

/// How the page names a BC3-role group in a claim: `BC3`, or `BC3 (name)` for another name.
fn bc3_label(name: &str) -> String {
    if name == "bc3" {
        "BC3".into()
    } else {
        format!("BC3 ({name})")
    }
}

/// "|mean bias| of `left` below `right`'s": the difference of the groups' absolute mean biases
/// (right - left) with its 95% stratified bootstrap interval over seeds (exact for few seeds),
/// and the verdict: agrees where the interval lies above 0, disagrees below; none from fewer
/// than 2 seeds a side or zero variance.
fn closer_claim(left: &[f64], right: &[f64]) -> (String, &'static str) {
    if left.iter().chain(right).any(|v| v.is_nan()) {
        return ("not measured".into(), "not measured by these runs");
    }
    if left.len() < 2 || right.len() < 2 {
        return (format!("n = {} and {}", left.len(), right.len()), NEEDS_SEEDS);
    }
    let (l, r) = (vec![left.to_vec()], vec![right.to_vec()]);
    let i = bootstrap::stratified_interval(
        &[&l, &r],
        &|g| stats::mean(&g[1][0]).abs() - stats::mean(&g[0][0]).abs(),
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    let text = format!(
        "|mean bias| {:.1} vs {:.1}; difference {:+.1} [{:+.1}, {:+.1}] ({}, n = {} and {})",
        stats::mean(left).abs(),
        stats::mean(right).abs(),
        i.estimate,
        i.low,
        i.high,
        resampling_label(i.resampling),
        left.len(),
        right.len()
    );
    // No permutation gate here, unlike P(BC3 > X): relabelling runs between groups whose
    // biases have opposite signs pulls both means towards 0, so a test of |mean| differences
    // cannot reject even noiseless biases of +11 and -21 at 5 seeds each (p = 52 / 252).
    let v = if stats::sample_var(left) + stats::sample_var(right) == 0.0 {
        ZERO_VARIANCE
    } else if i.low > 0.0 {
        "agrees"
    } else if i.high < 0.0 {
        "disagrees"
    } else {
        "too short to tell (the 95% interval includes 0)"
    };
    (text, v)
}

/// The level the exact rank test must reach before P(BC3 > X)'s verdict stands (two-sided).
const PERMUTATION_LEVEL: f64 = 0.05;

/// The verdict where P(BC3 > X)'s bootstrap interval excludes 0.5 but the exact rank test of
/// the same statistic (Mann-Whitney's, by relabelling) does not reach [`PERMUTATION_LEVEL`]:
/// at 2 or 3 seeds a side no data can (the least p is 0.2 at 2 and 3 seeds, 0.1 at 3 and 3),
/// so the percentile interval alone would give verdicts no rank test supports.
const PERMUTATION_GATE: &str =
    "too short to tell (the interval excludes 0.5, but the exact rank test does not reach 5%)";

/// The rank test as the page prints it: its p-value, its relabellings, and the least p
/// these seed counts allow.
fn permutation_label(t: &permutation::PermutationTest) -> String {
    match t.relabelling {
        permutation::Relabelling::Exact { count } => format!(
            "rank test p = {:.3}, exact over all {count} relabellings, the least p these seeds allow {:.3}",
            t.p_value, t.least_p_value
        ),
        permutation::Relabelling::Random { count } => {
            format!("rank test p = {:.3}, over {count} random relabellings", t.p_value)
        }
    }
}

/// Random resamples where a bootstrap is not enumerated exactly, and their seed (fixed, so a
/// page regenerates to the same numbers).
const BOOTSTRAP_RESAMPLES: usize = 20_000;
const BOOTSTRAP_SEED: u64 = 0x51a7;

fn resampling_label(r: bootstrap::Resampling) -> String {
    match r {
        bootstrap::Resampling::Exact { resamples } => format!("exact bootstrap, all {resamples} resamples"),
        bootstrap::Resampling::Random { resamples } => format!("bootstrap, {resamples} resamples"),
    }
}

/// The critic estimate a bias claim reads: the same for every algorithm in one claim.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Estimator {
    /// The plain mean over all K critics (REDQ's estimate; BC3's and DDPG's own).
    MeanOfCritics,
    /// The agent's own target rule (min of 2 for SAC/TD3, mean of K for BC3, the one critic).
    Own,
}

impl Estimator {
    fn label(self) -> &'static str {
        match self {
            Self::MeanOfCritics => "mean of all critics",
            Self::Own => "own estimate (target rule)",
        }
    }

    /// A run's bias at a row under this estimator, against the plain or the soft return.
    fn bias(self, r: &RunResults, b: &crate::experiments::results::BiasRow, soft: bool) -> f64 {
        match (self, soft) {
            (Self::MeanOfCritics, _) => r.mean_bias(b, soft),
            (Self::Own, false) => b.bias,
            (Self::Own, true) => b.soft_bias,
        }
    }
}

/// Fields of `[agent]` in which a controlled pair may differ: the ensemble, and the name.
const ENSEMBLE_KEYS: [&str; 5] = ["name", "members", "bagging", "target_rule", "actor_rule"];

/// Whether two groups differ only in the critic ensemble (same hyperparameters and schedule
/// otherwise): a gap between them is the ensemble's.
fn controlled(a: &[&RunResults], b: &[&RunResults]) -> bool {
    same_but_ensemble(a, b, &["seed"])
}

/// Whether two groups run the same tasks with the same agent but for [`ENSEMBLE_KEYS`], and the
/// same `[trainer]` but for `trainer_keys`: every run of `a` against every run of `b` on its task
/// (a multi-task group, or a seed run with another config, is judged by all its runs, not its
/// first), and both groups cover the same tasks.
fn same_but_ensemble(a: &[&RunResults], b: &[&RunResults], trainer_keys: &[&str]) -> bool {
    let strip = |t: &toml::Table, keys: &[&str]| -> toml::Table {
        t.iter()
            .filter(|(k, _)| !keys.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    };
    let tasks = |g: &[&RunResults]| {
        g.iter()
            .map(|r| r.env.clone())
            .collect::<std::collections::BTreeSet<_>>()
    };
    if a.is_empty() || tasks(a) != tasks(b) {
        return false;
    }
    a.iter().all(|x| {
        b.iter().filter(|y| y.env == x.env).all(|y| {
            strip(&x.agent, &ENSEMBLE_KEYS) == strip(&y.agent, &ENSEMBLE_KEYS)
                && strip(&x.trainer, trainer_keys) == strip(&y.trainer, trainer_keys)
        })
    })
}

/// "controlled" or "paper presets" for a comparison of BC3 with `other`.
fn comparison_kind(bc3: &[&RunResults], other: &[&RunResults]) -> &'static str {
    if controlled(bc3, other) {
        "controlled: the two differ only in the critic ensemble"
    } else {
        "not controlled: the presets differ in more than the ensemble (learning rate, temperature, warm-up)"
    }
}

/// A claim's test: each compared group's per-seed values -> (its numbers, its verdict).
type ClaimTest<'a> = dyn Fn(&[Vec<f64>]) -> (String, &'static str) + 'a;

/// One claim's numbers under one estimator at `step`: what the line says after the claim.
fn claim_text(
    step: u64,
    sets: &[(&str, &[&RunResults])],
    test: &ClaimTest<'_>,
    estimator: Estimator,
    soft: bool,
) -> String {
    let values: Vec<Vec<f64>> = sets
        .iter()
        .map(|(_, rs)| at_step(rs, step, |r, b| estimator.bias(r, b, soft)))
        .collect();
    let (numbers, v) = test(&values);
    format!("{}: {numbers} → **{v}**", estimator.label())
}

/// Figure 1's claims at the last bias step common to the runs involved (rows after the first
/// update only), for the plain and the soft return. Each claim is judged under the mean of all
/// critics (one estimator for every algorithm) with the agents' own estimates beside it; the
/// theorems' signed ordering (bias DDPG >= BC3 >= SAC) stands beside the paper's |bias| claims.
fn bias_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)]) {
    let last_step = |sets: &[&[&RunResults]]| {
        let all: Vec<&RunResults> = sets.iter().flat_map(|s| s.iter().copied()).collect();
        common_bias_steps(&all).last().copied()
    };
    let n = |v: &[f64]| v.len();
    // Groups by what they are (their configs), not by their names.
    let sacs = with_role(groups, Role::Sac);
    let bc3s = with_role(groups, Role::Bc3);
    let ddpg = with_role(groups, Role::Ddpg).into_iter().next().map(|(_, rs)| rs);
    let estimators = [Estimator::MeanOfCritics, Estimator::Own];
    for (which, soft) in [("plain return", false), ("soft return", true)] {
        let _ = writeln!(md, "- Against the {which}:");
        let mut line = |claim: String, sets: Vec<(&str, &[&RunResults])>, test: &ClaimTest<'_>| {
            let slices: Vec<&[&RunResults]> = sets.iter().map(|(_, rs)| *rs).collect();
            let text = match last_step(&slices) {
                Some(step) => {
                    let parts: Vec<String> = estimators
                        .iter()
                        .map(|e| claim_text(step, &sets, test, *e, soft))
                        .collect();
                    format!("at step {step}: {}", parts.join("; beside it, "))
                }
                None => "no bias step after the first update common to these runs yet".into(),
            };
            let _ = writeln!(md, "  - {claim}: {text};");
        };
        // The paper's signed claims about single algorithms.
        if let Some(d) = ddpg {
            line("\"DDPG overestimates\" (bias > 0)".into(), vec![("ddpg", d)], &|v| {
                (
                    format!("bias {} (n = {})", fmt_values(&v[0], 1), n(&v[0])),
                    sign_verdict(&v[0], true),
                )
            });
        }
        for (name, rs) in &sacs {
            line(
                format!("\"SAC underestimates\" ({name}, bias < 0)"),
                vec![(name, rs)],
                &|v| {
                    (
                        format!("bias {} (n = {})", fmt_values(&v[0], 1), n(&v[0])),
                        sign_verdict(&v[0], false),
                    )
                },
            );
        }
        if bc3s.is_empty() {
            let _ = writeln!(
                md,
                "  - BC3's claims: no BC3 runs (stochastic actor, K >= 2 critics, mean target) yet;"
            );
            continue;
        }
        if sacs.is_empty() && ddpg.is_none() {
            let others = groups
                .iter()
                .any(|(_, rs)| rs.first().is_some_and(|r| role(&r.agent) != Role::Bc3));
            let why = if others {
                "no SAC or DDPG runs to compare with."
            } else {
                no_other_algorithm(bc3s.len())
            };
            let _ = writeln!(md, "  - BC3's claims (against DDPG and SAC): {why}");
            continue;
        }
        for &(bc3_name, b) in &bc3s {
            let label = bc3_label(bc3_name);
            // "BC3 is closest": the groups' |mean bias|, the interval of their difference.
            let others: Vec<(&str, &[&RunResults])> = sacs.iter().copied().chain(ddpg.map(|d| ("ddpg", d))).collect();
            for (name, rs) in &others {
                line(
                    format!(
                        "\"{label} is closer to the true value than {name}\" (|mean bias| over seeds; {})",
                        comparison_kind(b, rs)
                    ),
                    vec![(bc3_name, b), (name, rs)],
                    &|v| closer_claim(&v[0], &v[1]),
                );
            }
            // The theorems' signed ordering: bias(DDPG) >= bias(BC3) >= bias(SAC).
            let ordering = |hi: &[f64], lo: &[f64]| -> (String, &'static str) {
                let d = match diff_ci(hi, lo) {
                    _ if hi.iter().chain(lo).any(|v| v.is_nan()) => "not measured".to_string(),
                    Some(c) => format!("{:.1} ± {:.1}", c.0, c.1),
                    None => NEEDS_SEEDS.to_string(),
                };
                (format!("difference {d} (Welch 95% CI)"), diff_verdict(hi, lo))
            };
            if let Some(d) = ddpg {
                line(
                    format!(
                        "Theorem 3.1, \"bias(DDPG) >= bias({label})\" (signed; {})",
                        comparison_kind(b, d)
                    ),
                    vec![("ddpg", d), (bc3_name, b)],
                    &|v| ordering(&v[0], &v[1]),
                );
            }
            for (name, rs) in &sacs {
                line(
                    format!(
                        "Theorem 3.2, \"bias({label}) >= bias({name})\" (signed; {})",
                        comparison_kind(b, rs)
                    ),
                    vec![(bc3_name, b), (name, rs)],
                    &|v| ordering(&v[0], &v[1]),
                );
            }
        }
    }
    md.push('\n');
}

/// "BC3 learns at least as well": BC3's final return against every other algorithm's.
fn return_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)], claim: &str, step: u64) {
    let bc3s = with_role(groups, Role::Bc3);
    let Some(&(bc3_name, bc3)) = bc3s.iter().find(|(n, _)| *n == "bc3").or(bc3s.first()) else {
        let _ = writeln!(md, "- \"{claim}\": no BC3 runs yet.\n");
        return;
    };
    // BC3 against the other algorithms only: its own variants are not "other methods" (the
    // ablations are compared with bc3 in the section across experiments).
    let others: Vec<&(String, Vec<&RunResults>)> = groups
        .iter()
        .filter(|(_, rs)| rs.first().is_some_and(|r| role(&r.agent) != Role::Bc3))
        .collect();
    if others.is_empty() {
        let _ = writeln!(md, "- \"{claim}\": {}\n", no_other_algorithm(bc3s.len()));
        return;
    }
    let b: Vec<f64> = bc3.iter().filter_map(|r| return_at(r, step)).collect();
    let _ = writeln!(
        md,
        "- \"{claim}\" (return at step {step} of {} minus the other's, Welch 95% CI):",
        bc3_label(bc3_name)
    );
    for (algo, rs) in others {
        let kind = comparison_kind(bc3, rs);
        let o: Vec<f64> = rs.iter().filter_map(|r| return_at(r, step)).collect();
        let text = match diff_ci(&b, &o) {
            Some(c) => {
                let v = match verdict(c, true) {
                    "agrees" => "BC3 better: agrees",
                    "disagrees" => "BC3 worse: disagrees",
                    _ => "no detectable difference at this budget and seed count: too short to tell",
                };
                format!("{} → **{v}**", fmt_ci((c.0, Some(c.1)), 1))
            }
            None => NEEDS_SEEDS.into(),
        };
        let _ = writeln!(md, "  - vs {algo} ({kind}): {text};");
    }
    md.push('\n');
}

/// The untrained policy's return of a run: the mean of its evaluations at or before
/// `learning_starts` (no update has changed the policy yet), else its first evaluation.
fn untrained_return(r: &RunResults) -> Option<f64> {
    let before: Vec<f64> = r
        .eval
        .iter()
        .filter(|e| e.0 <= r.learning_starts)
        .map(|e| e.1)
        .collect();
    if before.is_empty() {
        r.eval.first().map(|e| e.1)
    } else {
        Some(stats::mean(&before))
    }
}

/// Figure 2's "DDPG fails to make any progress on Humanoid": per seed, the return at `step`
/// minus the untrained policy's, with its Student-t 95% CI over seeds. An interval above 0 is
/// progress (the claim disagrees); one that includes 0 finds none at this budget.
fn ddpg_progress_claim(md: &mut String, groups: &[(String, Vec<&RunResults>)], step: u64) {
    for (name, rs) in with_role(groups, Role::Ddpg) {
        let gains: Vec<f64> = rs
            .iter()
            .filter_map(|r| Some(return_at(r, step)? - untrained_return(r)?))
            .collect();
        let mean = stats::mean(&gains);
        let text = match stats::ci95(&gains) {
            Some(h) => {
                let v = match verdict((mean, h), true) {
                    "agrees" => "progress: disagrees",
                    "disagrees" => "worse than untrained: agrees",
                    v if v.starts_with("too short") => {
                        "no detectable progress (the 95% CI includes 0): agrees as far as these seeds tell"
                    }
                    other => other,
                };
                format!("{} (n = {}) → **{v}**", fmt_ci((mean, Some(h)), 1), gains.len())
            }
            None => NEEDS_SEEDS.into(),
        };
        let _ = writeln!(
            md,
            "- \"DDPG fails to make any progress on Humanoid\" ({name}: return at step {step} minus the untrained policy's, \
             the mean of its evaluations up to the first update; 95% CI over seeds): {text};"
        );
    }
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
        // Its bases resolved: a config over a base may state neither the name nor the env.
        let config = bc3_agents::read_config_table(&path.parent()?.join(config.as_str()?)).ok()?;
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
            "**Incomplete:** {} of the {expected} cells of `{}` {} finished; not yet run or cut off: {}. \
             Verdicts below use only the finished cells.",
            expected - missing.len(),
            path.display(),
            if expected - missing.len() == 1 { "has" } else { "have" },
            missing.join(", ")
        )
    })
}

/// One claim's verdicts (plain return) as the page states them: (claim, under the mean of all
/// critics, under the agents' own estimates).
type ClaimVerdicts = Vec<(String, String, String)>;

/// The plain-return claims of a [`bias_claims`] text, with both verdicts of each line.
fn parse_claims(text: &str) -> ClaimVerdicts {
    let plain = text.split("- Against the soft return:").next().unwrap_or("");
    plain
        .lines()
        .filter_map(|l| l.strip_prefix("  - "))
        .filter_map(|l| {
            let (claim, rest) = l.split_once(": at step ")?;
            let verdicts: Vec<&str> = rest.split("**").skip(1).step_by(2).collect();
            Some((
                claim.to_owned(),
                verdicts.first()?.to_string(),
                verdicts.get(1)?.to_string(),
            ))
        })
        .collect()
}

/// Figure 1's claims side by side across experiments on the same task (e.g. the 50k and 100k
/// runs): what changed with the budget, claim by claim.
/// An experiment as the cross-experiment table sees it: name, task, claim verdicts, and each
/// cell's code path (`algo-sSEED` -> path).
type ExperimentClaims = (String, String, ClaimVerdicts, BTreeMap<String, String>);

fn claims_across(md: &mut String, experiments: &[ExperimentClaims]) {
    let mut by_env: BTreeMap<&str, Vec<&ExperimentClaims>> = BTreeMap::new();
    for e in experiments.iter().filter(|e| !e.2.is_empty()) {
        by_env.entry(e.1.as_str()).or_default().push(e);
    }
    for (env, exps) in by_env.into_iter().filter(|(_, e)| e.len() >= 2) {
        let _ = writeln!(
            md,
            "## Figure 1's claims across experiments ({env}, plain return)\n\nEach cell: the verdict under the mean of all critics / under the agents' own estimates, at each experiment's last bias step (see its section for the numbers); \"changed\" marks a claim whose verdicts differ between experiments.\n"
        );
        let names: Vec<&str> = exps.iter().map(|e| e.0.as_str()).collect();
        // Each experiment is its own set of runs: say where same-named cells ran differently.
        let mut differ = Vec::new();
        for (i, a) in exps.iter().enumerate() {
            for b in &exps[i + 1..] {
                for (cell, pa) in &a.3 {
                    if let Some(pb) = b.3.get(cell).filter(|pb| *pb != pa) {
                        differ.push(format!("{cell} ran on {pa} in {} and on {pb} in {}", a.0, b.0));
                    }
                }
            }
        }
        let _ = writeln!(
            md,
            "These experiments are separate runs, not one run continued to a larger budget: a cell of the \
             same name and seed starts from the same seed in each, and its numbers agree between them only \
             up to the step where they diverge.{}\n",
            if differ.is_empty() {
                String::new()
            } else {
                format!(
                    " Cells on different code paths (their products round differently): {}.",
                    differ.join("; ")
                )
            }
        );
        let _ = writeln!(md, "| claim | {} | changed |", names.join(" | "));
        let _ = writeln!(md, "|---|{}---|", "---|".repeat(names.len()));
        let mut claims: Vec<&str> = Vec::new();
        for e in &exps {
            for (c, _, _) in &e.2 {
                if !claims.contains(&c.as_str()) {
                    claims.push(c);
                }
            }
        }
        for claim in claims {
            let cells: Vec<String> = exps
                .iter()
                .map(|e| {
                    e.2.iter()
                        .find(|(c, _, _)| c == claim)
                        .map_or_else(|| "not in this experiment".into(), |(_, m, o)| format!("{m} / {o}"))
                })
                .collect();
            // Changed only between experiments that both judge the claim.
            let judged: Vec<&String> = cells.iter().filter(|c| *c != "not in this experiment").collect();
            let changed = judged.windows(2).any(|w| w[0] != w[1]);
            let _ = writeln!(
                md,
                "| {} | {} | {} |",
                claim.replace('|', "\\|"),
                cells.join(" | "),
                if changed { "changed" } else { "" }
            );
        }
        md.push('\n');
    }
}

/// One experiment's section; returns its task and its Figure-1 claims' verdicts.
fn section(
    md: &mut String,
    name: &str,
    runs: &[RunResults],
    fig_dir: &Path,
    page_dir: &Path,
) -> Result<(String, ClaimVerdicts)> {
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
    // Unfinished cells (no summary.json) are named and left out of every table and claim.
    let finished: Vec<RunResults> = runs.iter().filter(|r| r.code_path != "unfinished").cloned().collect();
    let unfinished: Vec<String> = runs
        .iter()
        .filter(|r| r.code_path == "unfinished")
        .map(|r| format!("{}-{}-s{}", r.algo, r.env, r.seed))
        .collect();
    let groups = by_algo(&finished);
    let step = common_eval_step(&groups).unwrap_or(0);
    let envs: Vec<&str> = {
        let mut e: Vec<&str> = runs.iter().map(|r| r.env.as_str()).collect();
        e.sort();
        e.dedup();
        e
    };
    let _ = writeln!(md, "## {name} ({})\n", envs.join(", "));
    if let Some(missing) = missing_cells(name, &finished) {
        let _ = writeln!(md, "{missing}\n");
    }
    if !unfinished.is_empty() {
        let _ = writeln!(
            md,
            "**Unfinished, left out of the tables and claims:** {}.\n",
            unfinished.join(", ")
        );
    }
    let _ = writeln!(md, "{}\n", provenance_line(runs));
    if let Some(line) = compute_line(&groups) {
        let _ = writeln!(md, "{line}\n");
    }
    let _ = writeln!(md, "![{name} learning curves]({})\n", rel(""));
    returns_table(md, &groups, step);
    few_run_statistics(md, &groups, step, &stem)?;
    let mut claims = Vec::new();
    if runs.iter().any(|r| !r.bias.is_empty()) {
        let _ = writeln!(md, "![{name} estimated vs true value]({})\n", rel("-bias"));
        if runs.iter().any(|r| r.bias.iter().any(|b| b.alpha > 0.0)) {
            let _ = writeln!(md, "![{name} estimated vs true soft value]({})\n", rel("-bias-soft"));
        }
        let _ = writeln!(md, "{}\n", bias_protocol_line(&groups));
        bias_table(md, &groups);
        md.push_str("Claims of the paper's Figure 1:\n\n");
        let mut text = String::new();
        bias_claims(&mut text, &groups);
        claims = parse_claims(&text);
        md.push_str(&text);
    }
    let claim = if envs.iter().any(|e| e.starts_with("Humanoid") || e.starts_with("Ant")) {
        "BC3 learns better on high-dimensional tasks"
    } else {
        "BC3 learns at least as well on low-dimensional tasks"
    };
    md.push_str("Claims about returns:\n\n");
    if envs.iter().any(|e| e.starts_with("Humanoid-")) {
        ddpg_progress_claim(md, &groups, step);
    }
    return_claims(md, &groups, claim, step);
    Ok((envs.join(", "), claims))
}

/// Whether `b` is an ablation of `a`: the same task, agent and schedule but for the critic
/// ensemble and the run's length (an ablation may stop earlier; it is compared at a common step).
fn ablation_of(a: &[&RunResults], b: &[&RunResults]) -> bool {
    same_but_ensemble(a, b, &["seed", "total_steps", "checkpoint_every"])
}

/// `members` and `bagging` of a group's config (`?` where absent).
fn ensemble_of(rs: &[&RunResults]) -> (i64, String) {
    let agent = rs.first().map(|r| &r.agent);
    let members = agent
        .and_then(|a| a.get("members"))
        .and_then(|v| v.as_integer())
        .unwrap_or(0);
    let bagging = agent
        .and_then(|a| a.get("bagging"))
        .and_then(|v| v.as_str())
        .unwrap_or("?")
        .to_owned();
    (members, bagging)
}

/// Figures 4 and 5 across experiments: every BC3-role group that is an ablation of the `bc3`
/// group on its task (other `members` or `bagging`, from any experiment), compared with `bc3`
/// at the last evaluation step they all reached (the `bc3` cells are read there even when they
/// ran longer), with the across-critic std (ddof 1) of the bias measurement at that step.
fn ablation_section(md: &mut String, experiments: &[Vec<RunResults>]) {
    let finished: Vec<&RunResults> = experiments
        .iter()
        .flatten()
        .filter(|r| r.code_path != "unfinished" && role(&r.agent) == Role::Bc3)
        .collect();
    let mut envs: Vec<&str> = finished.iter().map(|r| r.env.as_str()).collect();
    envs.sort();
    envs.dedup();
    for env in envs {
        let mut groups: BTreeMap<String, Vec<&RunResults>> = BTreeMap::new();
        for r in finished.iter().filter(|r| r.env == env) {
            groups.entry(r.algo.clone()).or_default().push(r);
        }
        let Some(reference) = groups.get("bc3").cloned() else {
            continue;
        };
        let ablations: Vec<(String, Vec<&RunResults>)> = groups
            .iter()
            .filter(|(name, rs)| {
                name.as_str() != "bc3" && ensemble_of(rs) != ensemble_of(&reference) && ablation_of(&reference, rs)
            })
            .map(|(n, rs)| (n.clone(), rs.clone()))
            .collect();
        if ablations.is_empty() {
            continue;
        }
        let mut all = vec![("bc3".to_owned(), reference.clone())];
        all.extend(ablations.iter().cloned());
        let Some(step) = common_eval_step(&all) else {
            continue;
        };
        let (ref_k, ref_bagging) = ensemble_of(&reference);
        let returns = |rs: &[&RunResults]| -> Vec<f64> { rs.iter().filter_map(|r| return_at(r, step)).collect() };
        let spread = |rs: &[&RunResults]| at_step(rs, step, member_std_ddof1);
        let _ = writeln!(
            md,
            "## Figures 4 and 5 across experiments ({env}, at env step {step})\n\n\
             BC3 (K = {ref_k}, bagging {ref_bagging}) against its ablations, every cell read at the \
             last evaluation step all reached; the ablations differ from it only in the critic \
             ensemble (and stop earlier). Critic std: the std of Q across the K critics (ddof 1), \
             mean over the bias measurement's pairs at that step.\n"
        );
        md.push_str("| cells | K | bagging | seeds | return | critic std (ddof 1) |\n|---|---|---|---|---|---|\n");
        for (name, rs) in &all {
            let (k, bagging) = ensemble_of(rs);
            let _ = writeln!(
                md,
                "| {name} | {k} | {bagging} | {} | {} | {} |",
                rs.len(),
                fmt_values(&returns(rs), 1),
                fmt_values(&spread(rs), 2)
            );
        }
        md.push('\n');
        let diff = |a: &[f64], b: &[f64], digits: usize| -> String {
            match diff_ci(a, b) {
                Some((m, h)) => format!("{m:+.digits$} ± {h:.digits$} (n = {} and {})", a.len(), b.len()),
                None => format!("n = {} and {}", a.len(), b.len()),
            }
        };
        let (ref_ret, ref_std) = (returns(&reference), spread(&reference));
        let random_init = ablations
            .iter()
            .find(|(_, rs)| ensemble_of(rs) == (ref_k, "shared".to_owned()) && ref_bagging != "shared");
        if let Some((name, rs)) = random_init {
            let (ret, std) = (returns(rs), spread(rs));
            let _ = writeln!(
                md,
                "Claims of the paper's Figure 4 (bc3 against {name}, random initialisation alone):\n\n\
                 - Bagging plus random initialisation learns better than random initialisation \
                 alone (return, bc3 - {name}): {} → **{}**\n\
                 - Bagging adds diversity between the critics (critic std, bc3 - {name}; the \
                 mechanism): {} → **{}**\n",
                diff(&ref_ret, &ret, 1),
                diff_verdict(&ref_ret, &ret),
                diff(&ref_std, &std, 2),
                diff_verdict(&ref_std, &std),
            );
        }
        let mut sizes: Vec<(i64, Vec<f64>)> = ablations
            .iter()
            .filter(|(_, rs)| ensemble_of(rs).1 == ref_bagging && ensemble_of(rs).0 != ref_k)
            .map(|(_, rs)| (ensemble_of(rs).0, returns(rs)))
            .collect();
        if !sizes.is_empty() {
            sizes.push((ref_k, ref_ret.clone()));
            sizes.sort_by_key(|(k, _)| *k);
            md.push_str("Claims of the paper's Figure 5 (the ensemble size K, return):\n\n");
            for pair in sizes.windows(2) {
                let ((a, ra), (b, rb)) = (&pair[0], &pair[1]);
                let _ = writeln!(
                    md,
                    "- K = {b} learns better than K = {a} (K{b} - K{a}): {} → **{}**",
                    diff(rb, ra, 1),
                    diff_verdict(rb, ra)
                );
            }
            // "Saturates at about 5": more than 5 critics do not learn better than 5.
            let smaller = sizes.iter().filter(|(k, _)| *k < ref_k).map(|(_, r)| r).next_back();
            let larger = sizes.iter().find(|(k, _)| *k > ref_k).map(|(_, r)| r);
            if let (Some(smaller), Some(larger)) = (smaller, larger) {
                let gain = diff_verdict(&ref_ret, smaller);
                let beyond = diff_verdict(larger, &ref_ret);
                let v = match (gain, beyond) {
                    ("agrees", "disagrees" | "too short to tell (the 95% CI includes 0)") => {
                        "agrees (K = 5 beats the smaller K, the larger K does not beat K = 5)"
                    }
                    (_, "agrees") => "disagrees (the larger K learns better than K = 5)",
                    ("disagrees", _) => "disagrees (the smaller K learns better than K = 5)",
                    _ => "too short to tell",
                };
                let _ = writeln!(md, "- Gains saturate at about K = 5: **{v}**");
            }
            md.push('\n');
        }
    }
}

/// Which matrix-product code path ran each cell, flagged where the experiment's cells differ:
/// runs on different code paths round differently, so they are not one run at another seed.
fn provenance_line(runs: &[RunResults]) -> String {
    let mut paths: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for r in runs {
        paths
            .entry(r.code_path.as_str())
            .or_default()
            .push(format!("{}-s{}", r.algo, r.seed));
    }
    let list = |cells: &[String]| cells.join(", ");
    match paths.len() {
        0 => String::new(),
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
    }
}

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
fn few_run_statistics(md: &mut String, groups: &[(String, Vec<&RunResults>)], step: u64, stem: &Path) -> Result<()> {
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
            let (nx, ny): (usize, usize) = (x.iter().map(Vec::len).sum(), y.iter().map(Vec::len).sum());
            let p = bootstrap::stratified_interval(
                &[x, y],
                &|g| bootstrap::probability_of_improvement(&g[0], &g[1]),
                BOOTSTRAP_RESAMPLES,
                BOOTSTRAP_SEED,
            );
            // The rank test of the same statistic gates the interval's verdict (see
            // PERMUTATION_GATE).
            let t = permutation::permutation_test(
                x,
                y,
                &bootstrap::probability_of_improvement,
                0.5,
                BOOTSTRAP_RESAMPLES,
                BOOTSTRAP_SEED,
            );
            let v = if nx < 2 || ny < 2 {
                NEEDS_SEEDS
            } else if !(p.low > 0.5 || p.high < 0.5) {
                "too short to tell (the 95% interval includes 0.5)"
            } else if t.p_value.is_nan() || t.p_value >= PERMUTATION_LEVEL {
                PERMUTATION_GATE
            } else if p.low > 0.5 {
                "BC3 better: agrees"
            } else {
                "BC3 worse: disagrees"
            };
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

/// The tabular experiment's page (`bc3-bench theory`'s `theory.md`), one heading level down,
/// its figure linked from the page's directory.
fn theory_section(md: &mut String, dir: &Path, page_dir: &Path) -> Result<()> {
    let page = dir.join("theory.md");
    let text = std::fs::read_to_string(&page).with_context(|| format!("reading {}", page.display()))?;
    let figure = relative_to(&dir.join("figure.png"), page_dir);
    for line in text.lines() {
        let line = line.replace("](figure.png)", &format!("]({figure})"));
        if line.starts_with('#') {
            md.push('#');
        }
        md.push_str(&line);
        md.push('\n');
    }
    md.push('\n');
    Ok(())
}

/// `path` as seen from `base` (both relative to the working directory), with `..` steps.
fn relative_to(path: &Path, base: &Path) -> String {
    let comps = |p: &Path| -> Vec<String> {
        p.components()
            .filter(|c| !matches!(c, std::path::Component::CurDir))
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect()
    };
    let (p, b) = (comps(path), comps(base));
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out: Vec<String> = vec!["..".into(); b.len() - common];
    out.extend(p[common..].iter().cloned());
    out.join("/")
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
           interval over seeds (Student's t with exact quantiles; Welch's for differences, at its fractional\n  \
           degrees of freedom) lies on one side; otherwise it is \"too short to tell\". A group with one seed\n  \
           gives no verdict (\"needs >= 2 seeds\"). With 3 seeds the intervals are wide.\n\
         - Bias: the critics' estimate Q(s, a) of M stored pairs against the Monte-Carlo return of R\n  \
           rollouts of the current policy restarted from each pair's simulator state. Two estimators:\n  \
           the **mean of all critics** (REDQ's, one estimator for every algorithm: each claim is judged on\n  \
           it) and the agent's **own estimate** (its target rule: min of 2 for SAC/TD3, mean of 5 for BC3,\n  \
           the one critic for DDPG), shown beside it; the std of Q across critics is the ensemble's\n  \
           diversity. \"Plain\" is the\n  \
           discounted return (the paper's Figure 1); \"soft\" adds the entropy bonus a soft critic learns,\n  \
           `G_soft = r_0 + sum_{t>=1} gamma^t (r_t - alpha log pi(a_t|s_t))`; REDQ's normalised bias is\n  \
           `mean over pairs of (Q - G_soft) / max(|G_soft|, 10)` (G_soft = G for DDPG/TD3). Rows measured\n  \
           before an agent's first gradient update are marked and left out of every claim.\n\
         - A comparison is **controlled** when the two configs differ only in the critic ensemble (members,\n  \
           bagging, target and actor rules), computed from their config files; otherwise the presets differ\n  \
           in learning rate, temperature or warm-up too, and a gap cannot be laid on the ensemble alone.\n\
         - Compute per cell, in core-hours (wall-clock seconds times threads, evaluation and bias\n  \
           measurements included, time a process sat stopped too), from its `summary.json`: metered\n  \
           where every process that ran a part of it recorded its part (`compute`); otherwise estimated\n  \
           as its env steps at its last invocation's speed, so a resumed run's earlier parts count at\n  \
           that speed, and a cell whose last invocation ran under a quarter of its steps is left untimed.\n\
         - Published returns (the TD3 paper's Table 1, CleanRL, rl-zoo, Tianshou) are final values after\n  \
           1M steps; none reports returns at these short\n  \
           budgets, so no equal-step comparison with them is possible from these runs.\n\n",
    );
    let mut across = Vec::new();
    let mut all_runs = Vec::new();
    for dir in &experiments {
        let name = dir
            .file_name()
            .map_or_else(|| "experiment".into(), |n| n.to_string_lossy().into_owned());
        if dir.join("verdicts.json").is_file() {
            theory_section(&mut md, dir, &page_dir)?;
            continue;
        }
        let runs = find_runs(std::slice::from_ref(dir))?;
        let (env, claims) = section(&mut md, &name, &runs, &fig_dir, &page_dir)?;
        let paths = runs
            .iter()
            .map(|r| (format!("{}-s{}", r.algo, r.seed), r.code_path.clone()))
            .collect();
        across.push((name, env, claims, paths));
        all_runs.push(runs);
    }
    claims_across(&mut md, &across);
    ablation_section(&mut md, &all_runs);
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
    }

    #[test]
    fn groups_are_found_by_role_not_by_name() {
        let agent = BC3.replace("name = 'bc3'", "name = 'bc3-table1'");
        let runs: Vec<RunResults> = (0..3)
            .flat_map(|seed| {
                [
                    run(
                        "bc3-table1",
                        seed,
                        &agent,
                        &[(200, Some(10), 10.0 + seed as f64, 10.0 + seed as f64)],
                    ),
                    run("sac-table1", seed, SAC_T1, &[(200, Some(10), -5.0 - seed as f64, 1.0)]),
                ]
            })
            .collect();
        let mut md = String::new();
        bias_claims(&mut md, &by_algo(&runs));
        assert!(!md.contains("no BC3 runs"), "{md}");
        assert!(
            md.contains("\"BC3 (bc3-table1) is closer to the true value than sac-table1\""),
            "{md}"
        );
        assert_eq!(role(&toml::from_str(DDPG).unwrap()), Role::Ddpg);
        assert_eq!(role(&toml::from_str(SAC).unwrap()), Role::Sac);
        let td3: toml::Table = toml::from_str("actor = 'deterministic'\nmembers = 2\ntarget_rule = 'min'").unwrap();
        assert_eq!(role(&td3), Role::Td3);
    }

    #[test]
    fn closeness_is_judged_on_the_groups_absolute_mean_with_its_interval() {
        // BC3's seeds straddle 0 (mean 0): per-seed |bias| would say 10, the group's |mean| is 0.
        let (text, v) = closer_claim(&[-10.0, 10.0, 0.0], &[4.0, 5.0, 6.0]);
        assert!(text.contains("|mean bias| 0.0 vs 5.0; difference +5.0 ["), "{text}");
        assert!(
            text.contains("exact bootstrap, all 729 resamples, n = 3 and 3"),
            "{text}"
        );
        assert!(
            v.starts_with("too short"),
            "the straddling group's interval reaches below 0: {v}"
        );
        let (_, v) = closer_claim(&[0.0, 0.1, -0.1], &[40.0, 50.0, 60.0]);
        assert_eq!(v, "agrees");
        assert_eq!(closer_claim(&[1.0, 1.0], &[2.0, 2.0]).1, ZERO_VARIANCE);
        assert_eq!(closer_claim(&[1.0], &[2.0, 3.0]).1, NEEDS_SEEDS);
    }

    #[test]
    fn zero_variance_gives_no_verdict_and_an_empty_group_says_so() {
        assert_eq!(sign_verdict(&[5.0, 5.0, 5.0], true), ZERO_VARIANCE);
        assert_eq!(diff_verdict(&[5.0, 5.0], &[1.0, 1.0]), ZERO_VARIANCE);
        assert_eq!(fmt_values(&[], 1), "no seeds");
    }

    #[test]
    fn returns_are_compared_at_one_common_step() {
        let mut a = run("bc3", 0, BC3, &[]);
        a.eval = (1..=10).map(|i| (i * 100, i as f64)).collect();
        let mut b = run("sac", 0, SAC, &[]);
        // Cut off at step 600: the comparison happens there, not at each run's own end.
        b.eval = (1..=6).map(|i| (i * 100, 10.0 * i as f64)).collect();
        let runs = [a.clone(), b];
        let groups = by_algo(&runs);
        assert_eq!(common_eval_step(&groups), Some(600));
        // The mean of the last 5 evaluations up to 600: (2 + 3 + 4 + 5 + 6) / 5.
        assert_eq!(return_at(&a, 600), Some(4.0));
        assert_eq!(return_at(&a, 650), None, "no evaluation at 650");
    }

    #[test]
    fn theory_figures_link_from_the_page() {
        assert_eq!(
            relative_to(Path::new("results/theory/figure.png"), Path::new("docs")),
            "../results/theory/figure.png"
        );
        assert_eq!(relative_to(Path::new("docs/a.png"), Path::new("docs")), "a.png");
    }

    #[test]
    fn one_seed_gives_no_verdict() {
        assert_eq!(sign_verdict(&[5.0], true), NEEDS_SEEDS);
        assert_eq!(diff_verdict(&[5.0], &[1.0, 2.0]), NEEDS_SEEDS);
        assert_eq!(sign_verdict(&[5.0, 6.0, 7.0], true), "agrees");
        assert_eq!(sign_verdict(&[5.0, f64::NAN], true), "not measured by these runs");
        assert_eq!(fmt_values(&[3.0], 1), "3.0 (1 seed: no interval)");
    }

    /// A run of `algo` with bias rows `(step, updates, bias, mean_bias)`.
    fn run(algo: &str, seed: u64, agent: &str, rows: &[(u64, Option<u64>, f64, f64)]) -> RunResults {
        let agent: toml::Table = toml::from_str(agent).unwrap();
        let trainer: toml::Table = toml::from_str(&format!("learning_starts = 100\nseed = {seed}")).unwrap();
        let bias = rows
            .iter()
            .map(|&(step, updates, bias, mean_bias)| {
                let mut row: crate::experiments::results::BiasRow = csv::Reader::from_reader(
                    "step,pairs,rollouts,alpha,estimate,true_value,bias,soft_true_value,soft_bias,normalized_bias_mean,normalized_bias_std,plain_normalized_bias_mean,plain_normalized_bias_std,true_value_sem,soft_true_value_sem,env_steps,seconds\n0,1,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n".as_bytes(),
                )
                .deserialize()
                .next()
                .unwrap()
                .unwrap();
                (row.step, row.updates, row.bias, row.soft_bias) = (step, updates, bias, bias);
                (row.mean_bias, row.mean_soft_bias) = (mean_bias, mean_bias);
                row
            })
            .collect();
        RunResults {
            algo: algo.into(),
            env: "Walker2d-v5".into(),
            seed,
            eval: vec![(1000, 1.0)],
            bias,
            learning_starts: 100,
            agent,
            trainer,
            code_path: "gemm AVX-512".into(),
            cost: None,
        }
    }

    const SAC: &str = "name = 'sac'\nactor = 'stochastic'\nmembers = 2\ntarget_rule = 'min'\nactor_lr = 0.0003";
    const SAC_T1: &str =
        "name = 'sac-table1'\nactor = 'stochastic'\nmembers = 2\ntarget_rule = 'min'\nactor_lr = 0.0001";
    const BC3: &str = "name = 'bc3'\nactor = 'stochastic'\nmembers = 5\ntarget_rule = 'mean'\nactor_lr = 0.0001";
    const DDPG: &str = "name = 'ddpg'\nactor = 'deterministic'\nmembers = 1\ntarget_rule = 'first'\nactor_lr = 0.0003";

    #[test]
    fn old_rows_without_the_member_mean_fall_back_only_where_it_is_the_own_estimate() {
        let b = run("bc3", 0, BC3, &[(200, None, 7.0, f64::NAN)]);
        let s = run("sac", 0, SAC, &[(200, None, 7.0, f64::NAN)]);
        assert_eq!(b.mean_bias(&b.bias[0], false), 7.0);
        assert!(s.mean_bias(&s.bias[0], false).is_nan());
    }

    #[test]
    fn claims_skip_untrained_rows_name_the_estimator_and_test_the_ordering() {
        // Rows at step 100 (= learning_starts, no update yet) have absurd values that would
        // flip every verdict; claims must read step 200 only.
        let mut runs = Vec::new();
        for seed in 0..3 {
            let j = seed as f64;
            runs.push(run(
                "ddpg",
                seed,
                DDPG,
                &[(100, Some(0), -99.0, -99.0), (200, Some(100), 50.0 + j, 50.0 + j)],
            ));
            runs.push(run(
                "bc3",
                seed,
                BC3,
                &[(100, None, 99.0, 99.0), (200, None, 10.0 + j, 10.0 + j)],
            ));
            // SAC: own (min) bias -20, member mean +30: the estimator changes the verdicts.
            runs.push(run(
                "sac",
                seed,
                SAC,
                &[(100, None, 99.0, 99.0), (200, None, -20.0 - j, 30.0 + j)],
            ));
            runs.push(run("sac-table1", seed, SAC_T1, &[(200, None, -5.0 - j, 1.0 + j)]));
        }
        let groups = by_algo(&runs);
        let mut md = String::new();
        bias_claims(&mut md, &groups);
        let line = |start: &str| -> String {
            md.lines()
                .find(|l| l.contains(start))
                .unwrap_or_else(|| panic!("no line with {start} in\n{md}"))
                .to_owned()
        };
        let d = line("DDPG overestimates");
        assert!(
            d.contains("at step 200") && d.contains("mean of all critics: bias 51.0"),
            "{d}"
        );
        assert!(d.contains("**agrees**"), "{d}");
        // SAC: under the member mean it OVERestimates (disagrees); its own min underestimates.
        let s = line("\"SAC underestimates\" (sac,");
        assert!(
            s.contains("mean of all critics: bias 31.0")
                && s.contains("→ **disagrees**; beside it, own estimate (target rule): bias -21.0"),
            "{s}"
        );
        assert!(s.ends_with("→ **agrees**;"), "{s}");
        // |bias|: BC3 11 vs SAC's member mean 31 (BC3 closer) and own 21 (closer too).
        let c = line("closer to the true value than sac\" (");
        assert!(c.contains("not controlled"), "{c}");
        assert!(c.matches("**agrees**").count() == 2, "{c}");
        let c = line("closer to the true value than sac-table1");
        assert!(
            c.contains("(|mean bias| over seeds; controlled: the two differ only in the critic ensemble)"),
            "{c}"
        );
        // Theorem 3.2 under the member mean: bias(BC3) = 11 < bias(SAC) = 31 → disagrees;
        // under SAC's own min (-21) → agrees.
        let t = line("bias(BC3) >= bias(sac)\" (");
        assert!(
            t.contains("difference -20.0") && t.contains("**disagrees**; beside it") && t.ends_with("**agrees**;"),
            "{t}"
        );
        let t = line("bias(DDPG) >= bias(BC3)");
        assert!(
            t.contains("difference 40.0") && t.matches("**agrees**").count() == 2,
            "{t}"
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

    #[test]
    fn ddpg_progress_is_the_gain_over_the_untrained_policy() {
        // Evaluations at 50 and 100 (= learning_starts) score the untrained policy.
        let curve = |seed: u64, gain: f64| {
            let mut r = run("ddpg", seed, DDPG, &[]);
            r.eval = vec![(50, 10.0), (100, 12.0)];
            // The last 5 evaluations (the return at step 600) come after the first update.
            r.eval.extend((2..=6).map(|i| (i * 100, 11.0 + gain)));
            r
        };
        let line = |runs: &[RunResults]| {
            let mut md = String::new();
            ddpg_progress_claim(&mut md, &by_algo(runs), 600);
            md
        };
        // Gains 100, 110, 120 over the untrained 11: mean 110 +- t(2) 4.303 * 10 / sqrt(3).
        let rising: Vec<RunResults> = (0..3).map(|s| curve(s, 100.0 + 10.0 * s as f64)).collect();
        let md = line(&rising);
        assert!(md.contains("110.0 ± 24.8 (n = 3) → **progress: disagrees**"), "{md}");
        let flat: Vec<RunResults> = [-5.0, 0.0, 6.0]
            .iter()
            .enumerate()
            .map(|(s, &g)| curve(s as u64, g))
            .collect();
        assert!(line(&flat).contains("**no detectable progress"), "{}", line(&flat));
        assert!(line(&rising[..1]).contains(NEEDS_SEEDS));
        // Without an evaluation before the first update, the first one stands for the untrained policy.
        let mut late = curve(0, 0.0);
        late.eval.retain(|e| e.0 > 100);
        assert_eq!(untrained_return(&late), Some(11.0));
        assert_eq!(untrained_return(&rising[0]), Some(11.0));
        // No DDPG group, no line.
        assert!(line(&[run("sac", 0, SAC, &[])]).is_empty());
    }

    #[test]
    fn claims_are_compared_across_experiments() {
        let text = "- Against the plain return:\n  - \"DDPG overestimates\" (bias > 0): at step 50: mean of all critics: bias 3 → **agrees**; beside it, own estimate (target rule): bias 3 → **agrees**;\n  - \"X\": no bias step after the first update common to these runs yet;\n- Against the soft return:\n  - \"DDPG overestimates\" (bias > 0): at step 50: m → **disagrees**; beside it, o → **disagrees**;\n";
        let parsed = parse_claims(text);
        assert_eq!(
            parsed,
            vec![(
                "\"DDPG overestimates\" (bias > 0)".to_string(),
                "agrees".to_string(),
                "agrees".to_string()
            )]
        );
        let mut later = parsed.clone();
        later[0].1 = "too short to tell (the 95% CI includes 0)".into();
        let mut md = String::new();
        claims_across(
            &mut md,
            &[
                ("a".into(), "Walker2d-v5".into(), parsed, BTreeMap::new()),
                ("b".into(), "Walker2d-v5".into(), later, BTreeMap::new()),
            ],
        );
        assert!(md.contains("| claim | a | b | changed |"), "{md}");
        assert!(
            md.contains("| agrees / agrees | too short to tell (the 95% CI includes 0) / agrees | changed |"),
            "{md}"
        );
        // A claim only one experiment judges is not "changed"; pipes in a claim are escaped.
        let mut md = String::new();
        let only = vec![("\"a |b|\"".to_string(), "agrees".to_string(), "agrees".to_string())];
        let other = vec![("x".to_string(), "agrees".to_string(), "agrees".to_string())];
        claims_across(
            &mut md,
            &[
                (
                    "a".into(),
                    "W".into(),
                    only,
                    BTreeMap::from([("bc3-s0".to_string(), "MKL AVX-512".to_string())]),
                ),
                (
                    "b".into(),
                    "W".into(),
                    other,
                    BTreeMap::from([("bc3-s0".to_string(), "gemm AVX-512".to_string())]),
                ),
            ],
        );
        assert!(
            md.contains("| \"a \\|b\\|\" | agrees / agrees | not in this experiment |  |"),
            "{md}"
        );
        assert!(
            md.contains("bc3-s0 ran on MKL AVX-512 in a and on gemm AVX-512 in b"),
            "{md}"
        );
    }

    /// A Humanoid BC3-role cell: evaluations up to `last` (return `ret` at every one), and a
    /// bias row at 100k with across-critic std `std` (ddof 0, as bias.csv stores it).
    fn ablation_run(algo: &str, seed: u64, members: usize, bagging: &str, last: u64, ret: f64, std: f64) -> RunResults {
        let agent = format!(
            "name = '{algo}'\nactor = 'stochastic'\nmembers = {members}\nbagging = '{bagging}'\ntarget_rule = 'mean'\nactor_lr = 0.0003"
        );
        let mut r = run(algo, seed, &agent, &[(100_000, Some(90_000), 1.0, 1.0)]);
        r.env = "Humanoid-v5".into();
        r.trainer = toml::from_str(&format!("learning_starts = 100\nseed = {seed}\ntotal_steps = {last}")).unwrap();
        r.eval = (1..=last / 50_000).map(|i| (i * 50_000, ret)).collect();
        r.bias[0].member_std = std;
        r.bias[0].members = Some(members);
        r
    }

    #[test]
    fn an_experiment_of_bc3_variants_claims_nothing_of_bc3_against_other_methods() {
        let mut runs = Vec::new();
        for s in 0..3 {
            let x = s as f64;
            runs.push(ablation_run(
                "bc3-k2",
                s,
                2,
                "independent",
                100_000,
                300.0 + 10.0 * x,
                3.0,
            ));
            runs.push(ablation_run(
                "bc3-k7",
                s,
                7,
                "independent",
                100_000,
                495.0 + 20.0 * x,
                2.0,
            ));
        }
        let dir = tempfile::tempdir().unwrap();
        let mut md = String::new();
        section(&mut md, "ablations", &runs, dir.path(), dir.path()).unwrap();
        // A variant of BC3 is not "another method": no P(BC3 > X), return gap or bias claim
        // between two of them (they are compared with bc3 across experiments instead).
        assert!(!md.contains("P(BC3 ("), "{md}");
        assert!(!md.contains("vs bc3-k"), "{md}");
        assert!(!md.contains("closer to the true value"), "{md}");
        assert_eq!(md.matches(NO_OTHER_ALGORITHM).count(), 4, "{md}");
        // A lone bc3 group (its experiment's other cells not finished) has no variants to point to.
        let alone: Vec<RunResults> = runs.iter().filter(|r| r.algo == "bc3-k2").cloned().collect();
        let mut md = String::new();
        section(&mut md, "alone", &alone, dir.path(), dir.path()).unwrap();
        assert!(!md.contains(NO_OTHER_ALGORITHM), "{md}");
        assert_eq!(
            md.matches("no finished run of another algorithm in this experiment yet.")
                .count(),
            4,
            "{md}"
        );
        // With another method beside them, the BC3 claims come back.
        let mut with_sac = runs.clone();
        for s in 0..3 {
            let mut r = ablation_run("sac", s, 2, "shared", 100_000, 200.0 + 5.0 * s as f64, 1.0);
            r.agent.insert("target_rule".into(), "min".into());
            with_sac.push(r);
        }
        let mut md = String::new();
        section(&mut md, "with-sac", &with_sac, dir.path(), dir.path()).unwrap();
        assert!(
            md.contains("P(BC3 (bc3-k2) > sac)") && md.contains("P(BC3 (bc3-k7) > sac)"),
            "{md}"
        );
        assert!(
            !md.contains("P(BC3 (bc3-k2) > bc3-k7)") && !md.contains(NO_OTHER_ALGORITHM),
            "{md}"
        );
        // Each comparison says whether it is controlled (here the configs differ only in the ensemble).
        let p_line = md.lines().find(|l| l.starts_with("- P(BC3 (bc3-k2) > sac)")).unwrap();
        assert!(
            p_line.contains(
                "seeds; exact bootstrap, all 729 resamples; rank test p = 0.100, exact over all 20 \
                 relabellings, the least p these seeds allow 0.100; controlled)"
            ),
            "{p_line}"
        );
        // 3 seeds wholly above 3 others: the interval is [1.00, 1.00], the rank test's p 0.1.
        assert!(p_line.ends_with(&format!("**{PERMUTATION_GATE}**")), "{p_line}");
        assert!(
            md.contains("  - vs sac (controlled: the two differ only in the critic ensemble): "),
            "{md}"
        );
    }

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
            section(&mut md, "p", &runs, dir.path(), dir.path()).unwrap();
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

    #[test]
    fn ablations_are_compared_with_bc3_across_experiments_at_their_common_step() {
        // bc3 ran 200k in one experiment; the ablations 100k in another.
        let bc3: Vec<RunResults> = (0..3)
            .map(|s| {
                ablation_run(
                    "bc3",
                    s,
                    5,
                    "independent",
                    200_000,
                    500.0 + 10.0 * s as f64,
                    2.0 + 0.1 * s as f64,
                )
            })
            .collect();
        let mut ablations = Vec::new();
        for s in 0..3 {
            let x = s as f64;
            ablations.push(ablation_run(
                "bc3-random-init",
                s,
                5,
                "shared",
                100_000,
                400.0 + 10.0 * x,
                1.0 + 0.1 * x,
            ));
            ablations.push(ablation_run(
                "bc3-k2",
                s,
                2,
                "independent",
                100_000,
                300.0 + 10.0 * x,
                3.0,
            ));
            ablations.push(ablation_run(
                "bc3-k7",
                s,
                7,
                "independent",
                100_000,
                495.0 + 20.0 * x,
                2.0,
            ));
        }
        let mut md = String::new();
        ablation_section(&mut md, &[bc3, ablations]);
        assert!(md.contains("Humanoid-v5, at env step 100000"), "{md}");
        // The bc3 cells are read at 100k, not at their own 200k end.
        assert!(md.contains("| bc3 | 5 | independent | 3 | 510.0 ± "), "{md}");
        assert!(md.contains("| bc3-random-init | 5 | shared | 3 | 410.0 ± "), "{md}");
        // ddof 1: 1.1 * sqrt(5 / 4).
        assert!(md.contains(&format!("{:.2} ± ", 1.1 * (1.25f64).sqrt())), "{md}");
        let line = |needle: &str| md.lines().find(|l| l.contains(needle)).unwrap_or_default().to_owned();
        assert!(
            line("Bagging plus random initialisation").ends_with("**agrees**"),
            "{md}"
        );
        assert!(line("Bagging adds diversity").ends_with("**agrees**"), "{md}");
        assert!(line("K = 5 learns better than K = 2").ends_with("**agrees**"), "{md}");
        assert!(
            line("K = 7 learns better than K = 5").contains("too short to tell"),
            "{md}"
        );
        assert!(line("saturate").contains("**agrees"), "{md}");
        // Without the bc3 cells there is nothing to compare with.
        let mut none = String::new();
        ablation_section(
            &mut none,
            &[vec![ablation_run("bc3-k2", 0, 2, "independent", 100_000, 1.0, 1.0)]],
        );
        assert!(none.is_empty(), "{none}");
    }

    #[test]
    fn a_controlled_pair_differs_only_in_the_ensemble() {
        let b = run("bc3", 0, BC3, &[]);
        let t1 = run("sac-table1", 1, SAC_T1, &[]);
        let s = run("sac", 1, SAC, &[]);
        assert!(controlled(&[&b], &[&t1]));
        assert!(!controlled(&[&b], &[&s]));
        // Every run counts, not the group's first: a second seed run with another learning rate
        // breaks the pair, and so does a second task whose runs differ.
        let mut odd = run("sac-table1", 2, SAC_T1, &[]);
        odd.agent.insert("critic_lr".into(), toml::Value::Float(0.01));
        assert!(!controlled(&[&b], &[&t1, &odd]));
        assert!(!controlled(&[&b, &b], &[&odd, &t1]));
        let (mut b_hop, mut t1_hop, mut s_hop) = (b.clone(), t1.clone(), s.clone());
        (b_hop.env, t1_hop.env, s_hop.env) = ("Hopper-v5".into(), "Hopper-v5".into(), "Hopper-v5".into());
        assert!(controlled(&[&b, &b_hop], &[&t1, &t1_hop]));
        assert!(!controlled(&[&b, &b_hop], &[&t1, &s_hop]));
        // Tasks that only one side ran: nothing to control.
        assert!(!controlled(&[&b, &b_hop], &[&t1]));
        assert!(!controlled(&[], &[&t1]));
    }

    #[test]
    fn welch_interval_of_a_difference() {
        // Equal variances and sizes: df = 2n - 2 = 4, t = 2.7764451 (scipy), se = sqrt(2 s^2 / n).
        let (d, h) = diff_ci(&[1.0, 2.0, 3.0], &[0.0, 1.0, 2.0]).unwrap();
        assert!((d - 1.0).abs() < 1e-12);
        assert!((h - 2.776_445_105_197_793 * (2.0f64 / 3.0).sqrt()).abs() < 1e-6, "{h}");
        assert!(diff_ci(&[1.0], &[2.0, 3.0]).is_none());
    }
}
