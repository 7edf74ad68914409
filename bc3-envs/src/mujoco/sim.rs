//! The shared MuJoCo simulation of every task: model loading, `frame_skip` stepping, Gymnasium's
//! `set_state`, seeded reset noise, integration-state snapshots, body poses and geoms.

use std::path::Path;
use std::sync::Arc;

use bc3_core::{Action, BodyPose, EnvError, GeomKind, GeomShape};
use mujoco_rs::wrappers::mj_data::{MjData, MjtState};
use mujoco_rs::wrappers::mj_model::{MjModel, MjtGeomBase, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// `mjSTATE_INTEGRATION`: everything `mj_step` reads, solver warm start included (a
/// qpos/qvel/act/time copy alone lets Humanoid rollouts diverge).
const STATE_SPEC: u32 = MjtState::mjSTATE_INTEGRATION as u32;

/// Reset noise added to the initial state, per element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// U(-scale, scale).
    Uniform(f64),
    /// scale * N(0, 1).
    Normal(f64),
}

/// One loaded model with its data, as Gymnasium's `MujocoEnv` holds them.
#[derive(Debug)]
pub struct MujocoSim {
    id: &'static str,
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    frame_skip: usize,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    rng: ChaCha8Rng,
}

impl MujocoSim {
    /// Loads `xml` for task `id`; `frame_skip` physics steps make one env step.
    pub fn load(id: &'static str, xml: &Path, frame_skip: usize) -> Result<Self, EnvError> {
        let model = MjModel::from_xml(xml).map_err(|e| EnvError::Simulator {
            env: id.into(),
            message: format!("loading {}: {e:?}", xml.display()),
        })?;
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Self {
            id,
            model,
            data,
            frame_skip,
            init_qpos,
            init_qvel,
            rng: ChaCha8Rng::seed_from_u64(0),
        })
    }

    /// The loaded model.
    pub fn model(&self) -> &MjModel {
        &self.model
    }

    /// The simulation data (positions, velocities, derived quantities).
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// `model.opt.timestep * frame_skip`, seconds per env step.
    pub fn dt(&self) -> f64 {
        self.model.opt().timestep * self.frame_skip as f64
    }

    /// Physics timestep, seconds.
    pub fn timestep(&self) -> f64 {
        self.model.opt().timestep
    }

    /// `qpos` right after loading (Gymnasium's `init_qpos`).
    pub fn init_qpos(&self) -> &[f64] {
        &self.init_qpos
    }

    /// `qvel` right after loading (Gymnasium's `init_qvel`).
    pub fn init_qvel(&self) -> &[f64] {
        &self.init_qvel
    }

    /// Re-seeds the reset-noise generator.
    pub fn seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// `mj_resetData`.
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// Gymnasium's `set_state`: writes qpos and qvel, then `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        let (nq, nv) = (self.init_qpos.len(), self.init_qvel.len());
        if qpos.len() != nq {
            return Err(EnvError::Dimension {
                what: "qpos",
                got: qpos.len(),
                expected: nq,
            });
        }
        if qvel.len() != nv {
            return Err(EnvError::Dimension {
                what: "qvel",
                got: qvel.len(),
                expected: nv,
            });
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        Ok(())
    }

    /// Gymnasium's `reset_model`: `set_state(init_qpos + qpos_noise, init_qvel + qvel_noise)`,
    /// drawing the qpos noise first as Gymnasium does.
    pub fn reset_with_noise(&mut self, qpos_noise: Noise, qvel_noise: Noise) -> Result<(), EnvError> {
        let dq = self.noise(qpos_noise, self.init_qpos.len());
        let dv = self.noise(qvel_noise, self.init_qvel.len());
        let qpos: Vec<f64> = self.init_qpos.iter().zip(dq).map(|(a, b)| a + b).collect();
        let qvel: Vec<f64> = self.init_qvel.iter().zip(dv).map(|(a, b)| a + b).collect();
        self.set_state(&qpos, &qvel)
    }

    fn noise(&mut self, kind: Noise, n: usize) -> Vec<f64> {
        match kind {
            // NumPy's `uniform(low, high)` formula.
            Noise::Uniform(s) => (0..n).map(|_| -s + 2.0 * s * self.rng.random::<f64>()).collect(),
            Noise::Normal(s) => (0..n).map(|_| s * self.rng.sample::<f64, _>(StandardNormal)).collect(),
        }
    }

    /// Gymnasium's `do_simulation`: `ctrl = action`, `frame_skip` x `mj_step`, then
    /// `mj_rnePostConstraint` so that `cfrc_ext` is valid.
    /// The action reaches `ctrl` unrounded at either precision.
    pub fn do_simulation(&mut self, action: Action<'_>) -> Result<(), EnvError> {
        let nu = self.data.ctrl().len();
        if action.len() != nu {
            return Err(EnvError::Dimension {
                what: "action",
                got: action.len(),
                expected: nu,
            });
        }
        for (i, c) in self.data.ctrl_mut().iter_mut().enumerate() {
            *c = action.get(i);
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
        Ok(())
    }

    /// Physics only: `ctrl = action`, then `frame_skip` x `mj_step`, nothing else (the floor
    /// that `bench env` compares the full env step against).
    pub fn step_physics(&mut self, action: &[f32]) {
        for (c, a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(*a);
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
    }

    /// `concat(qpos, qvel)`, Gymnasium's `state_vector()`.
    pub fn state_vector(&self) -> impl Iterator<Item = f64> + '_ {
        self.data.qpos().iter().chain(self.data.qvel()).copied()
    }

    /// The integration state (`mjSTATE_INTEGRATION`).
    pub fn physics_state(&self) -> Vec<f64> {
        self.data.state(STATE_SPEC).into_vec()
    }

    /// Restores an integration state taken by [`MujocoSim::physics_state`].
    pub fn set_physics_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let expected = self.model.state_size(STATE_SPEC);
        if state.len() != expected {
            return Err(EnvError::IncompatibleState {
                env: self.id.into(),
                reason: format!("physics has {} values, expected {expected}", state.len()),
            });
        }
        self.data.set_state(state, STATE_SPEC).map_err(|e| EnvError::Simulator {
            env: self.id.into(),
            message: format!("{e:?}"),
        })
    }

    /// Mass-weighted mean of the bodies' centres of mass, x and y (Gymnasium's `mass_center`).
    pub fn mass_center_xy(&self) -> [f64; 2] {
        let mass = self.model.body_mass();
        let xipos = self.data.xipos();
        let total: f64 = mass.iter().sum();
        let (mut x, mut y) = (0.0, 0.0);
        for (m, p) in mass.iter().zip(xipos) {
            x += m * p[0];
            y += m * p[1];
        }
        [x / total, y / total]
    }

    /// World poses of all bodies, `[nbody]`.
    pub fn body_poses(&self) -> Vec<BodyPose> {
        self.data
            .xpos()
            .iter()
            .zip(self.data.xquat())
            .map(|(p, q)| BodyPose { pos: *p, quat: *q })
            .collect()
    }

    /// Body names, `[nbody]`.
    pub fn body_names(&self) -> Vec<String> {
        (0..self.model.nbody() as usize)
            .map(|i| {
                self.model
                    .id_to_name(MjtObjBase::mjOBJ_BODY, i)
                    .filter(|n| !n.is_empty())
                    .map_or_else(|| format!("body{i}"), str::to_owned)
            })
            .collect()
    }

    /// Every geom with its shape, size and pose in its body's frame.
    pub fn geoms(&self) -> Vec<GeomShape> {
        let m = &self.model;
        let (types, sizes, pos, quat, bodies, rgba) = (
            m.geom_type(),
            m.geom_size(),
            m.geom_pos(),
            m.geom_quat(),
            m.geom_bodyid(),
            m.geom_rgba(),
        );
        (0..types.len())
            .map(|i| GeomShape {
                name: m
                    .id_to_name(MjtObjBase::mjOBJ_GEOM, i)
                    .filter(|n| !n.is_empty())
                    .map_or_else(|| format!("geom{i}"), str::to_owned),
                body: bodies[i] as usize,
                kind: match types[i] {
                    MjtGeomBase::mjGEOM_PLANE => GeomKind::Plane,
                    MjtGeomBase::mjGEOM_SPHERE => GeomKind::Sphere,
                    MjtGeomBase::mjGEOM_CAPSULE => GeomKind::Capsule,
                    MjtGeomBase::mjGEOM_ELLIPSOID => GeomKind::Ellipsoid,
                    MjtGeomBase::mjGEOM_CYLINDER => GeomKind::Cylinder,
                    MjtGeomBase::mjGEOM_BOX => GeomKind::Box,
                    _ => GeomKind::Other,
                },
                size: sizes[i],
                pos: pos[i],
                quat: quat[i],
                rgba: rgba[i],
            })
            .collect()
    }
}
