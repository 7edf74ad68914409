//! Float64 actions are applied at float64, as Gymnasium applies a float64 array: a trajectory
//! that Gymnasium recorded with float64 actions (`tests/fixtures/float64/`, written by
//! `record_gymnasium.py --float64` at full precision) replays bit-identically through
//! `Env::step_f64` (every observation and reward, every bit; flags exactly), while rounding the
//! same actions to float32 drifts away from it.

use std::collections::BTreeMap;
use std::io::Read;

use bc3_core::Env;
use bc3_envs::{EnvOptions, make};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
struct Fixture {
    env: String,
    episodes: Vec<Episode>,
}

#[derive(Debug, Deserialize)]
struct Episode {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    actions: Vec<Vec<f64>>,
    steps: Vec<Recorded>,
}

#[derive(Debug, Deserialize)]
struct Recorded {
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    info: BTreeMap<String, f64>,
}

fn fixtures() -> Vec<Fixture> {
    let dir = bc3_tests::fixtures_dir().join("float64");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".json.gz"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|path| {
            let mut text = String::new();
            flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap())
                .read_to_string(&mut text)
                .unwrap();
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        })
        .collect()
}

/// Replays `ep` with float64 actions (or rounded to float32) and returns the first step whose
/// observation or reward differs from Gymnasium's in any bit, if any.
fn first_difference(env: &mut dyn Env, ep: &Episode, float64: bool) -> Option<usize> {
    env.reset(Some(0));
    env.set_qpos_qvel(&ep.qpos, &ep.qvel).unwrap();
    for (t, (a, want)) in ep.actions.iter().zip(&ep.steps).enumerate() {
        let got = if float64 {
            env.step_f64(a).unwrap()
        } else {
            env.step(&a.iter().map(|v| *v as f32).collect::<Vec<_>>()).unwrap()
        };
        let same_obs =
            got.obs.len() == want.obs.len() && got.obs.iter().zip(&want.obs).all(|(g, w)| g.to_bits() == w.to_bits());
        if !same_obs || got.reward.to_bits() != want.reward.to_bits() {
            if std::env::var_os("BC3_DEBUG_REPLAY").is_some() {
                let diffs: Vec<(usize, f64, f64)> = got
                    .obs
                    .iter()
                    .zip(&want.obs)
                    .enumerate()
                    .filter(|(_, (g, w))| g.to_bits() != w.to_bits())
                    .map(|(i, (g, w))| (i, *g, *w))
                    .collect();
                eprintln!(
                    "{} step {t}: reward {} vs {}; obs {diffs:?}",
                    env.id(),
                    got.reward,
                    want.reward
                );
            }
            return Some(t);
        }
        assert_eq!(
            (got.terminated, got.truncated),
            (want.terminated, want.truncated),
            "{} step {t}",
            env.id()
        );
        if float64 {
            // Reward terms and diagnostics: equal to 1e-12 relative. Observations and rewards
            // above are bit-identical; a diagnostic such as Ant's `distance_from_origin` comes
            // from `np.linalg.norm` (a BLAS dot product, fused multiply-adds) in Gymnasium and can
            // differ in the last bit.
            for (name, value) in &got.info {
                if let Some(w) = want.info.get(*name) {
                    assert!(
                        (value - w).abs() <= 1e-12 * w.abs().max(1e-300),
                        "{} step {t}: info {name}: {value} vs Gymnasium's {w}",
                        env.id()
                    );
                }
            }
        }
    }
    None
}

#[test]
fn float64_gymnasium_trajectories_replay_bit_identically() {
    let all = fixtures();
    assert!(
        all.len() >= 5,
        "expected the float64 fixtures of 5 tasks, found {}",
        all.len()
    );
    for fx in &all {
        let mut env = make(&fx.env, &EnvOptions::default()).unwrap();
        let steps: usize = fx.episodes.iter().map(|e| e.steps.len()).sum();
        assert!(steps >= 100, "{}: short fixture ({steps} steps)", fx.env);
        for ep in &fx.episodes {
            assert_eq!(
                first_difference(env.as_mut(), ep, true),
                None,
                "{}: float64 replay differs from Gymnasium",
                fx.env
            );
        }
    }
}

#[test]
fn rounding_float64_actions_to_float32_drifts() {
    // The check above can fail: the rounded replay is not bit-identical on any task.
    for fx in fixtures() {
        let mut env = make(&fx.env, &EnvOptions::default()).unwrap();
        let drifted = fx
            .episodes
            .iter()
            .any(|ep| first_difference(env.as_mut(), ep, false).is_some());
        assert!(
            drifted,
            "{}: a float32-rounded replay matched float64 Gymnasium",
            fx.env
        );
    }
}

#[test]
fn a_float64_action_that_float32_would_round_is_refused_by_float32_only_envs() {
    // The trait's default `step_f64` refuses rather than silently rounding.
    struct F32Only(Box<dyn Env>);
    impl Env for F32Only {
        fn id(&self) -> &str {
            self.0.id()
        }
        fn observation_space(&self) -> &bc3_core::BoxSpace {
            self.0.observation_space()
        }
        fn action_space(&self) -> &bc3_core::BoxSpace {
            self.0.action_space()
        }
        fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
            self.0.reset(seed)
        }
        fn step(&mut self, action: &[f32]) -> Result<bc3_core::Step, bc3_core::EnvError> {
            self.0.step(action)
        }
        fn dt(&self) -> f64 {
            self.0.dt()
        }
        fn snapshot(&self) -> bc3_core::SimState {
            self.0.snapshot()
        }
        fn restore(&mut self, state: &bc3_core::SimState) -> Result<(), bc3_core::EnvError> {
            self.0.restore(state)
        }
        fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, bc3_core::EnvError> {
            self.0.set_qpos_qvel(qpos, qvel)
        }
    }
    let mut env = F32Only(make("Pendulum-v1", &EnvOptions::default()).unwrap());
    env.reset(Some(0));
    assert!(env.step_f64(&[0.5]).is_ok(), "0.5 is a float32 number");
    let err = env.step_f64(&[0.1]).unwrap_err().to_string();
    assert!(err.contains("float32") && err.contains("0.1"), "{err}");
}
