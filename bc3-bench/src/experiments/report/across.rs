//! The sections across experiments: Figure 1's claims side by side, and Figures 4 and 5 (the ablations against bc3).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::claims::ClaimVerdict;
use super::grouping::{Role, ablation_of, at_step, common_eval_step, ensemble_of, return_at, role};
use super::tables::member_std_ddof1;
use super::verdict::{EQUIVALENCE_MARGIN, diff_ci, diff_verdict, fmt_values, verdict, within_margin};
use crate::experiments::results::RunResults;
use bc3_core::stats::mean;

/// An experiment as the cross-experiment table sees it: name, task, claim verdicts, and each
/// cell's code path (`algo-sSEED` -> path).
type ExperimentClaims = (String, String, Vec<ClaimVerdict>, BTreeMap<String, String>);

/// Figure 1's claims side by side across experiments on the same task (e.g. the 50k and 100k
/// runs): what changed with the budget, claim by claim, from the verdicts carried as data.
pub(super) fn claims_across(md: &mut String, experiments: &[ExperimentClaims]) {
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
            for c in &e.2 {
                if !claims.contains(&c.claim.as_str()) {
                    claims.push(&c.claim);
                }
            }
        }
        for claim in claims {
            let cells: Vec<String> = exps
                .iter()
                .map(|e| {
                    e.2.iter().find(|c| c.claim == claim).map_or_else(
                        || "not in this experiment".into(),
                        |c| format!("{} / {}", c.mean_of_critics, c.own),
                    )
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

/// Figures 4 and 5 across experiments: every BC3-role group that is an ablation of the `bc3`
/// group on its task (other `members` or `bagging`, from any experiment), compared with `bc3`
/// at the last evaluation step they all reached (the `bc3` cells are read there even when they
/// ran longer), with the across-critic std (ddof 1) of the bias measurement at that step.
pub(super) fn ablation_section(md: &mut String, experiments: &[Vec<RunResults>]) {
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
            // "Saturates at about K_ref": K_ref beats the next smaller K, and the next larger K
            // learns no better than K_ref, shown by its difference's whole interval lying inside
            // the equivalence margin (an interval that merely includes 0 is not evidence).
            let smaller = sizes.iter().filter(|(k, _)| *k < ref_k).map(|(_, r)| r).next_back();
            let larger = sizes.iter().find(|(k, _)| *k > ref_k);
            if let (Some(smaller), Some((big_k, larger))) = (smaller, larger) {
                let gain = diff_verdict(&ref_ret, smaller);
                let margin = EQUIVALENCE_MARGIN * mean(&ref_ret).abs();
                let beyond = diff_ci(larger, &ref_ret);
                let equivalent = beyond.is_some_and(|c| within_margin(c, margin));
                let v = match (gain, beyond.map(|c| verdict(c, true))) {
                    (_, Some("agrees")) => format!("disagrees (K = {big_k} learns better than K = {ref_k})"),
                    ("disagrees", _) => format!("disagrees (the smaller K learns better than K = {ref_k})"),
                    ("agrees", _) if equivalent => format!(
                        "agrees (K = {ref_k} beats the smaller K, and K = {big_k} is within the margin of K = {ref_k})"
                    ),
                    _ => "too short to tell".to_owned(),
                };
                let _ = writeln!(
                    md,
                    "- Gains saturate at about K = {ref_k} (K = {ref_k} beats the next smaller K, and K = {big_k} \
                     learns no better: its difference's 95% interval inside ±{:.0}% of K = {ref_k}'s mean return, \
                     ±{margin:.1}): **{v}**",
                    EQUIVALENCE_MARGIN * 100.0
                );
            }
            md.push('\n');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::report::fixtures::ablation_run;

    #[test]
    fn claims_are_compared_across_experiments() {
        let verdict = |claim: &str, m: &str, o: &str| ClaimVerdict {
            claim: claim.into(),
            mean_of_critics: m.into(),
            own: o.into(),
        };
        let parsed = vec![verdict("\"DDPG overestimates\" (bias > 0)", "agrees", "agrees")];
        let mut later = parsed.clone();
        later[0].mean_of_critics = "too short to tell (the 95% CI includes 0)".into();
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
        let only = vec![verdict("\"a |b|\"", "agrees", "agrees")];
        let other = vec![verdict("x", "agrees", "agrees")];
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
        // bias.csv's member_std is the ddof-1 std already: shown as it is.
        assert!(md.contains("| 1.10 ± "), "{md}");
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
        // K = 7's +15 ± ~13 is not inside ±10% of K = 5's 510 (±51)? It is: the interval lies
        // within (-51, +51), and K = 5 beats K = 2.
        assert!(line("saturate").contains("**agrees"), "{md}");
        assert!(line("saturate").contains("Gains saturate at about K = 5 ("), "{md}");
        // Without the bc3 cells there is nothing to compare with.
        let mut none = String::new();
        ablation_section(
            &mut none,
            &[vec![ablation_run("bc3-k2", 0, 2, "independent", 100_000, 1.0, 1.0)]],
        );
        assert!(none.is_empty(), "{none}");
    }
}
