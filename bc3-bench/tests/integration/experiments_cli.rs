//! `sweep`, `plot`, `bias` and the Rerun recording, end to end through the binary: a small grid
//! run with two jobs (finished cells skipped on the second call), the SLURM script running a
//! cell, every shipped sweep expanding, the plots and table, and a `.rrd` that the rerun CLI of
//! the same version verifies and whose scalars read back equal to the CSV files.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{bc3_bench, failed, ok, root, scratch};

/// A two-config, two-seed sweep of the quick presets, cut to a few hundred updates.
fn tiny_sweep(dir: &Path) -> PathBuf {
    let quick = root().join("configs/quick");
    let text = format!(
        "name = \"tiny\"\nseeds = [1, 2]\nconfigs = [\"{}\", \"{}\"]\nsteps = 900\n\
         set = [\"trainer.learning_starts=500\", \"trainer.eval_every=300\", \"trainer.eval_episodes=2\", \
         \"agent.hidden=[16, 16]\", \"agent.batch_size=32\"]\n",
        quick.join("sac-pendulum.toml").display(),
        quick.join("td3-pendulum.toml").display()
    );
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_sweep_runs_in_parallel_skips_finished_cells_and_writes_a_slurm_script() {
    let dir = scratch("sweep");
    let sweep = tiny_sweep(&dir);
    let out = dir.join("runs");
    let first = ok(&bc3_bench()
        .arg("sweep")
        .arg(&sweep)
        .args(["--jobs", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(first.contains("4 cells, 0 finished, 4 to run with 2 jobs"), "{first}");
    for cell in [
        "sac-Pendulum-v1-s1",
        "sac-Pendulum-v1-s2",
        "td3-Pendulum-v1-s1",
        "td3-Pendulum-v1-s2",
    ] {
        let run = out.join("tiny").join(cell);
        assert!(run.join("summary.json").is_file(), "{cell} has no summary");
        // Each of the 2 jobs got its share of the cores, and the summary says how fast it ran.
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
        let cores = std::thread::available_parallelism().unwrap().get();
        assert_eq!(summary["cores"], cores, "{cell}: {summary}");
        assert_eq!(summary["threads"], (cores / 2).max(1), "{cell}: {summary}");
        for key in ["wall_seconds", "env_steps_per_s", "updates_per_s"] {
            assert!(
                summary[key].as_f64().is_some_and(|v| v > 0.0),
                "{cell}: {key} in {summary}"
            );
        }
        let eval = std::fs::read_to_string(run.join("eval.csv")).unwrap();
        assert_eq!(eval.lines().count(), 1 + 3, "{cell}: {eval}");
        assert!(run.join("run.rrd").is_file());
    }
    let second = ok(&bc3_bench()
        .arg("sweep")
        .arg(&sweep)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    assert!(second.contains("4 cells, 4 finished, 0 to run"), "{second}");

    // The SLURM script runs the same binary on the cell its array index names.
    let script = dir.join("tiny.sbatch");
    ok(&bc3_bench()
        .arg("sweep")
        .arg(&sweep)
        .arg("--out")
        .arg(&out)
        .arg("--slurm")
        .arg(&script)
        .output()
        .unwrap());
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.starts_with("#!/bin/bash\n"), "{text}");
    assert!(text.contains("#SBATCH --array=0-3\n"), "{text}");
    assert!(text.contains("--cell \"$SLURM_ARRAY_TASK_ID\""), "{text}");
    let victim = out.join("tiny").join("td3-Pendulum-v1-s1");
    std::fs::remove_dir_all(&victim).unwrap();
    let listed = ok(&bc3_bench()
        .arg("sweep")
        .arg(&sweep)
        .arg("--out")
        .arg(&out)
        .arg("--list")
        .output()
        .unwrap());
    let index = listed
        .lines()
        .find(|l| l.contains("td3-Pendulum-v1-s1"))
        .and_then(|l| l.split('\t').next())
        .unwrap()
        .to_owned();
    assert!(
        listed.lines().filter(|l| l.ends_with("Finished")).count() == 3,
        "{listed}"
    );
    let status = Command::new("bash")
        .arg(&script)
        .env("SLURM_ARRAY_TASK_ID", &index)
        .output()
        .unwrap();
    ok(&status);
    assert!(
        victim.join("summary.json").is_file(),
        "the SLURM task did not rerun its cell"
    );

    // Plot the sweep: both formats and the table.
    let fig = dir.join("fig");
    let plotted = ok(&bc3_bench()
        .arg("plot")
        .arg(out.join("tiny"))
        .arg("--out")
        .arg(&fig)
        .output()
        .unwrap());
    let png = std::fs::read(fig.with_extension("png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{plotted}");
    let svg = std::fs::read_to_string(fig.with_extension("svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("Pendulum-v1"),
        "svg without its panel title"
    );
    assert!(
        svg.contains("sac (n=2)") && svg.contains("td3 (n=2)"),
        "svg without its legend"
    );
    let md = std::fs::read_to_string(fig.with_extension("md")).unwrap();
    assert!(md.contains("| algorithm | Pendulum-v1 |"), "{md}");
    let sac_row = md.lines().find(|l| l.starts_with("| sac |")).unwrap();
    assert!(sac_row.contains("n = 2"), "{md}");
    // Its numbers: the final evaluations of the two seeds.
    let finals: Vec<f64> = ["sac-Pendulum-v1-s1", "sac-Pendulum-v1-s2"]
        .iter()
        .map(|c| {
            let eval = std::fs::read_to_string(out.join("tiny").join(c).join("eval.csv")).unwrap();
            eval.lines().last().unwrap().split(',').nth(1).unwrap().parse().unwrap()
        })
        .collect();
    let mean = (finals[0] + finals[1]) / 2.0;
    assert!(sac_row.contains(&format!("{mean:.1} ±")), "{sac_row} vs mean {mean:.1}");
}

/// A one-cell sweep named `name` of the quick SAC preset, cut to a few hundred updates.
fn one_cell_sweep(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\nseeds = [{seed}]\nconfigs = [\"{}\"]\nsteps = 600\n\
         set = [\"trainer.learning_starts=500\", \"trainer.eval_every=300\", \"trainer.eval_episodes=1\", \
         \"agent.hidden=[16, 16]\", \"agent.batch_size=32\"]\n",
        root().join("configs/quick/sac-pendulum.toml").display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn several_sweep_files_run_as_one_queue() {
    let dir = scratch("queue");
    let (a, b) = (one_cell_sweep(&dir, "qa", 3), one_cell_sweep(&dir, "qb", 4));
    let out = dir.join("runs");
    let run = ok(&bc3_bench()
        .arg("sweep")
        .args([&a, &b])
        .args(["--jobs", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(run.contains("sweep qa: 1 cells, 0 finished, 1 to run"), "{run}");
    assert!(run.contains("sweep qb: 1 cells, 0 finished, 1 to run"), "{run}");
    assert!(
        run.contains("2 sweeps as one queue: 2 cells to run, 2 at a time"),
        "{run}"
    );
    // Each file's cells land under its own name, as when it runs alone.
    for cell in ["qa/sac-Pendulum-v1-s3", "qb/sac-Pendulum-v1-s4"] {
        assert!(out.join(cell).join("summary.json").is_file(), "{cell}: {run}");
    }
    let listed = ok(&bc3_bench()
        .arg("sweep")
        .args([&a, &b])
        .arg("--list")
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    assert!(
        listed.contains("# sweep qa (") && listed.contains("# sweep qb ("),
        "{listed}"
    );
    assert_eq!(
        listed.lines().filter(|l| l.ends_with("\tFinished")).count(),
        2,
        "{listed}"
    );
    // One grid per SLURM script and per --cell index; one directory per queue.
    let err = failed(
        &bc3_bench()
            .arg("sweep")
            .args([&a, &b])
            .args(["--cell", "0"])
            .output()
            .unwrap(),
    );
    assert!(err.contains("--slurm and --cell take one sweep file, got 2"), "{err}");
    let err = failed(
        &bc3_bench()
            .arg("sweep")
            .args([&a, &b])
            .arg("--slurm")
            .arg(dir.join("q.sbatch"))
            .output()
            .unwrap(),
    );
    assert!(err.contains("--slurm and --cell take one sweep file"), "{err}");
    assert!(!dir.join("q.sbatch").exists());
    let err = failed(&bc3_bench().arg("sweep").args([&a, &a]).arg("--list").output().unwrap());
    assert!(
        err.contains("both have the run directory") && err.contains("qa"),
        "{err}"
    );
}

#[test]
fn every_shipped_sweep_expands_and_bad_sweeps_are_refused() {
    let sweeps = root().join("configs/sweeps");
    let mut n = 0;
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in [sweeps.clone(), sweeps.join("results")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                files.push(path);
            }
        }
    }
    for path in files {
        let listed = ok(&bc3_bench()
            .arg("sweep")
            .arg(&path)
            .arg("--list")
            .arg("--out")
            .arg(scratch("list"))
            .output()
            .unwrap());
        assert!(listed.lines().count() >= 6, "{}: {listed}", path.display());
        n += 1;
    }
    assert!(n >= 6 + 2 + 3, "only {n} sweeps");
    let fig2 = ok(&bc3_bench()
        .arg("sweep")
        .arg(sweeps.join("fig2-high-dim.toml"))
        .arg("--list")
        .output()
        .unwrap());
    assert_eq!(
        fig2.lines().count(),
        3 * 4 * 5,
        "fig 2: 3 tasks x 4 algorithms x 5 seeds"
    );

    let dir = scratch("badsweep");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\nseeds = [0]\nconfigs = []\nseed = 3\n").unwrap();
    let err = failed(&bc3_bench().arg("sweep").arg(&bad).arg("--list").output().unwrap());
    assert!(err.contains("seed") && err.contains("bad.toml"), "{err}");
    std::fs::write(&bad, "name = \"x\"\nseeds = [0]\nconfigs = [\"nope.toml\"]\n").unwrap();
    let err = failed(&bc3_bench().arg("sweep").arg(&bad).arg("--list").output().unwrap());
    assert!(err.contains("nope.toml"), "{err}");
    let cfg = root().join("configs/quick/sac-pendulum.toml");
    std::fs::write(
        &bad,
        format!(
            "name = \"x\"\nseeds = [0]\nconfigs = [\"{}\"]\nset = [\"agent.membrs=3\"]\n",
            cfg.display()
        ),
    )
    .unwrap();
    let err = failed(&bc3_bench().arg("sweep").arg(&bad).arg("--list").output().unwrap());
    assert!(err.contains("membrs"), "{err}");
    let err = failed(
        &bc3_bench()
            .arg("plot")
            .arg(&dir)
            .arg("--out")
            .arg(dir.join("f"))
            .output()
            .unwrap(),
    );
    assert!(err.contains("no run directories"), "{err}");
}

#[test]
fn the_rrd_verifies_and_reads_back_equal_to_the_csv_files() {
    let Some(venv) = crate::common::bootstrap_venv("rerun") else {
        return;
    };
    let dir = scratch("rrd");
    let out = ok(&bc3_bench()
        .arg("train")
        .arg(root().join("configs/paper/sac-hopper.toml"))
        .args([
            "--steps",
            "700",
            "--set",
            "trainer.learning_starts=400",
            "--set",
            "trainer.eval_every=350",
            "--set",
            "trainer.eval_episodes=2",
            "--set",
            "trainer.video_every=700",
            "--set",
            "trainer.bias_every=700",
            "--set",
            "trainer.bias.pairs=20",
            "--set",
            "trainer.bias.rollouts=2",
            "--set",
            "agent.hidden=[16, 16]",
            "--set",
            "agent.batch_size=32",
            "--set",
            "trainer.buffer_capacity=5000",
            "--rerun",
            "connect=127.0.0.1:1",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap());
    assert!(out.contains("no viewer reachable"), "{out}");
    let run = dir.join("sac-hopper").join("sac-Hopper-v5-s0");
    let rrd = run.join("run.rrd");
    let verify = Command::new(venv.join("rerun"))
        .args(["rrd", "verify"])
        .arg(&rrd)
        .output()
        .unwrap();
    ok(&verify);
    let check = Command::new(venv.join("python"))
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rerun/check_rrd.py"))
        .arg(&run)
        .output()
        .unwrap();
    let report = ok(&check);
    let line = report.lines().find(|l| l.starts_with('{')).unwrap();
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    assert_eq!(v["eval_points"], 2, "{report}");
    // Hopper has 5 bodies (world, torso, thigh, leg, foot); one frame per step plus the reset.
    assert_eq!(v["rollout_bodies"], 5, "{report}");
    assert!(v["rollout_frames"].as_u64().unwrap() >= 2, "{report}");
    // The bias measurement landed in bias.csv too.
    let bias = std::fs::read_to_string(run.join("bias.csv")).unwrap();
    assert_eq!(bias.lines().count(), 2, "{bias}");
    assert!(bias.lines().nth(1).unwrap().starts_with("700,20,2,"), "{bias}");
}

#[test]
fn bias_on_a_checkpoint_appends_to_bias_csv_and_refuses_runs_without_states() {
    let dir = scratch("biascmd");
    let cfg = root().join("configs/quick/ddpg-pendulum.toml");
    let base = [
        "--steps",
        "600",
        "--set",
        "trainer.learning_starts=300",
        "--set",
        "trainer.eval_every=300",
        "--set",
        "trainer.eval_episodes=1",
        "--set",
        "agent.hidden=[16, 16]",
        "--rerun",
        "off",
        "--quiet",
    ];
    ok(&bc3_bench()
        .arg("train")
        .arg(&cfg)
        .args(base)
        .args(["--set", "trainer.keep_states=true", "--name", "with", "--out"])
        .arg(&dir)
        .output()
        .unwrap());
    let run = dir.join("with").join("ddpg-Pendulum-v1-s1");
    assert!(!run.join("run.rrd").exists(), "--rerun off must not record");
    let printed = ok(&bc3_bench()
        .arg("bias")
        .arg(&run)
        .args(["--pairs", "30", "--rollouts", "2"])
        .output()
        .unwrap());
    assert!(printed.contains("30 pairs x 2 rollouts"), "{printed}");
    let csv = std::fs::read_to_string(run.join("bias.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("600,30,2,"), "{csv}");
    let pairs = std::fs::read_to_string(run.join("bias-pairs.csv")).unwrap();
    assert_eq!(pairs.lines().count(), 1 + 30);
    // The plot gains the bias figure.
    ok(&bc3_bench()
        .arg("plot")
        .arg(&run)
        .arg("--out")
        .arg(dir.join("fig"))
        .output()
        .unwrap());
    assert!(dir.join("fig-bias.png").is_file() && dir.join("fig-bias.svg").is_file());

    ok(&bc3_bench()
        .arg("train")
        .arg(&cfg)
        .args(base)
        .args(["--name", "without", "--out"])
        .arg(&dir)
        .output()
        .unwrap());
    let err = failed(
        &bc3_bench()
            .arg("bias")
            .arg(dir.join("without").join("ddpg-Pendulum-v1-s1"))
            .output()
            .unwrap(),
    );
    assert!(err.contains("keep_states=true"), "{err}");
}
