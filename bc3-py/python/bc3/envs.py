"""`bc3.make(id)`: bc3-envs' tasks as `gymnasium.Env`s.

The simulation steps in Rust. The reset noise is drawn in Python from Gymnasium's own
`np_random`, in the order and with the distributions of Gymnasium's `reset_model`, and the
resulting start state is handed to the native env; so on the same seed and actions an env from
`bc3.make(id)` gives the observations, rewards and flags of `gymnasium.make(id)`.
"""

import copy

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _bc3
from ._runtime import assets_dir

KNOWN_IDS = tuple(_bc3.KNOWN_IDS)

# Gymnasium v5's reset noise per MuJoCo task: (qvel noise kind, scale). qpos always gets
# U(-scale, scale); qvel gets U(-scale, scale) ("uniform") or scale * N(0, 1) ("normal").
_RESET_NOISE = {
    "Hopper-v5": ("uniform", 5e-3),
    "Walker2d-v5": ("uniform", 5e-3),
    "HalfCheetah-v5": ("normal", 0.1),
    "Ant-v5": ("normal", 0.1),
    "Humanoid-v5": ("uniform", 1e-2),
    "HumanoidStandup-v5": ("uniform", 1e-2),
    "InvertedPendulum-v5": ("uniform", 0.01),
    "InvertedDoublePendulum-v5": ("normal", 0.1),
}

class Bc3Env(gymnasium.Env):
    """A task of bc3-envs (MuJoCo or Pendulum) behind Gymnasium's API, with its time limit."""

    metadata = {"render_modes": []}

    def __init__(self, env_id, max_episode_steps=None):
        if env_id not in KNOWN_IDS:
            raise gymnasium.error.Error(
                f"bc3 has no env '{env_id}'; known ids: {', '.join(KNOWN_IDS)}"
            )
        self._id = env_id
        self._max_episode_steps = max_episode_steps
        assets = assets_dir()
        self._native = _bc3.NativeEnv(env_id, assets, max_episode_steps)
        low, high = self._native.action_bounds
        self.action_space = spaces.Box(
            np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32
        )
        model_file = _bc3.model_file(env_id)
        # Gymnasium's dtypes: float32 observations for Pendulum-v1, float64 for MuJoCo tasks.
        self._obs_dtype = np.float64 if model_file else np.float32
        low, high = self._native.observation_bounds
        self.observation_space = spaces.Box(
            np.asarray(low, dtype=self._obs_dtype), np.asarray(high, dtype=self._obs_dtype),
            dtype=self._obs_dtype,
        )
        if model_file is None:
            self._init_qpos = self._init_qvel = None
        else:
            import mujoco

            model = mujoco.MjModel.from_xml_path(f"{assets}/{model_file}")
            self._init_qpos = np.array(model.qpos0, dtype=np.float64).ravel()
            self._init_qvel = np.zeros(model.nv, dtype=np.float64)
        self.spec = gymnasium.envs.registration.EnvSpec(
            id=f"bc3/{env_id}",
            entry_point="bc3.envs:Bc3Env",
            kwargs={"env_id": env_id, "max_episode_steps": max_episode_steps},
        )

    @property
    def dt(self):
        """Simulated seconds per step."""
        return self._native.dt

    def _start_state(self):
        """Gymnasium's reset noise for this task, drawn from `self.np_random`."""
        rng = self.np_random
        if self._id == "Pendulum-v1":
            high = np.array([np.pi, 1.0])
            th, thdot = rng.uniform(low=-high, high=high)
            return [float(th)], [float(thdot)]
        kind, scale = _RESET_NOISE[self._id]
        qpos = self._init_qpos + rng.uniform(low=-scale, high=scale, size=self._init_qpos.size)
        if kind == "uniform":
            qvel = self._init_qvel + rng.uniform(low=-scale, high=scale, size=self._init_qvel.size)
        else:
            qvel = self._init_qvel + scale * rng.standard_normal(self._init_qvel.size)
        return qpos.tolist(), qvel.tolist()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        qpos, qvel = self._start_state()
        obs = self._native.reset_to(qpos, qvel)
        return obs.astype(self._obs_dtype, copy=False), {}

    def step(self, action):
        a = np.asarray(action)
        if a.dtype != np.float32 and a.dtype != np.float64:
            a = a.astype(np.float64)
        obs, reward, terminated, truncated, info = self._native.step(np.ascontiguousarray(a).reshape(-1))
        return obs.astype(self._obs_dtype, copy=False), float(reward), terminated, truncated, info

    def __deepcopy__(self, memo):
        twin = Bc3Env(self._id, self._max_episode_steps)
        twin._np_random = copy.deepcopy(self._np_random, memo)
        return twin


def make(env_id, max_episode_steps=None):
    """The bc3-envs task `env_id` (e.g. "Hopper-v5") as a `gymnasium.Env`, with Gymnasium's
    default time limit (1000 steps, 200 for Pendulum-v1) unless `max_episode_steps` is given."""
    return Bc3Env(env_id, max_episode_steps)
