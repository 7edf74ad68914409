//! Verdict primitives: intervals over seeds, their formatting, and the verdicts read from them.

use bc3_core::{bootstrap, permutation, stats};

/// `(mean, 95% CI half-width)` of `values` over seeds (Student's t); no half-width for fewer
/// than two seeds.
fn ci(values: &[f64]) -> (f64, Option<f64>) {
    (stats::mean(values), stats::ci95(values))
}

/// [`fmt_ci`] of per-seed values, saying so when there are none.
pub(super) fn fmt_values(values: &[f64], digits: usize) -> String {
    if values.is_empty() {
        "no seeds".into()
    } else {
        fmt_ci(ci(values), digits)
    }
}

pub(super) fn fmt_ci((m, h): (f64, Option<f64>), digits: usize) -> String {
    match h {
        _ if m.is_nan() => "not measured".into(),
        Some(h) => format!("{m:.digits$} ± {h:.digits$}"),
        None => format!("{m:.digits$} (1 seed: no interval)"),
    }
}

/// Welch's 95% CI of `mean(a) - mean(b)`: `(difference, half-width)`; `None` without 2
/// values in each.
pub(super) fn diff_ci(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    stats::welch_ci95(a, b)
}

/// What fewer than two seeds in a group allow.
pub(super) const NEEDS_SEEDS: &str = "needs >= 2 seeds";

/// What a zero-width interval (zero variance over seeds) allows.
const ZERO_VARIANCE: &str = "no verdict (zero variance over seeds)";

/// The verdict on "x > 0" (or "x < 0" with `positive = false`) from a 95% CI; none from a
/// zero-width interval.
pub(super) fn verdict((m, h): (f64, f64), positive: bool) -> &'static str {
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
pub(super) fn sign_verdict(values: &[f64], positive: bool) -> &'static str {
    if values.iter().any(|v| v.is_nan()) {
        return "not measured by these runs";
    }
    match stats::ci95(values) {
        Some(h) => verdict((stats::mean(values), h), positive),
        None => NEEDS_SEEDS,
    }
}

/// The verdict on "mean(a) > mean(b)" from Welch's interval of the difference.
pub(super) fn diff_verdict(a: &[f64], b: &[f64]) -> &'static str {
    if a.iter().chain(b).any(|v| v.is_nan()) {
        return "not measured by these runs";
    }
    diff_ci(a, b).map_or(NEEDS_SEEDS, |c| verdict(c, true))
}

/// The equivalence margin of the claims that assert the absence of a difference ("gains
/// saturate", "fails to make any progress"): a difference counts as none only where its whole
/// 95% interval lies within this fraction of the reference's mean return, either side.
pub(super) const EQUIVALENCE_MARGIN: f64 = 0.10;

/// Whether the 95% interval `(m, h)` lies inside `±margin`: evidence of no difference (an
/// interval that merely includes 0 is not).
pub(super) fn within_margin((m, h): (f64, f64), margin: f64) -> bool {
    h.is_finite() && margin > 0.0 && m - h > -margin && m + h < margin
}

/// The verdict where the bootstrap interval of "closer to the true value" excludes 0 but
/// Welch's t interval of the same difference does not: at 3 seeds a side a percentile bootstrap's
/// interval is about half as wide as one with t-level coverage, so alone it overstates.
pub(super) const BOOTSTRAP_ONLY: &str =
    "too short to tell (the bootstrap interval excludes 0, Welch's t interval does not)";

/// "|mean bias| of `left` below `right`'s": the difference of the groups' absolute mean biases
/// (right - left) with its 95% stratified bootstrap interval over seeds (exact for few seeds)
/// and, around the same estimate, Welch's t interval (the standard error and degrees of freedom
/// of the difference of the groups' means, which bound those of the difference of their
/// absolute values), and the verdict: agrees where both intervals lie above 0, disagrees where
/// both lie below ([`BOOTSTRAP_ONLY`] where the bootstrap alone would decide); none from fewer
/// than 2 seeds a side or zero variance.
pub(super) fn closer_claim(left: &[f64], right: &[f64]) -> (String, &'static str) {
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
    let half = diff_ci(right, left).map_or(f64::NAN, |(_, h)| h);
    let (wl, wh) = (i.estimate - half, i.estimate + half);
    let text = format!(
        "|mean bias| {:.1} vs {:.1}; difference {:+.1} [{:+.1}, {:+.1}] ({}, n = {} and {}), Welch's t [{:+.1}, {:+.1}]",
        stats::mean(left).abs(),
        stats::mean(right).abs(),
        i.estimate,
        i.low,
        i.high,
        resampling_label(i.resampling),
        left.len(),
        right.len(),
        wl,
        wh
    );
    // No permutation gate here, unlike P(BC3 > X): relabelling runs between groups whose
    // biases have opposite signs pulls both means towards 0, so a test of |mean| differences
    // cannot reject even noiseless biases of +11 and -21 at 5 seeds each (p = 52 / 252).
    let v = if stats::sample_var(left) + stats::sample_var(right) == 0.0 {
        ZERO_VARIANCE
    } else if i.low > 0.0 && wl > 0.0 {
        "agrees"
    } else if i.high < 0.0 && wh < 0.0 {
        "disagrees"
    } else if i.low > 0.0 || i.high < 0.0 {
        BOOTSTRAP_ONLY
    } else {
        "too short to tell (the 95% interval includes 0)"
    };
    (text, v)
}

/// The level the exact rank test must reach before P(BC3 > X)'s verdict stands (two-sided).
pub(super) const PERMUTATION_LEVEL: f64 = 0.05;

