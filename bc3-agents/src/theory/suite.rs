//! The paper's theorems as one tabular experiment: which MDPs, estimators and protocols, and
//! which comparisons decide each theorem.

use bc3_core::stats::mean;
use burn::tensor::Device;

use super::mdp::FiniteMdp;
use super::tabular::{Curves, Estimator, Init, Protocol, StepSize, TheoryError, World, run};
use super::verdict::{Comparison, Convergence, at_least, closer_to_zero, convergence};

/// The experiment's settings (the CLI's flags).
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteConfig {
    /// Seeds per (case, estimator, protocol); in a per-seed case, also its number of MDPs.
    pub seeds: u64,
    /// Env steps of the bias protocol.
    pub bias_steps: usize,
    /// Env steps of the convergence protocol.
    pub convergence_steps: usize,
    /// Reward-noise stds of the random MDPs (a random MDP per seed at each).
    pub noise_levels: Vec<f64>,
    /// Reward-noise stds at which every seed also learns on the one random MDP of seed 0.
    pub fixed_mdp_noise_levels: Vec<f64>,
    /// Ensemble sizes of BC3 (and of BC3 with random initialisation only).
    pub members: Vec<usize>,
    /// Seeds per chunk on the rayon pool.
    pub chunk: usize,
}

impl Default for SuiteConfig {
    fn default() -> Self {
        Self {
            seeds: 1000,
            bias_steps: 3000,
            convergence_steps: 60000,
            noise_levels: vec![0.5, 1.0, 2.0],
            fixed_mdp_noise_levels: vec![1.0],
            members: vec![2, 5, 7],
            chunk: 125,
        }
    }
}

/// What one cell learns on: one MDP for every seed, or an MDP per seed.
#[derive(Debug, Clone)]
pub struct Case {
    /// The name in tables and figures.
    pub name: String,
    /// One world for every seed, or seed i's world at index i.
    pub worlds: Vec<World>,
}

/// The random MDPs' shape: 20 states, 5 actions, 3 successors per pair, gamma 0.9, episodes
/// of 50 steps.
fn random_mdp(noise: f64, mdp_seed: u64) -> FiniteMdp {
    FiniteMdp::random(20, 5, 3, noise, 0.9, 50, mdp_seed)
}

/// The cases' names, in run order: `max-bias`, then `random-20x5-noiseσ` at each noise level
/// (a random MDP per seed), then `random-20x5-noiseσ-mdp0` at each fixed-MDP level.
pub fn case_names(config: &SuiteConfig) -> Vec<String> {
    std::iter::once("max-bias".to_owned())
        .chain(config.noise_levels.iter().map(|&n| random_mdp(n, 0).name))
        .chain(
            config
                .fixed_mdp_noise_levels
                .iter()
                .map(|&n| format!("{}-mdp0", random_mdp(n, 0).name)),
        )
        .collect()
}

/// The cases: Sutton and Barto's Example 6.7 (10 actions in B), shared by every seed; at each
/// noise level, random MDPs of one shape with seed i learning on the MDP of MDP seed i, so that
/// a verdict is about random MDPs of that shape, not one of them; and at each fixed-MDP level,
/// the MDP of seed 0 for every seed (the one MDP earlier runs measured).
pub fn cases(config: &SuiteConfig) -> Vec<Case> {
    let names = case_names(config);
    let mut out = vec![Case {
        name: names[0].clone(),
        worlds: vec![World::new(FiniteMdp::maximisation_bias(10))],
    }];
    for (i, &noise) in config.noise_levels.iter().enumerate() {
        out.push(Case {
            name: names[1 + i].clone(),
            worlds: (0..config.seeds)
                .map(|seed| World::new(random_mdp(noise, seed)))
                .collect(),
        });
    }
    for (i, &noise) in config.fixed_mdp_noise_levels.iter().enumerate() {
        out.push(Case {
            name: names[1 + config.noise_levels.len() + i].clone(),
            worlds: vec![World::new(random_mdp(noise, 0))],
        });
    }
    out
}

/// DDPG, SAC (shared and own draws), and BC3 with and without bagging at every K.
pub fn estimators(config: &SuiteConfig) -> Vec<Estimator> {
    let mut out = vec![Estimator::ddpg(), Estimator::sac_shared(), Estimator::sac_own()];
    out.extend(config.members.iter().map(|&k| Estimator::bc3(k)));
    out.extend(config.members.iter().map(|&k| Estimator::bc3_random_init(k)));
    out
}

/// The estimators a protocol runs: every one, but for the constant-step control, which runs
/// DDPG and BC3 at one K (5 where it is among the sizes).
pub fn estimators_for(config: &SuiteConfig, protocol: &Protocol) -> Vec<Estimator> {
    let all = estimators(config);
    if protocol.name != CONTROL {
        return all;
    }
    let k = if config.members.contains(&5) {
        5
    } else {
        config.members[0]
    };
    let bc3 = format!("bc3-k{k}");
    all.into_iter().filter(|e| e.name == "ddpg" || e.name == bc3).collect()
}

