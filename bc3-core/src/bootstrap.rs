//! The few-run statistics of Agarwal et al. 2021 ("Deep RL at the Edge of the Statistical
//! Precipice", the rliable library): interquartile mean, stratified bootstrap intervals,
//! probability of improvement and performance profiles. Scores are `[task][run]`: a bootstrap
//! resamples each task's runs with replacement, independently (stratified), as rliable does.
//!
//! Where the number of distinct ordered resamples is small (3 seeds: 3^3 = 27 per task), the
//! interval comes from enumerating all of them exactly instead of from random draws, so a
//! 3-seed interval is the same on every machine and says plainly how coarse it is.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::stats::mean;

/// Scores of one algorithm: `[task][run]`.
pub type Scores<'a> = &'a [Vec<f64>];

/// A statistic of resampled groups, each `[task][run]`.
pub type Statistic<'a> = dyn Fn(&[Vec<Vec<f64>>]) -> f64 + 'a;

/// The interquartile mean: the mean after cutting `floor(n / 4)` values from each end of the
/// sorted values (`scipy.stats.trim_mean(v, 0.25)`, what rliable's IQM calls); NaN when empty.
pub fn iqm(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut sorted = v.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    mean(&sorted[cut..v.len() - cut])
}

/// The `q`-quantile of sorted values, interpolating linearly between order statistics (numpy's
/// default); NaN when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// The `q`-quantile of an empirical distribution of equally likely sorted values: the smallest
/// value whose cumulative share reaches `q` (numpy's `method="inverted_cdf"`); NaN when empty.
pub fn inverse_cdf_quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// How a bootstrap interval was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resampling {
    /// Every ordered resample of every group, each once (small samples).
    Exact {
        /// How many resamples that is.
        resamples: usize,
    },
    /// Random resamples from a fixed seed.
    Random {
        /// How many.
        resamples: usize,
    },
}

/// A point estimate with its 95% percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// The statistic on the data as they are.
    pub estimate: f64,
    /// 2.5% quantile of the bootstrap distribution.
    pub low: f64,
    /// 97.5% quantile.
    pub high: f64,
    /// How the distribution was formed.
    pub resampling: Resampling,
}

/// Resamples at most this many exactly; beyond, `random_resamples` random draws.
pub const EXACT_LIMIT: usize = 100_000;

/// The statistic's 95% percentile interval over stratified bootstrap resamples of `groups`
/// (each a `[task][run]` score set; every task's runs resampled independently).
pub fn stratified_interval(
    groups: &[Scores<'_>],
    statistic: &Statistic<'_>,
    random_resamples: usize,
    seed: u64,
) -> Interval {
    let data: Vec<Vec<Vec<f64>>> = groups.iter().map(|g| g.to_vec()).collect();
    let estimate = statistic(&data);
    // Every (group, task) stratum with its run count.
    let strata: Vec<(usize, usize, usize)> = data
        .iter()
        .enumerate()
        .flat_map(|(g, tasks)| tasks.iter().enumerate().map(move |(t, runs)| (g, t, runs.len())))
        .collect();
    let exact = strata
        .iter()
        .try_fold(1usize, |acc, &(_, _, n)| {
            (0..n)
                .try_fold(acc, |a, _| a.checked_mul(n))
                .filter(|&a| a <= EXACT_LIMIT)
        })
        .filter(|_| strata.iter().all(|s| s.2 > 0));
    let mut values = Vec::new();
    let mut resample = data.clone();
    let resampling = match exact {
        Some(total) => {
            // Odometer over every stratum's index tuple.
            let mut digits: Vec<Vec<usize>> = strata.iter().map(|&(_, _, n)| vec![0; n]).collect();
            for _ in 0..total {
                for (s, &(g, t, _)) in strata.iter().enumerate() {
                    for (i, &d) in digits[s].iter().enumerate() {
                        resample[g][t][i] = data[g][t][d];
                    }
                }
                values.push(statistic(&resample));
                'carry: for (s, &(_, _, n)) in strata.iter().enumerate() {
                    for d in digits[s].iter_mut() {
                        *d += 1;
                        if *d < n {
                            break 'carry;
                        }
                        *d = 0;
                    }
                }
            }
            Resampling::Exact { resamples: total }
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..random_resamples {
                for &(g, t, n) in &strata {
                    for slot in resample[g][t].iter_mut() {
                        *slot = data[g][t][rng.random_range(0..n.max(1))];
                    }
                }
                values.push(statistic(&resample));
            }
            Resampling::Random {
                resamples: random_resamples,
            }
        }
    };
    values.retain(|v| !v.is_nan());
    values.sort_by(f64::total_cmp);
    // Exact: the bootstrap distribution's own quantiles (its inverse CDF), which random draws
    // approach; random: numpy's interpolated percentile of the draws, as rliable takes it.
    let q = |p: f64| match resampling {
        Resampling::Exact { .. } => inverse_cdf_quantile(&values, p),
        Resampling::Random { .. } => quantile(&values, p),
    };
    Interval {
        estimate,
        low: q(0.025),
        high: q(0.975),
        resampling,
    }
}

