//! Parity with Gymnasium itself: every task replays the recorded actions from the recorded
//! start states and must agree step by step with what Gymnasium returned (obs and reward to
//! 1e-6 relative, terminated and truncated exactly, every reward term present and equal).

use bc3_core::Env;
use bc3_envs::{EnvOptions, make};
use bc3_tests::{Fixture, close, load_fixture};

const RTOL: f64 = 1e-6;
/// Absolute floor for entries that are zero up to round-off (contact forces, sin of ~0).
const ATOL: f64 = 1e-9;

struct Report {
    steps: usize,
    terminations: usize,
    truncations: usize,
}

fn replay(fx: &Fixture) -> Report {
    let mut env = make(&fx.env, &EnvOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        (env.dt() - fx.dt).abs() < 1e-15,
        "{}: dt {} vs {}",
        fx.env,
        env.dt(),
        fx.dt
    );
    let mut report = Report {
        steps: 0,
        terminations: 0,
        truncations: 0,
    };
    for (e, ep) in fx.episodes.iter().enumerate() {
        env.reset(Some(0));
        env.set_qpos_qvel(&ep.qpos, &ep.qvel).unwrap();
        assert_eq!(ep.actions.len(), ep.steps.len());
        for (t, (action, want)) in ep.actions.iter().zip(&ep.steps).enumerate() {
            let got = env.step(action).unwrap();
            let at = format!("{} episode {e} step {t}", fx.env);
            assert_eq!(got.obs.len(), want.obs.len(), "{at}: obs length");
            for (i, (g, w)) in got.obs.iter().zip(&want.obs).enumerate() {
                assert!(close(*g, *w, RTOL, ATOL), "{at}: obs[{i}] = {g}, Gymnasium {w}");
            }
            assert!(
                close(got.reward, want.reward, RTOL, ATOL),
                "{at}: reward {} vs {}",
                got.reward,
                want.reward
            );
            assert_eq!(got.terminated, want.terminated, "{at}: terminated");
            assert_eq!(got.truncated, want.truncated, "{at}: truncated");
            for (name, w) in &want.info {
                if name.starts_with("reward_") || name.ends_with("_penalty") {
                    let g = got.info(name).unwrap_or_else(|| panic!("{at}: info lacks {name}"));
                    assert!(close(g, *w, RTOL, ATOL), "{at}: info {name} = {g}, Gymnasium {w}");
                } else if let Some(g) = got.info(name) {
                    assert!(close(g, *w, RTOL, ATOL), "{at}: info {name} = {g}, Gymnasium {w}");
                }
            }
            report.steps += 1;
            report.terminations += usize::from(got.terminated);
            report.truncations += usize::from(got.truncated);
        }
    }
    report
}

fn check(id: &str, must_terminate: bool) -> Report {
    let fx = load_fixture(id);
    assert_eq!(fx.env, id);
    let report = replay(&fx);
    assert!(report.steps >= 300, "{id}: only {} steps compared", report.steps);
    if must_terminate {
        assert!(report.terminations >= 1, "{id}: the fixture holds no termination");
    }
    report
}

/// The initial state Gymnasium adds reset noise to must be ours too.
fn check_init_state(id: &str) {
    let fx = load_fixture(id);
    let env = make(id, &EnvOptions::default()).unwrap();
    let snap = env.snapshot();
    // mjSTATE_INTEGRATION starts with time, then qpos, then qvel.
    let nq = fx.init_qpos.len();
    assert_eq!(&snap.physics[1..1 + nq], fx.init_qpos.as_slice(), "{id}: init_qpos");
    assert_eq!(
        &snap.physics[1 + nq..1 + nq + fx.init_qvel.len()],
        fx.init_qvel.as_slice(),
        "{id}: init_qvel"
    );
}

#[test]
fn hopper_matches_gymnasium() {
    check("Hopper-v5", true);
    check_init_state("Hopper-v5");
}

#[test]
fn walker2d_matches_gymnasium() {
    check("Walker2d-v5", true);
    check_init_state("Walker2d-v5");
}

#[test]
fn half_cheetah_matches_gymnasium_through_the_time_limit() {
    let report = check("HalfCheetah-v5", false);
    assert_eq!(report.truncations, 1, "the 1000-step episode must end truncated");
    assert_eq!(report.terminations, 0);
    check_init_state("HalfCheetah-v5");
}

#[test]
fn ant_matches_gymnasium() {
    check("Ant-v5", true);
    check_init_state("Ant-v5");
}

#[test]
fn humanoid_matches_gymnasium() {
    check("Humanoid-v5", true);
    check_init_state("Humanoid-v5");
}

#[test]
fn humanoid_standup_matches_gymnasium() {
    check("HumanoidStandup-v5", false);
    check_init_state("HumanoidStandup-v5");
}

#[test]
fn inverted_pendulum_matches_gymnasium() {
    check("InvertedPendulum-v5", true);
    check_init_state("InvertedPendulum-v5");
}

#[test]
fn inverted_double_pendulum_matches_gymnasium() {
    check("InvertedDoublePendulum-v5", true);
    check_init_state("InvertedDoublePendulum-v5");
}

#[test]
fn pendulum_matches_gymnasium() {
    let report = check("Pendulum-v1", false);
    assert_eq!(report.truncations, 2, "both 200-step episodes end truncated");
}
