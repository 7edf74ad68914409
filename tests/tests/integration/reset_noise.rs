//! Reset noise has Gymnasium's distributions and scales, and is reproducible by seed.

use bc3_core::Env;
use bc3_envs::{EnvOptions, make};
use bc3_tests::load_fixture;

enum Noise {
    /// qpos and qvel + U(-s, s).
    Uniform(f64),
    /// qpos + U(-s, s), qvel + s * N(0, 1).
    UniformNormal(f64),
}

/// (qpos, qvel) of `n` resets with consecutive seeds.
fn resets(id: &str, n: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let fx = load_fixture(id);
    let (nq, nv) = (fx.init_qpos.len(), fx.init_qvel.len());
    let mut env = make(id, &EnvOptions::default()).unwrap();
    (0..n)
        .map(|s| {
            env.reset(Some(s));
            let p = env.snapshot().physics;
            (p[1..1 + nq].to_vec(), p[1 + nq..1 + nq + nv].to_vec())
        })
        .collect()
}

fn check(id: &str, noise: Noise) {
    let fx = load_fixture(id);
    let samples = resets(id, 400);
    let (s, normal_qvel) = match noise {
        Noise::Uniform(s) => (s, false),
        Noise::UniformNormal(s) => (s, true),
    };
    let mut qpos_dev = Vec::new();
    let mut qvel_dev = Vec::new();
    for (qpos, qvel) in &samples {
        qpos_dev.extend(qpos.iter().zip(&fx.init_qpos).map(|(a, b)| a - b));
        qvel_dev.extend(qvel.iter().zip(&fx.init_qvel).map(|(a, b)| a - b));
    }
    let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    // qpos: uniform on (-s, s), std s / sqrt(3); nothing outside.
    assert!(
        qpos_dev.iter().all(|d| d.abs() <= s * (1.0 + 1e-12)),
        "{id}: qpos noise beyond +-{s}"
    );
    assert!(
        (std(&qpos_dev) / (s / 3f64.sqrt()) - 1.0).abs() < 0.05,
        "{id}: qpos noise std {}",
        std(&qpos_dev)
    );
    assert!(
        mean(&qpos_dev).abs() < 0.05 * s,
        "{id}: qpos noise mean {}",
        mean(&qpos_dev)
    );
    if normal_qvel {
        assert!(
            (std(&qvel_dev) / s - 1.0).abs() < 0.05,
            "{id}: qvel noise std {} (want {s})",
            std(&qvel_dev)
        );
        assert!(
            qvel_dev.iter().any(|d| d.abs() > 2.0 * s),
            "{id}: qvel noise never beyond 2 sigma: not normal"
        );
    } else {
        assert!(
            qvel_dev.iter().all(|d| d.abs() <= s * (1.0 + 1e-12)),
            "{id}: qvel noise beyond +-{s}"
        );
        assert!(
            (std(&qvel_dev) / (s / 3f64.sqrt()) - 1.0).abs() < 0.05,
            "{id}: qvel noise std {}",
            std(&qvel_dev)
        );
    }
    // Same seed, same state; another seed, another state.
    assert_eq!(resets(id, 3), resets(id, 3), "{id}: reset not reproducible");
    assert_ne!(samples[0], samples[1], "{id}: seeds 0 and 1 gave the same state");
}

#[test]
fn locomotion_reset_noise() {
    check("Hopper-v5", Noise::Uniform(5e-3));
    check("Walker2d-v5", Noise::Uniform(5e-3));
    check("HalfCheetah-v5", Noise::UniformNormal(0.1));
    check("Ant-v5", Noise::UniformNormal(0.1));
    check("Humanoid-v5", Noise::Uniform(1e-2));
    check("HumanoidStandup-v5", Noise::Uniform(1e-2));
    check("InvertedPendulum-v5", Noise::Uniform(1e-2));
    check("InvertedDoublePendulum-v5", Noise::UniformNormal(0.1));
}

#[test]
fn observation_and_action_shapes_are_gymnasiums() {
    for (id, obs, act) in [
        ("Hopper-v5", 11, 3),
        ("Walker2d-v5", 17, 6),
        ("HalfCheetah-v5", 17, 6),
        ("Ant-v5", 105, 8),
        ("Humanoid-v5", 348, 17),
        ("HumanoidStandup-v5", 348, 17),
        ("InvertedPendulum-v5", 4, 1),
        ("InvertedDoublePendulum-v5", 9, 1),
        ("Pendulum-v1", 3, 1),
    ] {
        let mut env = make(id, &EnvOptions::default()).unwrap();
        assert_eq!(env.observation_space().dim(), obs, "{id}");
        assert_eq!(env.action_space().dim(), act, "{id}");
        assert_eq!(env.reset(Some(0)).len(), obs, "{id}");
        assert!(env.action_space().is_bounded(), "{id}");
        let expected_limit = if id == "Pendulum-v1" { 200 } else { 1000 };
        assert_eq!(env.max_episode_steps(), Some(expected_limit), "{id}");
    }
}

#[test]
fn bodies_and_geoms_are_exposed_for_visualisation() {
    let mut env = make("Hopper-v5", &EnvOptions::default()).unwrap();
    env.reset(Some(0));
    let names = env.body_names();
    let poses = env.body_poses();
    assert_eq!(names.len(), poses.len());
    assert!(names.contains(&"torso".to_string()), "{names:?}");
    for p in &poses {
        let n = p.quat.iter().map(|q| q * q).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-9, "quaternion not unit: {:?}", p.quat);
    }
    let torso = names.iter().position(|n| n == "torso").unwrap();
    assert!(
        (poses[torso].pos[2] - 1.25).abs() < 0.02,
        "torso height {}",
        poses[torso].pos[2]
    );
    let geoms = env.geoms();
    assert!(
        geoms
            .iter()
            .any(|g| g.kind == bc3_core::GeomKind::Capsule && g.body == torso)
    );
    assert!(geoms.iter().any(|g| g.kind == bc3_core::GeomKind::Plane && g.body == 0));
}
