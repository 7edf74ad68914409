//! The paper's claims within one experiment: Figure 1's bias claims, the return claims and DDPG's progress.

use std::fmt::Write as _;

use bc3_core::stats;

use super::grouping::{Role, at_step, bc3_label, common_bias_steps, comparison_kind, return_at, role, with_role};
use super::verdict::{
    EQUIVALENCE_MARGIN, NEEDS_SEEDS, closer_claim, diff_ci, diff_verdict, fmt_ci, fmt_values, sign_verdict, verdict,
    within_margin,
};
use crate::experiments::results::RunResults;

/// What a BC3 claim against other methods says in an experiment of BC3 variants only.
pub(super) const NO_OTHER_ALGORITHM: &str = "no algorithm other than BC3 variants in this experiment (variants of bc3 that \
     differ only in the critic ensemble are compared with it in \"Figures 4 and 5 across experiments\").";

/// What a BC3 claim against other methods says when nothing else has finished:
/// [`NO_OTHER_ALGORITHM`] for an experiment of several BC3 variants, else that none has yet.
pub(super) fn no_other_algorithm(bc3_groups: usize) -> &'static str {
    if bc3_groups >= 2 {
        NO_OTHER_ALGORITHM
    } else {
        "no finished run of another algorithm in this experiment yet."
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

/// A claim's test: each compared group's per-seed values -> (its numbers, its verdict).
type ClaimTest<'a> = dyn Fn(&[Vec<f64>]) -> (String, &'static str) + 'a;

/// One claim's numbers under one estimator at `step`: what the line says after the claim, and
/// the verdict it states.
fn claim_text(
    step: u64,
    sets: &[(&str, &[&RunResults])],
    test: &ClaimTest<'_>,
    estimator: Estimator,
    soft: bool,
) -> (String, &'static str) {
    let values: Vec<Vec<f64>> = sets
        .iter()
        .map(|(_, rs)| at_step(rs, step, |r, b| estimator.bias(r, b, soft)))
        .collect();
    let (numbers, v) = test(&values);
    (format!("{}: {numbers} → **{v}**", estimator.label()), v)
}

/// One Figure-1 claim's verdicts against the plain return, as the page states them, carried as
/// data to the cross-experiment table: the claim, then its verdict under the mean of all
/// critics and under the agents' own estimates.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ClaimVerdict {
    /// The claim as the page words it.
    pub(super) claim: String,
    /// Its verdict under the mean of all critics.
    pub(super) mean_of_critics: String,
    /// Its verdict under the agents' own estimates.
    pub(super) own: String,
}

/// Figure 1's claims at the last bias step common to the runs involved (rows after the first
/// update only), for the plain and the soft return. Each claim is judged under the mean of all
/// critics (one estimator for every algorithm) with the agents' own estimates beside it; the
/// theorems' signed ordering (bias DDPG >= BC3 >= SAC) stands beside the paper's |bias| claims.
/// Returns the plain-return claims' verdicts, as written.
pub(super) fn bias_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)]) -> Vec<ClaimVerdict> {
    let mut verdicts = Vec::new();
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
                    let (parts, said): (Vec<String>, Vec<&str>) = estimators
                        .iter()
                        .map(|e| claim_text(step, &sets, test, *e, soft))
                        .unzip();
                    if !soft {
                        verdicts.push(ClaimVerdict {
                            claim: claim.clone(),
                            mean_of_critics: said[0].to_owned(),
                            own: said[1].to_owned(),
                        });
                    }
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
    verdicts
}

/// "BC3 learns at least as well": BC3's final return against every other algorithm's.
pub(super) fn return_claims(md: &mut String, groups: &[(String, Vec<&RunResults>)], claim: &str, step: u64) {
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
pub(super) fn untrained_return(r: &RunResults) -> Option<f64> {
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
/// progress (the claim disagrees); one below 0, or wholly inside ±[`EQUIVALENCE_MARGIN`] of the
/// untrained return, shows none (agrees); one that merely includes 0 is too short to tell.
pub(super) fn ddpg_progress_claim(md: &mut String, groups: &[(String, Vec<&RunResults>)], step: u64) {
    for (name, rs) in with_role(groups, Role::Ddpg) {
        let gains: Vec<f64> = rs
            .iter()
            .filter_map(|r| Some(return_at(r, step)? - untrained_return(r)?))
            .collect();
        let mean = stats::mean(&gains);
        let untrained: Vec<f64> = rs.iter().filter_map(|r| untrained_return(r)).collect();
        let margin = EQUIVALENCE_MARGIN * stats::mean(&untrained).abs();
        let text = match stats::ci95(&gains) {
            Some(h) => {
                // "No progress" needs evidence: the gain's whole interval inside the margin (or
                // below 0); an interval that merely includes 0 is too short to tell.
                let v = match verdict((mean, h), true) {
                    "agrees" => "progress: disagrees".to_owned(),
                    "disagrees" => "worse than untrained: agrees".to_owned(),
                    _ if within_margin((mean, h), margin) => format!(
                        "no progress beyond ±{:.0}% of the untrained return (±{margin:.1}): agrees",
                        EQUIVALENCE_MARGIN * 100.0
                    ),
                    v if v.starts_with("too short") => format!(
                        "too short to tell (the 95% CI includes 0 but reaches beyond ±{:.0}% of the untrained return, ±{margin:.1})",
                        EQUIVALENCE_MARGIN * 100.0
                    ),
                    other => other.to_owned(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::report::fixtures::{BC3, DDPG, SAC, SAC_T1, run};
    use crate::experiments::report::grouping::by_algo;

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
        // An interval that includes 0 but reaches beyond ±10% of the untrained 11 (±1.1): the
        // claim of no progress is not shown (it used to read as agreement).
        assert!(
            line(&flat).contains("**too short to tell (the 95% CI includes 0 but reaches beyond ±10%"),
            "{}",
            line(&flat)
        );
        let still: Vec<RunResults> = [-0.1, 0.0, 0.1]
            .iter()
            .enumerate()
            .map(|(s, &g)| curve(s as u64, g))
            .collect();
        assert!(
            line(&still).contains("no progress beyond ±10% of the untrained return (±1.1): agrees**"),
            "{}",
            line(&still)
        );
        assert!(line(&rising[..1]).contains(NEEDS_SEEDS));
        // Without an evaluation before the first update, the first one stands for the untrained policy.
        let mut late = curve(0, 0.0);
        late.eval.retain(|e| e.0 > 100);
        assert_eq!(untrained_return(&late), Some(11.0));
        assert_eq!(untrained_return(&rising[0]), Some(11.0));
        // No DDPG group, no line.
        assert!(line(&[run("sac", 0, SAC, &[])]).is_empty());
    }
}
