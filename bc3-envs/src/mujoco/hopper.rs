//! Hopper-v5 (`gymnasium/envs/mujoco/hopper_v5.py`, default arguments).

use super::planar::{PlanarBody, PlanarWalker};
use super::sim::MujocoSim;

/// One-legged hopper: obs `qpos[1:] ++ clip(qvel, -10, 10)` (11), reward forward + healthy - ctrl.
pub type Hopper = PlanarWalker<HopperBody>;

/// Hopper's id and health test.
#[derive(Debug, Clone, Copy, Default)]
pub struct HopperBody;

impl PlanarBody for HopperBody {
    const ID: &'static str = "Hopper-v5";

    /// `state_vector()[2:]` in (-100, 100), z in (0.7, inf), angle in (-0.2, 0.2), all strict.
    fn is_healthy(sim: &MujocoSim) -> bool {
        let q = sim.data().qpos();
        let (z, angle) = (q[1], q[2]);
        sim.state_vector().skip(2).all(|s| -100.0 < s && s < 100.0)
            && 0.7 < z
            && z < f64::INFINITY
            && -0.2 < angle
            && angle < 0.2
    }
}
