//! Nothing lost: a run killed at any moment (SIGKILL) and resumed, or stopped by SIGTERM /
//! SIGUSR1 and resumed, ends with run files equal to an uninterrupted run's, byte for byte;
//! a failed write names the file and leaves the last good checkpoint loadable; one run
//! directory takes one writer; out-of-range settings are refused before anything is written.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::common::{bc3_bench, scratch};

const STEPS: &str = "2400";

/// A small SAC-Pendulum run that checkpoints often and measures bias twice: every phase of
/// the loop (warm-up, updates, evaluation, bias rollouts, checkpoint writes) happens within a
/// few seconds.
fn train_args(out: &Path) -> Vec<String> {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/sac-pendulum.toml");
    let mut args: Vec<String> = vec!["train".into(), config.display().to_string()];
    for set in [
        "agent.hidden=[32, 32]",
        "agent.batch_size=64",
        "trainer.learning_starts=400",
        "trainer.eval_every=400",
        "trainer.eval_episodes=2",
        "trainer.checkpoint_every=300",
        "trainer.bias_every=1200",
        "trainer.bias.pairs=16",
        "trainer.bias.rollouts=2",
        "trainer.bias.threads=1",
    ] {
        args.extend(["--set".into(), set.into()]);
    }
    args.extend(
        ["--steps", STEPS, "--rerun", "off", "--quiet", "--name", "p", "--out"]
            .iter()
            .map(|s| s.to_string()),
    );
    args.push(out.display().to_string());
    args
}

fn run_dir(out: &Path) -> PathBuf {
    out.join("p").join("sac-Pendulum-v1-s1")
}

fn resume(out: &Path) -> Output {
    bc3_bench()
        .args(["train", "--quiet", "--rerun", "off", "--steps", STEPS, "--resume"])
        .arg(run_dir(out))
        .output()
        .unwrap()
}

/// Every run file, with bias.csv's wall-clock `seconds` column blanked (the one value that
/// differs between two identical runs).
fn files(dir: &Path) -> Vec<(String, String)> {
    ["metrics.csv", "episodes.csv", "eval.csv", "bias.csv", "bias-pairs.csv"]
        .iter()
        .map(|name| {
            let text = std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            let text = if *name == "bias.csv" {
                text.lines()
                    .map(|l| l.rsplit_once(',').map_or(l.to_owned(), |(head, _)| head.to_owned()))
                    .collect::<Vec<_>>()
                    .join("\n")
            } else {
                text
            };
            (name.to_string(), text)
        })
        .collect()
}

/// The uninterrupted run's files (`tag`: a directory of its own, tests run in parallel).
fn reference(tag: &str) -> Vec<(String, String)> {
    let out = scratch(&format!("reference-{tag}"));
    let o = bc3_bench().args(train_args(&out)).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = files(&run_dir(&out));
    std::fs::remove_dir_all(out).ok();
    f
}

fn assert_same(got: &[(String, String)], want: &[(String, String)], what: &str) {
    for ((name, g), (_, w)) in got.iter().zip(want) {
        assert!(g == w, "{what}: {name} differs from the uninterrupted run's");
    }
}

