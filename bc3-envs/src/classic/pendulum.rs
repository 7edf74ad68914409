//! Pendulum-v1 exactly as Gymnasium's `classic_control/pendulum.py` (g = 10).

use bc3_core::{BoxSpace, Env, EnvError, SimState, Step};

use crate::numpy_scalar::{square, square_f32};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// Swing-up pendulum: obs `[cos th, sin th, th_dot]`, action torque in `[-2, 2]`.
#[derive(Debug, Clone)]
pub struct Pendulum {
    th: f64,
    th_dot: f64,
    rng: ChaCha8Rng,
    obs_space: BoxSpace,
    act_space: BoxSpace,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    /// A pendulum hanging still until the first `reset`.
    pub fn new() -> Self {
        Self {
            th: 0.0,
            th_dot: 0.0,
            rng: ChaCha8Rng::seed_from_u64(0),
            obs_space: BoxSpace::new(vec![-1.0, -1.0, -MAX_SPEED], vec![1.0, 1.0, MAX_SPEED]),
            act_space: BoxSpace::new(vec![-(MAX_TORQUE as f64)], vec![MAX_TORQUE as f64]),
        }
    }

    /// Current `(theta, theta_dot)` (rad, rad/s).
    pub fn state(&self) -> (f64, f64) {
        (self.th, self.th_dot)
    }

    /// Gymnasium's observation: float32 `[cos th, sin th, th_dot]`, widened to f64.
    /// Gymnasium's dynamics given the control cost and torque term of the action.
    fn integrate(&mut self, u_cost: f64, torque: f64) -> Step {
        let costs = square(angle_normalize(self.th)) + 0.1 * square(self.th_dot) + u_cost;
        let new_th_dot = self.th_dot + (3.0 * G / (2.0 * L) * self.th.sin() + torque) * DT;
        let new_th_dot = new_th_dot.clamp(-MAX_SPEED, MAX_SPEED);
        self.th += new_th_dot * DT;
        self.th_dot = new_th_dot;
        Step {
            obs: self.obs(),
            reward: -costs,
            terminated: false,
            truncated: false,
            info: Vec::new(),
        }
    }

    fn obs(&self) -> Vec<f64> {
        vec![
            self.th.cos() as f32 as f64,
            self.th.sin() as f32 as f64,
            self.th_dot as f32 as f64,
        ]
    }
}

/// Wraps an angle into `[-pi, pi)` with Python's modulo semantics.
fn angle_normalize(x: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    (x + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI
}

impl Env for Pendulum {
    fn id(&self) -> &str {
        "Pendulum-v1"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        self.th = self.rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.th_dot = self.rng.random_range(-1.0..1.0);
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if action.len() != 1 {
            return Err(EnvError::Dimension {
                what: "action",
                got: action.len(),
                expected: 1,
            });
        }
        // Gymnasium clips in float32 and mixes f32 and f64 exactly like this (NumPy 2 promotion).
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let u_cost = (0.001f32 * square_f32(u)) as f64;
        let torque = (3.0f32 / (M * L * L) as f32 * u) as f64;
        Ok(self.integrate(u_cost, torque))
    }

    fn step_f64(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        if action.len() != 1 {
            return Err(EnvError::Dimension {
                what: "action",
                got: action.len(),
                expected: 1,
            });
        }
        // A float64 action stays float64 throughout, as in Gymnasium.
        let u = action[0].clamp(-f64::from(MAX_TORQUE), f64::from(MAX_TORQUE));
        Ok(self.integrate(0.001 * square(u), 3.0 / (M * L * L) * u))
    }

    fn dt(&self) -> f64 {
        DT
    }

    fn snapshot(&self) -> SimState {
        SimState {
            physics: vec![self.th, self.th_dot],
            aux: Vec::new(),
            elapsed_steps: 0,
        }
    }

    fn restore(&mut self, state: &SimState) -> Result<(), EnvError> {
        match state.physics.as_slice() {
            [th, th_dot] => {
                self.th = *th;
                self.th_dot = *th_dot;
                Ok(())
            }
            other => Err(EnvError::IncompatibleState {
                env: self.id().into(),
                reason: format!("physics has {} values, expected 2 (theta, theta_dot)", other.len()),
            }),
        }
    }

    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        match (qpos, qvel) {
            ([th], [th_dot]) => {
                self.th = *th;
                self.th_dot = *th_dot;
                Ok(self.obs())
            }
            _ => Err(EnvError::Dimension {
                what: "qpos+qvel",
                got: qpos.len() + qvel.len(),
                expected: 2,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_matches_python_modulo() {
        assert!((angle_normalize(3.5) - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert!((angle_normalize(-3.5) - (-3.5 + 2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert_eq!(angle_normalize(0.0), 0.0);
    }

    #[test]
    fn reset_noise_is_inside_gymnasium_ranges_and_seeded() {
        let mut env = Pendulum::new();
        let mut seen_neg = false;
        for s in 0..200 {
            env.reset(Some(s));
            let (th, th_dot) = env.state();
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&th));
            assert!((-1.0..1.0).contains(&th_dot));
            seen_neg |= th < -2.5;
        }
        assert!(seen_neg, "theta never near -pi: not uniform over (-pi, pi)");
        let a = {
            env.reset(Some(7));
            env.state()
        };
        let b = {
            env.reset(Some(7));
            env.state()
        };
        assert_eq!(a, b);
    }
}
