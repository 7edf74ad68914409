//! Test fixtures shared by the report's unit tests: runs, ablation cells and agent configs.

use crate::experiments::results::RunResults;

/// A run of `algo` with bias rows `(step, updates, bias, mean_bias)`.
pub(super) fn run(algo: &str, seed: u64, agent: &str, rows: &[(u64, Option<u64>, f64, f64)]) -> RunResults {
    let agent: toml::Table = toml::from_str(agent).unwrap();
    let trainer: toml::Table = toml::from_str(&format!("learning_starts = 100\nseed = {seed}")).unwrap();
    let bias = rows
        .iter()
        .map(|&(step, updates, bias, mean_bias)| {
            let mut row: crate::experiments::results::BiasRow = csv::Reader::from_reader(
                "step,pairs,rollouts,alpha,estimate,true_value,bias,soft_true_value,soft_bias,normalized_bias_mean,normalized_bias_std,plain_normalized_bias_mean,plain_normalized_bias_std,true_value_sem,soft_true_value_sem,env_steps,seconds\n0,1,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n".as_bytes(),
            )
            .deserialize()
            .next()
            .unwrap()
            .unwrap();
            (row.step, row.updates, row.bias, row.soft_bias) = (step, updates, bias, bias);
            (row.mean_bias, row.mean_soft_bias) = (mean_bias, mean_bias);
            row
        })
        .collect();
    RunResults {
        algo: algo.into(),
        env: "Walker2d-v5".into(),
        seed,
        eval: vec![(1000, 1.0)],
        bias,
        learning_starts: 100,
        agent,
        trainer,
        code_path: "gemm AVX-512".into(),
        code_paths: vec!["gemm AVX-512".into()],
        cost: None,
    }
}

pub(super) const SAC: &str = "name = 'sac'\nactor = 'stochastic'\nmembers = 2\ntarget_rule = 'min'\nactor_lr = 0.0003";
pub(super) const SAC_T1: &str =
    "name = 'sac-table1'\nactor = 'stochastic'\nmembers = 2\ntarget_rule = 'min'\nactor_lr = 0.0001";
pub(super) const BC3: &str = "name = 'bc3'\nactor = 'stochastic'\nmembers = 5\ntarget_rule = 'mean'\nactor_lr = 0.0001";
pub(super) const DDPG: &str =
    "name = 'ddpg'\nactor = 'deterministic'\nmembers = 1\ntarget_rule = 'first'\nactor_lr = 0.0003";

/// A Humanoid BC3-role cell: evaluations up to `last` (return `ret` at every one), and a
/// bias row at 100k with across-critic std `std` (ddof 0, as bias.csv stores it).
pub(super) fn ablation_run(
    algo: &str,
    seed: u64,
    members: usize,
    bagging: &str,
    last: u64,
    ret: f64,
    std: f64,
) -> RunResults {
    let agent = format!(
        "name = '{algo}'\nactor = 'stochastic'\nmembers = {members}\nbagging = '{bagging}'\ntarget_rule = 'mean'\nactor_lr = 0.0003"
    );
    let mut r = run(algo, seed, &agent, &[(100_000, Some(90_000), 1.0, 1.0)]);
    r.env = "Humanoid-v5".into();
    r.trainer = toml::from_str(&format!("learning_starts = 100\nseed = {seed}\ntotal_steps = {last}")).unwrap();
    r.eval = (1..=last / 50_000).map(|i| (i * 50_000, ret)).collect();
    r.bias[0].member_std = std;
    r.bias[0].members = Some(members);
    r
}
