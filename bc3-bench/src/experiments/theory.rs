//! `theory`: the paper's Theorems 3.1, 3.2 and 5.2 on finite MDPs (`bc3_agents::theory`),
//! over many seeds, into `results/theory/`: `curves.csv` (mean and 95% interval over seeds at
//! every measurement), `verdicts.json`, `theory.md` (the verdict tables), `summary.json`
//! (settings, provenance, wall time) and `figure.{png,svg}`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use bc3_agents::Provenance;
use bc3_agents::theory::{Cell, Comparison, Convergence, Draws, SuiteConfig, Verdicts, run_suite, verdicts};
use bc3_core::burn::tensor::Device;
use bc3_core::{stats, write_atomic};
use clap::Args;

use crate::build_info::this_build;
use crate::experiments::plot::{Panel, Series, register_font, write_figure};

/// Arguments of `theory`.
#[derive(Debug, Args)]
pub struct TheoryArgs {
    /// Output directory.
    #[arg(long, default_value = "results/theory")]
    out: PathBuf,
    /// Seeds per (case, estimator, protocol); a per-seed case draws one random MDP per seed.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// Env steps of the bias protocol (Theorems 3.1, 3.2).
    #[arg(long, default_value_t = 3000)]
    bias_steps: usize,
    /// Env steps of the convergence protocol (Theorem 5.2).
    #[arg(long, default_value_t = 60000)]
    convergence_steps: usize,
    /// Ensemble sizes of BC3, comma-separated.
    #[arg(long, default_value = "2,5,7", value_delimiter = ',')]
    members: Vec<usize>,
    /// Reward-noise stds of the random MDPs (one MDP per seed), comma-separated.
    #[arg(long, default_value = "0.5,1,2", value_delimiter = ',')]
    noise: Vec<f64>,
    /// Reward-noise stds at which every seed also learns on MDP seed 0's one random MDP,
    /// comma-separated (empty: none).
    #[arg(long, default_value = "1", value_delimiter = ',')]
    fixed_mdp_noise: Vec<f64>,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Seeds learning side by side in one chunk (one aggregation call per step for all of
    /// them); chunks run in parallel. Results do not depend on it.
    #[arg(long, default_value_t = 125)]
    chunk: usize,
}

/// Runs the command.
pub fn run(args: &TheoryArgs) -> Result<()> {
    if args.seeds < 2 {
        bail!("--seeds {}: need at least 2 seeds for any interval", args.seeds);
    }
    if args.members.iter().any(|&k| k < 2) {
        bail!("--members {:?}: BC3's ensembles need K >= 2", args.members);
    }
    for (flag, levels) in [("--noise", &args.noise), ("--fixed-mdp-noise", &args.fixed_mdp_noise)] {
        if levels.iter().any(|&n| !(n.is_finite() && n > 0.0)) {
            bail!("{flag} {levels:?}: reward-noise stds must be finite and > 0");
        }
    }
    if args.bias_steps < 2 || args.convergence_steps < 2 {
        bail!("--bias-steps and --convergence-steps must be >= 2");
    }
    let config = SuiteConfig {
        seeds: args.seeds,
        bias_steps: args.bias_steps,
        convergence_steps: args.convergence_steps,
        noise_levels: args.noise.clone(),
        fixed_mdp_noise_levels: args.fixed_mdp_noise.clone(),
        members: args.members.clone(),
        chunk: args.chunk.max(1),
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let started = Instant::now();
    let device = Device::flex();
    let cells = crate::session::with_threads(args.threads, || {
        run_suite(&config, &device, |cell| {
            eprintln!(
                "theory: {} / {} / {} ({} seeds) done at {:.0} s",
                cell.mdp,
                cell.protocol,
                cell.estimator.name,
                config.seeds,
                started.elapsed().as_secs_f64()
            );
        })
        .map_err(anyhow::Error::from)
    })?;
    let verdicts = verdicts(&config, &cells);
    let wall = started.elapsed().as_secs_f64();

    write_atomic(&args.out.join("curves.csv"), curves_csv(&cells)?.as_slice())?;
    write_atomic(
        &args.out.join("verdicts.json"),
        serde_json::to_string_pretty(&verdicts)?.as_bytes(),
    )?;
    let summary = serde_json::json!({
        "command": format!(
            "bc3-bench theory --seeds {} --bias-steps {} --convergence-steps {} --members {} --noise {} --fixed-mdp-noise {}",
            args.seeds, args.bias_steps, args.convergence_steps, join(&args.members), join(&args.noise),
            join(&args.fixed_mdp_noise)
        ),
        "seeds": args.seeds,
        "mdps": bc3_agents::theory::suite::case_names(&config),
        "protocols": format!("{:?}", bc3_agents::theory::suite::protocols(&config)),
        "provenance": Provenance::current(&this_build()),
        "threads": rayon::current_num_threads(),
        "wall_seconds": wall,
    });
    write_atomic(
        &args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    write_atomic(&args.out.join("theory.md"), page(&config, &verdicts, wall).as_bytes())?;
    register_font()?;
    figure(&args.out, &cells, &config)?;
    println!(
        "theory: {} cells in {wall:.0} s; results in {}",
        cells.len(),
        args.out.display()
    );
    Ok(())
}

fn join<T: std::fmt::Display>(v: &[T]) -> String {
    v.iter().map(ToString::to_string).collect::<Vec<_>>().join(",")
}

/// One row per (cell, measurement): mean and 95% half-width over seeds of every metric.
/// The columns of `curves.csv`.
pub const CURVES_COLUMNS: [&str; 15] = [
    "mdp",
    "protocol",
    "estimator",
    "members",
    "draws",
    "step",
    "seeds",
    "bias_mean",
    "bias_ci95",
    "bias_vs_v_star_mean",
    "bias_vs_v_star_ci95",
    "max_error_mean",
    "max_error_ci95",
    "member_std_ddof1_mean",
    "member_std_ddof1_ci95",
];

fn curves_csv(cells: &[Cell]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(CURVES_COLUMNS)?;
    for c in cells {
        for (t, &step) in c.curves.steps.iter().enumerate() {
            let cell = |f: &dyn Fn(&bc3_agents::theory::Snapshot) -> f64| {
                let v = c.curves.metric(t, f);
                [fmt(stats::mean(&v)), stats::ci95(&v).map_or_else(String::new, fmt)]
            };
            let mut row = vec![
                c.mdp.clone(),
                c.protocol.clone(),
                c.estimator.name.clone(),
                c.estimator.members.to_string(),
                match c.estimator.draws {
                    Draws::Shared => "shared".into(),
                    Draws::Own => "own".into(),
                },
                step.to_string(),
                c.curves.snapshots[t].len().to_string(),
            ];
            row.extend(cell(&|s| s.bias));
            row.extend(cell(&|s| s.bias_vs_v_star));
            row.extend(cell(&|s| s.max_error));
            if c.estimator.members > 1 {
                row.extend(cell(&|s| s.member_std));
            } else {
                row.extend([String::new(), String::new()]);
            }
            w.write_record(&row)?;
        }
    }
    w.into_inner().context("writing curves.csv")
}

fn fmt(x: f64) -> String {
    format!("{x:.6e}")
}

fn interval(c: &Comparison) -> String {
    if c.interval.0.is_finite() {
        format!("{:+.4} [{:+.4}, {:+.4}]", c.difference, c.interval.0, c.interval.1)
    } else {
        format!("{:+.4} (no interval)", c.difference)
    }
}

fn comparisons_table(md: &mut String, rows: &[&Comparison]) {
    md.push_str("| claim | MDP | left (mean, seeds) | right (mean, seeds) | difference [95% interval] | verdict |\n|---|---|---|---|---|---|\n");
    for c in rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} {:+.4} (n = {}) | {} {:+.4} (n = {}) | {} | **{}** |",
            c.claim,
            c.mdp,
            c.left.0,
            c.left.1,
            c.left.2,
            c.right.0,
            c.right.1,
            c.right.2,
            interval(c),
            c.outcome.label()
        );
    }
    md.push('\n');
}

