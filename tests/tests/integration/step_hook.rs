//! The trainer's step hook (what SB3's callbacks run on): it sees every step with the agent lent
//! to it, acting through the lent agent leaves the run unchanged, a stop ends the run before that
//! step's updates with a checkpoint to continue from, and a failing hook ends it at once.

use bc3_agents::{
    Agent, AgentBuilder, AgentConfig, Checkpoint, Event, HookControl, MemorySink, StepInfo, TrainError, Trainer,
    TrainerConfig,
};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

/// A hook's view of one step: (step, done, episode, reward).
type Seen = Vec<(u64, bool, Option<(f64, u32)>, f64)>;

fn config() -> TrainerConfig {
    TrainerConfig {
        total_steps: 450,
        learning_starts: 200,
        gradient_steps: 1,
        eval_every: 0,
        eval_episodes: 1,
        buffer_capacity: 10_000,
        seed: 3,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    }
}

/// Runs Pendulum for `config()` with `hook` (or none) into `dir`; the events, the run's result
/// and the agent's updates.
fn run(
    dir: &std::path::Path,
    hook: Option<Box<dyn bc3_agents::StepHook + '_>>,
) -> (Vec<Event>, Result<(), TrainError>, u64) {
    let device = device_by_name("flex").unwrap();
    let mut env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let mut eval_env = make("Pendulum-v1", &EnvOptions::default()).unwrap();
    let space = env.action_space().clone();
    let agent = AgentConfig {
        hidden: vec![16, 16],
        batch_size: 32,
        ..AgentConfig::sac()
    };
    let mut agent = AgentBuilder::new(agent).build(3, &space, 3, &device).unwrap();
    let mut sink = MemorySink::default();
    let result = {
        let mut trainer = Trainer::new(config(), agent.as_mut(), env.as_mut(), eval_env.as_mut());
        if let Some(hook) = hook {
            trainer.set_step_hook(hook);
        }
        trainer.run_with_checkpoints(&dir.join("last.bc3"), &mut sink)
    };
    (sink.events, result, agent.updates())
}

/// A fresh directory of its own for one test.
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("bc3-step-hook-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn updates(events: &[Event]) -> Vec<(u64, u64)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Update { step, update, .. } => Some((*step, *update)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_hook_sees_every_step_and_acting_through_the_lent_agent_changes_nothing() {
    let dir = fresh_dir("lent");
    let (plain, result, _) = run(&dir, None);
    result.unwrap();
    let mut seen: Seen = Vec::new();
    let mut actions = 0;
    let hook = |info: &StepInfo<'_>, agent: &mut dyn Agent| {
        seen.push((info.step, info.done(), info.episode, info.reward));
        assert_eq!(info.obs.len(), 3);
        // What SB3's EvalCallback does between steps: deterministic actions and a save.
        actions += agent.act(info.obs, false).len();
        let _ = agent.save_state();
        Ok(HookControl::Continue)
    };
    let (hooked, result, _) = run(&dir, Some(Box::new(hook)));
    result.unwrap();
    assert_eq!(hooked, plain, "the hook's deterministic acts and saves changed the run");
    assert_eq!(
        seen.iter().map(|s| s.0).collect::<Vec<_>>(),
        (1..=450).collect::<Vec<_>>()
    );
    assert_eq!(actions, 450);
    // Pendulum's episodes are cut at 200 steps: the hook sees the two ends, with their returns.
    let ends: Vec<_> = seen.iter().filter(|s| s.1).collect();
    assert_eq!(ends.iter().map(|s| s.0).collect::<Vec<_>>(), vec![200, 400]);
    let first: f64 = seen[..200].iter().map(|s| s.3).sum();
    let (ret, len) = ends[0].2.unwrap();
    assert_eq!(len, 200);
    assert!((ret - first).abs() < 1e-9, "{ret} != {first}");
    let episodes: Vec<(f64, u32)> = plain
        .iter()
        .filter_map(|e| match e {
            Event::Episode { ret, len, .. } => Some((*ret, *len)),
            _ => None,
        })
        .collect();
    assert_eq!(episodes, ends.iter().map(|s| s.2.unwrap()).collect::<Vec<_>>());
}

#[test]
fn a_stop_ends_the_run_before_that_steps_updates_with_a_checkpoint() {
    let dir = fresh_dir("stop");
    let hook = |info: &StepInfo<'_>, _: &mut dyn Agent| {
        Ok(if info.step == 300 {
            HookControl::Stop
        } else {
            HookControl::Continue
        })
    };
    let (events, result, updates_done) = run(&dir, Some(Box::new(hook)));
    match result {
        Err(TrainError::StoppedByHook { step: 300, checkpoint }) => {
            let saved = Checkpoint::load(&checkpoint).unwrap();
            assert_eq!(saved.state.step, 300);
        }
        other => panic!("expected a stop at 300, got {other:?}"),
    }
    // Updates run after steps 201..=299 only: step 300's is not done.
    assert_eq!(updates_done, 99);
    assert_eq!(updates(&events).last(), Some(&(299, 99)));
}

#[test]
fn a_failing_hook_ends_the_run_at_once_without_a_checkpoint() {
    let dir = fresh_dir("fail");
    let hook = |info: &StepInfo<'_>, _: &mut dyn Agent| {
        if info.step == 250 {
            Err("KeyError('boom')".to_owned())
        } else {
            Ok(HookControl::Continue)
        }
    };
    let (_, result, _) = run(&dir, Some(Box::new(hook)));
    match result {
        Err(e @ TrainError::Hook { step: 250, .. }) => assert!(e.to_string().contains("KeyError('boom')"), "{e}"),
        other => panic!("expected the hook's error at 250, got {other:?}"),
    }
    assert!(!&dir.join("last.bc3").exists());
}
