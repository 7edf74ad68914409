"""Stable-Baselines3's off-policy algorithms on bc3's trainer: `from bc3 import SAC` in place of
`from stable_baselines3 import SAC`, as sbx does.

    from bc3 import SAC                      # was: from stable_baselines3 import SAC
    model = SAC("MlpPolicy", "Pendulum-v1", verbose=1).learn(10_000)
    action, _ = model.predict(obs, deterministic=True)
    model.save("sac_pendulum")               # writes sac_pendulum.bc3model
    model = SAC.load("sac_pendulum")

`SAC`, `TD3` and `DDPG` take Stable-Baselines3 2.x's constructor arguments with its defaults;
`BC3` is SAC with five bagged critics and mean rules (the paper's Table 1). Every argument maps
onto one bc3 run config (`model.bc3_config`), with every key set, so nothing of a bc3 preset
leaks through; a value bc3 cannot honour raises NotImplementedError or ValueError naming the
argument, never ignored (docs/sb3.md has the table). bc3's trainer needs a run directory:
`bc3_out` (default "runs") holds `sb3/<algo>-<env>-s<seed>[_<n>]`, always a new one, so a model
never starts from another's checkpoint; `bc3_out=None` uses a temporary directory removed with
the model.
"""

import collections
import contextlib
import csv
import inspect
import pathlib
import re
import secrets
import shutil
import sys
import tempfile
import time
import weakref

import numpy as np

from . import _bc3, callbacks, tensorboard
from ._runtime import assets_dir
from .agent import MODEL_SUFFIX, Agent, _env_id, _toml_value
from .logger import Logger
from .sb3_arguments import (
    _REPLAY_ARGUMENTS,
    _TAIL_ARGUMENTS,
    _BC3_ARGUMENTS,
    _SINGLE_VALUED,
    _POLICY_KWARGS,
    _SDE_POLICY_KWARGS,
    _integer,
    _require,
    _constant_learning_rate,
    _gradient_steps,
    _exploration_noise,
    _temperature,
    _activation,
    _hidden,
    _check_policy_kwargs,
    _reserve_run_dir,
    _resolve_env,
    _device,
)

#: metrics.csv's columns that SB3's `train/` values are, as they are (where the row has them).
_TRAIN_COLUMNS = {"actor_loss": "train/actor_loss", "alpha": "train/ent_coef",
                  "alpha_loss": "train/ent_coef_loss"}


def _config_value(config_toml, key):
    """A scalar of a resolved config, as text (`name`, `env`, `members`, `actor_lr`: each key
    stands once in the TOML the extension writes, on a line of its own)."""
    found = re.search(rf"^{key} = \"?([^\"\n]*)\"?$", config_toml, re.M)
    return found.group(1) if found else None


def _sb3_table(values):
    """SB3's console table (its HumanOutputFormat): a `tag/` row per group, then its keys
    indented; floats as `%-8.3g`."""
    rows, tag = [], None
    for key in sorted(values):
        group, slash, name = key.partition("/")
        if not slash:
            group, name = "", key
        if group != tag and group:
            rows.append((group + "/", ""))
        tag = group
        value = values[key]
        rows.append((("   " if group else "") + name,
                     f"{value:<8.3g}" if isinstance(value, float) else str(value)))
    key_width = max(len(k) for k, _ in rows)
    value_width = max(len(v) for _, v in rows)
    dashes = "-" * (key_width + value_width + 7)
    lines = [f"| {k:<{key_width}} | {v:<{value_width}} |" for k, v in rows]
    return "\n".join([dashes, *lines, dashes])


def _csv_rows(path):
    """A run file's rows as dicts ([] when it does not exist yet)."""
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class _Policy:
    """`model.policy`: as much of SB3's policy object as bc3 has, its `predict` (the networks
    live in Rust; there is no torch module)."""

    def __init__(self, model):
        self._model = weakref.proxy(model)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """The model's `predict`."""
        return self._model.predict(observation, state, episode_start, deterministic)