fn tally(rows: &[&Comparison]) -> String {
    let count = |label: &str| rows.iter().filter(|c| c.outcome.label() == label).count();
    format!(
        "{} comparisons: {} hold, {} fail, {} too short to tell, {} without a verdict.",
        rows.len(),
        count("holds"),
        count("fails"),
        count("too short to tell"),
        count("no verdict")
    )
}

/// The Markdown page: settings, then each theorem's table with its tally.
fn page(config: &SuiteConfig, v: &Verdicts, wall: f64) -> String {
    let mut md = String::new();
    let _ = write!(
        md,
        "# The theorems in finite MDPs\n\n\
         Generated by `bc3-bench theory --seeds {seeds} --bias-steps {bias} --convergence-steps {conv}` \
         ({wall:.0} s on this machine); do not edit by hand. Q* is exact (value iteration to 1e-12). \
         Each cell is {seeds} seeds of tabular agents learning online from a growing replay buffer \
         (one update of every member per env step, uniform draws from the buffer), their targets \
         computed by bc3-core's own `Aggregate` rules:\n\n\
         - **ddpg**: one table, target `max_a Q(s', a)` (Q-learning);\n\
         - **sac-shared** / **sac-own**: two tables, target `max_a min(Q1, Q2)(s', a)`, on one shared \
           draw per update (SAC's clipped double Q) or a draw each (as double Q-learning updates);\n\
         - **bc3-kK**: K tables, each on its own draw, target the mean of all K at the mean's argmax;\n\
         - **bc3-random-init-kK**: the same on one shared draw (the members differ only by their \
           initialisation).\n\n\
         MDPs: `max-bias` is Sutton and Barto's Example 6.7 (B has 10 actions with reward N(-0.1, 1), \
         undiscounted), the same MDP for every seed. `random-20x5-noiseσ` draws **one random MDP per \
         seed** (seed i learns on MDP seed i: 20 states, 5 actions, 3 successors per pair with \
         Dirichlet(1) probabilities, mean rewards U(-1, 1), gamma 0.9, episodes of 50 steps, Gaussian \
         reward noise σ), so its verdicts are about random MDPs of that shape, the spread over MDPs \
         included, not about one of them. `random-20x5-noiseσ-mdp0` is MDP seed 0 alone, for every \
         seed: the one MDP earlier runs measured, kept as a named second case.\n\n\
         Protocols:\n\n\
         - **bias** (Theorems 3.1, 3.2): tables start at Q* + N(0, 0.1²) per member and entry, constant \
           step 0.1 (the deep agents' regime), epsilon-greedy behaviour (0.1) on the actor rule, \
           {bias} steps. The statistic is each seed's **greedy value's bias**, the mean over states of \
           `target_rule(Q(s, a*)) - Q*(s, a*)` at the greedy `a*`, averaged over the run's second half.\n\
         - **convergence** (Theorem 5.2): tables start at Q* + U(-10, 10), step `(1 + n)^-0.55` per member \
           and pair (condition 6: the sum diverges, the sum of squares converges), uniform behaviour \
           (condition 1), {conv} steps. The statistic is `max |Q_k - Q*|` over members and pairs. The \
           initial error decays like `exp(-(1 - gamma) sum of steps)`, so the exponent sits near 0.5 (a \
           first run at 0.8 and 20k steps kept 15-60% of the random MDPs' initial error: too short to tell).\n\
         - **{control}** (the control): the convergence protocol at a constant step 0.1, which breaks \
           condition 6, for ddpg and one BC3; Theorem 5.2's verdict must not read \"holds\" there.\n\n\
         Verdicts: a claim **holds** where the 95% interval of the difference lies above 0, **fails** \
         where it lies below, and is **too short to tell** where it contains 0; zero variance gives no \
         verdict. Signed biases use Welch's t interval; \"closer to Q*\" compares the groups' |mean \
         bias| with a percentile bootstrap over seeds (2000 resamples, fixed seed). Member stds are \
         ddof 1, so K = 2 and K = 7 compare.\n\n",
        seeds = config.seeds,
        bias = config.bias_steps,
        conv = config.convergence_steps,
        control = bc3_agents::theory::suite::CONTROL,
    );
    let group =
        |prefix: &str| -> Vec<&Comparison> { v.comparisons.iter().filter(|c| c.claim.starts_with(prefix)).collect() };
    for (title, prefix, note) in [
        (
            "Theorem 3.1: bias(DDPG) >= bias(BC3)",
            "Theorem 3.1",
            "The paper's signed ordering: a single table's max overestimates more than the mean of K bagged tables.",
        ),
        (
            "Theorem 3.2: bias(BC3) >= bias(SAC)",
            "Theorem 3.2",
            "The mean of K tables sits above the min of two, with either draw mode for SAC.",
        ),
        (
            "BC3 closest to Q* (the paper's Figure 1 reading)",
            "bc3-",
            "Right minus left of the groups' |mean bias|: positive where BC3's bias is the smaller in size.",
        ),
        (
            "Mechanism: bagging keeps the members apart",
            "Mechanism",
            "Across-member std (ddof 1), averaged over the run's second half: own draws against one shared draw.",
        ),
        (
            "Collapse: does the min of two tables on shared draws become one table?",
            "Collapse",
            "With one shared draw both tables move toward the same target, so their differences shrink by (1 - step) at every update of a pair.",
        ),
    ] {
        let rows = group(prefix);
        let _ = write!(md, "## {title}\n\n{note} {}\n\n", tally(&rows));
        comparisons_table(&mut md, &rows);
        if prefix == "Collapse" {
            md.push_str(
                "Each ensemble's across-member std (ddof 1, mean over seeds) at step 0 and over the run's second \
                 half (pairs the behaviour rarely takes keep their initial spread):\n\n\
                 | MDP | estimator | start | second half | second half / start |\n|---|---|---|---|---|\n",
            );
            for s in &v.spread {
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.4} | {:.4} | {:.2} |",
                    s.mdp,
                    s.estimator,
                    s.start,
                    s.late,
                    s.late / s.start
                );
            }
            md.push('\n');
        }
    }
    let settled = v.drift.iter().filter(|d| d.settled).count();
    let _ = write!(
        md,
        "## The bias claims' horizon: has the statistic settled?\n\n\
         Every bias claim above is made at the bias protocol's horizon, {bias} steps. Per seed, the change of \
         the greedy value's bias over the last quarter (its least-squares slope there times the quarter's \
         length), mean and 95% half-width over seeds, against the statistic's own mean and half-width; \
         *settled* where the change is within that half-width. {settled} of {cells} cells have settled; where \
         one has not, its claims hold at {bias} steps and may not at a longer horizon.\n\n\
         | MDP | estimator | bias statistic | change over the last quarter | settled |\n|---|---|---|---|---|\n",
        bias = config.bias_steps,
        cells = v.drift.len(),
    );
    for d in &v.drift {
        let _ = writeln!(
            md,
            "| {} | {} | {:+.4} ± {:.4} | {:+.4} ± {:.4} | {} |",
            d.mdp,
            d.estimator,
            d.statistic.0,
            d.statistic.1,
            d.last_quarter.0,
            d.last_quarter.1,
            if d.settled { "yes" } else { "no" }
        );
    }
    md.push('\n');
    let _ = write!(
        md,
        "## Theorem 5.2: BC3 converges to Q*\n\n\
         Holds where the log-log slope of `max |Q - Q*|` over the run's second half lies below -{stall} (its \
         95% interval: the error still falls at least like steps^-{stall}) and the end error is below {ratio}% \
         of the start error (the interval's upper end); **fails** where the slope's interval lies above -{stall}: \
         the error has stalled or grows. The control ({control}) breaks the theorem's step-size condition, so \
         there the verdict is expected to read fails (or at least not holds): it shows that this rule can fail.\n\n\
         What a finite run can show: that the error is still falling at the end and has fallen below a set \
         fraction of where it started, not that it reaches 0 (convergence is a limit); a stall or a rise is \
         evidence against. The other estimators (DDPG's Q-learning converges under the same conditions) are \
         shown for reference.\n\n\
         | MDP | protocol | estimator | seeds | start error | end error | end / start | late slope | end member std | verdict |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        ratio = bc3_agents::theory::verdict::CONVERGED_RATIO * 100.0,
        stall = bc3_agents::theory::verdict::STALL_SLOPE,
        control = bc3_agents::theory::suite::CONTROL,
    );
    for c in &v.convergence {
        let _ = writeln!(md, "{}", convergence_row(c));
    }
    md.push('\n');
    md.push_str(&control_summary(v));
    md.push_str("\n![theory figure](figure.png)\n");
    md
}