/// The convergence protocol with a constant step: it breaks Theorem 5.2's condition 6, so the
/// error stalls at the noise's level and the theorem's verdict must not read "holds" there.
pub const CONTROL: &str = "convergence-constant-step";

/// Theorems 3.1 and 3.2: tables at Q* + N(0, 0.1^2), constant step 0.1, epsilon-greedy (0.1)
/// behaviour. Theorem 5.2: tables at Q* + U(-10, 10), steps (1 + n)^-0.55 (condition 6),
/// uniform behaviour (condition 1). The initial error decays like exp(-(1 - gamma) sum of
/// steps): at exponent 0.8 and 20k steps the random MDPs (gamma 0.9) kept 15-60% of it, so the
/// exponent sits near condition 6's lower end, 0.5, where the sum grows fastest. The control
/// is the convergence protocol at a constant step 0.1.
pub fn protocols(config: &SuiteConfig) -> Vec<Protocol> {
    vec![
        Protocol {
            name: "bias".into(),
            init: Init::NearOptimal { std: 0.1 },
            step_size: StepSize::Constant(0.1),
            epsilon: 0.1,
            steps: config.bias_steps,
            snapshots: 30,
        },
        Protocol {
            name: "convergence".into(),
            init: Init::Far { range: 10.0 },
            step_size: StepSize::Polynomial { exponent: 0.55 },
            epsilon: 1.0,
            steps: config.convergence_steps,
            snapshots: 40,
        },
        Protocol {
            name: CONTROL.into(),
            init: Init::Far { range: 10.0 },
            step_size: StepSize::Constant(0.1),
            epsilon: 1.0,
            steps: config.convergence_steps,
            snapshots: 40,
        },
    ]
}

/// One (case, protocol, estimator) cell's curves.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The case's name.
    pub mdp: String,
    /// The protocol's name.
    pub protocol: String,
    /// The estimator.
    pub estimator: Estimator,
    /// Its curves over seeds.
    pub curves: Curves,
}

/// Every cell of the suite, `progress` called after each.
pub fn run_suite(
    config: &SuiteConfig,
    device: &Device,
    mut progress: impl FnMut(&Cell),
) -> Result<Vec<Cell>, TheoryError> {
    let seeds: Vec<u64> = (0..config.seeds).collect();
    let mut cells = Vec::new();
    for case in cases(config) {
        for protocol in protocols(config) {
            for estimator in estimators_for(config, &protocol) {
                let curves = run(&case.worlds, &estimator, &protocol, &seeds, config.chunk, device)?;
                let cell = Cell {
                    mdp: case.name.clone(),
                    protocol: protocol.name.clone(),
                    estimator,
                    curves,
                };
                progress(&cell);
                cells.push(cell);
            }
        }
    }
    Ok(cells)
}

/// Every theorem's comparisons and convergence verdicts.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Verdicts {
    /// Theorems 3.1, 3.2, "closest to Q*" and the mechanism, per MDP.
    pub comparisons: Vec<Comparison>,
    /// Theorem 5.2 per MDP and estimator.
    pub convergence: Vec<Convergence>,
    /// How far each estimator's members drift together in the bias protocol.
    pub spread: Vec<Spread>,
    /// How much each estimator's bias still moves over the bias protocol's last quarter.
    pub drift: Vec<Drift>,
}

/// The bias protocol's statistic at its horizon: whether it has settled. Per seed, the
/// least-squares slope of the greedy value's bias over the last quarter's measurements, times
/// the quarter's length; mean and 95% t half-width over seeds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Drift {
    /// The case.
    pub mdp: String,
    /// The estimator.
    pub estimator: String,
    /// The bias protocol's steps (the horizon every bias claim is made at).
    pub horizon: usize,
    /// The change of the bias over the last quarter, with its half-width.
    pub last_quarter: (f64, f64),
    /// The bias statistic (second-half mean) and its half-width.
    pub statistic: (f64, f64),
    /// Whether the drift is within the statistic's own half-width.
    pub settled: bool,
}

/// [`Drift`] from one bias cell.
fn drift(cell: &Cell) -> Drift {
    let steps = &cell.curves.steps;
    let last = steps.last().copied().unwrap_or(0);
    let quarter: Vec<usize> = (0..steps.len()).filter(|&t| 4 * steps[t] >= 3 * last).collect();
    let seeds = cell.curves.snapshots.first().map_or(0, Vec::len);
    let changes: Vec<f64> = (0..seeds)
        .map(|i| {
            let points: Vec<(f64, f64)> = quarter
                .iter()
                .map(|&t| (steps[t] as f64, cell.curves.snapshots[t][i].bias))
                .collect();
            super::verdict::least_squares_slope(&points) * (last as f64 / 4.0)
        })
        .collect();
    let late = cell.curves.late_mean(|s| s.bias);
    let with_ci = |v: &[f64]| (mean(v), bc3_core::stats::ci95(v).unwrap_or(f64::NAN));
    let (last_quarter, statistic) = (with_ci(&changes), with_ci(&late));
    Drift {
        mdp: cell.mdp.clone(),
        estimator: cell.estimator.name.clone(),
        horizon: last,
        last_quarter,
        statistic,
        settled: last_quarter.0.abs() <= statistic.1,
    }
}

