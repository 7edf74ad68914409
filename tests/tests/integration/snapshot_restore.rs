//! A snapshot restarts a rollout bit-exactly (the bias experiment rolls out from stored
//! states): save, step, restore, replay the same actions, and every number must be identical.

use bc3_core::Env;
use bc3_envs::{EnvOptions, KNOWN_IDS, make};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_actions(env: &dyn Env, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let space = env.action_space();
    (0..n)
        .map(|_| {
            space
                .low
                .iter()
                .zip(&space.high)
                .map(|(l, h)| rng.random_range(*l..*h) as f32)
                .collect()
        })
        .collect()
}

/// Steps through all `actions`, past terminations too (a fallen Humanoid in contact with the
/// floor is where the solver's warm start matters most); returns (obs, reward, flags) per step.
fn rollout(env: &mut dyn Env, actions: &[Vec<f32>]) -> Vec<(Vec<f64>, f64, bool, bool)> {
    actions
        .iter()
        .map(|a| {
            let s = env.step(a).unwrap();
            (s.obs, s.reward, s.terminated, s.truncated)
        })
        .collect()
}

#[test]
fn restore_replays_bit_exactly_for_every_task() {
    for id in KNOWN_IDS {
        let mut env = make(id, &EnvOptions::default()).unwrap();
        env.reset(Some(3));
        // Walk a little into the episode so the warm start and caches are non-trivial.
        let warm = random_actions(env.as_ref(), 20, 1);
        rollout(env.as_mut(), &warm);
        let snap = env.snapshot();
        // Small actions keep Humanoid up long enough to test a long horizon.
        let actions: Vec<Vec<f32>> = random_actions(env.as_ref(), 300, 2)
            .into_iter()
            .map(|a| a.iter().map(|x| x * 0.3).collect())
            .collect();
        let first = rollout(env.as_mut(), &actions);
        // Disturb the env thoroughly before restoring.
        env.reset(Some(99));
        let noise = random_actions(env.as_ref(), 7, 5);
        rollout(env.as_mut(), &noise);
        env.restore(&snap).unwrap();
        let second = rollout(env.as_mut(), &actions);
        assert_eq!(first.len(), second.len(), "{id}: episode length after restore");
        for (t, (a, b)) in first.iter().zip(&second).enumerate() {
            assert_eq!(
                a.0.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                b.0.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{id}: obs differ at step {t}"
            );
            assert_eq!(a.1.to_bits(), b.1.to_bits(), "{id}: reward differs at step {t}");
            assert_eq!((a.2, a.3), (b.2, b.3), "{id}: flags differ at step {t}");
        }
        assert!(
            first.iter().any(|s| s.0 != first[0].0),
            "{id}: the rollout did not move"
        );
    }
}

#[test]
fn restore_keeps_the_time_limit_counter() {
    let mut env = make("HalfCheetah-v5", &EnvOptions::default()).unwrap();
    env.reset(Some(0));
    let zero = vec![0.0f32; 6];
    for _ in 0..990 {
        env.step(&zero).unwrap();
    }
    let snap = env.snapshot();
    assert_eq!(snap.elapsed_steps, 990);
    env.reset(Some(1));
    env.restore(&snap).unwrap();
    let truncated_at = (1..=10).find(|_| env.step(&zero).unwrap().truncated);
    assert_eq!(
        truncated_at,
        Some(10),
        "restored counter must truncate after 10 more steps"
    );
}

#[test]
fn foreign_snapshots_are_refused() {
    let mut hopper = make("Hopper-v5", &EnvOptions::default()).unwrap();
    let humanoid = make("Humanoid-v5", &EnvOptions::default()).unwrap();
    let err = hopper.restore(&humanoid.snapshot()).unwrap_err().to_string();
    assert!(err.contains("Hopper-v5") && err.contains("expected"), "{err}");
}
