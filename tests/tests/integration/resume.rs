//! Exact resume: 2N steps straight, and N steps, checkpoint, resume (fresh agent, fresh envs),
//! N steps, give identical metrics. Checkpoints from another algorithm, other dimensions or
//! corrupted files are refused with a clear error, and nothing is overwritten.

use bc3_agents::{
    Agent, AgentBuilder, AgentConfig, Checkpoint, CheckpointError, Event, MemorySink, Trainer, TrainerConfig,
};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

const N: u64 = 400;

fn trainer_config() -> TrainerConfig {
    TrainerConfig {
        total_steps: 2 * N,
        learning_starts: 250,
        gradient_steps: 1,
        eval_every: 200,
        eval_episodes: 2,
        buffer_capacity: 10_000,
        seed: 3,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    }
}

fn agent(config: &AgentConfig, env_id: &str) -> (Box<dyn Agent>, Box<dyn Env>, Box<dyn Env>) {
    let device = device_by_name("flex").unwrap();
    let env = make(env_id, &EnvOptions::default()).unwrap();
    let eval_env = make(env_id, &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let config = AgentConfig {
        hidden: vec![32, 32],
        batch_size: 64,
        ..config.clone()
    };
    let agent = AgentBuilder::new(config)
        .build(env.observation_space().dim(), &space, 11, &device)
        .unwrap();
    (agent, env, eval_env)
}

/// Events that describe learning (throughput is wall-clock and differs by nature).
/// The error of resuming the checkpoint at `path` into a fresh `config` agent on `env_id`.
fn resume_error(path: &std::path::Path, config: &AgentConfig, env_id: &str) -> CheckpointError {
    let (mut a, mut env, mut eval_env) = agent(config, env_id);
    let checkpoint = Checkpoint::load(path).unwrap();
    Trainer::resume(checkpoint, a.as_mut(), env.as_mut(), eval_env.as_mut())
        .err()
        .unwrap()
}

fn learning_events(sink: MemorySink) -> Vec<Event> {
    sink.events
        .into_iter()
        .filter(|e| !matches!(e, Event::Throughput { .. }))
        .collect()
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("bc3-resume-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("checkpoint.bc3")
}

fn check_resume_is_exact(config: AgentConfig) {
    let name = config.name.clone();
    // 2N straight.
    let (mut a, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let mut straight = MemorySink::default();
    let mut t = Trainer::new(trainer_config(), a.as_mut(), env.as_mut(), eval_env.as_mut());
    t.run_until(2 * N, &mut straight).unwrap();
    let straight = learning_events(straight);

    // N, checkpoint, drop everything, resume into fresh objects, N more.
    let path = scratch(&name);
    let mut first = MemorySink::default();
    {
        let (mut a, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
        let mut t = Trainer::new(trainer_config(), a.as_mut(), env.as_mut(), eval_env.as_mut());
        t.run_until(N, &mut first).unwrap();
        t.save(&path).unwrap();
    }
    let (mut a, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let checkpoint = Checkpoint::load(&path).unwrap();
    let mut t = Trainer::resume(checkpoint, a.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
    assert_eq!(t.step(), N);
    let mut second = MemorySink::default();
    t.run_until(2 * N, &mut second).unwrap();
    let mut resumed = learning_events(first);
    resumed.extend(learning_events(second));

    assert_eq!(straight.len(), resumed.len(), "{name}: event counts");
    for (i, (a, b)) in straight.iter().zip(&resumed).enumerate() {
        assert_eq!(a, b, "{name}: event {i} differs after resume");
    }
    std::fs::remove_dir_all(path.parent().unwrap()).ok();
}

#[test]
fn resume_continues_the_same_run_soft_family() {
    check_resume_is_exact(AgentConfig::sac());
    check_resume_is_exact(AgentConfig::bc3());
}

#[test]
fn resume_continues_the_same_run_deterministic_family() {
    check_resume_is_exact(AgentConfig::td3());
}

#[test]
fn foreign_and_corrupted_checkpoints_are_refused_and_nothing_is_overwritten() {
    let path = scratch("refuse");
    {
        let (mut a, mut env, mut eval_env) = agent(&AgentConfig::sac(), "Pendulum-v1");
        let mut t = Trainer::new(trainer_config(), a.as_mut(), env.as_mut(), eval_env.as_mut());
        t.run_until(300, &mut MemorySink::default()).unwrap();
        t.save(&path).unwrap();
    }
    let original = std::fs::read(&path).unwrap();

    // Another algorithm.
    let err = resume_error(&path, &AgentConfig::td3(), "Pendulum-v1");
    assert!(
        matches!(err, CheckpointError::Incompatible(_)) && err.to_string().contains("'sac'"),
        "{err}"
    );

    // Other env dimensions.
    let err = resume_error(&path, &AgentConfig::sac(), "InvertedPendulum-v5");
    assert!(
        err.to_string().contains("Pendulum-v1") || err.to_string().contains("dimensions"),
        "{err}"
    );

    // A flipped byte and a truncated file.
    let bad = path.with_extension("corrupt");
    let mut bytes = original.clone();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&bad, &bytes).unwrap();
    let err = Checkpoint::load(&bad).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Corrupt { .. }) && err.to_string().contains("checksum"),
        "{err}"
    );
    std::fs::write(&bad, &original[..original.len() - 100]).unwrap();
    let err = Checkpoint::load(&bad).unwrap_err().to_string();
    assert!(err.contains("truncated"), "{err}");
    // A bincode-era file (formats 1-3) is refused with what to do, not read as garbage.
    let mut old = b"BC3CKPT3".to_vec();
    old.extend_from_slice(&original[8..]);
    std::fs::write(&bad, &old).unwrap();
    let err = Checkpoint::load(&bad).unwrap_err().to_string();
    assert!(err.contains("format 3") && err.contains("start it again"), "{err}");
    std::fs::write(&bad, b"not a checkpoint").unwrap();
    assert!(
        Checkpoint::load(&bad)
            .unwrap_err()
            .to_string()
            .contains("not a bc3 checkpoint")
    );

    assert_eq!(
        std::fs::read(&path).unwrap(),
        original,
        "a refused resume must not touch the checkpoint"
    );
    std::fs::remove_dir_all(path.parent().unwrap()).ok();
}

/// An env whose state cannot be saved (as a Python env's): Pendulum that refuses `restore`.
struct Unrestorable(Box<dyn Env>);

impl bc3_core::Wrapper for Unrestorable {
    type Inner = Box<dyn Env>;
    fn inner(&self) -> &Self::Inner {
        &self.0
    }
    fn inner_mut(&mut self) -> &mut Self::Inner {
        &mut self.0
    }
    fn restore(&mut self, _: &bc3_core::SimState) -> Result<(), bc3_core::EnvError> {
        Err(bc3_core::EnvError::External {
            env: "unrestorable".into(),
            message: "no restore".into(),
        })
    }
    fn restores_state(&self) -> bool {
        false
    }
}

#[test]
fn an_env_that_cannot_restore_resumes_at_a_new_episode_from_its_own_seed_stream() {
    use bc3_core::seeding::{Stream, derive};
    let config = AgentConfig::sac();
    let (mut a, env, eval_env) = agent(&config, "Pendulum-v1");
    let (mut env, mut eval_env) = (Unrestorable(env), Unrestorable(eval_env));
    let mut trainer = Trainer::new(trainer_config(), a.as_mut(), &mut env, &mut eval_env);
    // 300 steps: mid-way through the second 200-step episode.
    trainer.run_until(300, &mut MemorySink::default()).unwrap();
    let checkpoint = trainer.checkpoint();
    drop(trainer);
    assert_eq!((checkpoint.state.episodes, checkpoint.state.episode_len), (2, 100));
    let (mut b, env, eval_env) = agent(&config, "Pendulum-v1");
    let (mut env, mut eval_env) = (Unrestorable(env), Unrestorable(eval_env));
    let resumed = Trainer::resume(checkpoint.clone(), b.as_mut(), &mut env, &mut eval_env).unwrap();
    let state = resumed.checkpoint().state;
    assert_eq!(state.step, 300);
    assert_eq!((state.episodes, state.episode_len, state.episode_return), (3, 0, 0.0));
    // The new episode starts where a fresh env seeded from the run's third reset stream starts.
    let mut fresh = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let want = fresh.reset(Some(derive(checkpoint.trainer.seed, Stream::TrainReset, 2)));
    assert_eq!(state.obs, want);
    assert_ne!(state.obs, checkpoint.state.obs);
}

#[test]
fn the_compute_meter_chains_over_resumes_and_stays_unknown_after_an_unmetered_part() {
    let config = AgentConfig::sac();
    let (mut a, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let mut trainer = Trainer::new(trainer_config(), a.as_mut(), env.as_mut(), eval_env.as_mut());
    trainer.run_until(300, &mut MemorySink::default()).unwrap();
    let checkpoint = trainer.checkpoint();
    drop(trainer);
    let first = checkpoint.compute().expect("a fresh run is metered");
    assert_eq!(first.len(), 1);
    assert_eq!((first[0].from_step, first[0].to_step), (0, 300));
    assert!(first[0].seconds > 0.0 && first[0].threads >= 1);

    let (mut b, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let mut resumed = Trainer::resume(checkpoint.clone(), b.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
    resumed.run_until(400, &mut MemorySink::default()).unwrap();
    let parts = resumed.compute().unwrap();
    drop(resumed);
    assert_eq!(parts.len(), 2, "{parts:?}");
    assert_eq!(parts[0], first[0], "the earlier part is kept as recorded");
    assert_eq!((parts[1].from_step, parts[1].to_step), (300, 400));

    // A part run by a bc3 that did not meter it: the total would be an undercount.
    let mut unmetered = checkpoint;
    unmetered.parts[0].compute = None;
    let (mut c, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let resumed = Trainer::resume(unmetered, c.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
    assert_eq!(resumed.compute(), None);
    assert_eq!(resumed.checkpoint().compute(), None);
    assert_eq!(
        resumed.checkpoint().parts.len(),
        2,
        "the unmetered part is still a part"
    );
}

/// Every process that ran a part of a run keeps its own provenance through any number of
/// resumes (format 4 kept only the last writer's): three parts written under three builds
/// come back in order, each with its own, and the checkpoint's provenance is the last one's.
#[test]
fn every_part_keeps_its_own_provenance_through_every_resume() {
    use bc3_agents::BuildInfo;
    let config = AgentConfig::sac();
    let build = |commit: &str| BuildInfo {
        commit: commit.into(),
        features: vec!["test".into()],
    };
    let (mut a, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
    let mut trainer = Trainer::new(trainer_config(), a.as_mut(), env.as_mut(), eval_env.as_mut());
    trainer.set_build(build("first"));
    trainer.run_until(300, &mut MemorySink::default()).unwrap();
    let mut checkpoint = trainer.checkpoint();
    drop(trainer);
    for (commit, until) in [("second", 350), ("third", 400)] {
        let dir = scratch(&format!("parts-{commit}"));
        let path = dir.join("last.bc3");
        checkpoint.save(&path).unwrap();
        let loaded = bc3_agents::Checkpoint::load(&path).unwrap();
        assert_eq!(loaded.parts, checkpoint.parts, "the parts survive the file");
        let (mut b, mut env, mut eval_env) = agent(&config, "Pendulum-v1");
        let mut resumed = Trainer::resume(loaded, b.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
        resumed.set_build(build(commit));
        resumed.run_until(until, &mut MemorySink::default()).unwrap();
        checkpoint = resumed.checkpoint();
    }
    let commits: Vec<&str> = checkpoint
        .parts
        .iter()
        .map(|p| p.provenance.build_commit.as_str())
        .collect();
    assert_eq!(commits, ["first", "second", "third"]);
    let steps: Vec<(u64, u64)> = checkpoint
        .parts
        .iter()
        .map(|p| p.compute.as_ref().map(|c| (c.from_step, c.to_step)).unwrap())
        .collect();
    assert_eq!(steps, [(0, 300), (300, 350), (350, 400)]);
    assert_eq!(checkpoint.provenance().build_commit, "third");
}
