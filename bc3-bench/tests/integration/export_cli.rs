//! `export` writes a safetensors file that the 20-line numpy reader of the README
//! (`scripts/exported_policy.py`) runs to bc3's own deterministic actions within 1e-5, for both
//! actor families; a run without a checkpoint is refused with the fix.

use std::path::Path;
use std::process::Command;

use bc3_agents::{AgentBuilder, Checkpoint, RunConfig};
use bc3_envs::{EnvOptions, make};
use rand::{Rng, SeedableRng};

use crate::common::{bc3_bench, root};

/// bc3's deterministic actions of the run's checkpoint for `n` random observations.
fn reference(run_dir: &Path, n: usize) -> serde_json::Value {
    let run: RunConfig = toml::from_str(&std::fs::read_to_string(run_dir.join("config.toml")).unwrap()).unwrap();
    let checkpoint = Checkpoint::load(&run_dir.join("checkpoints/last.bc3")).unwrap();
    let env = make(&run.env, &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let obs_dim = env.observation_space().dim();
    let device = bc3_core::device_by_name("flex").unwrap();
    let mut agent = AgentBuilder::new(run.agent).build(obs_dim, &space, 0, &device).unwrap();
    agent.load_state(&checkpoint.agent).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut obs, mut actions) = (Vec::new(), Vec::new());
    for _ in 0..n {
        // f32-representable observations, so both sides see the same inputs.
        let o: Vec<f64> = (0..obs_dim).map(|_| rng.random_range(-8.0f32..8.0) as f64).collect();
        actions.push(agent.act(&o, false));
        obs.push(o);
    }
    serde_json::json!({ "obs": obs, "actions": actions })
}

#[test]
fn exported_policies_run_in_numpy_to_bc3s_actions() {
    let Some(venv) = crate::common::bootstrap_venv("numpy, safetensors") else {
        return;
    };
    let python = venv.join("python");
    let dir = std::env::temp_dir().join(format!("bc3-export-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    for algo in ["sac", "td3"] {
        let out = bc3_bench()
            .arg("train")
            .arg(root().join(format!("configs/quick/{algo}-pendulum.toml")))
            .args([
                "--steps",
                "500",
                "--set",
                "trainer.learning_starts=300",
                "--rerun",
                "off",
                "--quiet",
                "--out",
            ])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        // The one run directory the config's seed named.
        let parent = dir.join(format!("{algo}-pendulum"));
        let run_dir = std::fs::read_dir(&parent).unwrap().next().unwrap().unwrap().path();
        let file = dir.join(format!("{algo}.safetensors"));
        let out = bc3_bench()
            .arg("export")
            .arg(&run_dir)
            .arg("--out")
            .arg(&file)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

        let case = dir.join(format!("{algo}-case.json"));
        std::fs::write(&case, reference(&run_dir, 32).to_string()).unwrap();
        let script = root().join("scripts/exported_policy.py");
        let check = Command::new(&python)
            .arg(&script)
            .arg(&file)
            .arg("--check")
            .arg(&case)
            .output()
            .unwrap();
        let report = String::from_utf8_lossy(&check.stdout);
        assert!(
            check.status.success(),
            "{algo}: {report}{}",
            String::from_utf8_lossy(&check.stderr)
        );
        let report: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
        assert!(report["max_abs_diff"].as_f64().unwrap() <= 1e-5, "{algo}: {report}");
        assert_eq!(report["n"], 32);

        let meta = Command::new(&python).arg(&script).arg(&file).output().unwrap();
        let meta: serde_json::Value = serde_json::from_slice(&meta.stdout).unwrap();
        assert_eq!(meta["format"], "bc3-policy/1");
        assert_eq!(meta["algorithm"], algo);
        assert_eq!(meta["obs_dim"], "3");
        assert_eq!(meta["act_dim"], "1");
        assert_eq!(
            meta["actor"],
            if algo == "sac" {
                "squashed_gaussian"
            } else {
                "deterministic"
            }
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_without_a_checkpoint_is_refused_with_the_fix() {
    let dir = std::env::temp_dir().join(format!("bc3-export-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(root().join("configs/quick/sac-pendulum.toml"), dir.join("config.toml")).unwrap();
    let out = bc3_bench().arg("export").arg(&dir).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("has no checkpoint") && err.contains("train it first"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
