//! Each theorem's verdict from the seeds' numbers, with the interval that decides it.
//!
//! A comparison "left >= right" holds where the 95% interval of the difference lies above 0,
//! fails where it lies below, and is "too short to tell" where it contains 0. Zero variance or
//! fewer than two seeds per side give no verdict at all. Signed biases are compared with
//! Welch's t interval; "closer to Q*" compares the groups' |mean bias| (not the mean of each
//! seed's |bias|) with a percentile bootstrap interval of the difference of absolute means.

use bc3_core::bootstrap::{Resampling, stratified_interval};
use bc3_core::stats::{mean, sample_var, welch_ci95};
use serde::Serialize;

/// What the data say about a claim.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// The interval excludes 0 on the claim's side.
    Holds,
    /// The interval excludes 0 on the other side.
    Fails,
    /// The interval contains 0.
    TooShortToTell,
    /// No interval can be computed (fewer than 2 seeds, zero variance).
    NoVerdict,
}

impl Outcome {
    /// From a difference's interval, for the claim "difference > 0".
    pub fn of_interval(low: f64, high: f64) -> Self {
        if !(low.is_finite() && high.is_finite()) || high - low <= 0.0 {
            Outcome::NoVerdict
        } else if low > 0.0 {
            Outcome::Holds
        } else if high < 0.0 {
            Outcome::Fails
        } else {
            Outcome::TooShortToTell
        }
    }

    /// How the page prints it.
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Holds => "holds",
            Outcome::Fails => "fails",
            Outcome::TooShortToTell => "too short to tell",
            Outcome::NoVerdict => "no verdict",
        }
    }
}

/// "left >= right" on one statistic, with both groups and the deciding interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// The claim, e.g. `Theorem 3.1: bias(ddpg) >= bias(bc3-k5)`.
    pub claim: String,
    /// The MDP.
    pub mdp: String,
    /// The statistic compared (e.g. `bias`, `|mean bias|`, `member std`).
    pub statistic: String,
    /// Left group's name, mean and seed count.
    pub left: (String, f64, usize),
    /// Right group's.
    pub right: (String, f64, usize),
    /// The difference left - right (of the statistic).
    pub difference: f64,
    /// Its 95% interval.
    pub interval: (f64, f64),
    /// How the interval was computed (`Welch t`, `bootstrap (2000 resamples)`).
    pub method: String,
    /// The verdict.
    pub outcome: Outcome,
}

/// "mean(left) >= mean(right)" by Welch's t interval.
pub fn at_least(claim: &str, mdp: &str, statistic: &str, left: (&str, &[f64]), right: (&str, &[f64])) -> Comparison {
    let (difference, interval) = match welch_ci95(left.1, right.1) {
        Some((d, h)) => (d, (d - h, d + h)),
        None => (mean(left.1) - mean(right.1), (f64::NAN, f64::NAN)),
    };
    Comparison {
        claim: claim.into(),
        mdp: mdp.into(),
        statistic: statistic.into(),
        left: (left.0.into(), mean(left.1), left.1.len()),
        right: (right.0.into(), mean(right.1), right.1.len()),
        difference,
        interval,
        method: "Welch t".into(),
        outcome: Outcome::of_interval(interval.0, interval.1),
    }
}

/// "|mean(left)| <= |mean(right)|" (left closer to 0) by a percentile bootstrap of
/// `|mean(right)| - |mean(left)|`, resampling each group's seeds (stratified), from `seed`.
pub fn closer_to_zero(
    claim: &str,
    mdp: &str,
    left: (&str, &[f64]),
    right: (&str, &[f64]),
    resamples: usize,
    seed: u64,
) -> Comparison {
    let (l, r) = (vec![left.1.to_vec()], vec![right.1.to_vec()]);
    let statistic = |g: &[Vec<Vec<f64>>]| mean(&g[1][0]).abs() - mean(&g[0][0]).abs();
    let degenerate = left.1.len() < 2 || right.1.len() < 2 || sample_var(left.1) + sample_var(right.1) == 0.0;
    let i = stratified_interval(&[&l, &r], &statistic, resamples, seed);
    let interval = if degenerate {
        (f64::NAN, f64::NAN)
    } else {
        (i.low, i.high)
    };
    let method = match i.resampling {
        Resampling::Exact { resamples } => format!("exact bootstrap over seeds ({resamples} resamples)"),
        Resampling::Random { resamples } => format!("percentile bootstrap over seeds ({resamples} resamples)"),
    };
    Comparison {
        claim: claim.into(),
        mdp: mdp.into(),
        statistic: "|mean bias| (right - left)".into(),
        left: (left.0.into(), mean(left.1), left.1.len()),
        right: (right.0.into(), mean(right.1), right.1.len()),
        difference: i.estimate,
        interval,
        method,
        outcome: Outcome::of_interval(interval.0, interval.1),
    }
}

