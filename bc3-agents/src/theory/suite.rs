//! The paper's theorems as one tabular experiment: which MDPs, estimators and protocols, and
//! which comparisons decide each theorem.

use bc3_core::stats::mean;
use burn::tensor::Device;

use super::mdp::FiniteMdp;
use super::tabular::{Curves, Estimator, Init, Protocol, StepSize, TheoryError, run};
use super::verdict::{Comparison, Convergence, at_least, closer_to_zero, convergence};

/// The experiment's settings (the CLI's flags).
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteConfig {
    /// Seeds per (MDP, estimator, protocol).
    pub seeds: u64,
    /// Env steps of the bias protocol.
    pub bias_steps: usize,
    /// Env steps of the convergence protocol.
    pub convergence_steps: usize,
    /// Reward-noise stds of the random MDPs.
    pub noise_levels: Vec<f64>,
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
            members: vec![2, 5, 7],
            chunk: 125,
        }
    }
}

/// The MDPs: Sutton and Barto's Example 6.7 (10 actions in B) and a 20-state, 5-action random
/// MDP (3 successors per pair, gamma 0.9, episodes of 50 steps, MDP seed 0) at each noise level.
pub fn mdps(config: &SuiteConfig) -> Vec<FiniteMdp> {
    std::iter::once(FiniteMdp::maximisation_bias(10))
        .chain(
            config
                .noise_levels
                .iter()
                .map(|&noise| FiniteMdp::random(20, 5, 3, noise, 0.9, 50, 0)),
        )
        .collect()
}

/// DDPG, SAC (shared and own draws), and BC3 with and without bagging at every K.
pub fn estimators(config: &SuiteConfig) -> Vec<Estimator> {
    let mut out = vec![Estimator::ddpg(), Estimator::sac_shared(), Estimator::sac_own()];
    out.extend(config.members.iter().map(|&k| Estimator::bc3(k)));
    out.extend(config.members.iter().map(|&k| Estimator::bc3_random_init(k)));
    out
}

/// Theorems 3.1 and 3.2: tables at Q* + N(0, 0.1^2), constant step 0.1, epsilon-greedy (0.1)
/// behaviour. Theorem 5.2: tables at Q* + U(-10, 10), steps (1 + n)^-0.55 (condition 6),
/// uniform behaviour (condition 1). The initial error decays like exp(-(1 - gamma) sum of
/// steps): at exponent 0.8 and 20k steps the random MDPs (gamma 0.9) kept 15-60% of it, so the
/// exponent sits near condition 6's lower end, 0.5, where the sum grows fastest.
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
    ]
}

/// One (MDP, protocol, estimator) cell's curves.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The MDP's name.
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
    for mdp in mdps(config) {
        let q_star = mdp.q_star(1e-12);
        for protocol in protocols(config) {
            for estimator in estimators(config) {
                let curves = run(&mdp, &q_star, &estimator, &protocol, &seeds, config.chunk, device)?;
                let cell = Cell {
                    mdp: mdp.name.clone(),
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
    for mdp in mdps(config) {
        let m = mdp.name.as_str();
        let bias = |name: &str| find(m, "bias", name).map(|c| c.curves.late_mean(|s| s.bias));
        let spread = |name: &str| find(m, "bias", name).map(|c| c.curves.late_mean(|s| s.member_std));
        for &k in &config.members {
            let bc3 = format!("bc3-k{k}");
            let random_init = format!("bc3-random-init-k{k}");
            if let (Some(d), Some(b)) = (bias("ddpg"), bias(&bc3)) {
                comparisons.push(at_least(
                    &format!("Theorem 3.1: bias(ddpg) >= bias({bc3})"),
                    m,
                    "bias",
                    ("ddpg", &d),
                    (&bc3, &b),
                ));
            }
            for sac in ["sac-shared", "sac-own"] {
                if let (Some(b), Some(s)) = (bias(&bc3), bias(sac)) {
                    comparisons.push(at_least(
                        &format!("Theorem 3.2: bias({bc3}) >= bias({sac})"),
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
                        &format!("{bc3} is closer to Q* than {other}"),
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
                    &format!("Mechanism: member std({bc3}) >= member std({random_init})"),
                    m,
                    "member std (ddof 1)",
                    (&bc3, &own),
                    (&random_init, &shared),
                ));
            }
        }
        if let (Some(own), Some(shared)) = (spread("sac-own"), spread("sac-shared")) {
            comparisons.push(at_least(
                "Collapse: member std(sac-own) >= member std(sac-shared)",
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
            if let Some(c) = find(m, "convergence", &estimator.name) {
                let errors: Vec<Vec<f64>> = (0..c.curves.steps.len())
                    .map(|t| c.curves.metric(t, |s| s.max_error))
                    .collect();
                let last = c.curves.steps.len() - 1;
                let end_std = c.curves.metric(last, |s| s.member_std);
                conv.push(convergence(m, &estimator.name, &c.curves.steps, &errors, &end_std));
            }
        }
    }
    Verdicts {
        comparisons,
        convergence: conv,
        spread: spread_rows,
    }
}
