//! Walker2d-v5 (`gymnasium/envs/mujoco/walker2d_v5.py`, default arguments, `walker2d_v5.xml`).

use super::planar::{PlanarBody, PlanarWalker};
use super::sim::MujocoSim;

/// Planar biped: obs `qpos[1:] ++ clip(qvel, -10, 10)` (17), reward forward + healthy - ctrl.
pub type Walker2d = PlanarWalker<Walker2dBody>;

/// Walker2d's id and health test.
#[derive(Debug, Clone, Copy, Default)]
pub struct Walker2dBody;

impl PlanarBody for Walker2dBody {
    const ID: &'static str = "Walker2d-v5";

    /// z in (0.8, 2.0) and angle in (-1, 1), strict.
    fn is_healthy(sim: &MujocoSim) -> bool {
        let q = sim.data().qpos();
        let (z, angle) = (q[1], q[2]);
        0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
    }
}
