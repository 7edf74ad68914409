//! The ONE off-policy loop every agent shares: warm-up with uniform actions, act, store,
//! update, evaluate, emit events.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use bc3_core::phase::{Phase, time, timed};
use bc3_core::seeding::{self, Stream};
use bc3_core::{Env, EnvError, ReplayBuffer, Transition};
use rand::Rng;

use crate::agent::Agent;
use crate::bias::{BiasError, EnvFactory, measure_agent_bias};
use crate::checkpoint::SinkMarks;
use crate::checkpoint::{Checkpoint, CheckpointError, ComputePart, LoopState, RunPart};
use crate::config::TrainerConfig;
use crate::events::{Event, EventSink};
use crate::provenance::{BuildInfo, Provenance};
use crate::rollout::{evaluate, record_rollout};
use crate::step_hook::{HookControl, StepHook, StepInfo};

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The environment refused a step.
    #[error("environment error at step {step}: {source}")]
    Env {
        /// Env step.
        step: u64,
        /// The env's error.
        source: EnvError,
    },
    /// A loss became NaN or infinite.
    #[error(
        "{name} is {value} at env step {step} (update {update}): training diverged; lower the learning rates or check the rewards. {}",
        describe_last_good(last_good)
    )]
    NonFinite {
        /// Env step.
        step: u64,
        /// Update count.
        update: u64,
        /// Which scalar.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The newest checkpoint written before the divergence (step, path).
        last_good: Option<(u64, std::path::PathBuf)>,
    },
    /// The bias measurement failed.
    #[error("bias measurement at env step {step} failed: {source}")]
    Bias {
        /// Env step.
        step: u64,
        /// Why.
        source: BiasError,
    },
    /// A checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The run's files could not be made durable before a checkpoint.
    #[error("{message}. {}", describe_last_good(last_good))]
    Sink {
        /// What failed, naming the file.
        message: String,
        /// The newest checkpoint written before it (step, path).
        last_good: Option<(u64, std::path::PathBuf)>,
    },
    /// A stop was requested ([`Trainer::set_stop_flag`], e.g. SIGTERM): the run stopped at a
    /// step boundary after writing a checkpoint.
    #[error("stopped at env step {step} on request; checkpoint written to {}", checkpoint.display())]
    Interrupted {
        /// Env steps done.
        step: u64,
        /// The checkpoint just written.
        checkpoint: std::path::PathBuf,
    },
    /// The step hook asked to stop ([`HookControl::Stop`]): the run stopped after that env
    /// step, before its updates, and wrote a checkpoint.
    #[error("stopped at env step {step} by the step hook; checkpoint written to {}", checkpoint.display())]
    StoppedByHook {
        /// Env steps done.
        step: u64,
        /// The checkpoint just written.
        checkpoint: std::path::PathBuf,
    },
    /// The step hook failed: training ended at once, with no new checkpoint.
    #[error("the step hook failed at env step {step}: {message}")]
    Hook {
        /// Env step.
        step: u64,
        /// The hook's error.
        message: String,
    },
}

fn describe_last_good(last_good: &Option<(u64, std::path::PathBuf)>) -> String {
    match last_good {
        Some((step, path)) => format!(
            "The last good state is the checkpoint of step {step}: {}",
            path.display()
        ),
        None => "No checkpoint was written before it.".to_owned(),
    }
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Env steps done.
    pub steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Every evaluation's `(step, mean return)`.
    pub evaluations: Vec<(u64, f64)>,
}

/// The loop with its state: start fresh with [`Trainer::new`], or continue a saved run with
/// [`Trainer::resume`]; [`Trainer::run_until`] advances it, [`Trainer::save`] checkpoints it.
pub struct Trainer<'a> {
    config: TrainerConfig,
    agent: &'a mut dyn Agent,
    env: &'a mut dyn Env,
    eval_env: &'a mut dyn Env,
    buffer: ReplayBuffer,
    state: LoopState,
    clock: (Instant, u64),
    /// Where and at which step the newest checkpoint was written.
    last_checkpoint: Option<(u64, std::path::PathBuf)>,
    /// Makes env copies for the bias rollouts.
    env_factory: Option<Box<EnvFactory<'a>>>,
    /// Set from outside (a signal handler) to stop at the next step boundary.
    stop: Option<Arc<AtomicBool>>,
    /// Sees every env step with the agent lent to it (see [`Trainer::set_step_hook`]).
    hook: Option<Box<dyn StepHook + 'a>>,
    /// The hook asked to stop.
    hook_stopped: bool,
    /// Resolve the updates' scalars every this many updates (see [`Trainer::set_metrics_every`]).
    metrics_every: u64,
    /// The build recorded in each checkpoint's [`Provenance`] (see [`Trainer::set_build`]).
    build: BuildInfo,
    /// The parts of this run that processes before this one ran (provenance and compute).
    earlier_parts: Vec<RunPart>,
    /// When this process's part began, and at which env step.
    part_start: (Instant, u64),
}

