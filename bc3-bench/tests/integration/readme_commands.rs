//! Every command line of the README's `sh` blocks runs as printed, at fewer env steps, in a
//! scratch copy of the checkout's `configs/` and `results/`, and prints or writes what the
//! README says it does. A README line this test does not know fails it: a new command gets a
//! case here (or a stated reason why this test cannot run it).

use std::fs;
use std::path::Path;
use std::process::Command;

use crate::common::{bc3_bench, bootstrap_venv, ok, root, scratch};

/// Env steps of every training the README's commands start here (the sweeps' cells too).
const STEPS: &str = "300";

/// The command lines of the README's ```sh blocks, without their trailing comments.
fn readme_command_lines() -> Vec<String> {
    let text = fs::read_to_string(root().join("README.md")).unwrap();
    let mut lines = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        if line.starts_with("```") {
            inside = !inside && line.trim() == "```sh";
            continue;
        }
        if inside {
            let command = line.split("  #").next().unwrap_or("").trim();
            if !command.is_empty() {
                lines.push(command.to_owned());
            }
        }
    }
    lines
}

/// Copies `from` into `to` recursively.
fn copy_tree(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// Every sweep file under `dir` made short: `steps` cells of one evaluation episode.
fn shorten_sweeps(dir: &Path) {
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            shorten_sweeps(&path);
            continue;
        }
        let mut sweep: toml::Table = toml::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
        sweep.insert("steps".into(), toml::Value::Integer(STEPS.parse().unwrap()));
        let set = sweep
            .entry("set")
            .or_insert_with(|| toml::Value::Array(Vec::new()))
            .as_array_mut()
            .unwrap();
        for item in [format!("trainer.eval_every={STEPS}"), "trainer.eval_episodes=1".into()] {
            set.push(toml::Value::String(item));
        }
        fs::write(&path, toml::to_string(&sweep).unwrap()).unwrap();
    }
}

/// `train` arguments at [`STEPS`] env steps (`--steps N` replaced or added); a resume goes 100
/// steps past the run it continues.
fn short_train(args: &[&str]) -> Vec<String> {
    let steps = if args.contains(&"--resume") { "400" } else { STEPS };
    let mut out: Vec<String> = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if *a == "--steps" {
            it.next();
            continue;
        }
        out.push((*a).to_owned());
    }
    out.extend(["--steps".into(), steps.into(), "--quiet".into()]);
    out
}

/// Runs `bc3-bench ARGS` in `dir`, returning its output (it must succeed).
fn cli(dir: &Path, args: &[String]) -> String {
    ok(&bc3_bench().current_dir(dir).args(args).output().unwrap())
}