class _StepDriver:
    """Calls an SB3 callback at every env step bc3's trainer shows (`Learner.learn`'s
    `callback`): the step as a rollout of one (`train_freq=1`), with SB3's `locals`, the
    episode statistics (`ep_info_buffer`) kept as SB3's `_update_info_buffer` keeps them."""

    def __init__(self, model, callback, total_timesteps, log_interval, tb_log_name):
        self.model, self.callback = model, callback
        self.began = time.monotonic()
        space = model.action_space
        self._low, self._high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
        self._obs_dtype = getattr(model.observation_space, "dtype", np.float64)
        self.locals = {"self": model, "total_timesteps": total_timesteps, "callback": callback,
                       "log_interval": log_interval, "tb_log_name": tb_log_name,
                       "train_freq": model.train_freq,
                       "action_noise": getattr(model, "action_noise", None),
                       "learning_starts": model.learning_starts, "replay_buffer": None,
                       "num_collected_steps": 0, "num_collected_episodes": 0,
                       "continue_training": True, "env": model.get_env()}
        self._total_timesteps, self._log_interval = total_timesteps, log_interval

    def __call__(self, step, action, reward, terminated, truncated, next_obs, obs, episode, info):
        callback, model = self.callback, self.model
        done = bool(terminated or truncated)
        info = dict(info)
        if done:
            info["terminal_observation"] = np.asarray(next_obs, dtype=self._obs_dtype)
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
            if episode is not None:
                info["episode"] = {"r": float(episode[0]), "l": int(episode[1]),
                                   "t": round(time.monotonic() - self.began, 6)}
        actions = np.asarray(action, dtype=np.float32)[None]
        self.locals.update(
            new_obs=np.asarray(obs, dtype=self._obs_dtype)[None], actions=actions,
            buffer_actions=(2.0 * (actions - self._low) / (self._high - self._low) - 1.0).astype(np.float32),
            rewards=np.array([reward], dtype=np.float32), dones=np.array([done]), infos=[info],
            num_collected_steps=1, num_collected_episodes=0)
        callback.update_locals(self.locals)
        if not callback.on_step():
            self.locals["continue_training"] = False
            return False
        if done:
            if "episode" in info:
                model.ep_info_buffer.append(info["episode"])
            if "is_success" in info:
                model.ep_success_buffer.append(info["is_success"])
            model._episode_num += 1
            self.locals["num_collected_episodes"] = 1
            # SB3's `_dump_logs` every `log_interval` episodes: what callbacks recorded goes out.
            if self._log_interval is not None and model._episode_num % self._log_interval == 0:
                model.logger.dump(step=model.num_timesteps)
        callback.on_rollout_end()
        # The next rollout starts before its step, as SB3's (none after the last).
        if model.num_timesteps < self._total_timesteps:
            callback.on_rollout_start()
        return True


