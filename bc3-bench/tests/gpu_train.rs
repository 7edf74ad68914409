//! `train --device wgpu` runs the whole loop (acting, the one-transfer replay batches, the
//! updates, evaluation, checkpoints) on burn's wgpu backend, and SAC learns Pendulum on it: the
//! quick preset with learning rates 1e-3, batch 64 and 500 warm-up steps, 4000 env steps
//! (3500 updates), must end at a mean evaluation return >= -400 and 500 above its first
//! evaluation (an untrained policy scores -1200 to -1800; on flex this setting ends at -180 to
//! -230 for seeds 1-4). The CPU learning tests' budget, 15k steps, would take ~15 min on a
//! software Vulkan driver. Skips when the build has no GPU backend, or with `BC3_NO_VULKAN=1`;
//! `BC3_REQUIRE_WGPU=1` makes a skip fail.

use std::process::Command;

#[path = "integration/common.rs"]
mod common;
use common::root;

fn wgpu_available() -> bool {
    let built = bc3_core::device::DEVICE_NAMES.contains(&"wgpu");
    let no_driver = std::env::var("BC3_NO_VULKAN").as_deref() == Ok("1");
    if !built || no_driver {
        assert!(
            std::env::var("BC3_REQUIRE_WGPU").as_deref() != Ok("1"),
            "BC3_REQUIRE_WGPU=1 but wgpu cannot run here (built: {built}, BC3_NO_VULKAN: {no_driver})"
        );
        eprintln!("skipping: no wgpu backend in this build, or no Vulkan driver");
        return false;
    }
    true
}

#[test]
fn quick_pendulum_learns_on_wgpu() {
    if !wgpu_available() {
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let status = Command::new(env!("CARGO_BIN_EXE_bc3-bench"))
        .current_dir(root())
        .args([
            "train",
            "configs/quick/sac-pendulum.toml",
            "--device",
            "wgpu",
            "--steps",
            "4000",
        ])
        .args(["--set", "trainer.eval_every=2000", "--set", "trainer.eval_episodes=5"])
        .args(["--set", "trainer.learning_starts=500", "--set", "agent.batch_size=64"])
        .args(["--set", "agent.actor_lr=0.001", "--set", "agent.critic_lr=0.001"])
        .args(["--set", "agent.alpha_lr=0.001"])
        .args(["--rerun", "off", "--quiet", "--threads", "1", "--name", "gpu", "--out"])
        .arg(out.path())
        .status()
        .unwrap();
    assert!(status.success(), "train --device wgpu failed");
    let run = out.path().join("gpu/sac-Pendulum-v1-s1");
    let eval = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let means: Vec<f64> = eval
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    eprintln!(
        "wgpu SAC on Pendulum: evaluations {means:?} in {:.0} s",
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(means.len(), 2, "one evaluation per 2000 steps: {eval}");
    assert!(
        means[1] >= -400.0 && means[1] >= means[0] + 500.0,
        "no learning on wgpu: evaluations {means:?} (the last must reach -400 and beat the first by 500)"
    );
    let summary = std::fs::read_to_string(run.join("summary.json")).unwrap();
    assert!(summary.contains("\"steps\": 4000"), "{summary}");
}
