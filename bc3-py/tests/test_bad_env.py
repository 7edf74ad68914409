"""A Python env that returns something bc3 cannot use gets a Python exception naming the
problem (never a panic or an abort), an env's own exception comes through with its traceback,
and the run's last checkpoint stays intact."""

import traceback

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import bc3

from conftest import QUICK_SAC

# Small runs: random actions for 300 steps, then updates; a checkpoint every 500 steps.
SMALL = {"trainer.learning_starts": 300, "trainer.eval_every": 0, "trainer.checkpoint_every": 500,
         "agent.hidden": [16, 16], "agent.batch_size": 32}


class ToyEnv(gymnasium.Env):
    """A 1-D point pushed by its action; each test breaks one thing at step `at`."""

    def __init__(self, fault=None, at=5):
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.fault, self.at, self.t, self.x = fault, at, 0, 0.0

    def _obs(self):
        obs = np.array([self.x, self.t / 100.0])
        if self.t == self.at:
            if self.fault == "shape":
                return np.zeros(3)
            if self.fault == "dtype":
                return np.array(["a", "b"])
            if self.fault == "nan":
                obs[1] = np.nan
            if self.fault == "inf":
                obs[0] = np.inf
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, float(self.np_random.uniform(-1, 1))
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        self.x += 0.1 * float(action[0])
        reward = -abs(self.x)
        if self.fault == "raise" and self.total_steps() >= self.at:
            self.explode()
        if self.fault == "reward" and self.t == self.at:
            reward = float("inf")
        truncated = self.t >= 50
        if self.fault == "old_api":
            return self._obs(), reward, truncated, {}
        return self._obs(), reward, False, truncated, {}

    # A step counter across episodes, for faults late in a run.
    _count = 0

    def total_steps(self):
        ToyEnv._count += 1
        return ToyEnv._count

    def explode(self):
        raise RuntimeError("the toy env broke")


def agent(fault, out, at=5):
    return bc3.Agent("sac", ToyEnv(fault, at), eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)


def test_observation_of_the_wrong_shape(out):
    with pytest.raises(ValueError, match=r"observation of shape \[3\].*says \(2,\)"):
        agent("shape", out).learn(1000, progress_bar=False)


def test_observation_of_the_wrong_dtype(out):
    with pytest.raises(TypeError, match="dtype <U1.*floating-point"):
        agent("dtype", out).learn(1000, progress_bar=False)


def test_nan_in_an_observation(out):
    with pytest.raises(ValueError, match="NaN at index 1"):
        agent("nan", out).learn(1000, progress_bar=False)


def test_inf_in_an_observation(out):
    with pytest.raises(ValueError, match="inf at index 0"):
        agent("inf", out).learn(1000, progress_bar=False)


def test_inf_reward(out):
    with pytest.raises(ValueError, match="reward inf"):
        agent("reward", out).learn(1000, progress_bar=False)


def test_old_four_tuple_step(out):
    with pytest.raises(TypeError, match="old 4-tuple"):
        agent("old_api", out).learn(1000, progress_bar=False)


def test_non_box_action_space(out):
    env = ToyEnv()
    env.action_space = spaces.Discrete(3)
    with pytest.raises(TypeError, match="action space is Discrete.*needs a gymnasium.spaces.Box"):
        bc3.Agent("sac", env, out=out)


def test_non_box_observation_space(out):
    env = ToyEnv()
    env.observation_space = spaces.Dict({"x": spaces.Box(-1, 1, shape=(1,))})
    with pytest.raises(TypeError, match="observation space is Dict.*FlattenObservation"):
        bc3.Agent("sac", env, out=out)


def test_env_exception_propagates_and_checkpoint_survives(out):
    ToyEnv._count = 0
    a = agent("raise", out, at=720)
    with pytest.raises(RuntimeError, match="the toy env broke") as info:
        a.learn(2000, progress_bar=False)
    frames = [f.name for f in traceback.extract_tb(info.value.__traceback__)]
    assert "explode" in frames, frames  # the env's own traceback
    # The checkpoint of step 500 is intact: a new agent on the directory starts from it.
    again = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)
    assert again.num_timesteps == 500
    assert again.run_dir == a.run_dir
    again.learn(600, progress_bar=False)
    assert again.num_timesteps == 600


def test_bias_needs_a_native_task(out):
    with pytest.raises(ValueError, match="bias_every.*native|bias_every.*bc3-envs"):
        bc3.Agent(QUICK_SAC, gymnasium.make("Pendulum-v1"), out=out,
                  overrides={"trainer.bias_every": 1000})
