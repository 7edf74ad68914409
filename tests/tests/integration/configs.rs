//! Every shipped config parses (unknown keys rejected), validates, and names a known env.

use bc3_agents::RunConfig;

#[test]
fn every_shipped_config_is_valid() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut seen = 0;
    for dir in ["quick", "paper", "ablations", "controlled"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let run = RunConfig::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
                run.agent
                    .validate()
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(
                    bc3_envs::KNOWN_IDS.contains(&run.env.as_str()),
                    "{}: env {}",
                    path.display(),
                    run.env
                );
                seen += 1;
            }
        }
    }
    assert!(seen >= 4 + 25 + 12 + 24, "only {seen} configs found");
}

#[test]
fn unknown_keys_are_rejected_with_their_name() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/quick/sac-pendulum.toml"),
    )
    .unwrap()
    .replace("batch_size = 128", "batch_size = 128\nbatchsize = 64");
    let err = toml::from_str::<RunConfig>(&text).unwrap_err().to_string();
    assert!(err.contains("batchsize"), "{err}");
}

#[test]
fn the_paper_presets_differ_only_in_the_documented_alpha() {
    let (table, text) = (load("paper/bc3-hopper.toml"), load("paper/bc3-text-alpha-hopper.toml"));
    assert_eq!(table.agent, bc3_agents::AgentConfig::bc3());
    assert_eq!(text.agent, bc3_agents::AgentConfig::bc3_text_alpha());
}

/// `configs/<rel>`, its bases resolved.
fn load(rel: &str) -> RunConfig {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(rel);
    RunConfig::from_file(&p).unwrap_or_else(|e| panic!("{e}"))
}

const TASKS: [(&str, &str); 6] = [
    ("hopper", "Hopper-v5"),
    ("walker2d", "Walker2d-v5"),
    ("halfcheetah", "HalfCheetah-v5"),
    ("ant", "Ant-v5"),
    ("humanoid", "Humanoid-v5"),
    ("humanoidstandup", "HumanoidStandup-v5"),
];

#[test]
fn every_paper_preset_is_its_algorithms_preset_on_its_task() {
    for algo in ["bc3", "sac", "td3", "ddpg"] {
        for (file, env) in TASKS {
            let run = load(&format!("paper/{algo}-{file}.toml"));
            assert_eq!(run.env, env, "paper/{algo}-{file}");
            assert_eq!(
                run.agent,
                bc3_agents::AgentConfig::preset(algo).unwrap(),
                "paper/{algo}-{file}"
            );
            assert_eq!(run.trainer.total_steps, 1_000_000);
            assert_eq!((run.trainer.eval_every, run.trainer.eval_episodes), (1000, 10));
            assert_eq!(run.trainer.buffer_capacity, 1_000_000);
        }
    }
}

#[test]
fn the_ablations_change_only_what_they_ablate() {
    for (file, env) in &TASKS[3..] {
        let paper = load(&format!("paper/bc3-{file}.toml"));
        let random_init = load(&format!("ablations/bc3-random-init-{file}.toml"));
        assert_eq!(random_init.env, *env);
        assert_eq!(random_init.agent.bagging, bc3_core::BaggingMode::Shared);
        let mut expected = paper.agent.clone();
        expected.name = "bc3-random-init".into();
        expected.bagging = bc3_core::BaggingMode::Shared;
        assert_eq!(random_init.agent, expected);
        assert_eq!(random_init.trainer, paper.trainer);
        for k in [2, 5, 7] {
            let run = load(&format!("ablations/bc3-k{k}-{file}.toml"));
            let mut expected = paper.agent.clone();
            expected.name = format!("bc3-k{k}");
            expected.members = k;
            assert_eq!(run.agent, expected);
            assert_eq!(run.trainer, paper.trainer);
        }
    }
}

/// The keys `configs/<rel>` states itself (its `base` not resolved), as `section.key`.
fn own_keys(rel: &str) -> (Option<String>, Vec<String>) {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(rel);
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let base = table.get("base").and_then(|b| b.as_str()).map(str::to_owned);
    let mut keys = Vec::new();
    for (section, value) in &table {
        match value.as_table() {
            Some(t) => keys.extend(t.keys().map(|k| format!("{section}.{k}"))),
            None if section != "base" => keys.push(section.clone()),
            None => {}
        }
    }
    keys.sort();
    (base, keys)
}

/// Each controlled SAC file is laid over its BC3 partner and states only the critic ensemble's
/// keys, so that the pair differs in nothing else by construction; the Table 1 BC3 is the
/// paper preset under another label, and the text-alpha BC3 changes only alpha and Adam's rate.
#[test]
fn each_controlled_pair_differs_only_in_the_critic_ensemble() {
    const ENSEMBLE_KEYS: [&str; 5] = [
        "agent.actor_rule",
        "agent.bagging",
        "agent.members",
        "agent.name",
        "agent.target_rule",
    ];
    for variant in ["table1", "text-alpha"] {
        for (file, env) in TASKS {
            let (base, keys) = own_keys(&format!("controlled/sac-{variant}-{file}.toml"));
            assert_eq!(
                base.as_deref(),
                Some(format!("bc3-{variant}-{file}.toml").as_str()),
                "{variant}/{file}"
            );
            assert_eq!(
                keys, ENSEMBLE_KEYS,
                "{variant}/{file}: the SAC file must state only the ensemble keys"
            );
            let (b, s) = (
                load(&format!("controlled/bc3-{variant}-{file}.toml")),
                load(&format!("controlled/sac-{variant}-{file}.toml")),
            );
            assert_eq!(b.env, env);
            assert_eq!((b.agent.members, s.agent.members), (5, 2));
            assert_eq!(b.agent.bagging, bc3_core::BaggingMode::Independent);
            assert_eq!(s.agent.bagging, bc3_core::BaggingMode::Shared);
            let (alpha, lr) = match variant {
                "table1" => (0.02, 1e-4),
                _ => (0.2, 3e-4),
            };
            assert_eq!(b.agent.temperature, bc3_agents::Temperature::Fixed { alpha });
            assert_eq!((b.agent.actor_lr, b.agent.critic_lr), (lr, lr));
            // The Table 1 BC3 is the paper preset itself (only its label differs).
            if variant == "table1" {
                let paper = load(&format!("paper/bc3-{file}.toml"));
                assert_eq!(
                    bc3_agents::AgentConfig {
                        name: "bc3".into(),
                        ..b.agent.clone()
                    },
                    paper.agent
                );
                assert_eq!(b.trainer, paper.trainer);
            }
        }
    }
}

#[test]
fn every_sweep_file_names_existing_valid_configs() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sweeps");
    let mut files = Vec::new();
    for dir in [root.clone(), root.join("results")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                files.push(path);
            }
        }
    }
    assert!(files.len() >= 6 + 2 + 3, "only {} sweep files", files.len());
    for path in files {
        let sweep: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for config in sweep["configs"].as_array().unwrap() {
            let config = path.parent().unwrap().join(config.as_str().unwrap());
            RunConfig::from_file(&config).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        }
    }
}
