//! Every shipped config parses (unknown keys rejected), validates, and names a known env.

use bc3_agents::RunConfig;

#[test]
fn every_shipped_config_is_valid() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut seen = 0;
    for dir in ["quick", "paper"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let run: RunConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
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
    assert!(seen >= 6, "only {seen} configs found");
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
    let load = |name: &str| -> RunConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/paper/{name}.toml"));
        toml::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (table, text) = (load("bc3-hopper"), load("bc3-text-alpha-hopper"));
    assert_eq!(table.agent, bc3_agents::AgentConfig::bc3());
    assert_eq!(text.agent, bc3_agents::AgentConfig::bc3_text_alpha());
}
