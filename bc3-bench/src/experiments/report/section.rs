//! One experiment's section of the page (its tables, statistics and claims), and the tabular experiment's page.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::claims::ClaimVerdict;
use super::claims::{bias_claims, ddpg_progress_claim, return_claims};
use super::few_run::few_run_statistics;
use super::grouping::{by_algo, common_eval_step};
use super::tables::{bias_protocol_line, bias_table, compute_line, provenance_line, returns_table};
use crate::experiments::plot::plot_runs;
use crate::experiments::results::RunResults;

/// Where the sweep files of the experiments under `results` are: `configs/sweeps/results/`
/// of the checkout that holds `results/` (whatever the working directory).
pub(super) fn sweeps_dir(results: &Path) -> PathBuf {
    let checkout = results
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    checkout.join("configs/sweeps/results")
}

/// The cells of the sweep file `NAME.toml` in `sweeps` with no finished run here, if that sweep
/// file exists (its path is shown from the checkout's root).
fn missing_cells(sweeps: &Path, name: &str, runs: &[RunResults]) -> Option<String> {
    let path = sweeps.join(format!("{name}.toml"));
    let shown = Path::new("configs/sweeps/results").join(format!("{name}.toml"));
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
        format!("All {expected} cells of `{}` are in.", shown.display())
    } else {
        format!(
            "**Incomplete:** {} of the {expected} cells of `{}` {} finished; not yet run or cut off: {}. \
             Verdicts below use only the finished cells.",
            expected - missing.len(),
            shown.display(),
            if expected - missing.len() == 1 { "has" } else { "have" },
            missing.join(", ")
        )
    })
}

