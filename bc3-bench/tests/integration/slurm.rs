//! `sweep --slurm` on a real single-node SLURM (`scripts/slurm_local.sh start` sets it up and
//! exports SLURM_CONF; `scripts/test.sh` does so and sets BC3_REQUIRE_SLURM=1): a 2-cell array
//! runs to completion through `sbatch`, and a cell sent USR1 (what `--signal` delivers before a
//! time limit) checkpoints, requeues itself and resumes to the end.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{bc3_bench, scratch};

/// Whether a SLURM controller answers; panics instead of skipping when BC3_REQUIRE_SLURM=1.
fn slurm_available() -> bool {
    let ok = std::env::var_os("SLURM_CONF").is_some()
        && Command::new("sinfo")
            .args(["-h", "-o", "%t"])
            .output()
            .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("idle"));
    if !ok && std::env::var_os("BC3_REQUIRE_SLURM").is_some() {
        panic!(
            "BC3_REQUIRE_SLURM is set but no idle SLURM node answers: run `eval \"$(scripts/slurm_local.sh start)\"`"
        );
    }
    if !ok {
        eprintln!("skipping: no SLURM (run `eval \"$(scripts/slurm_local.sh start)\"` to test against a local one)");
    }
    ok
}

fn sweep_file(dir: &Path, seeds: &str, steps: u64) -> PathBuf {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/sac-pendulum.toml");
    let text = format!(
        "name = \"slurm\"\nseeds = [{seeds}]\nconfigs = [\"{}\"]\nsteps = {steps}\n\
         set = [\"agent.hidden=[32, 32]\", \"agent.batch_size=64\", \"trainer.learning_starts=300\", \
         \"trainer.eval_every=500\", \"trainer.eval_episodes=2\", \"trainer.checkpoint_every=250\"]\n",
        config.display()
    );
    let path = dir.join("sweep.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Writes the array script and submits it; returns the job id.
fn submit(dir: &Path, sweep: &Path) -> String {
    let script = dir.join("sweep.sbatch");
    let o = bc3_bench()
        .arg("sweep")
        .arg(sweep)
        .arg("--slurm")
        .arg(&script)
        .arg("--out")
        .arg(dir.join("runs"))
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new("sbatch").arg("--parsable").arg(&script).output().unwrap();
    assert!(o.status.success(), "sbatch: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_owned()
}

/// Waits until SLURM lists no task of `job` (finished, failed or cancelled).
fn wait_gone(job: &str, limit: Duration) {
    let t0 = Instant::now();
    loop {
        let o = Command::new("squeue").args(["-h", "-j", job]).output().unwrap();
        if String::from_utf8_lossy(&o.stdout).trim().is_empty() {
            return;
        }
        assert!(t0.elapsed() < limit, "job {job} still queued after {limit:?}");
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn steps_done(run: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(run.join("summary.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["steps"].as_u64()
}

fn logs(dir: &Path) -> String {
    let mut all = String::new();
    if let Ok(entries) = std::fs::read_dir(dir.join("runs/slurm/logs")) {
        for e in entries.flatten() {
            all.push_str(&std::fs::read_to_string(e.path()).unwrap_or_default());
        }
    }
    all
}

#[test]
fn a_two_cell_array_runs_to_completion_and_a_signalled_cell_resumes() {
    if !slurm_available() {
        return;
    }
    // 1. Two cells through sbatch, to the end.
    let dir = scratch("array");
    let job = submit(&dir, &sweep_file(&dir, "1, 2", 1200));
    wait_gone(&job, Duration::from_secs(300));
    for seed in [1, 2] {
        let run = dir.join(format!("runs/slurm/sac-Pendulum-v1-s{seed}"));
        assert_eq!(steps_done(&run), Some(1200), "cell s{seed}: {}", logs(&dir));
    }

    // 2. USR1 to a running cell's batch shell: it checkpoints, exits 75, requeues and resumes.
    let dir = scratch("signal");
    let job = submit(&dir, &sweep_file(&dir, "3", 4000));
    let run = dir.join("runs/slurm/sac-Pendulum-v1-s3");
    let t0 = Instant::now();
    while !run.join("checkpoints/last.bc3").is_file() {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint: {}", logs(&dir));
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = Command::new("scancel")
        .args(["--signal=USR1", "--batch"])
        .arg(format!("{job}_0"))
        .output()
        .unwrap();
    assert!(o.status.success(), "scancel: {}", String::from_utf8_lossy(&o.stderr));
    wait_gone(&job, Duration::from_secs(400));
    let log = logs(&dir);
    assert_eq!(steps_done(&run), Some(4000), "the signalled cell did not finish: {log}");
    assert!(log.contains("stopped by a signal"), "no stop in the log: {log}");
    assert!(log.contains("resuming"), "no resume in the log: {log}");
}