class _OffPolicyAlgorithm:
    """What SAC, TD3, DDPG and BC3 share: SB3's constructor (bound against the class's
    signature, so an unknown keyword raises TypeError as SB3's does), `learn`, `predict`,
    `save`, `load`, `get_env`, `set_env`, `num_timesteps`. Subclasses give the preset, the
    defaults that differ, and their agent keys (`_family_rows`)."""

    _preset = None        # bc3's preset and agent name
    _arguments = ()       # (name, default) after policy and env, in SB3's order
    _fixed = {}           # attributes SB3 sets itself (DDPG: no delay, no smoothing)
    _net_arch = [256, 256]
    _n_critics = 2
    _policy_kwargs = _POLICY_KWARGS
    _deterministic = False  # TD3/DDPG: predict ignores `deterministic`, as SB3's
    _critic_loss_scale = 1  # SB3's critic_loss per member over bc3's (SAC: 0.5 MSE, TD3: MSE)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        params = [inspect.Parameter("policy", inspect.Parameter.POSITIONAL_OR_KEYWORD),
                  inspect.Parameter("env", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        params += [inspect.Parameter(n, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=d)
                   for n, d in cls._arguments]
        params += [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d)
                   for n, d in cls._keyword_arguments()]
        cls.__signature__ = inspect.Signature(params)

    @classmethod
    def _keyword_arguments(cls):
        """Keyword-only arguments after SB3's: bc3's own (BC3 adds its rules)."""
        return _BC3_ARGUMENTS

    def __init__(self, *args, **kwargs):
        try:
            bound = self.__signature__.bind(*args, **kwargs)
        except TypeError as e:
            raise TypeError(f"{type(self).__name__}.__init__(): {e}") from None
        bound.apply_defaults()
        arguments = dict(bound.arguments)
        _require("policy", arguments.pop("policy"), ("MlpPolicy",),
                 "bc3's networks are MLPs on 1-D Box observations")
        self._take_env(arguments.pop("env"))
        setup = arguments.pop("_init_setup_model")
        self._bc3_out = arguments.pop("bc3_out")
        self._bc3_threads = _integer("bc3_threads", arguments.pop("bc3_threads"))
        for name, value in {**arguments, **self._fixed}.items():
            setattr(self, name, value)
        self.policy_kwargs = dict(self.policy_kwargs or {})
        self._agent = None
        if setup:
            self._setup_model()

    # ----- the config ------------------------------------------------------------------------

    def _refuse_unsupported(self):
        """Raises for an argument bc3 honours at one value only, set to another."""
        for name, (supported, reason) in _SINGLE_VALUED.items():
            if hasattr(self, name):
                _require(name, getattr(self, name), supported, reason)
        _require("verbose", self.verbose, (0, 1, 2), "SB3's levels are 0, 1 and 2")
        if self.tensorboard_log is not None:
            tensorboard.summary_writer_class()  # ImportError with the fix, before a run is made

    def _network_rows(self):
        """(argument, key, value) of the networks, from policy_kwargs and the class's defaults."""
        kwargs = self.policy_kwargs
        _check_policy_kwargs(kwargs, self._policy_kwargs)
        activation = _activation(kwargs["activation_fn"]) if "activation_fn" in kwargs else "relu"
        return [
            ("policy_kwargs['net_arch']", "agent.hidden", _hidden(kwargs.get("net_arch", self._net_arch))),
            ("policy_kwargs['activation_fn']", "agent.activation", activation),
            ("policy_kwargs['n_critics']", "agent.members",
             _integer("policy_kwargs['n_critics']", kwargs.get("n_critics", self._n_critics))),
        ]

    def _common_rows(self):
        """(argument, key, value) of the keys every algorithm sets; `None` as the argument
        marks SB3 behaviour that no argument sets (evaluation off, no recordings)."""
        lr = _constant_learning_rate(self.learning_rate)
        seed = secrets.randbelow(2**31) if self.seed is None else _integer("seed", self.seed)
        return [
            ("learning_rate", "agent.actor_lr", lr),
            ("learning_rate", "agent.critic_lr", lr),
            ("learning_rate", "agent.alpha_lr", lr),
            ("buffer_size", "trainer.buffer_capacity", _integer("buffer_size", self.buffer_size)),
            ("learning_starts", "trainer.learning_starts", _integer("learning_starts", self.learning_starts)),
            ("batch_size", "agent.batch_size", _integer("batch_size", self.batch_size)),
            ("tau", "agent.tau", float(self.tau)),
            ("gamma", "agent.gamma", float(self.gamma)),
            ("gradient_steps", "trainer.gradient_steps",
             _gradient_steps(self.train_freq, self.gradient_steps)),
            ("seed", "trainer.seed", seed),
            (None, "agent.name", self._preset),
            (None, "agent.actor_batch", "critic"),  # SB3's actor step reuses the critics' batch
            (None, "trainer.total_steps", 1),  # set by learn
            (None, "trainer.eval_every", 0),
            (None, "trainer.eval_episodes", 1),
            (None, "trainer.checkpoint_every", 0),
            (None, "trainer.video_every", 0),
            (None, "trainer.bias_every", 0),
            (None, "trainer.keep_states", False),
        ]

    def _family_rows(self):
        """(argument, key, value) of the keys that differ between the algorithms."""
        raise NotImplementedError

    def _resolve(self):
        """The resolved bc3 config (TOML) for this model's arguments."""
        self._refuse_unsupported()
        rows = self._common_rows() + self._network_rows() + self._family_rows()
        items = [f"{key}={_toml_value(value)}" for _, key, value in rows]
        try:
            config, _, seed = _bc3.resolve_config(self._preset, self._env_name(), None, items)
        except ValueError as e:
            raise ValueError(f"{self._argument_named_in(str(e), rows)}{e}") from None
        return config, self._env_name(), seed

    @staticmethod
    def _argument_named_in(message, rows):
        """"<argument>: " for the config key a bc3 error message names, so that it names the
        SB3 argument too."""
        for argument, key, _ in rows:
            if argument is not None and re.search(re.escape(key) + r"\b", message):
                return f"{argument}: "
        return ""

    def _setup_model(self):
        """Maps the arguments (as the attributes hold them now) onto a bc3 config and builds the
        learner in a new run directory, as SB3's `_setup_model` builds the networks."""
        config, env_id, seed = self._resolve()
        device = _device(self.device)
        self._stats_window_size = _integer("stats_window_size", self.stats_window_size)
        run_dir = self._new_run_dir(f"{self._preset}-{env_id}-s{seed}")
        try:
            learner = self._new_learner(config, run_dir)
        except BaseException:
            with contextlib.suppress(OSError):
                run_dir.rmdir()  # reserved just now and still empty: a refused model writes nothing
            raise
        if self.verbose >= 1:
            print(f"Using {device} device")
        self._attach(learner)

    def _new_run_dir(self, stem):
        """A new run directory under `bc3_out`, or a temporary one removed with the model."""
        if self._bc3_out is None:
            run_dir = pathlib.Path(tempfile.mkdtemp(prefix="bc3-sb3-"))
            weakref.finalize(self, shutil.rmtree, run_dir, True)
            return run_dir
        return _reserve_run_dir(self._bc3_out, stem.replace("/", "-"))

    def _env_kwargs(self):
        """The learner's env arguments: the native task (its model files) or the Python env."""
        return {"assets_dir": assets_dir()} if self._native_id else {"env": self.env}

    def _new_learner(self, config, run_dir):
        """bc3's learner for `config` on this model's env, in `run_dir` (it continues the
        checkpoint there, if any)."""
        try:
            return _bc3.Learner(config, str(run_dir), device=_device(self.device),
                                threads=self._bc3_threads, **self._env_kwargs())
        except ValueError as e:
            raise ValueError(f"device={self.device!r}: {e}" if "device" in str(e) else str(e)) from None

    def _attach(self, learner):
        """Wraps `learner` (a new one, or one `load` or `set_env` built)."""
        self._agent = Agent(None, None, _learner=learner)
        self.policy = _Policy(self)
        self._timesteps_base = learner.num_timesteps

    def _require_agent(self):
        """The wrapped `bc3.Agent`, once `_setup_model` (or `load`) made it."""
        if self._agent is None:
            raise RuntimeError("the model is not set up (_init_setup_model=False): call _setup_model() first")
        return self._agent

    # ----- SB3's methods -----------------------------------------------------------------------

    def learn(self, total_timesteps, callback=None, log_interval=4, tb_log_name=None,
              reset_num_timesteps=True, progress_bar=False):
        """Trains `total_timesteps` more env steps, as SB3's `learn` (bc3's trainer continues
        its own run: the replay buffer and the optimisers carry over). `reset_num_timesteps`
        restarts the `num_timesteps` counter (and the episode statistics) from 0, as SB3's does;
        bc3's warm-up is not repeated. `callback`: an SB3 callback (SB3's own classes, a
        subclass of its or bc3's `BaseCallback`), a list of them, or a function
        `f(locals, globals) -> bool`, called as SB3 calls them (bc3.callbacks says how). With
        `tensorboard_log`, SB3's TensorBoard scalars are written while it trains
        (bc3.tensorboard), every `log_interval` episodes, in `<tensorboard_log>/<tb_log_name>_<N>`
        (`tb_log_name` defaults to the class name, as SB3's), with what callbacks record on
        `self.logger` (dumped every `log_interval` episodes, as SB3's `_dump_logs`). With verbose >= 1 and `log_interval` not None, SB3's table is printed when
        learn ends (bc3's trainer runs in Rust: no table every `log_interval` episodes)."""
        agent = self._require_agent()
        if self.env is None:
            raise ValueError(f"learn: this model was loaded without an env: pass env= to "
                             f"{type(self).__name__}.load, or call set_env(env)")
        callback = callbacks.resolve_callback(callback)
        start = agent.num_timesteps
        if reset_num_timesteps:
            self._timesteps_base = start
        if reset_num_timesteps or getattr(self, "ep_info_buffer", None) is None:
            self.ep_info_buffer = collections.deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = collections.deque(maxlen=self._stats_window_size)
            self._episode_num = 0
        total = int(total_timesteps)
        self._total_timesteps = total + self.num_timesteps
        began = self._learn_began = time.monotonic()
        self._num_timesteps_at_start = self.num_timesteps
        name = type(self).__name__ if tb_log_name is None else str(tb_log_name)
        with self._tensorboard_log(name, reset_num_timesteps, log_interval, start) as board:
            if not self._custom_logger:
                self._logger = Logger(stdout=self.verbose >= 1, tensorboard=board, table=_sb3_table,
                                      folder=None if board is None else str(board.log_dir))
            driver = None
            if callback is not None:
                callback.init_callback(self)
                driver = _StepDriver(self, callback, self._total_timesteps, log_interval, name)
                callback.on_training_start(driver.locals, globals())
                if total > 0:
                    callback.on_rollout_start()
            if total > 0:
                agent.learn(start + total, progress_bar=bool(progress_bar), rerun="off",
                            step_callback=driver)
            if callback is not None:
                callback.on_training_end()
        if self.verbose >= 1 and log_interval is not None:
            print(_sb3_table(self._logged_values(time.monotonic() - began, agent.num_timesteps - start)))
        return self

    @property
    def logger(self):
        """SB3's `model.logger`: what callbacks `record` and `dump` (bc3.logger), or the logger
        `set_logger` gave."""
        if getattr(self, "_logger", None) is None:
            self._logger = Logger(stdout=self.verbose >= 1, table=_sb3_table)
        return self._logger

    def set_logger(self, logger):
        """Uses `logger` (SB3's `Logger`, from `stable_baselines3.common.logger.configure`, or
        anything with `record` and `dump`) from now on, as SB3's `set_logger`."""
        self._logger = logger
        self._custom_logger = True

    _custom_logger = False

    def dump_logs(self):
        """SB3's `dump_logs` (what its `LogEveryNTimesteps` calls): records `time/episodes`,
        `rollout/ep_rew_mean` and `rollout/ep_len_mean` (over `ep_info_buffer`),
        `rollout/success_rate`, `time/fps`, `time/time_elapsed` and `time/total_timesteps` on
        `model.logger`, then dumps it at `num_timesteps`."""
        began = getattr(self, "_learn_began", None)
        if began is None or getattr(self, "ep_info_buffer", None) is None:
            raise RuntimeError("dump_logs: call it during or after learn (SB3 needs its episode "
                               "buffers too)")
        elapsed = max(time.monotonic() - began, sys.float_info.epsilon)
        logger = self.logger
        logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if self.ep_info_buffer:
            logger.record("rollout/ep_rew_mean", float(np.mean([e["r"] for e in self.ep_info_buffer])))
            logger.record("rollout/ep_len_mean", float(np.mean([e["l"] for e in self.ep_info_buffer])))
        logger.record("time/fps", int((self.num_timesteps - self._num_timesteps_at_start) / elapsed))
        logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if self.ep_success_buffer:
            logger.record("rollout/success_rate", float(np.mean(self.ep_success_buffer)))
        logger.dump(step=self.num_timesteps)

    def get_vec_normalize_env(self):
        """None: bc3 trains on the env as given, with no VecNormalize (SB3's EvalCallback asks)."""
        return None

    def _tensorboard_log(self, tb_log_name, reset_num_timesteps, log_interval, start):
        """The TensorBoard writer of a learn beginning at run step `start` (a context that
        tails the run files while it trains), or a context doing nothing without
        tensorboard_log."""
        if self.tensorboard_log is None:
            return contextlib.nullcontext()
        log_dir = tensorboard.run_log_dir(self.tensorboard_log, tb_log_name, reset_num_timesteps)
        if self.verbose >= 1:
            print(f"Logging to {log_dir}")
        return tensorboard.TensorBoardLog(
            self._agent.run_dir, log_dir, base=self._timesteps_base, start=start,
            log_interval=log_interval, window=self._stats_window_size,
            train_values=self._train_reader())

    def _logged_values(self, elapsed, steps):
        """SB3's `rollout/`, `time/` and `train/` values after a learn of `steps` env steps."""
        values = {"time/fps": int(steps / max(elapsed, 1e-9)), "time/time_elapsed": int(elapsed),
                  "time/total_timesteps": self.num_timesteps}
        return {**values, **self._rollout_values(), **self._train_values()}

    def _rollout_values(self):
        """`time/episodes` and the means of the last `stats_window_size` training episodes
        counted since the counter was reset (episodes.csv)."""
        rows = _csv_rows(self._agent.run_dir / "episodes.csv")
        episodes = [e for e in rows if int(e["step"]) > self._timesteps_base]
        window = episodes[-self._stats_window_size:]
        return {"time/episodes": len(episodes), **tensorboard.rollout_values(window)}

    def _train_values(self):
        """The last logged update's `train/` values (metrics.csv) and the updates done."""
        metrics = _csv_rows(self._agent.run_dir / "metrics.csv")
        if not metrics:
            return {}
        return {**self._train_reader()(metrics[-1]), "train/n_updates": self._agent._learner.updates}

    def _train_reader(self):
        """A function of a metrics.csv row giving SB3's `train/` values but `n_updates`: the
        losses as logged, the critic loss in SB3's definition (summed over the critics; SAC's
        with SB3's factor 0.5, bc3's mean over them has it). It reads the config now, so it
        can run while `learn` holds the learner."""
        config = self._agent.config
        scale = int(_config_value(config, "members")) * self._critic_loss_scale
        learning_rate = float(_config_value(config, "actor_lr"))

        def train_values(row):
            values = {"train/critic_loss": float(row["critic_loss"]) * scale,
                      "train/learning_rate": learning_rate}
            values.update({name: float(row[k]) for k, name in _TRAIN_COLUMNS.items() if row.get(k)})
            return values

        return train_values

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """`(actions, state)` as SB3's: one observation `[obs_dim]` gives `[act_dim]`, a batch
        `[n, obs_dim]` gives `[n, act_dim]`, float32 within the action bounds; `state` comes
        back as it was given (bc3 has no recurrent policies). TD3 and DDPG ignore
        `deterministic`, as SB3's do."""
        deterministic = bool(deterministic) or self._deterministic
        actions, _ = self._require_agent().predict(observation, deterministic=deterministic)
        return actions, state

    def save(self, path, exclude=None, include=None):
        """Writes the model (config, spaces, weights, optimiser state; no replay buffer, as SB3)
        as bc3's model file; `.bc3model` is appended when `path` has no suffix (SB3 appends
        `.zip`). Returns the path written."""
        if exclude or include:
            raise NotImplementedError("save(exclude=, include=): bc3's model file is written whole")
        if not isinstance(path, (str, pathlib.PurePath)):
            raise TypeError(f"save: path={path!r}: bc3 writes to a file path, not a file object")
        return self._require_agent().save(path)

    @classmethod
    def load(cls, path, env=None, device="auto", custom_objects=None, print_system_info=False,
             force_reset=True, **kwargs):
        """A model from a file `save` wrote (SB3's `load`): without `env` it predicts; with one
        (an env object or id, with the saved spaces) it can `learn` again, in a new run
        directory under `bc3_out`. `custom_objects` is accepted and unused (nothing in bc3's
        file is unpickled); `tensorboard_log` sets where `learn` writes TensorBoard logs; other
        keyword arguments, which SB3 applies as changed hyperparameters, are refused."""
        model = cls.__new__(cls)
        model._bc3_out = kwargs.pop("bc3_out", "runs")
        model._bc3_threads = _integer("bc3_threads", kwargs.pop("bc3_threads", 0))
        model.tensorboard_log = kwargs.pop("tensorboard_log", None)
        if model.tensorboard_log is not None:
            tensorboard.summary_writer_class()
        if kwargs:
            raise NotImplementedError(f"load({', '.join(kwargs)}=...): bc3 cannot change a saved "
                                      "model's hyperparameters; build a new model instead")
        _require("force_reset", force_reset, (True,), "bc3 starts a new episode after load")
        if print_system_info:
            print(f"bc3 {_bc3.__version__}, Python {sys.version.split()[0]}, NumPy {np.__version__}")
        model.device, model.verbose, model.seed, model._stats_window_size = device, 0, None, 100
        model.env = model.observation_space = model.action_space = model._native_id = None
        path = pathlib.Path(path)
        if not path.exists() and path.suffix == "":
            path = path.with_suffix(MODEL_SUFFIX)
        kwargs = {"device": _device(device), "threads": model._bc3_threads}
        if env is not None:
            model._take_env(env)
            kwargs.update(model._env_kwargs())
            kwargs["run_dir"] = str(model._new_run_dir(f"{cls._preset}-{model._env_name()}-loaded"))
        learner = _bc3.Learner.load(str(path), **kwargs)
        saved = _config_value(learner.config_toml, "name")
        if saved != cls._preset:
            raise ValueError(f"{path} holds a {saved} model: load it with {str(saved).upper()}.load")
        model._attach(learner)
        return model

    def _take_env(self, given):
        """Takes `given` (an env, an id, or a vector env of one) as the model's env."""
        env, native_id = _resolve_env(given)
        self._use_env(env, native_id)
        self._given_vec_env = given if hasattr(given, "num_envs") else None

    _given_vec_env = None

    def _use_env(self, env, native_id):
        """Takes `env` (and its spaces) as the model's env."""
        self.env, self._native_id = env, native_id
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def _env_name(self):
        """The env's id, as bc3's config records it."""
        return self._native_id or _env_id(self.env)

    def get_env(self):
        """The env the model trains on: the vector env of one it was given, if so; where
        Stable-Baselines3 is loaded (its callbacks, its
        `evaluate_policy`), a `DummyVecEnv` over that env object, as SB3's `get_env` gives
        (its callbacks read `training_env.num_envs`); else the Gymnasium env itself. None for a
        model loaded without an env."""
        if self.env is None:
            return None
        if self._given_vec_env is not None:
            return self._given_vec_env
        vec_env = sys.modules.get("stable_baselines3.common.vec_env")
        if vec_env is None:
            return self.env
        view = getattr(self, "_vec_env_view", None)
        if view is None or view.envs[0] is not self.env:
            view = self._vec_env_view = vec_env.DummyVecEnv([lambda: self.env])
        return view

    def set_env(self, env, force_reset=True):
        """Trains on `env` from the next `learn` (SB3's `set_env`): the same spaces are required
        (ValueError otherwise), and once the model has trained, the same env id (bc3's run
        continues its checkpoint, which names its env)."""
        _require("force_reset", force_reset, (True,), "bc3 starts a new episode on the next learn")
        agent = self._require_agent()
        new_env, native_id = _resolve_env(env)
        for name in ("observation_space", "action_space"):
            if self.env is not None and getattr(new_env, name) != getattr(self, name):
                raise ValueError(f"set_env: the env's {name} {getattr(new_env, name)} is not the "
                                 f"model's {getattr(self, name)}")
        counted, run_dir, config = self.num_timesteps, agent.run_dir, agent.config
        trained = run_dir is not None and (run_dir / "checkpoints" / "last.bc3").is_file()
        new_id = native_id or _env_id(new_env)
        if trained and _config_value(config, "env") != new_id:
            raise ValueError(f"set_env: this model trained on {_config_value(config, 'env')}, not "
                             f"{new_id}; bc3 continues a run on its own env (save, then load with "
                             "the new env)")
        self._use_env(new_env, native_id)
        self._given_vec_env = env if hasattr(env, "num_envs") else None
        if trained:
            learner = self._new_learner(config, run_dir)
        else:
            run_dir = run_dir or self._new_run_dir(f"{self._preset}-{self._env_name()}-loaded")
            learner = self._reloaded(agent, run_dir)
        self._attach(learner)
        self._timesteps_base -= counted

    def _reloaded(self, agent, run_dir):
        """A learner on the model's (new) env holding `agent`'s weights, saved and loaded: it
        has not trained, so there is no checkpoint to continue."""
        with tempfile.TemporaryDirectory(prefix="bc3-sb3-") as tmp:
            saved = agent.save(pathlib.Path(tmp) / "model")
            return _bc3.Learner.load(str(saved), run_dir=str(run_dir), device=_device(self.device),
                                     threads=self._bc3_threads, **self._env_kwargs())

    def get_parameters(self):
        """The networks' parameters as NumPy arrays, in SB3's layout `{"policy": {name: array}}`:
        the actor's (`actor.*`) and the online critics' (`critic.*`) float32 arrays under bc3's
        names (burn's `Linear` weights are `[in, out]`, SB3's torch ones `[out, in]`). The
        target networks and the optimisers' states are not included (SB3 also gives
        `actor.optimizer` and the like)."""
        return {"policy": self._require_agent()._learner.parameters()}

    def set_parameters(self, load_path_or_dict, exact_match=True, device="auto"):
        """Sets the networks' parameters from `get_parameters()`'s dict (arrays, or anything
        `np.asarray` takes, torch tensors included) or from a saved model's file. With
        `exact_match` every parameter must be given, as SB3's; without, the named ones are set.
        The target networks and the optimisers' moments stay (the targets follow by Polyak
        averaging). ValueError names an unknown or missing name, a wrong shape or a non-finite
        value; nothing is set then."""
        _device(device)
        if isinstance(load_path_or_dict, (str, pathlib.PurePath)):
            path = pathlib.Path(load_path_or_dict)
            if not path.exists() and path.suffix == "":
                path = path.with_suffix(MODEL_SUFFIX)
            params = {"policy": _bc3.Learner.load(str(path)).parameters()}
        elif isinstance(load_path_or_dict, dict):
            params = load_path_or_dict
        else:
            raise TypeError(f"set_parameters: give get_parameters()'s dict or a model file's path, "
                            f"not {type(load_path_or_dict).__name__}")
        others = sorted(set(params) - {"policy"})
        if others:
            raise NotImplementedError(f"set_parameters: {', '.join(others)}: bc3 sets the networks "
                                      "(\"policy\") only, not optimiser states")
        policy = params.get("policy", {})
        learner = self._require_agent()._learner
        if exact_match:
            missing = sorted(set(learner.parameters()) - set(policy))
            if missing:
                raise ValueError(f"set_parameters: exact_match=True and {', '.join(missing)} not "
                                 "given (pass exact_match=False to set some)")
        tensors = []
        for name, value in policy.items():
            if hasattr(value, "detach"):  # a torch tensor
                value = value.detach().cpu().numpy()
            array = np.ascontiguousarray(value, dtype=np.float32)
            tensors.append((str(name), list(array.shape), array.reshape(-1)))
        learner.set_parameters(tensors)

    @property
    def num_timesteps(self):
        """Env steps since the last `learn(reset_num_timesteps=True)`, as SB3 counts them."""
        return self._require_agent().num_timesteps - self._timesteps_base

    @property
    def bc3_timesteps(self):
        """Env steps bc3's trainer has run in this model's run, over every `learn`."""
        return self._require_agent().num_timesteps

    @property
    def bc3_config(self):
        """The resolved bc3 run config, as TOML (what the run directory's config.toml holds)."""
        return self._require_agent().config

    @property
    def run_dir(self):
        """bc3's run directory (None for a model loaded without an env)."""
        return self._require_agent().run_dir


