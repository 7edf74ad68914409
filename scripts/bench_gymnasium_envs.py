"""Gymnasium's own env steps/s, the reference for `bc3-bench bench env`.

Same protocol as the Rust side: pre-drawn uniform random float32 actions, reset on
termination or truncation, single thread, median over repeats. Prints one JSON object per task.
Run by `bc3-bench bench env` with the venv of `scripts/bootstrap.sh --venv`.
"""

import json
import statistics
import sys
import time

import gymnasium as gym
import numpy as np


def bench(env_id: str, steps: int, repeats: int) -> float:
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(1024, low.shape[0])).astype(np.float32)
    rates = []
    env.reset(seed=0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[i % 1024])
            if terminated or truncated:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    steps, repeats, ids = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
    for env_id in ids:
        print(json.dumps({"env": env_id, "steps_per_s": bench(env_id, steps, repeats)}), flush=True)


if __name__ == "__main__":
    main()
