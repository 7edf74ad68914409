"""Train bc3's SAC on a Gymnasium env defined right here, then use the trained policy.

    pip install ./bc3-py
    python examples/python/train_custom_env.py --steps 20000

The env is a point on a plane that must reach a target: observation (x, y, target x, target y),
action a velocity in [-1, 1]^2, reward minus the distance to the target. Any env with 1-D Box
observation and action spaces works the same way.
"""

import argparse

import gymnasium
import numpy as np
from gymnasium import spaces

import bc3


class TargetReach(gymnasium.Env):
    """A point that moves by 0.1 * action per step towards a random target; 100 steps."""

    def __init__(self):
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _obs(self):
        return np.concatenate([self.pos, self.target]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, size=2)
        self.target = self.np_random.uniform(-1, 1, size=2)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.1 * np.asarray(action, dtype=np.float64), -2, 2)
        self.t += 1
        distance = float(np.linalg.norm(self.pos - self.target))
        return self._obs(), -distance, False, self.t >= 100, {"distance": distance}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--out", default="runs")
    args = parser.parse_args()

    agent = bc3.Agent(
        "sac", TargetReach(), seed=0, out=args.out, name="target-reach",
        overrides={"agent.hidden": [64, 64], "agent.batch_size": 128,
                   "trainer.learning_starts": 1000, "trainer.eval_every": 1000,
                   "trainer.eval_episodes": 5},
    )
    agent.learn(args.steps)
    print(f"final evaluation return {agent.last_learn['final_eval']:.1f}; run in {agent.run_dir}")

    # The trained policy, as SB3's predict gives it.
    env = TargetReach()
    obs, _ = env.reset(seed=123)
    done, distance = False, None
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        done, distance = terminated or truncated, info["distance"]
    print(f"distance to the target after one episode: {distance:.3f}")


if __name__ == "__main__":
    main()
