//! A user's rule from TOML to checkpoint: the `user_rule` example binary (the `bc3-bench` command
//! line with `median` and `quantile(P)` registered) trains with its rule named by `--set` and by a
//! sweep's `set`; the run's `config.toml` and checkpoint carry the rule; a resume under another
//! rule is refused with both names; the stock binary refuses the name, listing what it knows; bad
//! parameters are refused by the rule's own factory.

use std::path::PathBuf;
use std::process::Command;

use crate::common::{bc3_bench, failed, ok, root, scratch};

/// The example binary `cargo test` built beside this test (`target/<profile>/examples/`).
fn user_rule() -> Command {
    let exe = std::env::current_exe().expect("test binary");
    let example: PathBuf = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .join("examples")
        .join("user_rule");
    assert!(
        example.is_file(),
        "{} is missing: `cargo test` builds examples (or `cargo build --release --examples`)",
        example.display()
    );
    let mut c = Command::new(example);
    c.env("RUST_BACKTRACE", "0");
    c
}

/// `binary train --resume run --steps 800`.
fn resume(mut binary: Command, run: &std::path::Path) -> std::process::Output {
    binary
        .arg("train")
        .arg("--resume")
        .arg(run)
        .args(["--steps", "800", "--quiet"])
        .output()
        .unwrap()
}

/// The quick BC3 preset cut to a few hundred updates, with `rule` as its target rule.
const SHORT: [&str; 10] = [
    "--steps",
    "700",
    "--set",
    "trainer.learning_starts=500",
    "--set",
    "trainer.eval_every=350",
    "--set",
    "agent.hidden=[16, 16]",
    "--set",
    "agent.batch_size=32",
];

#[test]
fn a_registered_rule_trains_from_set_and_sweep_and_its_name_is_kept_and_checked() {
    let dir = scratch("user-rule");
    let config = root().join("configs/quick/bc3-pendulum.toml");
    let out = dir.join("runs");
    let text = ok(&user_rule()
        .arg("train")
        .arg(&config)
        .args(SHORT)
        .args(["--set", "agent.target_rule=quantile(0.25)", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(text.contains("final evaluation return"), "{text}");
    let run = out.join("bc3-pendulum").join("bc3-Pendulum-v1-s1");
    let written = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(written.contains("target_rule = \"quantile(0.25)\""), "{written}");
    // Reading the checkpoint here needs the name registered in this process too (its config
    // holds the rule's name, which only a binary that registers it can parse).
    let _ = bc3_core::rule_registry::register_rule(
        "quantile",
        std::sync::Arc::new(|_: &[f64]| Ok(Box::new(bc3_core::AggregateRule::Min) as Box<dyn bc3_core::Aggregate>)),
    );
    let checkpoint = bc3_agents::Checkpoint::load(&run.join("checkpoints/last.bc3")).unwrap();
    assert_eq!(
        checkpoint.agent.rules.get("target").map(String::as_str),
        Some("quantile(0.25)")
    );

    // The stock binary does not know the rule: its refusal names it and the way to add one.
    let refused = failed(&resume(bc3_bench(), &run));
    assert!(
        refused.contains("unknown rule 'quantile'") && refused.contains("with_rule"),
        "{refused}"
    );

    // Another rule under the run's config: the resume is refused with both names.
    let edited = written.replace("target_rule = \"quantile(0.25)\"", "target_rule = \"quantile(0.75)\"");
    std::fs::write(run.join("config.toml"), edited).unwrap();
    let refused = failed(&resume(user_rule(), &run));
    assert!(
        refused.contains("quantile(0.25)") && refused.contains("quantile(0.75)"),
        "{refused}"
    );
    std::fs::write(run.join("config.toml"), &written).unwrap();
    // The rule it was written with: the resume goes on to step 800.
    ok(&resume(user_rule(), &run));
    let eval = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    assert!(eval.lines().any(|l| l.starts_with("700,")), "{eval}");

    // The factory's own check.
    let refused = failed(
        &user_rule()
            .arg("train")
            .arg(&config)
            .args(SHORT)
            .args(["--set", "agent.target_rule=quantile(2)", "--out"])
            .arg(dir.join("bad"))
            .output()
            .unwrap(),
    );
    assert!(
        refused.contains("quantile takes one parameter P in [0, 1]"),
        "{refused}"
    );

    // A sweep whose `set` names the rule: its cells run the same binary.
    let sweep = dir.join("median.toml");
    std::fs::write(
        &sweep,
        format!(
            "name = \"median\"\nseeds = [2]\nconfigs = [\"{}\"]\nsteps = 700\n\
             set = [\"agent.target_rule=median\", \"trainer.learning_starts=500\", \"trainer.eval_every=350\", \
             \"agent.hidden=[16, 16]\", \"agent.batch_size=32\"]\n",
            config.display()
        ),
    )
    .unwrap();
    let text = ok(&user_rule()
        .arg("sweep")
        .arg(&sweep)
        .args(["--jobs", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(text.contains("1 cells, 0 finished, 1 to run"), "{text}");
    let cell = out.join("median").join("bc3-Pendulum-v1-s2");
    assert!(cell.join("summary.json").is_file(), "{text}");
    let written = std::fs::read_to_string(cell.join("config.toml")).unwrap();
    assert!(written.contains("target_rule = \"median\""), "{written}");
    std::fs::remove_dir_all(&dir).ok();
}