impl<'a> Trainer<'a> {
    /// A fresh run: empty buffer, first reset from stream `(seed, TrainReset, 0)`.
    pub fn new(
        config: TrainerConfig,
        agent: &'a mut dyn Agent,
        env: &'a mut dyn Env,
        eval_env: &'a mut dyn Env,
    ) -> Self {
        let buffer = ReplayBuffer::new(
            config.buffer_capacity,
            env.observation_space().dim(),
            env.action_space().dim(),
            config.keep_states || config.bias_every > 0,
        );
        let obs = env.reset(Some(seeding::derive(config.seed, Stream::TrainReset, 0)));
        let state = LoopState {
            step: 0,
            episodes: 1,
            episode_return: 0.0,
            episode_len: 0,
            obs,
            env: env.snapshot(),
            warmup_rng: seeding::rng(config.seed, Stream::Warmup, 0),
            evaluations: Vec::new(),
        };
        Self {
            config,
            agent,
            env,
            eval_env,
            buffer,
            state,
            clock: (Instant::now(), 0),
            last_checkpoint: None,
            build: BuildInfo::unknown(),
            env_factory: None,
            stop: None,
            hook: None,
            hook_stopped: false,
            metrics_every: 1,
            earlier_parts: Vec::new(),
            part_start: (Instant::now(), 0),
        }
    }

    /// Continues the run saved in `checkpoint`; the agent must have been built with the same
    /// config and dimensions, and `env` must be the same task.
    pub fn resume(
        checkpoint: Checkpoint,
        agent: &'a mut dyn Agent,
        env: &'a mut dyn Env,
        eval_env: &'a mut dyn Env,
    ) -> Result<Self, CheckpointError> {
        if checkpoint.env != env.id() {
            return Err(CheckpointError::Incompatible(format!(
                "it was written for {}, not {}",
                checkpoint.env,
                env.id()
            )));
        }
        agent.load_state(&checkpoint.agent)?;
        let mut state = checkpoint.state;
        if env.restores_state() {
            env.reset(None);
            env.restore(&state.env)
                .map_err(|e| CheckpointError::Incompatible(e.to_string()))?;
        } else {
            // The env's state was not saved (a Python env): the interrupted episode is dropped
            // and a new one starts from the next episode's own reset stream, as after an
            // episode end, so the resumed run is still reproducible from the checkpoint.
            let reset = seeding::derive(checkpoint.trainer.seed, Stream::TrainReset, state.episodes);
            state.obs = env.reset(Some(reset));
            (state.episode_return, state.episode_len) = (0.0, 0);
            state.episodes += 1;
        }
        let step = state.step;
        Ok(Self {
            config: checkpoint.trainer,
            agent,
            env,
            eval_env,
            buffer: checkpoint.buffer,
            state,
            clock: (Instant::now(), step),
            last_checkpoint: None,
            build: BuildInfo::unknown(),
            env_factory: None,
            stop: None,
            hook: None,
            hook_stopped: false,
            metrics_every: 1,
            earlier_parts: checkpoint.parts,
            part_start: (Instant::now(), step),
        })
    }

    /// The cadence [`Trainer::set_metrics_every`] should get for `device`: every update on CPU
    /// (reading is free, and every update is checked for NaN), every 10th on a GPU (the files'
    /// and Rerun's own cadence, so nothing they keep is lost).
    pub fn default_metrics_every(device: &burn::tensor::Device) -> u64 {
        if bc3_core::device::is_cpu(device) { 1 } else { 10 }
    }