/// One experiment's section; returns, per task, the task and its Figure-1 claims' verdicts.
/// An experiment over several tasks (a sweep over a set of tasks) gets one subsection per task:
/// returns and statistics never pool tasks here (the across-task section does that, on
/// normalised returns).
pub(super) fn section(
    md: &mut String,
    name: &str,
    runs: &[RunResults],
    fig_dir: &Path,
    page_dir: &Path,
    sweeps: &Path,
) -> Result<Vec<(String, Vec<ClaimVerdict>)>> {
    // Unfinished cells (no summary.json) are named and left out of every table and claim.
    let finished: Vec<RunResults> = runs.iter().filter(|r| r.code_path != "unfinished").cloned().collect();
    let unfinished: Vec<String> = runs
        .iter()
        .filter(|r| r.code_path == "unfinished")
        .map(|r| format!("{}-{}-s{}", r.algo, r.env, r.seed))
        .collect();
    let envs: Vec<&str> = {
        let mut e: Vec<&str> = runs.iter().map(|r| r.env.as_str()).collect();
        e.sort();
        e.dedup();
        e
    };
    let _ = writeln!(md, "## {name} ({})\n", envs.join(", "));
    if let Some(missing) = missing_cells(sweeps, name, &finished) {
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
    if let [env] = envs.as_slice() {
        let claims = task_section(md, name, &fig_dir.join(name), runs, &finished, page_dir)?;
        return Ok(vec![((*env).to_owned(), claims)]);
    }
    let mut out = Vec::new();
    for env in envs {
        let _ = writeln!(md, "### {name}: {env}\n");
        let of_env = |r: &&RunResults| r.env == env;
        let runs: Vec<RunResults> = runs.iter().filter(of_env).cloned().collect();
        let finished: Vec<RunResults> = finished.iter().filter(of_env).cloned().collect();
        let stem = fig_dir.join(format!("{name}-{env}"));
        let claims = task_section(md, &format!("{name} {env}"), &stem, &runs, &finished, page_dir)?;
        out.push((env.to_owned(), claims));
    }
    Ok(out)
}

/// One task's part of an experiment's section: compute, curves, returns, statistics, bias and
/// claims, its figures at `stem`.
fn task_section(
    md: &mut String,
    label: &str,
    stem: &Path,
    runs: &[RunResults],
    finished: &[RunResults],
    page_dir: &Path,
) -> Result<Vec<ClaimVerdict>> {
    plot_runs(
        runs,
        stem,
        Some(&format!("{label}: evaluation return (mean ± 1 std over seeds)")),
    )?;
    let rel = |suffix: &str| {
        let p = PathBuf::from(format!("{}{suffix}.png", stem.display()));
        p.strip_prefix(page_dir).unwrap_or(&p).display().to_string()
    };
    let groups = by_algo(finished);
    let step = common_eval_step(&groups).unwrap_or(0);
    if let Some(line) = compute_line(&groups) {
        let _ = writeln!(md, "{line}\n");
    }
    let _ = writeln!(md, "![{label} learning curves]({})\n", rel(""));
    returns_table(md, &groups, step);
    few_run_statistics(md, &groups, step, stem)?;
    let mut claims = Vec::new();
    if runs.iter().any(|r| !r.bias.is_empty()) {
        let _ = writeln!(md, "![{label} estimated vs true value]({})\n", rel("-bias"));
        if runs.iter().any(|r| r.bias.iter().any(|b| b.alpha > 0.0)) {
            let _ = writeln!(md, "![{label} estimated vs true soft value]({})\n", rel("-bias-soft"));
        }
        let _ = writeln!(md, "{}\n", bias_protocol_line(&groups));
        bias_table(md, &groups);
        md.push_str("Claims of the paper's Figure 1:\n\n");
        claims = bias_claims(md, &groups);
    }
    let high = |e: &str| e.starts_with("Humanoid") || e.starts_with("Ant");
    let claim = if runs.iter().any(|r| high(&r.env)) {
        "BC3 learns better on high-dimensional tasks"
    } else {
        "BC3 learns at least as well on low-dimensional tasks"
    };
    md.push_str("Claims about returns:\n\n");
    if runs.iter().any(|r| r.env.starts_with("Humanoid-")) {
        ddpg_progress_claim(md, &groups, step);
    }
    return_claims(md, &groups, claim, step);
    Ok(claims)
}

/// The tabular experiment's page (`bc3-bench theory`'s `theory.md`), one heading level down,
/// its figure linked from the page's directory.
pub(super) fn theory_section(md: &mut String, dir: &Path, page_dir: &Path) -> Result<()> {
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
pub(super) fn relative_to(path: &Path, base: &Path) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_cells_are_found_from_the_results_directory_not_the_working_directory() {
        assert_eq!(
            sweeps_dir(Path::new("/lab/bc3/results")),
            Path::new("/lab/bc3/configs/sweeps/results")
        );
        assert_eq!(sweeps_dir(Path::new("results")), Path::new("./configs/sweeps/results"));
        let dir = tempfile::tempdir().unwrap();
        let sweeps = sweeps_dir(&dir.path().join("results"));
        std::fs::create_dir_all(&sweeps).unwrap();
        let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/controlled/sac-table1-hopper.toml");
        std::fs::write(
            sweeps.join("x.toml"),
            format!(
                "name = \"x\"\nseeds = [0, 1]\nconfigs = [{:?}]\n",
                config.display().to_string()
            ),
        )
        .unwrap();
        let line = missing_cells(&sweeps, "x", &[]).unwrap();
        assert!(
            line.starts_with("**Incomplete:** 0 of the 2 cells of `configs/sweeps/results/x.toml`")
                && line.contains("sac-table1-Hopper-v5-s0, sac-table1-Hopper-v5-s1"),
            "{line}"
        );
        assert!(missing_cells(&sweeps, "absent", &[]).is_none());
    }
    use crate::experiments::report::claims::NO_OTHER_ALGORITHM;
    use crate::experiments::report::fixtures::ablation_run;
    use crate::experiments::report::verdict::PERMUTATION_GATE;

    #[test]
    fn theory_figures_link_from_the_page() {
        assert_eq!(
            relative_to(Path::new("results/theory/figure.png"), Path::new("docs")),
            "../results/theory/figure.png"
        );
        assert_eq!(relative_to(Path::new("docs/a.png"), Path::new("docs")), "a.png");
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
        section(&mut md, "ablations", &runs, dir.path(), dir.path(), dir.path()).unwrap();
        // A variant of BC3 is not "another method": no P(BC3 > X), return gap or bias claim
        // between two of them (they are compared with bc3 across experiments instead).
        assert!(!md.contains("P(BC3 ("), "{md}");
        assert!(!md.contains("vs bc3-k"), "{md}");
        assert!(!md.contains("closer to the true value"), "{md}");
        assert_eq!(md.matches(NO_OTHER_ALGORITHM).count(), 4, "{md}");
        // A lone bc3 group (its experiment's other cells not finished) has no variants to point to.
        let alone: Vec<RunResults> = runs.iter().filter(|r| r.algo == "bc3-k2").cloned().collect();
        let mut md = String::new();
        section(&mut md, "alone", &alone, dir.path(), dir.path(), dir.path()).unwrap();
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
        section(&mut md, "with-sac", &with_sac, dir.path(), dir.path(), dir.path()).unwrap();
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
    fn an_experiment_over_two_tasks_never_pools_them() {
        // Hopper: bc3 and sac-table1, 3 seeds each, bc3 wholly above; Walker2d: sac-table1 alone.
        let cell = |algo: &str, agent: &str, env: &str, seed: u64, ret: f64| {
            let mut r = super::super::fixtures::run(algo, seed, agent, &[]);
            r.env = env.into();
            r.eval = vec![(100_000, ret), (200_000, ret)];
            r
        };
        let (bc3, sac) = (super::super::fixtures::BC3, super::super::fixtures::SAC_T1);
        let mut runs = Vec::new();
        for s in 0..3 {
            runs.push(cell("bc3", bc3, "Hopper-v5", s, 2000.0 + 10.0 * s as f64));
            runs.push(cell("sac-table1", sac, "Hopper-v5", s, 400.0 + 10.0 * s as f64));
        }
        runs.push(cell("sac-table1", sac, "Walker2d-v5", 0, 5000.0));
        let dir = tempfile::tempdir().unwrap();
        let mut md = String::new();
        let out = section(&mut md, "two", &runs, dir.path(), dir.path(), dir.path()).unwrap();
        let envs: Vec<&str> = out.iter().map(|(e, _)| e.as_str()).collect();
        assert_eq!(envs, ["Hopper-v5", "Walker2d-v5"]);
        assert!(
            md.contains("### two: Hopper-v5") && md.contains("### two: Walker2d-v5"),
            "{md}"
        );
        assert!(!md.contains("NaN"), "{md}");
        // Hopper's sac-table1 row holds its 3 seeds alone, not Walker2d's 5000 beside them.
        let hopper = &md[md.find("### two: Hopper-v5").unwrap()..md.find("### two: Walker2d-v5").unwrap()];
        let row = hopper.lines().find(|l| l.starts_with("| sac-table1 | 3 |")).unwrap();
        assert!(
            row.contains("s0: 400, s1: 410, s2: 420") && !row.contains("5000"),
            "{row}"
        );
        assert!(hopper.contains("- P(BC3 > sac-table1) = 1.00 [1.00, 1.00]"), "{hopper}");
        assert!(dir.path().join("two-Hopper-v5.png").is_file());
    }
}
