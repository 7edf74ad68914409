//! BC3 on Hopper-v5 in one file, top to bottom, on bc3's public API:
//! the env, an agent with a user-written aggregation rule, the trainer, a sink, a checkpoint
//! and a resume.
//!
//! ```sh
//! cargo run --release --example train_bc3 -- [ENV_STEPS] [CHECKPOINT_PATH]
//! ```
//!
//! Defaults: 5000 env steps (1000 of them uniform-random warm-up), checkpoint in the system's
//! temporary directory. `scripts/bootstrap.sh` must have fetched MuJoCo and Gymnasium's models.

use std::path::PathBuf;

use bc3_agents::{AgentBuilder, AgentConfig, Checkpoint, Event, EventSink, Trainer, TrainerConfig};
use bc3_core::burn::tensor::Tensor;
use bc3_core::{Aggregate, AggregateCtx, device_by_name};
use bc3_envs::{EnvOptions, make};

/// 1. A user's aggregation rule: the mean of the K target critics without the most optimistic
///    one (a mild pessimism between BC3's mean and SAC's min). `q` is `[K, N]`, the result `[N]`.
struct MeanWithoutMax;

impl Aggregate for MeanWithoutMax {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        let k = q.dims()[0] as f64;
        let sum = q.clone().sum_dim(0).squeeze_dim::<1>(0);
        let max = q.max_dim(0).squeeze_dim::<1>(0);
        (sum - max).div_scalar(k - 1.0)
    }

    fn name(&self) -> String {
        "mean-without-max".into()
    }
}

/// 2. A user's sink: prints every evaluation (the CLI's sinks write CSV files and Rerun).
struct PrintEvaluations;

impl EventSink for PrintEvaluations {
    fn emit(&mut self, event: &Event) {
        if let Event::Evaluation { step, mean, std, .. } = event {
            println!("step {step:>6}: evaluation return {mean:8.1} +- {std:.1}");
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let steps: u64 = args.next().map_or(Ok(5000), |s| s.parse())?;
    let checkpoint: PathBuf = args
        .next()
        .map_or_else(|| std::env::temp_dir().join("bc3-example-hopper.bc3"), PathBuf::from);

    // 3. Two copies of the task: one to train on, one to evaluate on (separately seeded).
    let mut env = make("Hopper-v5", &EnvOptions::default())?;
    let mut eval_env = make("Hopper-v5", &EnvOptions::default())?;
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();

    // 4. BC3 (K = 5 critics, each on its own mini-batch; paper Table 1) with our rule as the
    //    Bellman target; the actor still maximises the mean of the K critics.
    let device = device_by_name("flex")?;
    let seed = 0;
    let build = || {
        AgentBuilder::new(AgentConfig::bc3())
            .target_rule(Box::new(MeanWithoutMax))
            .build(obs_dim, &space, seed, &device)
    };
    let mut agent = build()?;

    // 5. The one off-policy loop: evaluate every 1000 steps, checkpoint halfway and at the end.
    let schedule = TrainerConfig {
        total_steps: steps,
        learning_starts: 1000.min(steps),
        eval_every: 1000,
        eval_episodes: 5,
        buffer_capacity: steps as usize,
        seed,
        checkpoint_every: steps.div_ceil(2),
        ..TrainerConfig::default()
    };
    {
        let mut trainer = Trainer::new(schedule.clone(), agent.as_mut(), env.as_mut(), eval_env.as_mut());
        trainer.run_until(steps / 2, &mut PrintEvaluations)?;
        trainer.save(&checkpoint)?;
        println!("checkpoint of step {} in {}", trainer.step(), checkpoint.display());
    }

    // 6. Resume from the checkpoint with a freshly built agent, as a restarted job would: the
    //    rest of the run continues the same curve bit for bit.
    let mut agent = build()?;
    let mut trainer = Trainer::resume(
        Checkpoint::load(&checkpoint)?,
        agent.as_mut(),
        env.as_mut(),
        eval_env.as_mut(),
    )?;
    trainer.run_with_checkpoints(&checkpoint, &mut PrintEvaluations)?;
    let summary = trainer.summary();
    println!(
        "done: {} env steps, {} updates, last evaluation {:?}",
        summary.steps,
        summary.updates,
        summary.evaluations.last().map(|e| e.1)
    );
    Ok(())
}