#[test]
fn every_readme_command_runs_at_reduced_steps() {
    let dir = scratch("readme-commands");
    copy_tree(&root().join("configs"), &dir.join("configs"));
    shorten_sweeps(&dir.join("configs/sweeps"));
    copy_tree(&root().join("results"), &dir.join("results"));
    fs::create_dir_all(dir.join("docs")).unwrap();
    fs::create_dir_all(dir.join("scripts")).unwrap();
    for script in ["collect_results.sh", "rewrite_bias_csv.py"] {
        fs::copy(root().join("scripts").join(script), dir.join("scripts").join(script)).unwrap();
    }
    let lines = readme_command_lines();
    assert!(lines.len() >= 15, "only {} README command lines found", lines.len());
    for line in &lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            // The test command: CI runs it (.ci/run), this test is part of it.
            ["scripts/test.sh"] | ["scripts/test.sh", "--gpu"] => {}
            // `scripts/run.sh` alone: its two commands (scripts/run.sh), at reduced steps.
            ["scripts/run.sh"] => {
                let train = [
                    "train",
                    "configs/paper/bc3-hopper.toml",
                    "--name",
                    "readme",
                    "--force",
                    "--set",
                    "trainer.video_every=5000",
                ];
                let out = cli(&dir, &short_train(&train));
                assert!(out.contains("final evaluation return"), "{out}");
                let run = dir.join("runs/readme/bc3-Hopper-v5-s0");
                for f in [
                    "config.toml",
                    "eval.csv",
                    "episodes.csv",
                    "metrics.csv",
                    "checkpoints/last.bc3",
                    "summary.json",
                    "run.rrd",
                ] {
                    assert!(run.join(f).is_file(), "run.sh's run lacks {f}");
                }
                let plot = ["plot", "runs/readme", "--out", "runs/readme/figure"].map(String::from);
                cli(&dir, &plot);
                for f in ["figure.png", "figure.svg", "figure.md"] {
                    assert!(dir.join("runs/readme").join(f).is_file(), "run.sh's plot lacks {f}");
                }
            }
            ["scripts/run.sh", "train", rest @ ..] => {
                // `--rerun spawn` starts a viewer, which a test machine has not: `save` writes
                // the same recording.
                let rest: Vec<&str> = rest.iter().map(|a| if *a == "spawn" { "save" } else { a }).collect();
                let mut args = vec!["train"];
                // The --rerun line trains the config an earlier line trained: a user would add
                // --force (or --name) to start it again, as the error says.
                if rest.contains(&"--rerun") {
                    args.push("--force");
                }
                args.extend(rest);
                let out = cli(&dir, &short_train(&args));
                assert!(out.contains("final evaluation return"), "{line}: {out}");
            }
            ["scripts/run.sh", "sweep", file, "--slurm", script, "&&", "sbatch", _] => {
                // The SLURM test (slurm::) submits such a script to a real SLURM.
                cli(&dir, &["sweep", file, "--slurm", script].map(String::from));
                let text = fs::read_to_string(dir.join(script)).unwrap();
                assert!(text.contains("#SBATCH --array"), "{text}");
            }
            ["scripts/run.sh", "sweep", file, "--list"] => {
                let out = cli(&dir, &["sweep", file, "--list"].map(String::from));
                assert!(out.contains("bc3-Hopper-v5-s0"), "{out}");
            }
            ["scripts/run.sh", "sweep", file, "--jobs", jobs] => {
                let out = cli(&dir, &["sweep", file, "--jobs", jobs].map(String::from));
                let sweep: toml::Table = toml::from_str(&fs::read_to_string(dir.join(file)).unwrap()).unwrap();
                let cells = sweep["configs"].as_array().unwrap().len() * sweep["seeds"].as_array().unwrap().len();
                let finished = out.lines().filter(|l| l.starts_with("finished ")).count();
                assert_eq!(finished, cells, "{line}: {out}");
            }
            ["scripts/run.sh", "plot", runs, "--out", out] => {
                cli(&dir, &["plot", runs, "--out", out].map(String::from));
                for ext in ["png", "svg", "md"] {
                    assert!(dir.join(format!("{out}.{ext}")).is_file(), "{line}: no .{ext}");
                }
            }
            ["scripts/run.sh", "report", results, "--out", page] => {
                cli(&dir, &["report", results, "--out", page].map(String::from));
                let text = fs::read_to_string(dir.join(page)).unwrap();
                assert!(text.contains("Figure 1") || text.contains("# "), "{text}");
            }
            ["scripts/run.sh", "theory", "--out", out] => {
                // The full run takes minutes: fewer seeds and steps, same command.
                let args = [
                    "theory",
                    "--out",
                    out,
                    "--seeds",
                    "16",
                    "--bias-steps",
                    "200",
                    "--convergence-steps",
                    "400",
                ];
                cli(&dir, &args.map(String::from));
                assert!(
                    dir.join(out).read_dir().unwrap().next().is_some(),
                    "{line}: nothing written"
                );
            }
            ["scripts/collect_results.sh", sweep] => {
                let out = Command::new("bash")
                    .arg(dir.join("scripts/collect_results.sh"))
                    .arg(sweep)
                    .current_dir(&dir)
                    .env("BC3_BIN", env!("CARGO_BIN_EXE_bc3-bench"))
                    .output()
                    .unwrap();
                let out = ok(&out);
                assert!(out.contains(&format!("collected results/{sweep}/")), "{out}");
            }
            [viewer, rrd] if viewer.ends_with("rerun-venv/bin/rerun") => {
                // The viewer is a window; its CLI checks the file the window would open.
                if let Some(bin) = bootstrap_venv("rerun") {
                    let out = Command::new(bin.join("rerun"))
                        .args(["rrd", "verify"])
                        .arg(dir.join(rrd))
                        .output()
                        .unwrap();
                    ok(&out);
                }
            }
            // The GPU build: the GPU stage of the test command trains on wgpu (gpu_train).
            ["cargo", "run", "--release", "--features", "bc3-core/wgpu", ..] => {}
            _ => panic!("README command line this test does not know: {line}"),
        }
    }
    fs::remove_dir_all(&dir).ok();
}
