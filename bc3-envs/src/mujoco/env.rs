//! [`MujocoEnv`]: the one `Env` implementation for every MuJoCo task; a task only says how it
//! resets, observes and rewards ([`Task`]).

use bc3_core::{Action, BodyPose, BoxSpace, Env, EnvError, GeomShape, RewardTerms, SimState, Step};

use super::sim::MujocoSim;

/// What a task computes from the simulation after each step.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Scalar reward.
    pub reward: f64,
    /// Terminal state reached.
    pub terminated: bool,
    /// Reward terms and diagnostics, Gymnasium's `info` names.
    pub info: RewardTerms,
}

/// The task-specific half of a Gymnasium MuJoCo env (the `*_v5.py` file).
pub trait Task: Send + std::fmt::Debug {
    /// Registered id, e.g. `Hopper-v5`.
    fn id(&self) -> &'static str;
    /// Observation length for this model.
    fn obs_dim(&self, sim: &MujocoSim) -> usize;
    /// `reset_model`: noise around the initial state, then `set_state`.
    fn reset_model(&self, sim: &mut MujocoSim) -> Result<(), EnvError>;
    /// `_get_obs`, appended to `out`.
    fn observe(&self, sim: &MujocoSim, out: &mut Vec<f64>);
    /// The position whose change over `dt` is the forward velocity, read before and after each
    /// step (x for planar walkers, main-body xy for Ant, mass centre xy for Humanoid).
    fn progress(&self, sim: &MujocoSim) -> [f64; 2] {
        [sim.data().qpos()[0], 0.0]
    }
    /// Reward, termination and info after a step from `before` to `after` progress positions.
    fn outcome(&self, sim: &MujocoSim, action: Action<'_>, before: [f64; 2], after: [f64; 2]) -> Outcome;
}

/// A MuJoCo task with Gymnasium v5 semantics (without the time limit: see
/// [`crate::TimeLimit`]).
#[derive(Debug)]
pub struct MujocoEnv<T: Task> {
    sim: MujocoSim,
    task: T,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    /// The task's progress position at the current state (Gymnasium reads it from data that
    /// the previous step left, which a snapshot must carry).
    progress: [f64; 2],
}

impl<T: Task> MujocoEnv<T> {
    /// Wraps a loaded simulation with its task; the action bounds are the actuators' ctrlrange.
    pub fn new(sim: MujocoSim, task: T) -> Self {
        let obs_space = BoxSpace::unbounded(task.obs_dim(&sim));
        let ranges = sim.model().actuator_ctrlrange();
        // Gymnasium casts the bounds to float32.
        let act_space = BoxSpace::new(
            ranges.iter().map(|r| r[0] as f32 as f64).collect(),
            ranges.iter().map(|r| r[1] as f32 as f64).collect(),
        );
        let progress = task.progress(&sim);
        Self {
            sim,
            task,
            obs_space,
            act_space,
            progress,
        }
    }

    /// The simulation, for inspection.
    pub fn sim(&self) -> &MujocoSim {
        &self.sim
    }

    /// One step at the action's own precision (Gymnasium's `step`).
    fn step_action(&mut self, action: Action<'_>) -> Result<Step, EnvError> {
        let before = self.progress;
        self.sim.do_simulation(action)?;
        let after = self.task.progress(&self.sim);
        self.progress = after;
        let out = self.task.outcome(&self.sim, action, before, after);
        Ok(Step {
            obs: self.observe(),
            reward: out.reward,
            terminated: out.terminated,
            truncated: false,
            info: out.info,
        })
    }

    fn observe(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.obs_space.dim());
        self.task.observe(&self.sim, &mut obs);
        obs
    }
}

impl<T: Task> Env for MujocoEnv<T> {
    fn id(&self) -> &str {
        self.task.id()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.sim.seed(seed);
        }
        self.sim.reset_data();
        // Noise vectors have the model's own lengths, so set_state cannot fail here.
        self.task
            .reset_model(&mut self.sim)
            .expect("reset noise has the model's dimensions");
        self.progress = self.task.progress(&self.sim);
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.step_action(Action::F32(action))
    }

    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        self.step_action(Action::F64(action))
    }

    fn dt(&self) -> f64 {
        self.sim.dt()
    }

    fn snapshot(&self) -> SimState {
        SimState {
            physics: self.sim.physics_state(),
            aux: self.progress.to_vec(),
            elapsed_steps: 0,
        }
    }

    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        let progress: [f64; 2] = state
            .aux
            .as_slice()
            .try_into()
            .map_err(|_| EnvError::IncompatibleState {
                env: self.id().into(),
                reason: format!("aux has {} values, expected 2", state.aux.len()),
            })?;
        self.sim.set_physics_state(&state.physics)?;
        self.progress = progress;
        Ok(())
    }

    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.sim.set_state(qpos, qvel)?;
        self.progress = self.task.progress(&self.sim);
        Ok(self.observe())
    }

    fn body_poses(&self) -> Vec<BodyPose> {
        self.sim.body_poses()
    }
    fn body_names(&self) -> Vec<String> {
        self.sim.body_names()
    }
    fn geoms(&self) -> Vec<GeomShape> {
        self.sim.geoms()
    }
}

/// `weight * sum(a^2)` computed exactly as Gymnasium's `ctrl_cost_weight *
/// np.sum(np.square(action))` is: for a float32 action in float32 (NumPy 2 keeps a float32
/// array's sum in float32, with its pairwise summation order, and the Python-float weight is
/// "weak"), for a float64 action in float64. Where forward reward and control cost nearly
/// cancel, the other precision would differ from Gymnasium's reward by more than 1e-6 relative.
pub(crate) fn control_cost(weight: f64, action: Action<'_>) -> f64 {
    match action {
        Action::F32(a) => {
            let squares: Vec<f32> = a.iter().map(|a| a * a).collect();
            f64::from(weight as f32 * numpy_pairwise_sum(&squares))
        }
        Action::F64(a) => {
            let squares: Vec<f64> = a.iter().map(|a| a * a).collect();
            weight * numpy_pairwise_sum(&squares)
        }
    }
}

/// NumPy's `pairwise_sum` (float32 and float64 share it): sequential below 8 elements, eight
/// interleaved accumulators up to 128, recursive halving (at a multiple of 8) beyond.
pub(crate) fn numpy_pairwise_sum<T: Copy + Default + std::ops::Add<Output = T> + std::ops::AddAssign>(a: &[T]) -> T {
    let n = a.len();
    if n < 8 {
        a.iter().fold(T::default(), |acc, x| acc + *x)
    } else if n <= 128 {
        let mut r = [T::default(); 8];
        r.copy_from_slice(&a[..8]);
        let whole = n - n % 8;
        for chunk in a[8..whole].chunks_exact(8) {
            for (acc, x) in r.iter_mut().zip(chunk) {
                *acc += *x;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &a[whole..] {
            res += *x;
        }
        res
    } else {
        let half = (n / 2) - (n / 2) % 8;
        numpy_pairwise_sum(&a[..half]) + numpy_pairwise_sum(&a[half..])
    }
}

/// Appends `v` clipped to `[lo, hi]`.
pub(crate) fn extend_clipped(out: &mut Vec<f64>, v: impl IntoIterator<Item = f64>, lo: f64, hi: f64) {
    out.extend(v.into_iter().map(|x| x.clamp(lo, hi)));
}
