//! A two-sided stratified permutation test of two groups' scores: the companion of a bootstrap
//! interval at few seeds.
//!
//! Why: with 2 or 3 seeds a side, a percentile-bootstrap interval can exclude its null line
//! (`[0.00, 0.00]` for a probability of improvement under complete separation) although no
//! test of "the two groups are the same" can reject at 5%: 5 runs split 2 + 3 in only 10 ways,
//! so the most extreme split has p = 2 / 10. The test here relabels the runs of each task
//! between the groups (scores are `[task][run]`, as in [`crate::bootstrap`]), recomputes the
//! statistic, and counts relabellings at least as far from the null value as the data.
//! Where the relabellings are few it enumerates all of them, so the p-value is exact and the
//! same on every machine.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::bootstrap::{EXACT_LIMIT, Scores};

/// A statistic of two groups, each `[task][run]`.
pub type TwoGroupStatistic<'a> = dyn Fn(&[Vec<f64>], &[Vec<f64>]) -> f64 + 'a;

/// How the relabellings were formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relabelling {
    /// Every split of every task's runs, each once.
    Exact {
        /// How many relabellings that is (the product over tasks of C(n + m, n)).
        count: usize,
    },
    /// Random relabellings from a fixed seed.
    Random {
        /// How many.
        count: usize,
    },
}

/// A permutation test's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PermutationTest {
    /// The statistic on the data as they are.
    pub statistic: f64,
    /// Two-sided p-value: the share of relabellings whose statistic is at least as far from
    /// the null value as the data's (the data's own split is one of them).
    pub p_value: f64,
    /// The smallest p-value any data could reach with these group sizes and ties: the share
    /// of relabellings at the largest distance. At or above 0.05, no data of this size can
    /// reject at 5%.
    pub least_p_value: f64,
    /// How the relabellings were formed.
    pub relabelling: Relabelling,
}

/// Tolerance for "at least as far": relabellings that tie the data's statistic up to
/// floating-point rounding count as extreme.
const TIE_TOLERANCE: f64 = 1e-9;

/// The two-sided stratified permutation test of `statistic(x, y)` against `null` (0.5 for a
/// probability of improvement, 0 for a difference). Exact where the relabellings number at
/// most [`EXACT_LIMIT`], else `random` relabellings drawn from `seed`, with p = (1 + extreme) /
/// (1 + random) so that it is never 0. NaN p-values where a task has no runs on one side.
pub fn permutation_test(
    x: Scores<'_>,
    y: Scores<'_>,
    statistic: &TwoGroupStatistic<'_>,
    null: f64,
    random: usize,
    seed: u64,
) -> PermutationTest {
    let observed = statistic(x, y);
    let tasks = x.len().min(y.len());
    if tasks == 0 || (0..tasks).any(|t| x[t].is_empty() || y[t].is_empty()) || !observed.is_finite() {
        return PermutationTest {
            statistic: observed,
            p_value: f64::NAN,
            least_p_value: f64::NAN,
            relabelling: Relabelling::Exact { count: 0 },
        };
    }
    // Each task's runs pooled: the first x[t].len() of a relabelling go to x.
    let pooled: Vec<Vec<f64>> = (0..tasks)
        .map(|t| [x[t].as_slice(), y[t].as_slice()].concat())
        .collect();
    let sizes: Vec<usize> = (0..tasks).map(|t| x[t].len()).collect();
    let exact = pooled.iter().zip(&sizes).try_fold(1usize, |acc, (p, &k)| {
        acc.checked_mul(binomial(p.len(), k)?).filter(|&a| a <= EXACT_LIMIT)
    });
    let distance = |xs: &[Vec<f64>], ys: &[Vec<f64>]| (statistic(xs, ys) - null).abs();
    let data_distance = (observed - null).abs();
    let mut distances = Vec::new();
    let (mut xs, mut ys): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (x[..tasks].to_vec(), y[..tasks].to_vec());
    let relabelling = match exact {
        Some(count) => {
            let splits: Vec<Vec<Vec<bool>>> = pooled.iter().zip(&sizes).map(|(p, &k)| subsets(p.len(), k)).collect();
            // Odometer over every task's split.
            let mut digits = vec![0usize; tasks];
            for _ in 0..count {
                for t in 0..tasks {
                    split_into(&pooled[t], &splits[t][digits[t]], &mut xs[t], &mut ys[t]);
                }
                distances.push(distance(&xs, &ys));
                for t in 0..tasks {
                    digits[t] += 1;
                    if digits[t] < splits[t].len() {
                        break;
                    }
                    digits[t] = 0;
                }
            }
            Relabelling::Exact { count }
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut shuffled = pooled.clone();
            for _ in 0..random {
                for t in 0..tasks {
                    shuffled[t].shuffle(&mut rng);
                    let k = sizes[t];
                    xs[t].copy_from_slice(&shuffled[t][..k]);
                    ys[t].copy_from_slice(&shuffled[t][k..]);
                }
                distances.push(distance(&xs, &ys));
            }
            Relabelling::Random { count: random }
        }
    };
    let at_least = |d: f64| distances.iter().filter(|&&v| v >= d - TIE_TOLERANCE).count();
    let largest = distances.iter().copied().fold(data_distance, f64::max);
    let (p_value, least_p_value) = match relabelling {
        Relabelling::Exact { count } => (
            at_least(data_distance) as f64 / count as f64,
            at_least(largest) as f64 / count as f64,
        ),
        Relabelling::Random { count } => (
            (1 + at_least(data_distance)) as f64 / (1 + count) as f64,
            (1 + at_least(largest)) as f64 / (1 + count) as f64,
        ),
    };
    PermutationTest {
        statistic: observed,
        p_value,
        least_p_value,
        relabelling,
    }
}

