"""Runs a policy exported by `bc3-bench export` with numpy alone (plus the `safetensors` reader).

    python scripts/exported_policy.py policy.safetensors                # prints the metadata
    python scripts/exported_policy.py policy.safetensors --check FILE   # (tests) compares actions

FILE is JSON {"obs": [[...], ...], "actions": [[...], ...]} with bc3's deterministic actions.
"""
import json
import sys

import numpy as np
from safetensors import safe_open


def load_policy(path):
    """The deterministic policy of an exported run: obs [N, obs_dim] -> actions [N, act_dim]."""
    with safe_open(path, framework="numpy") as f:
        meta = f.metadata()
        w = {k: f.get_tensor(k) for k in f.keys()}
    act = {"relu": lambda x: np.maximum(x, 0), "tanh": np.tanh, "silu": lambda x: x / (1 + np.exp(-x))}[meta["activation"]]
    low, high = (np.array(json.loads(meta[k]), dtype=np.float32) for k in ("action_low", "action_high"))
    scale, offset = (high - low) / np.float32(2), (high + low) / np.float32(2)
    n, a = int(meta["actor_layers"]), int(meta["act_dim"])

    def policy(obs):
        h = np.asarray(obs, dtype=np.float32)
        for i in range(n):
            h = h @ w[f"actor.layers.{i}.weight"] + w[f"actor.layers.{i}.bias"]
            h = act(h) if i < n - 1 else h
        mean = h[:, :a]  # squashed_gaussian: [mean | log_std]; deterministic: all of it
        return scale * np.tanh(mean) + offset

    return policy, meta


if __name__ == "__main__":
    policy, meta = load_policy(sys.argv[1])
    if len(sys.argv) == 4 and sys.argv[2] == "--check":
        case = json.load(open(sys.argv[3]))
        got = policy(np.array(case["obs"], dtype=np.float32))
        err = float(np.max(np.abs(got - np.array(case["actions"], dtype=np.float32))))
        print(json.dumps({"max_abs_diff": err, "n": len(case["obs"]), "algorithm": meta["algorithm"]}))
        sys.exit(0 if err <= 1e-5 else 1)
    print(json.dumps(meta, indent=2))
