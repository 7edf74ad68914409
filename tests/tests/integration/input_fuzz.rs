//! Fuzzing what users and disks hand to bc3: mutated config files never panic the parser or the
//! range checks, and damaged checkpoints (random bit flips, truncations) are refused with an
//! error, never loaded and never a panic.

use bc3_agents::{AgentBuilder, AgentConfig, Checkpoint, MemorySink, RunConfig, Trainer, TrainerConfig};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};
use proptest::prelude::*;

fn shipped_configs() -> Vec<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut texts = Vec::new();
    for dir in ["quick", "paper", "controlled"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                texts.push(std::fs::read_to_string(path).unwrap());
            }
        }
    }
    texts.sort();
    texts
}

/// An edit of a config text: replace a value after `=` on line `line`, or splice raw text in.
#[derive(Debug, Clone)]
enum Edit {
    Value { line: usize, value: String },
    Splice { at: usize, text: String },
    Cut { at: usize, len: usize },
}

fn edit() -> impl Strategy<Value = Edit> {
    let value = prop_oneof![
        "-?[0-9]{1,4}(\\.[0-9]{0,3})?(e-?[0-9])?",
        "\"[a-z()0-9,.\\-]{0,12}\"",
        "\\[[0-9, ]{0,10}\\]",
        "(nan|inf|-inf|true|false|0|-0.0|1e309)",
        "\\{ mode = \"(fixed|learned)\"(, alpha = -?[0-9.]{1,4})?(, initial = [0-9.]{1,3})? \\}",
        any::<String>(),
    ];
    prop_oneof![
        (0usize..60, value).prop_map(|(line, value)| Edit::Value { line, value }),
        (0usize..3000, "[\\[\\]=\"a-z0-9_.\n ]{0,12}").prop_map(|(at, text)| Edit::Splice { at, text }),
        (0usize..3000, 0usize..40).prop_map(|(at, len)| Edit::Cut { at, len }),
    ]
}

fn apply(text: &str, e: &Edit) -> String {
    match e {
        Edit::Value { line, value } => text
            .lines()
            .enumerate()
            .map(|(i, l)| match l.split_once('=') {
                Some((key, _)) if i == line % text.lines().count().max(1) => format!("{key}= {value}"),
                _ => l.to_owned(),
            })
            .collect::<Vec<_>>()
            .join("\n"),
        Edit::Splice { at, text: t } => {
            let at = floor_char(text, *at);
            format!("{}{t}{}", &text[..at], &text[at..])
        }
        Edit::Cut { at, len } => {
            let a = floor_char(text, *at);
            let b = floor_char(text, a + len);
            format!("{}{}", &text[..a], &text[b..])
        }
    }
}

fn floor_char(s: &str, i: usize) -> usize {
    let mut i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_configs_parse_or_error_never_panic(pick in 0usize..1000, edits in proptest::collection::vec(edit(), 1..4)) {
        let configs = shipped_configs();
        let mut text = configs[pick % configs.len()].clone();
        for e in &edits {
            text = apply(&text, e);
        }
        if let Ok(run) = toml::from_str::<RunConfig>(&text) {
            // The range checks name a key on every refusal.
            if let Err(e) = run.validate() {
                prop_assert!(e.contains("agent.") || e.contains("trainer."), "{}", e);
            }
        }
    }
}

/// A real checkpoint of a short SAC run on Pendulum (with bias states in the buffer).
fn real_checkpoint() -> Vec<u8> {
    let device = device_by_name("flex").unwrap();
    let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let mut agent = AgentBuilder::new(AgentConfig {
        hidden: vec![8],
        batch_size: 16,
        ..AgentConfig::sac()
    })
    .build(3, &space, 5, &device)
    .unwrap();
    let config = TrainerConfig {
        total_steps: 120,
        learning_starts: 60,
        eval_every: 0,
        buffer_capacity: 200,
        keep_states: true,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    };
    let mut trainer = Trainer::new(config, agent.as_mut(), env.as_mut(), eval_env.as_mut());
    trainer.run_until(120, &mut MemorySink::default()).unwrap();
    let path = std::env::temp_dir().join(format!("bc3-fuzz-ckpt-{}.bc3", std::process::id()));
    trainer.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(path).ok();
    bytes
}

#[test]
fn damaged_checkpoints_are_refused_never_loaded_never_a_panic() {
    let good = real_checkpoint();
    let path = std::env::temp_dir().join(format!("bc3-fuzz-damaged-{}.bc3", std::process::id()));
    std::fs::write(&path, &good).unwrap();
    assert!(Checkpoint::load(&path).is_ok(), "the undamaged checkpoint must load");
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases: 1500,
        failure_persistence: None,
        ..ProptestConfig::default()
    });
    let n = good.len();
    let damage = prop_oneof![
        // 1-8 bit flips anywhere (header, length, checksum, payload).
        proptest::collection::vec((0..n, 0u8..8), 1..9).prop_map(|flips| (flips, None)),
        // A truncation, possibly with flips.
        (proptest::collection::vec((0..n, 0u8..8), 0..3), 0..n).prop_map(|(flips, len)| (flips, Some(len))),
    ];
    runner
        .run(&damage, |(flips, len)| {
            let mut bytes = good.clone();
            for (i, bit) in &flips {
                bytes[*i] ^= 1 << bit;
            }
            if let Some(len) = len {
                bytes.truncate(len);
            }
            if bytes == good {
                return Ok(()); // two flips of the same bit cancel
            }
            std::fs::write(&path, &bytes).unwrap();
            let result = Checkpoint::load(&path);
            prop_assert!(result.is_err(), "a damaged checkpoint loaded ({flips:?}, {len:?})");
            let msg = result.err().map(|e| e.to_string()).unwrap_or_default();
            prop_assert!(msg.contains(&path.display().to_string()), "{}", msg);
            Ok(())
        })
        .unwrap();
    std::fs::remove_file(path).ok();
}
