//! `examples/train_bc3.rs` (the README's single-file walk-through) runs to the end: a short
//! run, its checkpoint, a resume from it, and the summary. `cargo test` builds the examples
//! before running any test.

use std::process::Command;

#[test]
fn the_train_bc3_example_trains_checkpoints_and_resumes() {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/<this test> -> target/<profile>/examples/train_bc3
    let example = exe
        .parent()
        .and_then(|d| d.parent())
        .unwrap()
        .join("examples")
        .join("train_bc3");
    assert!(
        example.is_file(),
        "{} is missing: build it with `cargo build --release --examples` (a plain `cargo test` does)",
        example.display()
    );
    let dir = std::env::temp_dir().join(format!("bc3-example-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let checkpoint = dir.join("hopper.bc3");
    let out = Command::new(&example).arg("1200").arg(&checkpoint).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("step   1000: evaluation return"), "{stdout}");
    assert!(stdout.contains("checkpoint of step 600"), "{stdout}");
    // 1000 warm-up steps, then one update per step.
    assert!(stdout.contains("done: 1200 env steps, 200 updates"), "{stdout}");
    assert!(checkpoint.is_file());
    std::fs::remove_dir_all(&dir).ok();
}
