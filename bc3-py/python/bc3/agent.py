"""`bc3.Agent`: SB3's interface (`learn`, `predict`, `save`, `load`) on bc3's one trainer.

    agent = bc3.Agent("bc3", env, seed=0)          # a preset, or any TOML run config
    agent.learn(100_000)                            # env: any Gymnasium env, or a task name
    action, _ = agent.predict(obs, deterministic=True)
    agent.save("bc3-hopper")                        # bc3-hopper.bc3model
    agent = bc3.Agent.load("bc3-hopper", env=env)

`learn` writes the run directory `bc3-bench train` writes (`<out>/<name>/<algo>-<env>-s<seed>`:
config.toml, CSVs, checkpoints/last.bc3, run.rrd, summary.json), so `bc3-bench report`, `plot`
and, for bc3's own tasks, `train --resume` work on it; an Agent made on a directory holding a
checkpoint starts from it, and `learn` continues it.
"""

import copy
import json
import math
import pathlib
import signal
import sys
import threading
import tomllib

import numpy as np

from . import _bc3
from ._runtime import assets_dir

MODEL_SUFFIX = ".bc3model"

#: Exit status after SIGTERM stopped `learn` (its checkpoint written), as `bc3-bench train`'s.
EXIT_STOPPED = 75


class _Terminated(BaseException):
    """Raised by the SIGTERM handler `learn` installs, inside bc3's signal polling."""


