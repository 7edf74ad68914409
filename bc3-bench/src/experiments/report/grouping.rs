//! Runs grouped and matched: by algorithm, by role, controlled pairs and ablations, and the steps compared at.

use std::collections::BTreeMap;

use bc3_core::stats;

use crate::experiments::results::{RunResults, algo_order};

/// Evaluations averaged per seed at the end of a run ("final return"): the last 5, which
/// lowers the noise of a single 10-episode evaluation without reaching far back.
pub(super) const FINAL_EVALS: usize = 5;

/// A run's return at env step `step`: the mean of its last [`FINAL_EVALS`] evaluations at or
/// before `step`; `None` for a run that has not evaluated at `step` itself (cut off earlier).
pub(super) fn return_at(r: &RunResults, step: u64) -> Option<f64> {
    let upto: Vec<f64> = r.eval.iter().filter(|e| e.0 <= step).map(|e| e.1).collect();
    let reached = r.eval.iter().any(|e| e.0 == step);
    (reached && !upto.is_empty()).then(|| stats::mean(&upto[upto.len().saturating_sub(FINAL_EVALS)..]))
}

/// The step every finished run of `groups` has evaluated at, the latest such: return claims
/// compare all cells there, so a longer run is not compared at its own later end.
pub(super) fn common_eval_step(groups: &[(String, Vec<&RunResults>)]) -> Option<u64> {
    let runs: Vec<&RunResults> = groups.iter().flat_map(|(_, rs)| rs.iter().copied()).collect();
    let first = runs.first()?;
    first
        .eval
        .iter()
        .rev()
        .map(|e| e.0)
        .find(|&s| runs.iter().all(|r| r.eval.iter().any(|e| e.0 == s)))
}

/// Runs of one experiment grouped by algorithm, BC3 first.
pub(super) fn by_algo(runs: &[RunResults]) -> Vec<(String, Vec<&RunResults>)> {
    let mut groups: BTreeMap<(usize, String), Vec<&RunResults>> = BTreeMap::new();
    for r in runs {
        groups.entry(algo_order(&r.algo)).or_default().push(r);
    }
    groups.into_iter().map(|((_, a), rs)| (a, rs)).collect()
}

/// The steps every run of `rs` measured bias at after its first gradient update (the only
/// rows claims use).
pub(super) fn common_bias_steps(rs: &[&RunResults]) -> Vec<u64> {
    let mut steps: Vec<u64> = rs
        .first()
        .map(|r| r.bias.iter().filter(|b| r.trained(b)).map(|b| b.step).collect())
        .unwrap_or_default();
    steps.retain(|s| rs.iter().all(|r| r.bias.iter().any(|b| b.step == *s && r.trained(b))));
    steps
}

/// Per-seed values of `f` at bias step `step`.
pub(super) fn at_step(
    rs: &[&RunResults],
    step: u64,
    f: impl Fn(&RunResults, &crate::experiments::results::BiasRow) -> f64,
) -> Vec<f64> {
    rs.iter()
        .filter_map(|r| r.bias.iter().find(|b| b.step == step).map(|b| f(r, b)))
        .collect()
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
pub(super) fn with_role<'a>(
    groups: &'a [(String, Vec<&'a RunResults>)],
    wanted: Role,
) -> Vec<(&'a str, &'a [&'a RunResults])> {
    groups
        .iter()
        .filter(|(_, rs)| rs.first().is_some_and(|r| role(&r.agent) == wanted))
        .map(|(a, rs)| (a.as_str(), rs.as_slice()))
        .collect()
}

/// How the page names a BC3-role group in a claim: `BC3`, or `BC3 (name)` for another name.
pub(super) fn bc3_label(name: &str) -> String {
    if name == "bc3" {
        "BC3".into()
    } else {
        format!("BC3 ({name})")
    }
}

/// Fields of `[agent]` in which a controlled pair may differ: the ensemble, and the name.
const ENSEMBLE_KEYS: [&str; 5] = ["name", "members", "bagging", "target_rule", "actor_rule"];

/// Whether two groups differ only in the critic ensemble (same hyperparameters and schedule
/// otherwise): a gap between them is the ensemble's.
pub(super) fn controlled(a: &[&RunResults], b: &[&RunResults]) -> bool {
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
pub(super) fn comparison_kind(bc3: &[&RunResults], other: &[&RunResults]) -> &'static str {
    if controlled(bc3, other) {
        "controlled: the two differ only in the critic ensemble"
    } else {
        "not controlled: the presets differ in more than the ensemble (learning rate, temperature, warm-up)"
    }
}

/// Whether `b` is an ablation of `a`: the same task, agent and schedule but for the critic
/// ensemble and the run's length (an ablation may stop earlier; it is compared at a common step).
pub(super) fn ablation_of(a: &[&RunResults], b: &[&RunResults]) -> bool {
    same_but_ensemble(a, b, &["seed", "total_steps", "checkpoint_every"])
}

/// `members` and `bagging` of a group's config (`?` where absent).
pub(super) fn ensemble_of(rs: &[&RunResults]) -> (i64, String) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::report::claims::bias_claims;
    use crate::experiments::report::fixtures::{BC3, DDPG, SAC, SAC_T1, run};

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
}
