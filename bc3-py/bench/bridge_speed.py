"""The cost of the Python crossing: env steps/s of SAC's learning phase (one update per env
step) for bc3 on a Gymnasium env object (Python in the loop), bc3 on the same task natively (no
Python in the loop), `bc3.SAC` (the SB3-compatible class, called exactly as the SB3 column is),
and Stable-Baselines3 on the same env objects with the same networks, batch and buffer, at one
thread, in interleaved rounds.

    python bc3-py/bench/bridge_speed.py --tasks Pendulum-v1,Hopper-v5 --rounds 3 --steps 3000

Run it in a venv with bc3 installed (pip install ./bc3-py) and, for the SB3 column,
stable-baselines3 and torch. Pause other work first (`uptime` before and after): a figure
taken while something else runs is not a figure. Prints one CSV row per (round, task, impl).
"""

import argparse
import os
import sys
import tempfile
import time
import warnings

import gymnasium
import numpy as np

import bc3

# Per task: hidden widths, batch, warm-up steps (SB3 and bc3 alike).
SHAPES = {"Pendulum-v1": ([64, 64], 128, 1000), "Hopper-v5": ([256, 256], 256, 1000)}


def bc3_rate(task, native, steps, out, phase="learning"):
    """bc3's env steps/s in the learning phase, or (`phase="warmup"`) in the warm-up phase:
    random actions, no updates, what the crossing costs without the updates beside it."""
    hidden, batch, warmup = SHAPES[task]
    if phase == "warmup":
        warmup = 100
    env = task if native else gymnasium.make(task)
    eval_env = None if native else gymnasium.make(task)
    agent = bc3.Agent("sac", env, eval_env=eval_env, seed=0, out=out, threads=1, overrides={
        "agent.hidden": hidden, "agent.batch_size": batch,
        "trainer.learning_starts": warmup if phase == "learning" else 10**9,
        "trainer.eval_every": 0, "trainer.checkpoint_every": 0, "trainer.buffer_capacity": 100_000})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the warm-up phase's "no gradient update will run"
        agent.learn(warmup + 1, progress_bar=False, rerun="off")
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        agent.learn(warmup + 1 + steps, progress_bar=False, rerun="off")
    return steps / (time.perf_counter() - t)


def sb3_rate(task, steps, sac_class=None, **extra):
    """SB3's SAC, or with `sac_class` another class called the same way (`bc3.SAC`)."""
    if sac_class is None:
        import torch
        from stable_baselines3 import SAC

        torch.set_num_threads(1)
        sac_class = SAC
    hidden, batch, warmup = SHAPES[task]
    model = sac_class("MlpPolicy", gymnasium.make(task), policy_kwargs={"net_arch": hidden},
                      batch_size=batch, learning_starts=warmup, buffer_size=100_000, train_freq=1,
                      gradient_steps=1, seed=0, device="cpu", verbose=0, **extra)
    model.learn(warmup + 1)
    t = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t)


def gym_rate(task, steps):
    """Gymnasium's own step with random actions (resetting at episode ends): what the bridge
    adds on top of is `1/bridge - 1/native - 1/gym` seconds a step."""
    env = gymnasium.make(task)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="Pendulum-v1,Hopper-v5")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--impls", default="bc3-bridge,bc3-native,bc3-sb3,sb3,gym")
    p.add_argument("--phase", default="learning", choices=["learning", "warmup"],
                   help="warmup: bc3's rows without updates (e.g. --steps 6000 "
                        "--impls bc3-bridge,bc3-native,gym)")
    args = p.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print(f"# load before: {os.getloadavg()}", file=sys.stderr)
    print("round,task,impl,env_steps_per_s")
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for task in args.tasks.split(","):
                for impl in args.impls.split(","):
                    out = os.path.join(tmp, f"r{r}-{impl}")
                    if impl == "bc3-bridge":
                        rate = bc3_rate(task, False, args.steps, out, args.phase)
                    elif impl == "bc3-native":
                        rate = bc3_rate(task, True, args.steps, out, args.phase)
                    elif impl == "gym":
                        rate = gym_rate(task, args.steps)
                    elif impl == "bc3-sb3":
                        rate = sb3_rate(task, args.steps, bc3.SAC, bc3_out=out, bc3_threads=1)
                    else:
                        rate = sb3_rate(task, args.steps)
                    print(f"{r},{task},{impl},{rate:.1f}", flush=True)
    print(f"# load after: {os.getloadavg()}", file=sys.stderr)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