/// Resumes until the run finishes (restarting it when it was killed before its first
/// checkpoint, as a sweep does), then checks the files, the checkpoint and summary.json.
fn finish_and_check(out: &Path, want: &[(String, String)], what: &str) {
    let dir = run_dir(out);
    if dir.join("checkpoints/last.bc3").is_file() {
        let o = resume(out);
        assert!(
            o.status.success(),
            "{what}: resume failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    } else {
        let mut args = train_args(out);
        args.push("--force".into());
        let o = bc3_bench().args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{what}: restart failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert_same(&files(&dir), want, what);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 2400, "{what}");
    assert_compute_chains(&summary, what);
    // The checkpoint loads: `eval` reads it.
    let o = bc3_bench()
        .arg("eval")
        .arg(&dir)
        .args(["--episodes", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{what}: {}", String::from_utf8_lossy(&o.stderr));
}

/// The metered compute of a finished run: parts that chain from step 0 to its last step (each
/// resume starts at the step its checkpoint reached), each timed, summing to its core-hours.
fn assert_compute_chains(summary: &serde_json::Value, what: &str) -> usize {
    let compute = &summary["compute"];
    let parts = compute["parts"]
        .as_array()
        .unwrap_or_else(|| panic!("{what}: no compute parts in {summary}"));
    assert!(!parts.is_empty(), "{what}");
    let mut at = 0;
    let mut hours = 0.0;
    for p in parts {
        assert_eq!(p["from_step"].as_u64(), Some(at), "{what}: {compute}");
        at = p["to_step"].as_u64().unwrap();
        let (seconds, threads) = (p["seconds"].as_f64().unwrap(), p["threads"].as_f64().unwrap());
        assert!(seconds > 0.0 && threads >= 1.0, "{what}: {compute}");
        hours += seconds * threads / 3600.0;
    }
    assert_eq!(at, 2400, "{what}: {compute}");
    let recorded = compute["core_hours"].as_f64().unwrap();
    assert!((recorded - hours).abs() < 1e-9, "{what}: {recorded} vs {hours}");
    parts.len()
}

fn spawn(out: &Path) -> Child {
    bc3_bench()
        .args(train_args(out))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn sigkill_at_twenty_random_moments_then_resume_gives_the_uninterrupted_files() {
    let want = reference("kill");
    // How long an uninterrupted run takes here, to spread the kills over all of it.
    let out = scratch("timing");
    let t0 = Instant::now();
    assert!(bc3_bench().args(train_args(&out)).output().unwrap().status.success());
    let span = t0.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&out).ok();

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    for k in 0..20 {
        let out = scratch(&format!("kill{k}"));
        let mut child = spawn(&out);
        // Kill once, or twice in a row for every fourth case (a kill during the resume).
        let kills = if k % 4 == 3 { 2 } else { 1 };
        for round in 0..kills {
            let at = rng.random_range(0.05..0.95) * span;
            std::thread::sleep(Duration::from_secs_f64(at));
            child.kill().ok();
            child.wait().unwrap();
            if round + 1 < kills && run_dir(&out).join("checkpoints/last.bc3").is_file() {
                child = bc3_bench()
                    .args(["train", "--quiet", "--rerun", "off", "--resume"])
                    .arg(run_dir(&out))
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap();
            }
        }
        finish_and_check(&out, &want, &format!("kill {k}"));
        std::fs::remove_dir_all(out).ok();
    }
}

#[test]
fn sigterm_and_sigusr1_checkpoint_exit_75_and_resume_equal() {
    let want = reference("signal");
    let mut stopped = 0;
    for (name, signal) in [
        ("sigterm", libc::SIGTERM),
        ("sigusr1", libc::SIGUSR1),
        ("sigint", libc::SIGINT),
    ] {
        let out = scratch(name);
        let child = spawn(&out);
        // Wait until training is under way (the first checkpoint exists), then signal.
        let t0 = Instant::now();
        while !run_dir(&out).join("checkpoints/last.bc3").is_file() && t0.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(20));
        }
        // SAFETY: kill(2) on our own child's PID.
        unsafe {
            libc::kill(child.id() as libc::pid_t, signal);
        }
        let o = child.wait_with_output().unwrap();
        let msg = String::from_utf8_lossy(&o.stderr);
        if o.status.success() {
            // The run had already finished: nothing to stop.
            continue;
        }
        assert_eq!(o.status.code(), Some(75), "{name}: {msg}");
        stopped += 1;
        assert!(msg.contains("resume with: bc3-bench train --resume"), "{name}: {msg}");
        let summary = run_dir(&out).join("summary.json");
        assert!(!summary.exists(), "{name}: a stopped run must not look finished");
        finish_and_check(&out, &want, name);
        // The stopped process's part and the resumed one's are both counted.
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        assert_eq!(assert_compute_chains(&summary, name), 2, "{name}");
        std::fs::remove_dir_all(out).ok();
    }
    assert!(
        stopped >= 2,
        "only {stopped} of 3 signalled runs were still running to be stopped"
    );
}

#[test]
fn a_failed_checkpoint_write_names_the_file_and_keeps_the_last_good_checkpoint() {
    let out = scratch("fsize");
    // First part of the run, with its checkpoint.
    let mut args = train_args(&out);
    let steps = args.iter().position(|a| a == "--steps").unwrap() + 1;
    args[steps] = "900".into();
    assert!(bc3_bench().args(&args).output().unwrap().status.success());
    let ckpt = run_dir(&out).join("checkpoints/last.bc3");
    let good = std::fs::read(&ckpt).unwrap();
    // Continue with a file-size limit below the checkpoint's size: its next write fails.
    let limit = (good.len() / 2) as libc::rlim_t;
    let mut cmd = bc3_bench();
    cmd.args(["train", "--quiet", "--rerun", "off", "--steps", "2400", "--resume"])
        .arg(run_dir(&out));
    // SAFETY: only async-signal-safe calls (setrlimit, signal) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
            // Without this, exceeding the limit kills the process (SIGXFSZ) instead of failing the write.
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let o = cmd.output().unwrap();
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the write should have failed: {msg}");
    assert!(msg.contains("last.bc3"), "the error must name the file: {msg}");
    // The last good checkpoint is untouched and still loads.
    assert_eq!(std::fs::read(&ckpt).unwrap(), good);
    let o = bc3_bench()
        .arg("eval")
        .arg(run_dir(&out))
        .args(["--episodes", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // And the run continues from it to the uninterrupted result.
    let want = reference("fsize");
    finish_and_check(&out, &want, "after a failed write");
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn a_second_writer_is_refused_naming_the_first() {
    let out = scratch("lock");
    let mut first = spawn(&out);
    let t0 = Instant::now();
    while !run_dir(&out).join(".lock").is_file() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = resume(&out);
    let msg = String::from_utf8_lossy(&o.stderr);
    let finished_first = first.try_wait().unwrap().is_some();
    if !finished_first {
        assert!(!o.status.success(), "{msg}");
        assert!(
            msg.contains("in use by another bc3 process") && msg.contains(&format!("PID {}", first.id())),
            "{msg}"
        );
        let mut args = train_args(&out);
        args.push("--force".into());
        let o = bc3_bench().args(args).output().unwrap();
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("in use"));
    }
    first.kill().ok();
    first.wait().unwrap();
    // A lock left by a dead process does not block.
    if run_dir(&out).join("checkpoints/last.bc3").is_file() {
        let o = resume(&out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn out_of_range_settings_are_refused_before_anything_is_written() {
    let out = scratch("ranges");
    for (set, needle) in [
        (
            "trainer.buffer_capacity=10",
            "trainer.buffer_capacity = 10 is smaller than agent.batch_size",
        ),
        ("trainer.total_steps=0", "trainer.total_steps = 0"),
        ("agent.critic_lr=-1", "agent.critic_lr = -1"),
        ("agent.gamma=1.5", "agent.gamma = 1.5"),
        ("trainer.gradient_steps=0", "trainer.gradient_steps = 0"),
        ("agent.temperature.initial=0", "agent.temperature.initial = 0"),
    ] {
        let mut args = train_args(&out);
        let steps = args.iter().position(|a| a == "--steps").unwrap();
        args.drain(steps..steps + 2);
        args.extend(["--set".into(), set.into()]);
        let o = bc3_bench().args(&args).output().unwrap();
        let msg = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && msg.contains(needle), "{set}: {msg}");
        assert!(!run_dir(&out).exists(), "{set}: a run directory was written");
    }
    let mut args = train_args(&out);
    let steps = args.iter().position(|a| a == "--steps").unwrap() + 1;
    args[steps] = "0".into();
    let o = bc3_bench().args(&args).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("trainer.total_steps = 0"));
    assert!(!run_dir(&out).exists(), "--steps 0 wrote a run directory");
    // No update at all is legal but warned about.
    let mut args = train_args(&out);
    args[steps] = "300".into();
    let o = bc3_bench().args(&args).output().unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no gradient update will run"));
    std::fs::remove_dir_all(out).ok();
}