class SAC(_OffPolicyAlgorithm):
    """Soft Actor-Critic with SB3 2.x's arguments and defaults, on bc3's trainer: two critics
    on one mini-batch, min target and min actor objective, learned temperature."""

    _preset = "sac"
    _arguments = (
        ("learning_rate", 3e-4),
        *_REPLAY_ARGUMENTS,
        ("ent_coef", "auto"),
        ("target_update_interval", 1),
        ("target_entropy", "auto"),
        ("use_sde", False),
        ("sde_sample_freq", -1),
        ("use_sde_at_warmup", False),
        ("stats_window_size", 100),
        *_TAIL_ARGUMENTS,
    )
    _policy_kwargs = _POLICY_KWARGS | _SDE_POLICY_KWARGS

    def _family_rows(self):
        bagging, target_rule, actor_rule = self._ensemble()
        return [
            (None, "agent.actor", "stochastic"),
            (None, "agent.bagging", bagging),
            ("target_rule", "agent.target_rule", target_rule),
            ("actor_rule", "agent.actor_rule", actor_rule),
            ("ent_coef", "agent.temperature", _temperature(self.ent_coef, self.target_entropy)),
            ("action_noise", "agent.exploration_noise", self._no_action_noise()),
            ("target_update_interval", "agent.policy_delay", 1),
            (None, "agent.target_noise", 0.0),
            (None, "agent.target_noise_clip", 0.0),
        ]

    def _ensemble(self):
        """(bagging, target rule, actor rule): SAC's shared batch, min and min."""
        return ("shared", "min", "min")

    def _no_action_noise(self):
        """SAC explores by sampling its policy; SB3 would add action_noise on top, bc3 cannot."""
        if self.action_noise is not None:
            raise NotImplementedError("action_noise with SAC/BC3 is not supported: bc3's stochastic "
                                      "actor explores by sampling only (TD3 and DDPG take it)")
        return 0.0