/// An estimator's across-member std (ddof 1, mean over seeds) at the start of the bias
/// protocol and over its second half: a shared draw pulls the members together (their
/// differences shrink by (1 - step) at each update of a pair), own draws keep them apart.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Spread {
    /// The MDP.
    pub mdp: String,
    /// The estimator.
    pub estimator: String,
    /// Mean member std at step 0.
    pub start: f64,
    /// Mean over seeds of the second half's mean member std.
    pub late: f64,
}

/// The comparisons that decide each claim, from the suite's cells.
pub fn verdicts(config: &SuiteConfig, cells: &[Cell]) -> Verdicts {
    let find = |mdp: &str, protocol: &str, name: &str| {
        cells
            .iter()
            .find(|c| c.mdp == mdp && c.protocol == protocol && c.estimator.name == name)
    };
    let mut comparisons = Vec::new();
    let mut conv = Vec::new();
    let mut spread_rows = Vec::new();
    let mut drift_rows = Vec::new();
    let at = config.bias_steps;
    for name in case_names(config) {
        let m = name.as_str();
        let bias = |name: &str| find(m, "bias", name).map(|c| c.curves.late_mean(|s| s.bias));
        let spread = |name: &str| find(m, "bias", name).map(|c| c.curves.late_mean(|s| s.member_std));
        for &k in &config.members {
            let bc3 = format!("bc3-k{k}");
            let random_init = format!("bc3-random-init-k{k}");
            if let (Some(d), Some(b)) = (bias("ddpg"), bias(&bc3)) {
                comparisons.push(at_least(
                    &format!("Theorem 3.1 at {at} steps: bias(ddpg) >= bias({bc3})"),
                    m,
                    "bias",
                    ("ddpg", &d),
                    (&bc3, &b),
                ));
            }
            for sac in ["sac-shared", "sac-own"] {
                if let (Some(b), Some(s)) = (bias(&bc3), bias(sac)) {
                    comparisons.push(at_least(
                        &format!("Theorem 3.2 at {at} steps: bias({bc3}) >= bias({sac})"),
                        m,
                        "bias",
                        (&bc3, &b),
                        (sac, &s),
                    ));
                }
            }
            for other in ["ddpg", "sac-shared", "sac-own"] {
                if let (Some(b), Some(o)) = (bias(&bc3), bias(other)) {
                    comparisons.push(closer_to_zero(
                        &format!("{bc3} is closer to Q* than {other} at {at} steps"),
                        m,
                        (&bc3, &b),
                        (other, &o),
                        2000,
                        0x7e0,
                    ));
                }
            }
            if let (Some(own), Some(shared)) = (spread(&bc3), spread(&random_init)) {
                comparisons.push(at_least(
                    &format!("Mechanism at {at} steps: member std({bc3}) >= member std({random_init})"),
                    m,
                    "member std (ddof 1)",
                    (&bc3, &own),
                    (&random_init, &shared),
                ));
            }
        }
        if let (Some(own), Some(shared)) = (spread("sac-own"), spread("sac-shared")) {
            comparisons.push(at_least(
                &format!("Collapse at {at} steps: member std(sac-own) >= member std(sac-shared)"),
                m,
                "member std (ddof 1)",
                ("sac-own", &own),
                ("sac-shared", &shared),
            ));
        }
        for estimator in estimators(config).iter().filter(|e| e.members > 1) {
            if let Some(c) = find(m, "bias", &estimator.name) {
                spread_rows.push(Spread {
                    mdp: m.into(),
                    estimator: estimator.name.clone(),
                    start: mean(&c.curves.metric(0, |s| s.member_std)),
                    late: mean(&c.curves.late_mean(|s| s.member_std)),
                });
            }
        }
        for estimator in estimators(config) {
            if let Some(c) = find(m, "bias", &estimator.name) {
                drift_rows.push(drift(c));
            }
        }
        for protocol in ["convergence", CONTROL] {
            for estimator in estimators(config) {
                if let Some(c) = find(m, protocol, &estimator.name) {
                    let errors: Vec<Vec<f64>> = (0..c.curves.steps.len())
                        .map(|t| c.curves.metric(t, |s| s.max_error))
                        .collect();
                    let last = c.curves.steps.len() - 1;
                    let end_std = c.curves.metric(last, |s| s.member_std);
                    conv.push(convergence(
                        m,
                        protocol,
                        &estimator.name,
                        &c.curves.steps,
                        &errors,
                        &end_std,
                    ));
                }
            }
        }
    }
    Verdicts {
        comparisons,
        convergence: conv,
        spread: spread_rows,
        drift: drift_rows,
    }
}