/// C(n, k), or None where it overflows.
fn binomial(n: usize, k: usize) -> Option<usize> {
    if k > n {
        return Some(0);
    }
    let k = k.min(n - k);
    (0..k).try_fold(1usize, |acc, i| Some(acc.checked_mul(n - i)? / (i + 1)))
}

/// Every subset of `k` of `n` items, as membership masks.
fn subsets(n: usize, k: usize) -> Vec<Vec<bool>> {
    fn extend(from: usize, n: usize, left: usize, mask: &mut Vec<bool>, out: &mut Vec<Vec<bool>>) {
        if left == 0 {
            out.push(mask.clone());
            return;
        }
        for i in from..=n - left {
            mask[i] = true;
            extend(i + 1, n, left - 1, mask, out);
            mask[i] = false;
        }
    }
    let mut out = Vec::new();
    extend(0, n, k, &mut vec![false; n], &mut out);
    out
}

/// Writes the runs that `mask` picks into `xs` and the rest into `ys`, in order.
fn split_into(pooled: &[f64], mask: &[bool], xs: &mut [f64], ys: &mut [f64]) {
    let (mut i, mut j) = (0, 0);
    for (&v, &in_x) in pooled.iter().zip(mask) {
        if in_x {
            xs[i] = v;
            i += 1;
        } else {
            ys[j] = v;
            j += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bootstrap::probability_of_improvement;
    use crate::stats::mean;

    fn p_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> PermutationTest {
        permutation_test(x, y, &probability_of_improvement, 0.5, 1000, 7)
    }

    #[test]
    fn binomials_and_subsets_count_splits() {
        assert_eq!(binomial(5, 2), Some(10));
        assert_eq!(binomial(6, 3), Some(20));
        assert_eq!(binomial(10, 5), Some(252));
        assert_eq!(binomial(4, 0), Some(1));
        assert_eq!(binomial(4, 4), Some(1));
        let s = subsets(5, 2);
        assert_eq!(s.len(), 10);
        assert!(s.iter().all(|m| m.iter().filter(|&&b| b).count() == 2));
        let mut dedup = s.clone();
        dedup.sort();
        dedup.dedup();
        assert_eq!(dedup.len(), 10, "each split once");
    }

    #[test]
    fn complete_separation_at_few_seeds_cannot_reach_five_percent() {
        // 2 against 3, wholly apart: the two most extreme of C(5, 2) = 10 splits, p = 0.2
        // (scipy.stats.mannwhitneyu([1, 2], [3, 4, 5], method="exact").pvalue = 0.2).
        let t = p_of_improvement(&[vec![1.0, 2.0]], &[vec![3.0, 4.0, 5.0]]);
        assert_eq!(t.statistic, 0.0);
        assert_eq!(t.relabelling, Relabelling::Exact { count: 10 });
        assert!((t.p_value - 0.2).abs() < 1e-12, "{t:?}");
        assert!((t.least_p_value - 0.2).abs() < 1e-12);
        // 3 against 3: 2 / 20 = 0.1 (scipy: 0.1).
        let t = p_of_improvement(&[vec![4.0, 5.0, 6.0]], &[vec![1.0, 2.0, 3.0]]);
        assert_eq!(t.statistic, 1.0);
        assert!((t.p_value - 0.1).abs() < 1e-12, "{t:?}");
        // 5 against 5 can: 2 / 252 (scipy: 0.00794).
        let t = p_of_improvement(&[vec![6.0, 7.0, 8.0, 9.0, 10.0]], &[vec![1.0, 2.0, 3.0, 4.0, 5.0]]);
        assert!((t.p_value - 2.0 / 252.0).abs() < 1e-12, "{t:?}");
        assert!(t.p_value < 0.05);
    }

    #[test]
    fn a_partial_overlap_counts_every_split_as_far_out() {
        // x = [1, 2, 5], y = [3, 4, 6]: U = 2 of 9 pairs (P = 2/9). Of the 20 splits, U in
        // {0, 1, 2, 7, 8, 9} lie at least |2/9 - 1/2| out: 1 + 1 + 2 + 2 + 1 + 1 = 8, p = 0.4
        // (scipy.stats.mannwhitneyu([1, 2, 5], [3, 4, 6], method="exact").pvalue = 0.4).
        let t = p_of_improvement(&[vec![1.0, 2.0, 5.0]], &[vec![3.0, 4.0, 6.0]]);
        assert!((t.statistic - 2.0 / 9.0).abs() < 1e-12);
        assert!((t.p_value - 0.4).abs() < 1e-12, "{t:?}");
        assert!((t.least_p_value - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_difference_of_means_is_tested_against_zero() {
        // x = [0, 1], y = [10, 12, 14]: the split {0, 1} | {10, 12, 14} is the only one as far
        // from 0 (|mean x - mean y| = 11.5); its mirror cannot exist with unequal sizes, so
        // p = 1 / 10.
        let diff = |a: &[Vec<f64>], b: &[Vec<f64>]| mean(&a[0]) - mean(&b[0]);
        let t = permutation_test(&[vec![0.0, 1.0]], &[vec![10.0, 12.0, 14.0]], &diff, 0.0, 1000, 0);
        assert!((t.statistic + 11.5).abs() < 1e-12);
        assert!((t.p_value - 0.1).abs() < 1e-12, "{t:?}");
    }

    #[test]
    fn tasks_are_relabelled_within_themselves() {
        // Two tasks of 2 + 2 runs: 6 x 6 = 36 relabellings; runs never cross tasks, so a task
        // with huge scores cannot swap into the other.
        let x = vec![vec![3.0, 4.0], vec![1003.0, 1004.0]];
        let y = vec![vec![1.0, 2.0], vec![1001.0, 1002.0]];
        let t = p_of_improvement(&x, &y);
        assert_eq!(t.relabelling, Relabelling::Exact { count: 36 });
        assert_eq!(t.statistic, 1.0);
        // Only the data's split and its mirror in both tasks reach distance 0.5: 2 / 36.
        assert!((t.p_value - 2.0 / 36.0).abs() < 1e-12, "{t:?}");
        let t = p_of_improvement(&[vec![1.0], vec![]], &[vec![2.0], vec![3.0]]);
        assert!(t.p_value.is_nan(), "a task with no runs on one side has no test");
    }

    #[test]
    fn random_relabellings_are_seeded_and_approach_the_exact_p_value() {
        // 10 against 10 interleaved: C(20, 10) = 184756 relabellings, over the exact limit.
        // U = 41 of 100 pairs; enumerating all 184756 splits in Python gives 97708 at least as
        // far from 0.5, p = 0.52885 (scipy.stats.mannwhitneyu(x, y, method="exact") agrees).
        let x = vec![vec![1.0, 2.5, 3.0, 7.0, 8.0, 9.5, 12.0, 13.5, 15.0, 17.0]];
        let y = vec![vec![2.0, 4.0, 5.0, 6.0, 10.0, 11.0, 14.0, 16.0, 18.0, 19.0]];
        let draw = |seed| permutation_test(&x, &y, &probability_of_improvement, 0.5, 20_000, seed);
        let a = draw(3);
        assert_eq!(a.relabelling, Relabelling::Random { count: 20_000 });
        assert!((a.statistic - 0.41).abs() < 1e-12);
        assert_eq!(a, draw(3), "fixed seed");
        // Binomial standard error at 20000 draws: 0.0035.
        assert!((a.p_value - 97_708.0 / 184_756.0).abs() < 0.015, "{a:?}");
    }
}
