"""bc3: Bagged Critic for Continuous Control, from Python.

    import bc3, gymnasium
    env = gymnasium.make("Pendulum-v1")             # any Gymnasium env with Box spaces
    agent = bc3.Agent("sac", env, seed=0).learn(10_000)
    action, _ = agent.predict(obs, deterministic=True)

`bc3.make("Hopper-v5")` gives bc3's own MuJoCo tasks as Gymnasium envs (the same
observations, rewards and flags as `gymnasium.make`, stepped in Rust), and
`bc3.Agent("bc3", "Hopper-v5")` trains on one with no Python in the loop. `from bc3 import SAC`
(also TD3, DDPG, BC3) stands in for `from stable_baselines3 import SAC`: SB3's arguments,
defaults and methods on bc3's trainer (docs/sb3.md).
"""

from ._runtime import load_mujoco as _load_mujoco

_load_mujoco()

from . import _bc3  # noqa: E402 - after MuJoCo's library is loaded
from .agent import EXIT_STOPPED, Agent  # noqa: E402
from .envs import KNOWN_IDS, Bc3Env, make  # noqa: E402
from .sb3 import BC3, DDPG, SAC, TD3  # noqa: E402

PRESETS = tuple(_bc3.PRESETS)
__version__ = _bc3.__version__

__all__ = ["Agent", "BC3", "Bc3Env", "DDPG", "EXIT_STOPPED", "KNOWN_IDS", "PRESETS", "SAC", "TD3",
           "make", "__version__"]