/// The verdict where P(BC3 > X)'s bootstrap interval excludes 0.5 but the exact rank test of
/// the same statistic (Mann-Whitney's, by relabelling) does not reach [`PERMUTATION_LEVEL`]:
/// at 2 or 3 seeds a side no data can (the least p is 0.2 at 2 and 3 seeds, 0.1 at 3 and 3),
/// so the percentile interval alone would give verdicts no rank test supports.
pub(super) const PERMUTATION_GATE: &str =
    "too short to tell (the interval excludes 0.5, but the exact rank test does not reach 5%)";

/// A p-value to three decimals, or in scientific notation below 0.001 (a stratified test over
/// several tasks reaches 2.5e-4, which three decimals would print as 0).
fn fmt_p(p: f64) -> String {
    if p > 0.0 && p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// The rank test as the page prints it: its p-value, its relabellings, and the least p
/// these seed counts allow.
pub(super) fn permutation_label(t: &permutation::PermutationTest) -> String {
    match t.relabelling {
        permutation::Relabelling::Exact { count } => format!(
            "rank test p = {}, exact over all {count} relabellings, the least p these seeds allow {}",
            fmt_p(t.p_value),
            fmt_p(t.least_p_value)
        ),
        permutation::Relabelling::Random { count } => {
            format!("rank test p = {}, over {count} random relabellings", fmt_p(t.p_value))
        }
    }
}

/// Random resamples where a bootstrap is not enumerated exactly, and their seed (fixed, so a
/// page regenerates to the same numbers).
pub(super) const BOOTSTRAP_RESAMPLES: usize = 20_000;
pub(super) const BOOTSTRAP_SEED: u64 = 0x51a7;

pub(super) fn resampling_label(r: bootstrap::Resampling) -> String {
    match r {
        bootstrap::Resampling::Exact { resamples } => format!("exact bootstrap, all {resamples} resamples"),
        bootstrap::Resampling::Random { resamples } => format!("bootstrap, {resamples} resamples"),
    }
}

/// P(BC3 > X) over a group's tasks at once, with its stratified bootstrap interval, the exact
/// rank test of the same statistic relabelling runs within each task (which gates the verdict:
/// [`PERMUTATION_GATE`]), and the verdict of "BC3 outperforms".
pub(super) struct Improvement {
    /// The bootstrap interval of P(BC3 > SAC).
    pub(super) interval: bootstrap::Interval,
    /// The rank test of the same statistic.
    pub(super) test: permutation::PermutationTest,
    /// Runs a side, over the tasks.
    pub(super) n: (usize, usize),
    /// The verdict on "BC3 outperforms".
    pub(super) verdict: &'static str,
}

/// [`Improvement`] of `x` over `y` (`[task][run]`; normalisation does not change it).
pub(super) fn improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> Improvement {
    let interval = bootstrap::stratified_interval(
        &[x, y],
        &|g| bootstrap::probability_of_improvement(&g[0], &g[1]),
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    let test = permutation::permutation_test(
        x,
        y,
        &bootstrap::probability_of_improvement,
        0.5,
        BOOTSTRAP_RESAMPLES,
        BOOTSTRAP_SEED,
    );
    let n = (x.iter().map(Vec::len).sum(), y.iter().map(Vec::len).sum());
    let verdict = if n.0 < 2 || n.1 < 2 {
        NEEDS_SEEDS
    } else if !(interval.low > 0.5 || interval.high < 0.5) {
        "too short to tell (the 95% interval includes 0.5)"
    } else if test.p_value.is_nan() || test.p_value >= PERMUTATION_LEVEL {
        PERMUTATION_GATE
    } else if interval.low > 0.5 {
        "BC3 better: agrees"
    } else {
        "BC3 worse: disagrees"
    };
    Improvement {
        interval,
        test,
        n,
        verdict,
    }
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
        let (text, v) = closer_claim(&[0.0, 0.1, -0.1], &[40.0, 50.0, 60.0]);
        assert_eq!(v, "agrees");
        // Welch's t: d = 50, se = sqrt(0.01 / 3 + 100 / 3), df = 2.0002, t = 4.3024.
        assert!(text.contains("Welch's t [+25.2, +74.8]"), "{text}");
        // 3 seeds a side that the exact bootstrap separates but Welch's t interval does not.
        let (text, v) = closer_claim(&[0.0, 1.0, 2.0], &[2.0, 6.0, 10.0]);
        assert_eq!(v, BOOTSTRAP_ONLY, "{text}");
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
    fn one_seed_gives_no_verdict() {
        assert_eq!(sign_verdict(&[5.0], true), NEEDS_SEEDS);
        assert_eq!(diff_verdict(&[5.0], &[1.0, 2.0]), NEEDS_SEEDS);
        assert_eq!(sign_verdict(&[5.0, 6.0, 7.0], true), "agrees");
        assert_eq!(sign_verdict(&[5.0, f64::NAN], true), "not measured by these runs");
        assert_eq!(fmt_values(&[3.0], 1), "3.0 (1 seed: no interval)");
    }

    #[test]
    fn no_difference_needs_the_whole_interval_inside_the_margin() {
        assert!(within_margin((1.0, 2.0), 5.0));
        assert!(
            !within_margin((1.0, 5.0), 5.0),
            "an interval that includes 0 is not enough"
        );
        assert!(!within_margin((4.0, 2.0), 5.0));
        assert!(!within_margin((0.0, f64::NAN), 5.0));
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