/// What the constant-step control's verdicts say about the convergence rule: where it fails the
/// rule can fail; where it holds the rule cannot tell that control from convergence at this
/// horizon (the page says which cells).
fn control_summary(v: &Verdicts) -> String {
    use bc3_agents::theory::Outcome;
    let control: Vec<&Convergence> = v
        .convergence
        .iter()
        .filter(|c| c.protocol == bc3_agents::theory::suite::CONTROL)
        .collect();
    if control.is_empty() {
        return String::new();
    }
    let named = |o: Outcome| -> Vec<String> {
        control
            .iter()
            .filter(|c| c.outcome == o)
            .map(|c| format!("{} / {}", c.mdp, c.estimator))
            .collect()
    };
    let (fails, holds) = (named(Outcome::Fails), named(Outcome::Holds));
    let undecided = control.len() - fails.len() - holds.len();
    let mut out = format!(
        "**The control:** of its {} cells, the verdict reads fails on {}, holds on {} and decides nothing on {}. ",
        control.len(),
        fails.len(),
        holds.len(),
        undecided
    );
    out.push_str(&if fails.is_empty() {
        "It never fails here, so at this horizon the rule has not been seen to fail on a run that breaks the theorem's condition. ".to_owned()
    } else {
        format!("The rule can fail, and does where the error stalls ({}). ", fails.join(", "))
    });
    if !holds.is_empty() {
        let _ = write!(
            out,
            "Where it holds ({}), a constant step's error is still falling and already below the set fraction \
             at the last step: at this horizon the rule cannot tell that transient from convergence, so a \
             \"holds\" above is evidence of a falling error, not of convergence.",
            holds.join(", ")
        );
    }
    out.push('\n');
    out
}