class BC3(SAC):
    """BC3 (Bagged Critic for Continuous Control) with SAC's SB3 arguments: five critics
    (`policy_kwargs['n_critics']`), each on its own mini-batch, the mean of the target
    critics in the Bellman target (`target_rule`) and the mean of the critics in the actor's
    objective (`actor_rule`: any rule bc3 registers, e.g. "min", "redq(2)", "mean-std(0.5)"),
    with the paper's Table 1 learning rate 1e-4 and fixed ent_coef 0.02. Everything else is
    SB3 SAC's defaults (learning_starts 100, batch 256 per critic, ...)."""

    _preset = "bc3"
    _arguments = tuple((n, {"learning_rate": 1e-4, "ent_coef": 0.02}.get(n, d)) for n, d in SAC._arguments)
    _n_critics = 5

    @classmethod
    def _keyword_arguments(cls):
        """BC3's rules, then bc3's own."""
        return (("target_rule", "mean"), ("actor_rule", "mean"), *_BC3_ARGUMENTS)

    def _ensemble(self):
        """One mini-batch per critic, and the rules given."""
        return ("independent", str(self.target_rule), str(self.actor_rule))


class TD3(_OffPolicyAlgorithm):
    """TD3 with SB3 2.x's arguments and defaults, on bc3's trainer: two critics, min target,
    actor on the first critic, delayed actor and targets, target policy smoothing; exploration
    only from `action_noise` (SB3's default None: none after the warm-up)."""

    _preset = "td3"
    _arguments = (
        ("learning_rate", 1e-3),
        *_REPLAY_ARGUMENTS,
        ("policy_delay", 2),
        ("target_policy_noise", 0.2),
        ("target_noise_clip", 0.5),
        ("stats_window_size", 100),
        *_TAIL_ARGUMENTS,
    )
    _net_arch = [400, 300]
    _deterministic = True
    _critic_loss_scale = 2

    def _family_rows(self):
        act_dim = int(np.prod(self.action_space.shape))
        return [
            (None, "agent.actor", "deterministic"),
            (None, "agent.bagging", "shared"),
            (None, "agent.target_rule", "min"),
            (None, "agent.actor_rule", "first"),
            (None, "agent.temperature", {"mode": "fixed", "alpha": 0.0}),
            ("action_noise", "agent.exploration_noise", _exploration_noise(self.action_noise, act_dim)),
            ("policy_delay", "agent.policy_delay", _integer("policy_delay", self.policy_delay)),
            ("target_policy_noise", "agent.target_noise", float(self.target_policy_noise)),
            ("target_noise_clip", "agent.target_noise_clip", float(self.target_noise_clip)),
        ]


class DDPG(TD3):
    """DDPG with SB3 2.x's arguments and defaults: SB3's TD3 with one critic, no policy delay
    and no target smoothing (SB3's DDPG takes no policy_delay, target_policy_noise,
    target_noise_clip or stats_window_size)."""

    _preset = "ddpg"
    _arguments = (("learning_rate", 1e-3), *_REPLAY_ARGUMENTS, *_TAIL_ARGUMENTS)
    _fixed = {"policy_delay": 1, "target_policy_noise": 0.0, "target_noise_clip": 0.0,
              "stats_window_size": 100}
    _n_critics = 1
