"""What `learn(callback=...)` costs a step: bc3.SAC's warm-up phase (no updates, so the step is
the env and the bridge alone) without a callback and with an SB3-style callback that does
nothing, interleaved rounds, microseconds per env step (median of the rounds).

    python callback_cost.py Pendulum-v1 20000          # bc3's native task
    python callback_cost.py Pendulum-v1 20000 python   # gymnasium.make's env through the bridge
"""

import statistics
import sys
import time

import gymnasium

import bc3
from bc3.callbacks import BaseCallback


class Noop(BaseCallback):
    """A callback that only goes on."""

    def _on_step(self):
        return True


def main():
    env_id, steps = sys.argv[1], int(sys.argv[2])
    python_env = len(sys.argv) > 3
    us = {"none": [], "noop": []}
    for _ in range(3):
        for kind in us:
            env = gymnasium.make(env_id) if python_env else env_id
            model = bc3.SAC("MlpPolicy", env, learning_starts=steps + 1, seed=0, bc3_out=None,
                            bc3_threads=1)
            began = time.perf_counter()
            model.learn(steps, callback=Noop() if kind == "noop" else None)
            us[kind].append((time.perf_counter() - began) / steps * 1e6)
    where = "python env" if python_env else "native"
    for kind, values in us.items():
        print(f"{env_id} {where} {kind}: us/step {[round(v, 1) for v in values]} "
              f"median {statistics.median(values):.1f}")


if __name__ == "__main__":
    main()