/// Theorem 5.2's evidence for one estimator: the error's fall and its late trend.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Convergence {
    /// The MDP.
    pub mdp: String,
    /// The protocol (`convergence`, or the `convergence-constant-step` control).
    pub protocol: String,
    /// The estimator.
    pub estimator: String,
    /// Seeds.
    pub seeds: usize,
    /// Mean `max |Q - Q*|` at step 0.
    pub start_error: f64,
    /// Mean `max |Q - Q*|` at the last step, with its t half-width.
    pub end_error: (f64, f64),
    /// Mean of each seed's end / start error, with its t half-width.
    pub ratio: (f64, f64),
    /// Mean of each seed's log-log slope of the error over the run's second half, with its t
    /// half-width: negative while the error still falls.
    pub slope: (f64, f64),
    /// Mean across-member std (ddof 1) at the last step (NaN for one table).
    pub end_member_std: f64,
    /// Holds: the slope's interval lies below `-STALL_SLOPE` and the ratio's upper bound below
    /// [`CONVERGED_RATIO`]; fails: the slope's interval lies above `-STALL_SLOPE` (the error
    /// has stalled or grows).
    pub outcome: Outcome,
}

/// The fraction of its initial error a converging estimator must be below at the end.
pub const CONVERGED_RATIO: f64 = 0.05;

/// The slowest decay that still counts as falling: over the run's second half the error must
/// shrink at least like `steps^-STALL_SLOPE`. An error on a plateau (log-log slope near 0)
/// fails, so that the verdict can fail where the theorem's conditions do not hold; the
/// converging runs' slopes are -0.3 to -1.1.
pub const STALL_SLOPE: f64 = 0.05;

/// Theorem 5.2's verdict from each seed's `(step, max error)` series and end member std.
pub fn convergence(
    mdp: &str,
    protocol: &str,
    estimator: &str,
    steps: &[usize],
    errors: &[Vec<f64>],
    end_member_std: &[f64],
) -> Convergence {
    let seeds = errors.first().map_or(0, Vec::len);
    let last = steps.len().saturating_sub(1);
    let start: Vec<f64> = errors.first().cloned().unwrap_or_default();
    let end: Vec<f64> = errors.get(last).cloned().unwrap_or_default();
    let ratio: Vec<f64> = start.iter().zip(&end).map(|(s, e)| e / s).collect();
    let late: Vec<usize> = (0..steps.len())
        .filter(|&t| steps[t] > 0 && 2 * steps[t] > steps[last])
        .collect();
    let slopes: Vec<f64> = (0..seeds)
        .map(|i| {
            let points: Vec<(f64, f64)> = late
                .iter()
                .map(|&t| ((steps[t] as f64).ln(), errors[t][i].max(1e-300).ln()))
                .collect();
            least_squares_slope(&points)
        })
        .collect();
    let with_ci = |v: &[f64]| (mean(v), bc3_core::stats::ci95(v).unwrap_or(f64::NAN));
    let (slope, ratio) = (with_ci(&slopes), with_ci(&ratio));
    let outcome = if !(slope.1.is_finite() && ratio.1.is_finite()) || slope.1 == 0.0 {
        Outcome::NoVerdict
    } else if slope.0 + slope.1 < -STALL_SLOPE && ratio.0 + ratio.1 < CONVERGED_RATIO {
        Outcome::Holds
    } else if slope.0 - slope.1 > -STALL_SLOPE {
        Outcome::Fails
    } else {
        Outcome::TooShortToTell
    };
    Convergence {
        mdp: mdp.into(),
        protocol: protocol.into(),
        estimator: estimator.into(),
        seeds,
        start_error: mean(&start),
        end_error: with_ci(&end),
        ratio,
        slope,
        end_member_std: mean(end_member_std),
        outcome,
    }
}