/// IQM over all runs of all tasks (rliable's aggregate IQM on one algorithm's scores).
pub fn aggregate_iqm(scores: &[Vec<f64>]) -> f64 {
    iqm(&scores.concat())
}

/// Mean over all runs of all tasks.
pub fn aggregate_mean(scores: &[Vec<f64>]) -> f64 {
    mean(&scores.concat())
}

/// rliable's probability of improvement P(X > Y): per task the Mann-Whitney statistic
/// `(1 / (n m)) sum_ij S(x_i, y_j)` with `S = 1, 1/2, 0` for `>`, `=`, `<`, averaged over
/// tasks; NaN where a task has no runs on either side.
pub fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    let per_task: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(xs, ys)| {
            if xs.is_empty() || ys.is_empty() {
                return f64::NAN;
            }
            let wins: f64 = xs
                .iter()
                .flat_map(|a| ys.iter().map(move |b| (a, b)))
                .map(|(a, b)| match a.total_cmp(b) {
                    std::cmp::Ordering::Greater => 1.0,
                    std::cmp::Ordering::Equal => 0.5,
                    std::cmp::Ordering::Less => 0.0,
                })
                .sum();
            wins / (xs.len() * ys.len()) as f64
        })
        .collect();
    mean(&per_task)
}

/// A performance profile: for each threshold `tau`, the fraction of all runs (over tasks)
/// whose score exceeds it.
pub fn performance_profile(scores: &[Vec<f64>], taus: &[f64]) -> Vec<f64> {
    let all = scores.concat();
    taus.iter()
        .map(|&tau| all.iter().filter(|&&s| s > tau).count() as f64 / all.len().max(1) as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_matches_scipy_trim_mean() {
        // scipy.stats.trim_mean([1, 2, 3, 4, 100, 7, 8, 9], 0.25) = 5.5 (cuts 2 from each end).
        assert!((iqm(&[1.0, 2.0, 3.0, 4.0, 100.0, 7.0, 8.0, 9.0]) - 5.5).abs() < 1e-12);
        // n = 3: floor(3/4) = 0 cut: the plain mean.
        assert!((iqm(&[1.0, 2.0, 9.0]) - 4.0).abs() < 1e-12);
        // n = 5: one cut from each end.
        assert!((iqm(&[5.0, 1.0, 3.0, 100.0, 4.0]) - 4.0).abs() < 1e-12);
        assert!(iqm(&[]).is_nan());
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.quantile([1, 2, 3, 4], [0.025, 0.5, 0.975]) = [1.075, 2.5, 3.925]
        for (q, want) in [(0.025, 1.075), (0.5, 2.5), (0.975, 3.925)] {
            assert!((quantile(&[1.0, 2.0, 3.0, 4.0], q) - want).abs() < 1e-12);
        }
    }

    /// The exact bootstrap distribution of the mean of 3 values, enumerated independently:
    /// all 27 ordered resamples.
    fn exact_means(v: [f64; 3]) -> Vec<f64> {
        let mut out = Vec::new();
        for a in v {
            for b in v {
                for c in v {
                    out.push((a + b + c) / 3.0);
                }
            }
        }
        out.sort_by(f64::total_cmp);
        out
    }

    #[test]
    fn three_seeds_are_enumerated_exactly() {
        let scores = vec![vec![1.0, 4.0, 10.0]];
        let i = stratified_interval(&[&scores], &|g| aggregate_mean(&g[0]), 1000, 0);
        assert_eq!(i.resampling, Resampling::Exact { resamples: 27 });
        let exact = exact_means([1.0, 4.0, 10.0]);
        // 1/27 = 3.7% of the resamples are (1, 1, 1): the 2.5% quantile is their mean, 1, and
        // likewise the 97.5% one is 10.
        assert_eq!((exact[0], exact[26]), (1.0, 10.0));
        assert_eq!((i.low, i.high), (1.0, 10.0), "{i:?}");
        assert_eq!(
            inverse_cdf_quantile(&exact, 0.05),
            exact[1],
            "ceil(0.05 * 27) = 2nd value"
        );
        assert_eq!(i.estimate, 5.0);
        // Two groups of 3: 27 x 27 resamples, still exact.
        let other = vec![vec![0.0, 1.0, 2.0]];
        let d = stratified_interval(
            &[&scores, &other],
            &|g| aggregate_mean(&g[0]) - aggregate_mean(&g[1]),
            1000,
            0,
        );
        assert_eq!(d.resampling, Resampling::Exact { resamples: 729 });
        assert!(d.low < d.estimate && d.estimate < d.high);
    }

    #[test]
    fn random_resampling_is_seeded_and_approaches_the_exact_distribution() {
        let scores = vec![vec![1.0, 4.0, 10.0]];
        let exact = exact_means([1.0, 4.0, 10.0]);
        // Force the random path by asking for more than the exact limit in another stratum.
        let big: Vec<Vec<f64>> = vec![(0..20).map(f64::from).collect()];
        let stat = |g: &[Vec<Vec<f64>>]| aggregate_mean(&g[0]);
        let a = stratified_interval(&[&scores, &big], &stat, 20_000, 11);
        assert_eq!(a.resampling, Resampling::Random { resamples: 20_000 });
        assert_eq!(
            a,
            stratified_interval(&[&scores, &big], &stat, 20_000, 11),
            "fixed seed"
        );
        // The random 2.5% and 97.5% quantiles of the 27-point distribution are the exact ones.
        let exact_interval = stratified_interval(&[&scores], &stat, 0, 0);
        assert_eq!((a.low, a.high), (exact_interval.low, exact_interval.high), "{a:?}");
        assert_eq!((a.low, a.high), (exact[0], exact[26]));
    }

    #[test]
    fn probability_of_improvement_counts_pairs() {
        // x = [3, 5], y = [1, 3, 6]: pairs 3>1, 3=3 (1/2), 3<6, 5>1, 5>3, 5<6 -> 3.5 / 6.
        let p = probability_of_improvement(&[vec![3.0, 5.0]], &[vec![1.0, 3.0, 6.0]]);
        assert!((p - 3.5 / 6.0).abs() < 1e-12);
        // Averaged over tasks.
        let p2 = probability_of_improvement(&[vec![3.0, 5.0], vec![1.0]], &[vec![1.0, 3.0, 6.0], vec![0.0]]);
        assert!((p2 - (3.5 / 6.0 + 1.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn profiles_are_fractions_above_each_threshold() {
        let p = performance_profile(&[vec![1.0, 2.0], vec![3.0, 4.0]], &[0.0, 1.5, 3.0, 10.0]);
        assert_eq!(p, vec![1.0, 0.75, 0.25, 0.0]);
    }
}