fn convergence_row(c: &Convergence) -> String {
    format!(
        "| {} | {} | {} | {} | {:.3} | {:.4} ± {:.4} | {:.4} ± {:.4} | {:.3} ± {:.3} | {} | **{}** |",
        c.mdp,
        c.protocol,
        c.estimator,
        c.seeds,
        c.start_error,
        c.end_error.0,
        c.end_error.1,
        c.ratio.0,
        c.ratio.1,
        c.slope.0,
        c.slope.1,
        if c.end_member_std.is_finite() {
            format!("{:.4}", c.end_member_std)
        } else {
            "-".into()
        },
        c.outcome.label()
    )
}

/// Bias over time (bias protocol) and log10 max error (convergence protocol) per MDP.
fn figure(out: &std::path::Path, cells: &[Cell], config: &SuiteConfig) -> Result<()> {
    let names: Vec<String> = std::iter::once("ddpg".to_owned())
        .chain(["sac-shared", "sac-own"].map(String::from))
        .chain(
            config
                .members
                .iter()
                .filter(|&&k| k == 5 || config.members.len() == 1)
                .flat_map(|k| [format!("bc3-k{k}"), format!("bc3-random-init-k{k}")]),
        )
        .collect();
    let mut panels = Vec::new();
    for (protocol, label) in [("bias", "greedy value's bias"), ("convergence", "log10 max |Q - Q*|")] {
        for mdp in bc3_agents::theory::suite::case_names(config) {
            let series = names
                .iter()
                .enumerate()
                .filter_map(|(colour, name)| {
                    let c = cells
                        .iter()
                        .find(|c| c.mdp == mdp && c.protocol == protocol && &c.estimator.name == name)?;
                    let points = c
                        .curves
                        .steps
                        .iter()
                        .enumerate()
                        .map(|(t, &step)| {
                            let v = if protocol == "bias" {
                                c.curves.metric(t, |s| s.bias)
                            } else {
                                c.curves.metric(t, |s| s.max_error.max(1e-12).log10())
                            };
                            (step as f64, stats::mean(&v), stats::ci95_half_width(&v))
                        })
                        .collect();
                    Some(Series {
                        label: name.clone(),
                        colour,
                        points,
                        interval: None,
                    })
                })
                .collect();
            panels.push(Panel {
                title: format!("{mdp} — {label}"),
                series,
            });
        }
    }
    write_figure(
        &out.join("figure"),
        &format!(
            "Tabular agents on the deep agents' rules ({} seeds, 95% intervals)",
            config.seeds
        ),
        &panels,
        "env steps",
        "",
        false,
    )
}