    /// Reads the updates' scalars (and checks them for NaN) every `n`-th update only, emitting
    /// [`Event::Update`] for those: each read waits for the device, so a GPU run wants ~10-100;
    /// on CPU the read is free and the default 1 keeps every update. Training is unchanged.
    pub fn set_metrics_every(&mut self, n: u64) {
        self.metrics_every = n.max(1);
    }

    /// A flag that, once set (e.g. by a SIGINT/SIGTERM/SIGUSR1 handler), makes
    /// [`Trainer::run_with_checkpoints`] finish the current env step and its updates, write a
    /// checkpoint and return [`TrainError::Interrupted`].
    pub fn set_stop_flag(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    /// Calls `hook` after every env step (SB3's callbacks go through it); it can stop the run.
    pub fn set_step_hook(&mut self, hook: Box<dyn StepHook + 'a>) {
        self.hook = Some(hook);
    }

    fn stop_requested(&self) -> bool {
        self.hook_stopped || self.stop.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
    }

    /// Gives the trainer a way to make copies of its env (same task, any seed): the bias
    /// measurement (`bias_every`) rolls out from stored states in such copies.
    pub fn set_env_factory(&mut self, factory: Box<EnvFactory<'a>>) {
        self.env_factory = Some(factory);
    }

    /// The agent being trained.
    pub fn agent(&self) -> &dyn Agent {
        &*self.agent
    }

    /// Measures the bias now (see [`crate::bias`]), with the trainer's env factory.
    pub fn measure_bias(&self) -> Result<crate::BiasReport, TrainError> {
        let step = self.state.step;
        let factory = self.env_factory.as_deref().ok_or_else(|| TrainError::Bias {
            step,
            source: BiasError::MakeEnv("the trainer has no env factory (Trainer::set_env_factory)".into()),
        })?;
        measure_agent_bias(
            &*self.agent,
            &self.buffer,
            factory,
            &self.config.bias,
            step,
            seeding::derive(self.config.seed, Stream::Bias, step),
        )
        .map_err(|source| TrainError::Bias { step, source })
    }

    /// The loop's schedule.
    pub fn config(&self) -> &TrainerConfig {
        &self.config
    }

    /// Extends (or shortens) the run, e.g. to continue a finished run for longer.
    pub fn set_total_steps(&mut self, total_steps: u64) {
        self.config.total_steps = total_steps;
    }

    /// Env steps done.
    pub fn step(&self) -> u64 {
        self.state.step
    }

    /// The replay buffer.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Everything needed to continue this run later.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            env: self.env.id().to_owned(),
            trainer: self.config.clone(),
            agent: self.agent.save_state(),
            state: LoopState {
                env: self.env.snapshot(),
                ..self.state.clone()
            },
            buffer: self.buffer.clone(),
            outputs: Default::default(),
            parts: self.parts(),
        }
    }

    /// Every part of the run so far, oldest first: the earlier processes' parts, then this
    /// one's up to now, with this process's provenance.
    pub fn parts(&self) -> Vec<RunPart> {
        let mut parts = self.earlier_parts.clone();
        parts.push(RunPart {
            provenance: Provenance::current(&self.build),
            compute: Some(ComputePart {
                from_step: self.part_start.1,
                to_step: self.state.step,
                seconds: self.part_start.0.elapsed().as_secs_f64(),
                threads: rayon::current_num_threads(),
            }),
        });
        parts
    }

    /// The run's compute so far, every part's (`None` when an earlier part was not metered, so
    /// the total would be an undercount).
    pub fn compute(&self) -> Option<Vec<ComputePart>> {
        self.parts().into_iter().map(|p| p.compute).collect()
    }

    /// Names the build that runs this trainer, recorded in every checkpoint's provenance (the
    /// CLI passes its commit and features; unset, they read `unknown`).
    pub fn set_build(&mut self, build: BuildInfo) {
        self.build = build;
    }

    /// Writes [`Trainer::checkpoint`] atomically to `path`.
    pub fn save(&mut self, path: &Path) -> Result<(), CheckpointError> {
        self.save_with_outputs(path, Default::default())
    }

    /// [`Trainer::save`] recording how far the run's files reached (see [`EventSink::sync`]).
    fn save_with_outputs(&mut self, path: &Path, outputs: SinkMarks) -> Result<(), CheckpointError> {
        Checkpoint {
            outputs,
            ..self.checkpoint()
        }
        .save(path)?;
        self.last_checkpoint = Some((self.state.step, path.to_owned()));
        Ok(())
    }

    /// Runs to `total_steps`, writing a checkpoint to `path` every `checkpoint_every` steps and
    /// at the end, so that a killed or diverged run keeps its last good state. Before each
    /// checkpoint the sink makes its files durable; the checkpoint records their lengths.
    /// When the stop flag is set, it checkpoints at the next step boundary and returns
    /// [`TrainError::Interrupted`].
    pub fn run_with_checkpoints(&mut self, path: &Path, sink: &mut dyn EventSink) -> Result<(), TrainError> {
        let every = if self.config.checkpoint_every == 0 {
            self.config.total_steps
        } else {
            self.config.checkpoint_every
        };
        while self.state.step < self.config.total_steps {
            let next = (self.state.step / every + 1) * every;
            self.run_until(next, sink)?;
            let outputs = sink.sync().map_err(|message| TrainError::Sink {
                message,
                last_good: self.last_checkpoint.clone(),
            })?;
            self.save_with_outputs(path, outputs)?;
            if self.hook_stopped {
                return Err(TrainError::StoppedByHook {
                    step: self.state.step,
                    checkpoint: path.to_owned(),
                });
            }
            if self.stop_requested() {
                return Err(TrainError::Interrupted {
                    step: self.state.step,
                    checkpoint: path.to_owned(),
                });
            }
        }
        Ok(())
    }

    /// Advances to env step `until` (capped at `total_steps`), emitting events to `sink`:
    /// each env step is collect, learn, then the periodic work due at that step.
    pub fn run_until(&mut self, until: u64, sink: &mut dyn EventSink) -> Result<(), TrainError> {
        let until = until.min(self.config.total_steps);
        while self.state.step < until && !self.stop_requested() {
            self.collect(sink)?;
            if self.hook_stopped {
                // As SB3's `on_step` returning False: no updates for the step that stopped it.
                break;
            }
            let step = self.state.step;
            if step > self.config.learning_starts {
                self.learn(step, sink)?;
            }
            self.periodic(step, sink)?;
        }
        Ok(())
    }

    /// One env step: a uniform action during warm-up, else the agent's exploring one; stores
    /// the transition and resets at episode ends.
    fn collect(&mut self, sink: &mut dyn EventSink) -> Result<(), TrainError> {
        let step = self.state.step;
        let action: Vec<f32> = if step < self.config.learning_starts {
            let space = self.env.action_space();
            let rng = &mut self.state.warmup_rng;
            space
                .low
                .iter()
                .zip(&space.high)
                .map(|(l, h)| rng.random_range(*l..=*h) as f32)
                .collect()
        } else {
            timed(Phase::Act, || self.agent.act(&self.state.obs, true))
        };
        let pre_state = timed(Phase::BufferPush, || {
            self.buffer.keeps_states().then(|| self.env.snapshot())
        });
        let s = timed(Phase::EnvStep, || self.env.step(&action)).map_err(|source| TrainError::Env { step, source })?;
        // Only termination stops bootstrapping: a time-limit truncation stores terminated = false.
        timed(Phase::BufferPush, || {
            self.buffer.push(Transition {
                obs: &self.state.obs,
                action: &action,
                reward: s.reward,
                next_obs: &s.obs,
                terminated: s.terminated,
                state: pre_state.as_ref(),
            })
        });
        self.state.episode_return += s.reward;
        self.state.episode_len += 1;
        self.state.step += 1;
        if !s.done() {
            if self.hook.is_none() {
                self.state.obs = s.obs;
                return Ok(());
            }
            self.state.obs.clone_from(&s.obs);
            return self.call_hook(&action, &s, None);
        }
        let (step, ret, len) = (self.state.step, self.state.episode_return, self.state.episode_len);
        timed(Phase::Sinks, || sink.emit(&Event::Episode { step, ret, len }));
        (self.state.episode_return, self.state.episode_len) = (0.0, 0);
        // Every reset is its own stream (run seed, episode index), so a resumed run needs
        // no hidden env RNG state and no two runs share a start state.
        let reset = seeding::derive(self.config.seed, Stream::TrainReset, self.state.episodes);
        self.state.obs = timed(Phase::EnvStep, || self.env.reset(Some(reset)));
        self.state.episodes += 1;
        self.call_hook(&action, &s, Some((ret, len)))
    }

    /// Shows the step just taken to the hook, if any, lending it the agent.
    fn call_hook(&mut self, action: &[f32], s: &bc3_core::Step, episode: Option<(f64, u32)>) -> Result<(), TrainError> {
        let Some(hook) = self.hook.as_mut() else {
            return Ok(());
        };
        let info = StepInfo {
            step: self.state.step,
            action,
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
            next_obs: &s.obs,
            obs: &self.state.obs,
            episode,
            info: &s.info,
        };
        let step = info.step;
        match timed(Phase::Sinks, || hook.after_step(&info, &mut *self.agent)) {
            Ok(HookControl::Continue) => Ok(()),
            Ok(HookControl::Stop) => {
                self.hook_stopped = true;
                Ok(())
            }
            Err(message) => Err(TrainError::Hook { step, message }),
        }
    }

    /// `gradient_steps` updates; every `metrics_every`-th one's scalars are read, checked for
    /// NaN and emitted.
    fn learn(&mut self, step: u64, sink: &mut dyn EventSink) -> Result<(), TrainError> {
        for _ in 0..self.config.gradient_steps {
            let pending = self.agent.update(&self.buffer);
            let update = self.agent.updates();
            if !update.is_multiple_of(self.metrics_every) {
                continue;
            }
            let metrics = timed(Phase::Sinks, || pending.resolve());
            if let Some((name, value)) = metrics.non_finite() {
                let last_good = self.last_checkpoint.clone();
                return Err(TrainError::NonFinite {
                    step,
                    update,
                    name,
                    value,
                    last_good,
                });
            }
            timed(Phase::Sinks, || sink.emit(&Event::Update { step, update, metrics }));
        }
        Ok(())
    }

    /// The work due at `step`: evaluation (and throughput), a recorded rollout, a bias measurement.
    fn periodic(&mut self, step: u64, sink: &mut dyn EventSink) -> Result<(), TrainError> {
        let due = |every: u64| every > 0 && step.is_multiple_of(every);
        let env_error = |source| TrainError::Env { step, source };
        if due(self.config.eval_every) {
            let (episodes, seed) = (self.config.eval_episodes, self.config.seed);
            let (mean, std, returns) = timed(Phase::Evaluation, || {
                evaluate(self.agent, self.eval_env, episodes, seed)
            })
            .map_err(env_error)?;
            let _t = time(Phase::Sinks);
            self.state.evaluations.push((step, mean));
            sink.emit(&Event::Evaluation {
                step,
                mean,
                std,
                returns,
            });
            let elapsed = self.clock.0.elapsed().as_secs_f64();
            let steps_per_s = (step - self.clock.1) as f64 / elapsed.max(1e-9);
            sink.emit(&Event::Throughput { step, steps_per_s });
            self.clock = (Instant::now(), step);
        }
        if due(self.config.video_every) {
            let _t = time(Phase::Periodic);
            let seed = seeding::derive(self.config.seed, Stream::Video, 0);
            let rollout = record_rollout(self.agent, self.eval_env, seed).map_err(env_error)?;
            sink.emit(&Event::Rollout { step, rollout });
        }
        if due(self.config.bias_every) {
            let _t = time(Phase::Periodic);
            let report = self.measure_bias()?;
            sink.emit(&Event::Bias { step, report });
        }
        Ok(())
    }

    /// What the run reports.
    pub fn summary(&self) -> TrainSummary {
        TrainSummary {
            steps: self.state.step,
            updates: self.agent.updates(),
            evaluations: self.state.evaluations.clone(),
        }
    }
}

/// Trains `agent` on `env` for `config.total_steps`, evaluating on `eval_env` (a separate,
/// separately seeded copy).
pub fn train(
    config: &TrainerConfig,
    agent: &mut dyn Agent,
    env: &mut dyn Env,
    eval_env: &mut dyn Env,
    sink: &mut dyn EventSink,
) -> Result<TrainSummary, TrainError> {
    let mut trainer = Trainer::new(config.clone(), agent, env, eval_env);
    trainer.run_until(config.total_steps, sink)?;
    Ok(trainer.summary())
}