def _toml_value(value):
    """A Python value as the TOML text `--set KEY=VALUE` takes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"override value {value} is not a finite number")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"override value {value!r} of type {type(value).__name__} has no TOML form")


def _env_id(env):
    spec = getattr(env, "spec", None)
    if spec is not None and getattr(spec, "id", None):
        return spec.id
    return type(getattr(env, "unwrapped", env)).__name__


def _eval_copy(env):
    """A second env to evaluate on: `gymnasium.make(env.spec)` where the env came from a
    registry, else a deep copy."""
    import gymnasium

    spec = getattr(env, "spec", None)
    if spec is not None and spec.entry_point is not None:
        try:
            return gymnasium.make(spec)
        except Exception:  # noqa: BLE001 - fall back to a copy, which names its own problem
            pass
    try:
        return copy.deepcopy(env)
    except Exception as e:
        raise TypeError(
            f"bc3 evaluates on a second env and could not copy {_env_id(env)} ({e}): "
            "pass one with eval_env=..."
        ) from e


class Agent:
    """An agent (`"sac"`, `"bc3"`, `"td3"`, `"ddpg"`, or a TOML config path) on `env` (a
    Gymnasium env object, stepped through Python, or a bc3 task name such as "Hopper-v5",
    stepped natively with no Python in the loop).

    `overrides` take the keys of `bc3-bench train --set` (`{"agent.members": 7}`); the
    aggregation rules are the built-in ones, named as in the config (`"mean"`, `"min"`,
    `"redq(2)"`, ...): a rule written in Python is not supported. `device` is `flex` or
    `ndarray` (CPU) or a GPU in a build with that feature; `threads` 0 means one per core.
    """

    def __init__(self, preset_or_config, env, seed=None, out="runs", name=None, overrides=None,
                 eval_env=None, device="flex", threads=0, _learner=None):
        if _learner is not None:
            self._learner = _learner
            return
        spec = str(preset_or_config)
        native = isinstance(env, str)
        env_id = env if native else _env_id(env)
        items = [f"{k}={_toml_value(v)}" for k, v in (overrides or {}).items()]
        config, algo, seed_used = _bc3.resolve_config(spec, env_id, seed, items)
        run_name = name or (spec if spec in _bc3.PRESETS else pathlib.Path(spec).stem)
        run_dir = pathlib.Path(out) / run_name / f"{algo}-{env_id.replace('/', '-')}-s{seed_used}"
        if native:
            self._learner = _bc3.Learner(config, str(run_dir), assets_dir=assets_dir(),
                                         device=device, threads=threads)
        else:
            if eval_env is None:
                eval_env = _eval_copy(env)
            self._learner = _bc3.Learner(config, str(run_dir), env=env, eval_env=eval_env,
                                         device=device, threads=threads)

    def learn(self, total_timesteps, progress_bar=True, rerun="save", step_callback=None):
        """Trains until the run has `total_timesteps` env steps (continuing from the run
        directory's checkpoint where there is one) and returns the agent.

        Ctrl-C stops at the next step with the checkpoint written and raises KeyboardInterrupt;
        SIGTERM (a cluster's preemption) does the same and exits with status 75, as
        `bc3-bench train` does. `learn` again on the same run directory resumes.
        `rerun`: "save" (run.rrd), "spawn", "connect[=URL]" or "off".
        `step_callback(step, action, reward, terminated, truncated, next_obs, obs, episode,
        info)` runs on this thread after every env step while the trainer waits (this agent's
        `predict`, `save` and `num_timesteps` work inside it); a false return stops training
        there, its exception stops it and propagates (SB3's callbacks go through it: bc3.SAC).
        """
        previous = None
        if threading.current_thread() is threading.main_thread():
            def on_sigterm(signum, frame):
                raise _Terminated()

            previous = signal.signal(signal.SIGTERM, on_sigterm)
        try:
            self.last_learn = self._learner.learn(int(total_timesteps), progress_bar, rerun, step_callback)
        except _Terminated:
            print(f"bc3: stopped by SIGTERM; checkpoint in {self.run_dir}/checkpoints; "
                  "learn() on the same run directory resumes", file=sys.stderr)
            raise SystemExit(EXIT_STOPPED) from None
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        return self

    def predict(self, observation, deterministic=True):
        """`(action, None)` for one observation `[obs_dim]` or a batch `[n, obs_dim]`, as SB3's
        `predict` returns it; actions are float32 within the env's bounds."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = np.ascontiguousarray(obs.reshape(1, -1) if single else obs)
        if batch.ndim != 2:
            raise ValueError(f"predict: observation of shape {obs.shape}; give [obs_dim] or [n, obs_dim]")
        actions = self._learner.predict(batch, deterministic)
        return (actions[0] if single else actions), None

    def save(self, path):
        """Writes the agent (config, weights, optimiser state; no replay buffer) to `path`
        (`.bc3model` is appended when it has no suffix); returns the path written."""
        path = pathlib.Path(path)
        if path.suffix == "":
            path = path.with_suffix(MODEL_SUFFIX)
        self._learner.save(str(path))
        return path

    @classmethod
    def load(cls, path, env=None, out=None, eval_env=None, device="flex", threads=0):
        """An agent from a file `save` wrote. Without `env` it can `predict`; with one (a
        Gymnasium env, or the saved task's name) it can also `learn` again, into `out`."""
        path = pathlib.Path(path)
        if not path.exists() and path.suffix == "":
            path = path.with_suffix(MODEL_SUFFIX)
        run_dir = None
        kwargs = {"device": device, "threads": threads}
        if isinstance(env, str):
            kwargs["assets_dir"] = assets_dir()
        elif env is not None:
            kwargs["env"] = env
            kwargs["eval_env"] = eval_env if eval_env is not None else _eval_copy(env)
        if env is not None:
            run_dir = str(pathlib.Path(out or "runs") / path.stem)
        learner = _bc3.Learner.load(str(path), run_dir=run_dir, **kwargs)
        return cls(None, None, _learner=learner)

    @property
    def num_timesteps(self):
        """Env steps trained so far."""
        return self._learner.num_timesteps

    @property
    def run_dir(self):
        """The run directory `learn` writes (None for an agent loaded without an env)."""
        d = self._learner.run_dir
        return None if d is None else pathlib.Path(d)

    @property
    def saved_by(self):
        """What produced the model file this agent was loaded from, as a dict (`build_commit`,
        `kernel_code_path`, `cpu`, ...; "unknown" for a file saved before bc3 recorded it), or
        None for an agent not loaded from a file."""
        text = self._learner.saved_by_toml
        return None if text is None else tomllib.loads(text)

    @property
    def config(self):
        """The resolved run config, as TOML text (what the run directory's config.toml holds)."""
        return self._learner.config_toml

