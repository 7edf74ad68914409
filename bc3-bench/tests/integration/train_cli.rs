//! `bc3-bench train` end to end: a run directory with its files, no silent overwrite, config
//! errors naming the key and the file, and a killed run resumed from its last checkpoint.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{bc3_bench, scratch};

/// `bc3-bench train CONFIG EXTRA... --out OUT`, run to completion.
fn train(cfg: &Path, extra: &[&str], out: &Path) -> std::process::Output {
    bc3_bench()
        .arg("train")
        .arg(cfg)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The quick SAC preset with a short schedule: `steps` total, evaluations and checkpoints every `every`.
fn config(dir: &Path, steps: u64, every: u64) -> PathBuf {
    let quick =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/sac-pendulum.toml"))
            .unwrap();
    let text = quick
        .replace("total_steps = 15000", &format!("total_steps = {steps}"))
        .replace("eval_every = 5000", &format!("eval_every = {every}"))
        .replace("eval_episodes = 10", "eval_episodes = 2")
        .replace("learning_starts = 1000", "learning_starts = 300")
        .replace("checkpoint_every = 0", &format!("checkpoint_every = {every}"));
    let path = dir.join("quick.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_run_writes_its_directory_and_refuses_to_overwrite() {
    let dir = scratch("files");
    let cfg = config(&dir, 1000, 500);
    let out = dir.join("runs");
    let status = bc3_bench()
        .arg("train")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let run = out.join("quick").join("sac-Pendulum-v1-s1");
    for f in [
        "config.toml",
        "metrics.csv",
        "episodes.csv",
        "eval.csv",
        "summary.json",
        "checkpoints/last.bc3",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let eval = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let rows: Vec<&str> = eval.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{eval}");
    assert!(
        rows[1].starts_with("1000,") && rows[1].split(',').nth(3).unwrap().split(';').count() == 2,
        "{eval}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 1000);
    assert_eq!(summary["updates"], 700);

    let again = train(&cfg, &[], &out);
    assert!(!again.status.success());
    let msg = String::from_utf8_lossy(&again.stderr);
    assert!(
        msg.contains("already exists") && msg.contains("--force") && msg.contains("--resume"),
        "{msg}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join("eval.csv")).unwrap(),
        eval,
        "refused run must not touch the files"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn config_errors_name_the_key_and_the_file() {
    let dir = scratch("badcfg");
    let cfg = config(&dir, 1000, 500);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("tau = 0.005", "tua = 0.005");
    std::fs::write(&cfg, text).unwrap();
    let o = train(&cfg, &[], &dir.join("runs"));
    assert!(!o.status.success());
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(msg.contains("tua") && msg.contains("quick.toml"), "{msg}");
    assert!(!dir.join("runs").exists(), "nothing is created for a bad config");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_killed_run_resumes_from_its_last_checkpoint() {
    let dir = scratch("kill");
    let cfg = config(&dir, 6000, 500);
    let out = dir.join("runs");
    let run = out.join("quick").join("sac-Pendulum-v1-s1");
    let mut child = bc3_bench()
        .arg("train")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ckpt = run.join("checkpoints/last.bc3");
    let t0 = Instant::now();
    while !ckpt.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no checkpoint within 2 minutes"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !run.join("summary.json").exists(),
        "the run was killed before finishing"
    );

    let o = bc3_bench().arg("train").arg("--resume").arg(&run).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("resuming"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 6000);
    let evals = summary["evaluations"].as_array().unwrap();
    assert_eq!(evals.last().unwrap()[0], 6000);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn set_overrides_are_validated_and_eval_reads_the_checkpoint() {
    let dir = scratch("set");
    let cfg = config(&dir, 800, 400);
    let out = dir.join("runs");
    let o = train(
        &cfg,
        &[
            "--set",
            "agent.members=3",
            "--set",
            "agent.target_rule=redq(2)",
            "--set",
            "trainer.seed=4",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run = out.join("quick").join("sac-Pendulum-v1-s4");
    let resolved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        resolved.contains("members = 3") && resolved.contains("target_rule = \"redq(2)\""),
        "{resolved}"
    );

    let o = train(&cfg, &["--set", "agent.memebers=3"], &out);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && msg.contains("memebers") && msg.contains("quick.toml"),
        "{msg}"
    );
    let o = train(&cfg, &["--set", "agent.target_rule=median"], &out);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && msg.contains("median") && msg.contains("Grammar"),
        "{msg}"
    );

    let o = bc3_bench()
        .arg("eval")
        .arg(&run)
        .args(["--episodes", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval-checkpoint.json")).unwrap()).unwrap();
    assert_eq!(eval["step"], 800);
    assert_eq!(eval["returns"].as_array().unwrap().len(), 2);
    std::fs::remove_dir_all(dir).ok();
}

/// MKL asked for (`BC3_BLAS=mkl`) but missing (here: pointed at a missing file): the run says
/// so and how to fix it, instead of silently switching to the other kernel; `BC3_BLAS=gemm` (a
/// deliberate choice) is quiet; a `BC3_BLAS` that names no kernel is refused before the run
/// starts, naming the valid values.
#[test]
fn a_missing_mkl_is_reported_with_the_fix() {
    let dir = scratch("nomkl");
    let cfg = config(&dir, 400, 400);
    let run = |env: &[(&str, &str)], name: &str| {
        bc3_bench()
            .arg("train")
            .arg(&cfg)
            .args(["--rerun", "off", "--quiet", "--name", name, "--out"])
            .arg(dir.join("runs"))
            .envs(env.iter().copied())
            .output()
            .unwrap()
    };
    let o = run(&[("BC3_MKL", "/nonexistent/libmkl_rt.so.3"), ("BC3_BLAS", "mkl")], "a");
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("MKL not loaded (looked for /nonexistent/libmkl_rt.so.3)") && err.contains("BC3_MKL="),
        "{err}"
    );
    let o = run(&[("BC3_BLAS", "gemm")], "b");
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("MKL not loaded"));
    let o = run(&[("BC3_BLAS", "openblas")], "c");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("BC3_BLAS=\"openblas\" names no matrix-product kernel") && err.contains("BC3_BLAS=mkl"),
        "{err}"
    );
    assert!(
        !dir.join("runs").join("c").exists(),
        "refused before the run directory is made"
    );
}