/// The least-squares slope of `y` on `x`; NaN for fewer than two distinct `x`.
pub fn least_squares_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 { sxy / sxx } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_decide_the_outcome() {
        assert_eq!(Outcome::of_interval(0.1, 0.3), Outcome::Holds);
        assert_eq!(Outcome::of_interval(-0.3, -0.1), Outcome::Fails);
        assert_eq!(Outcome::of_interval(-0.1, 0.3), Outcome::TooShortToTell);
        assert_eq!(
            Outcome::of_interval(0.2, 0.2),
            Outcome::NoVerdict,
            "zero width: zero variance"
        );
        assert_eq!(Outcome::of_interval(f64::NAN, f64::NAN), Outcome::NoVerdict);
    }

    #[test]
    fn welch_comparisons_match_a_hand_computation() {
        // a = [1, 2, 3] (mean 2, var 1), b = [0, 0, 0, 1] (mean 0.25, var 0.25):
        // se^2 = 1/3 + 0.25/4 = 0.3958; df = 0.3958^2 / ((1/3)^2/2 + 0.0625^2/3) = 2.75573.
        let c = at_least("c", "m", "bias", ("a", &[1.0, 2.0, 3.0]), ("b", &[0.0, 0.0, 0.0, 1.0]));
        assert!((c.difference - 1.75).abs() < 1e-12);
        let t = bc3_core::stats::t975(2.755_725_190_839_694);
        let h = t * 0.395_833_333_333_333_3f64.sqrt();
        assert!(
            (c.interval.0 - (1.75 - h)).abs() < 1e-9 && (c.interval.1 - (1.75 + h)).abs() < 1e-9,
            "{c:?}"
        );
        assert_eq!(c.outcome, Outcome::of_interval(1.75 - h, 1.75 + h));
        let same = at_least("c", "m", "bias", ("a", &[1.0, 1.0]), ("b", &[1.0, 1.0]));
        assert_eq!(same.outcome, Outcome::NoVerdict, "zero variance gives no verdict");
        let one = at_least("c", "m", "bias", ("a", &[1.0]), ("b", &[0.0, 2.0]));
        assert_eq!(one.outcome, Outcome::NoVerdict, "one seed gives no verdict");
    }

    #[test]
    fn closeness_compares_absolute_group_means_not_mean_absolute_values() {
        // Left's seeds straddle 0 (mean 0, mean |x| = 1); right's sit at 0.5. Left is closer by
        // |mean|, though its mean |bias| is larger.
        let left: Vec<f64> = (0..200).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let right: Vec<f64> = (0..200).map(|i| 0.5 + 0.01 * f64::from(i % 3)).collect();
        let c = closer_to_zero("c", "m", ("left", &left), ("right", &right), 2000, 7);
        assert!((c.difference - (0.51 - 0.0)).abs() < 0.01, "{c:?}");
        assert_eq!(c.outcome, Outcome::Holds, "{c:?}");
        assert_eq!(
            c,
            closer_to_zero("c", "m", ("left", &left), ("right", &right), 2000, 7),
            "seeded"
        );
    }

    #[test]
    fn a_falling_error_converges_and_a_flat_one_does_not() {
        let steps: Vec<usize> = (0..=10).map(|t| t * 100).collect();
        let falling: Vec<Vec<f64>> = steps
            .iter()
            .map(|&s| {
                (0..5)
                    .map(|i| 10.0 * (1.0 + s as f64).powf(-1.0 - 0.01 * f64::from(i)))
                    .collect()
            })
            .collect();
        let c = convergence("m", "p", "e", &steps, &falling, &[0.0; 5]);
        assert_eq!(c.outcome, Outcome::Holds, "{c:?}");
        assert!((c.slope.0 + 1.02).abs() < 0.05, "{c:?}");
        // A plateau with noise around it (a constant step's end state): its slope's interval
        // straddles 0, which the verdict reads as stalled.
        let flat: Vec<Vec<f64>> = steps
            .iter()
            .enumerate()
            .map(|(t, _)| {
                (0..5)
                    .map(|i| 1.0 + 0.005 * (((t * 7 + i * 3) % 5) as f64 - 2.0))
                    .collect()
            })
            .collect();
        let c = convergence("m", "p", "e", &steps, &flat, &[0.0; 5]);
        assert_eq!(c.outcome, Outcome::Fails, "{c:?}");
        // A slow fall (steps^-0.02) is stalled too; steps^-0.2 still falls but has not reached
        // 5% of the start: too short to tell.
        let power = |p: f64| -> Vec<Vec<f64>> {
            steps
                .iter()
                .map(|&s| (0..5).map(|i| (1.0 + s as f64).powf(-p - 0.001 * i as f64)).collect())
                .collect()
        };
        assert_eq!(
            convergence("m", "p", "e", &steps, &power(0.02), &[0.0; 5]).outcome,
            Outcome::Fails
        );
        assert_eq!(
            convergence("m", "p", "e", &steps, &power(0.2), &[0.0; 5]).outcome,
            Outcome::TooShortToTell
        );
    }
}
