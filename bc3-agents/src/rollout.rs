//! Episodes of the current policy outside training: the periodic evaluation and the recorded
//! rollouts (body poses) that viewers replay.

use bc3_core::seeding::{self, Stream};
use bc3_core::{Env, EnvError, stats};

use crate::agent::Agent;
use crate::events::Rollout;

/// Runs `agent` deterministically on `eval_env` for `episodes` episodes: (mean, std, returns).
/// Episode e starts from stream `(seed, EvalEpisode, e)`: the same start states at every
/// evaluation of one run, different ones for another run seed.
pub fn evaluate(
    agent: &mut dyn Agent,
    eval_env: &mut dyn Env,
    episodes: usize,
    seed: u64,
) -> Result<(f64, f64, Vec<f64>), EnvError> {
    let mut returns = Vec::with_capacity(episodes);
    for e in 0..episodes {
        let mut obs = eval_env.reset(Some(seeding::derive(seed, Stream::EvalEpisode, e as u64)));
        let mut ret = 0.0;
        loop {
            let a = agent.act(&obs, false);
            let s = eval_env.step(&a)?;
            ret += s.reward;
            if s.done() {
                break;
            }
            obs = s.obs;
        }
        returns.push(ret);
    }
    Ok((stats::mean(&returns), stats::std(&returns), returns))
}

/// One deterministic episode of `agent` on `env` (reset with `seed`), recorded as body poses.
pub fn record_rollout(agent: &mut dyn Agent, env: &mut dyn Env, seed: u64) -> Result<Rollout, EnvError> {
    let mut obs = env.reset(Some(seed));
    let mut frames = vec![env.body_poses()];
    let mut ret = 0.0;
    loop {
        let a = agent.act(&obs, false);
        let s = env.step(&a)?;
        ret += s.reward;
        frames.push(env.body_poses());
        if s.done() {
            break;
        }
        obs = s.obs;
    }
    Ok(Rollout {
        body_names: env.body_names(),
        geoms: env.geoms(),
        frames,
        dt: env.dt(),
        ret,
    })
}