#[cfg(test)]
mod tests {
    use bc3_agents::theory::verdict::convergence;

    use super::*;

    #[test]
    fn the_control_summary_names_where_the_rule_fails_and_where_it_cannot_tell() {
        let steps: Vec<usize> = (0..=10).map(|t| t * 100).collect();
        let series = |p: f64| -> Vec<Vec<f64>> {
            steps
                .iter()
                .map(|&s| {
                    (0..5)
                        .map(|i| 10.0 * (1.0 + s as f64).powf(-p - 0.001 * i as f64))
                        .collect()
                })
                .collect()
        };
        let control = bc3_agents::theory::suite::CONTROL;
        let v = Verdicts {
            comparisons: vec![],
            convergence: vec![
                convergence("flat", control, "ddpg", &steps, &series(0.0), &[0.0; 5]),
                convergence("fast", control, "bc3-k5", &steps, &series(1.0), &[0.0; 5]),
                convergence("fast", "convergence", "bc3-k5", &steps, &series(1.0), &[0.0; 5]),
            ],
            spread: vec![],
            drift: vec![],
        };
        let s = control_summary(&v);
        assert!(
            s.contains("of its 2 cells, the verdict reads fails on 1, holds on 1 and decides nothing on 0"),
            "{s}"
        );
        assert!(s.contains("does where the error stalls (flat / ddpg)"), "{s}");
        assert!(s.contains("Where it holds (fast / bc3-k5)"), "{s}");
        let none = Verdicts {
            convergence: vec![v.convergence[2].clone()],
            ..v
        };
        assert_eq!(control_summary(&none), "", "no control, no line");
    }
}
