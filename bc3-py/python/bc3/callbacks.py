"""Stable-Baselines3's callback protocol for `model.learn(callback=...)`, with bc3's own
`BaseCallback`, `CallbackList`, `CheckpointCallback`, `EvalCallback` and the stopping callbacks
for where SB3 is not installed. Where it is, SB3's own classes (and a user's subclasses of its
`BaseCallback`) run unchanged: `learn` only calls the protocol's methods.

What `learn` calls, in SB3's order (bc3's trainer updates after every env step, so every step is
one rollout of `train_freq=1`):

    init_callback(model); on_training_start(locals, globals)
    per env step: on_rollout_start(); update_locals(locals); on_step() -> bool; on_rollout_end()
    on_training_end()

`on_step` runs on the thread that called `learn`, while bc3's trainer waits between that step and
its update; `model.predict`, `model.save` and `model.num_timesteps` work from inside it. A false
return stops training before that step's update (the checkpoint is written, `learn` returns); an
exception stops it and propagates, the last checkpoint left as it was. `self.locals` holds SB3's
names for the step: `new_obs`, `actions`, `rewards`, `dones`, `infos` (each with one env's row;
at an episode end `infos[0]` has `terminal_observation`, `TimeLimit.truncated` and Monitor's
`episode`, and `new_obs` is the reset's observation, as a VecEnv gives them), and
`num_collected_steps`, `num_collected_episodes`, `total_timesteps`, `log_interval`, `callback`.
"""

import abc
import os
import pathlib
import warnings

import numpy as np

__all__ = ["BaseCallback", "CallbackList", "CheckpointCallback", "ConvertCallback", "EvalCallback",
           "EventCallback", "EveryNTimesteps", "LogEveryNTimesteps", "StopTrainingOnMaxEpisodes",
           "StopTrainingOnNoModelImprovement", "StopTrainingOnRewardThreshold", "evaluate_policy"]


class BaseCallback(abc.ABC):
    """SB3's `BaseCallback`: subclass it and implement `_on_step` (return False to stop)."""

    def __init__(self, verbose=0):
        self.verbose = verbose
        self.n_calls = 0
        self.num_timesteps = 0
        self.locals = {}
        self.globals = {}
        self.model = self.training_env = self.logger = self.parent = None

    def init_callback(self, model):
        """Binds the callback to `model` (SB3: before training starts)."""
        self.model = model
        self.training_env = model.get_env()
        self.logger = model.logger
        self._init_callback()

    def _init_callback(self):
        pass

    def on_training_start(self, locals_, globals_):
        """Called once when `learn` starts."""
        self.locals, self.globals = locals_, globals_
        self.num_timesteps = self.model.num_timesteps
        self._on_training_start()

    def _on_training_start(self):
        pass

    def on_rollout_start(self):
        """Called before each collection of steps."""
        self._on_rollout_start()

    def _on_rollout_start(self):
        pass

    @abc.abstractmethod
    def _on_step(self):
        """Returns False to stop training."""

    def on_step(self):
        """Called after every env step; False stops training."""
        self.n_calls += 1
        self.num_timesteps = self.model.num_timesteps
        return self._on_step()

    def on_rollout_end(self):
        """Called after each collection of steps, before the updates."""
        self._on_rollout_end()

    def _on_rollout_end(self):
        pass

    def on_training_end(self):
        """Called once when `learn` ends."""
        self._on_training_end()

    def _on_training_end(self):
        pass

    def update_locals(self, locals_):
        """Takes the step's variables (SB3's `locals()` of `collect_rollouts`)."""
        self.locals.update(locals_)
        self.update_child_locals(locals_)

    def update_child_locals(self, locals_):
        """Passes the variables on to child callbacks."""


class EventCallback(BaseCallback):
    """A callback that triggers a child callback on an event (SB3's `EventCallback`)."""

    def __init__(self, callback=None, verbose=0):
        super().__init__(verbose=verbose)
        self.callback = callback
        if callback is not None:
            callback.parent = self

    def init_callback(self, model):
        super().init_callback(model)
        if self.callback is not None:
            self.callback.init_callback(self.model)

    def _on_training_start(self):
        if self.callback is not None:
            self.callback.on_training_start(self.locals, self.globals)

    def _on_event(self):
        return self.callback.on_step() if self.callback is not None else True

    def _on_step(self):
        return True

    def update_child_locals(self, locals_):
        if self.callback is not None:
            self.callback.update_locals(locals_)


class CallbackList(BaseCallback):
    """Runs several callbacks in order; training stops if any returns False (all still run)."""

    def __init__(self, callbacks):
        super().__init__()
        self.callbacks = list(callbacks)

    def _init_callback(self):
        for callback in self.callbacks:
            callback.init_callback(self.model)

    def _on_training_start(self):
        for callback in self.callbacks:
            callback.on_training_start(self.locals, self.globals)

    def _on_rollout_start(self):
        for callback in self.callbacks:
            callback.on_rollout_start()

    def _on_step(self):
        continue_training = True
        for callback in self.callbacks:
            continue_training = callback.on_step() and continue_training
        return continue_training

    def _on_rollout_end(self):
        for callback in self.callbacks:
            callback.on_rollout_end()

    def _on_training_end(self):
        for callback in self.callbacks:
            callback.on_training_end()

    def update_child_locals(self, locals_):
        for callback in self.callbacks:
            callback.update_locals(locals_)


class ConvertCallback(BaseCallback):
    """A function `f(locals, globals) -> bool` as a callback (what it returns is the answer)."""

    def __init__(self, callback, verbose=0):
        super().__init__(verbose)
        self.callback = callback

    def _on_step(self):
        return self.callback(self.locals, self.globals) if self.callback is not None else True


class EveryNTimesteps(EventCallback):
    """Triggers `callback` every `n_steps` env steps."""

    def __init__(self, n_steps, callback):
        super().__init__(callback)
        self.n_steps = int(n_steps)
        self.last_time_trigger = 0

    def _on_step(self):
        if self.num_timesteps - self.last_time_trigger >= self.n_steps:
            self.last_time_trigger = self.num_timesteps
            return self._on_event()
        return True


class LogEveryNTimesteps(EveryNTimesteps):
    """Calls `model.dump_logs()` every `n_steps` env steps (SB3's `LogEveryNTimesteps`)."""

    def __init__(self, n_steps):
        super().__init__(n_steps, callback=ConvertCallback(self._log_data))

    def _log_data(self, _locals, _globals):
        self.model.dump_logs()
        return True


class CheckpointCallback(BaseCallback):
    """Saves the model every `save_freq` calls to `<save_path>/<name_prefix>_<steps>_steps`
    (bc3's model file, `.bc3model`; SB3 writes `.zip`)."""

    def __init__(self, save_freq, save_path, name_prefix="rl_model", save_replay_buffer=False,
                 save_vecnormalize=False, verbose=0):
        super().__init__(verbose)
        if save_replay_buffer:
            raise NotImplementedError("CheckpointCallback(save_replay_buffer=True): bc3's replay "
                                      "buffer lives in the run directory's checkpoint, which "
                                      "learn writes; it is not saved beside the model")
        self.save_freq, self.save_path, self.name_prefix = int(save_freq), save_path, name_prefix
        self.save_vecnormalize = save_vecnormalize

    def _init_callback(self):
        if self.save_path is not None:
            os.makedirs(self.save_path, exist_ok=True)

    def _on_step(self):
        if self.save_freq > 0 and self.n_calls % self.save_freq == 0:
            path = pathlib.Path(self.save_path) / f"{self.name_prefix}_{self.num_timesteps}_steps"
            written = self.model.save(path)
            if self.verbose >= 2:
                print(f"Saving model checkpoint to {written}")
        return True


class EvalCallback(EventCallback):
    """Evaluates the model every `eval_freq` calls on `eval_env` (`n_eval_episodes` episodes),
    records `eval/mean_reward` and `eval/mean_ep_length`, keeps `best_mean_reward` (saving the
    best model to `best_model_save_path/best_model`) and `last_mean_reward`, and writes
    `log_path/evaluations.npz` (`timesteps`, `results`, `ep_lengths`) as SB3's does.
    `callback_on_new_best` runs on each new best, `callback_after_eval` after each evaluation."""

    def __init__(self, eval_env, callback_on_new_best=None, callback_after_eval=None,
                 n_eval_episodes=5, eval_freq=10000, log_path=None, best_model_save_path=None,
                 deterministic=True, render=False, verbose=1, warn=True):
        super().__init__(callback_after_eval, verbose=verbose)
        self.callback_on_new_best = callback_on_new_best
        if callback_on_new_best is not None:
            callback_on_new_best.parent = self
        self.eval_env = _make_env(eval_env)
        self.n_eval_episodes, self.eval_freq = int(n_eval_episodes), int(eval_freq)
        self.best_mean_reward = self.last_mean_reward = -np.inf
        self.deterministic, self.render, self.warn = deterministic, render, warn
        self.best_model_save_path = best_model_save_path
        self.log_path = None if log_path is None else os.path.join(log_path, "evaluations")
        self.evaluations_timesteps, self.evaluations_results, self.evaluations_length = [], [], []

    def _init_callback(self):
        for path in (self.best_model_save_path, self.log_path and os.path.dirname(self.log_path)):
            if path:
                os.makedirs(path, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def _on_step(self):
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        rewards, lengths = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.n_eval_episodes,
                                           deterministic=self.deterministic, render=self.render,
                                           return_episode_rewards=True, warn=self.warn)
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(rewards)
        self.evaluations_length.append(lengths)
        if self.log_path is not None:
            np.savez(self.log_path, timesteps=self.evaluations_timesteps,
                     results=self.evaluations_results, ep_lengths=self.evaluations_length)
        mean_reward, std_reward = float(np.mean(rewards)), float(np.std(rewards))
        mean_length = float(np.mean(lengths))
        self.last_mean_reward = mean_reward
        if self.verbose >= 1:
            print(f"Eval num_timesteps={self.num_timesteps}, episode_reward={mean_reward:.2f} +/- {std_reward:.2f}")
            print(f"Episode length: {mean_length:.2f} +/- {np.std(lengths):.2f}")
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_ep_length", mean_length)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        continue_training = True
        if mean_reward > self.best_mean_reward:
            if self.verbose >= 1:
                print("New best mean reward!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = mean_reward
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def update_child_locals(self, locals_):
        if self.callback:
            self.callback.update_locals(locals_)


class StopTrainingOnRewardThreshold(BaseCallback):
    """Stops training once the parent `EvalCallback`'s best mean reward reaches the threshold."""

    def __init__(self, reward_threshold, verbose=0):
        super().__init__(verbose=verbose)
        self.reward_threshold = reward_threshold

    def _on_step(self):
        if self.parent is None:
            raise ValueError("StopTrainingOnRewardThreshold must be used with an EvalCallback "
                             "(as its callback_on_new_best)")
        continue_training = bool(self.parent.best_mean_reward < self.reward_threshold)
        if self.verbose >= 1 and not continue_training:
            print(f"Stopping training because the mean reward {self.parent.best_mean_reward:.2f} "
                  f"is above the threshold {self.reward_threshold}")
        return continue_training


class StopTrainingOnMaxEpisodes(BaseCallback):
    """Stops training after `max_episodes` training episodes (counted from `learn`'s start)."""

    def __init__(self, max_episodes, verbose=0):
        super().__init__(verbose=verbose)
        self.max_episodes = int(max_episodes)
        self.n_episodes = 0

    def _on_step(self):
        self.n_episodes += int(np.sum(self.locals["dones"]))
        continue_training = self.n_episodes < self.max_episodes
        if self.verbose >= 1 and not continue_training:
            print(f"Stopping training with a total of {self.num_timesteps} steps because the "
                  f"{self.max_episodes} episodes were reached")
        return continue_training


class StopTrainingOnNoModelImprovement(BaseCallback):
    """Stops training when the parent `EvalCallback`'s best mean reward has not improved for
    `max_no_improvement_evals` evaluations in a row (after `min_evals` evaluations)."""

    def __init__(self, max_no_improvement_evals, min_evals=0, verbose=0):
        super().__init__(verbose=verbose)
        self.max_no_improvement_evals, self.min_evals = int(max_no_improvement_evals), int(min_evals)
        self.last_best_mean_reward = -np.inf
        self.no_improvement_evals = 0

    def _on_step(self):
        if self.parent is None:
            raise ValueError("StopTrainingOnNoModelImprovement must be used with an EvalCallback "
                             "(as its callback_after_eval)")
        if self.n_calls > self.min_evals:
            if self.parent.best_mean_reward > self.last_best_mean_reward:
                self.no_improvement_evals = 0
            else:
                self.no_improvement_evals += 1
        self.last_best_mean_reward = self.parent.best_mean_reward
        return self.no_improvement_evals <= self.max_no_improvement_evals


def resolve_callback(callback):
    """`learn`'s `callback` as one callback object: None stays None, a list becomes a
    `CallbackList`, a function `f(locals, globals)` a `ConvertCallback`; an object with the
    protocol's methods (SB3's classes, bc3's) is used as it is. TypeError for anything else."""
    if callback is None:
        return None
    if isinstance(callback, (list, tuple)):
        return CallbackList([resolve_callback(c) for c in callback])
    protocol = ("init_callback", "on_training_start", "on_rollout_start", "on_step",
                "on_rollout_end", "on_training_end", "update_locals")
    if all(callable(getattr(callback, name, None)) for name in protocol):
        return callback
    if callable(callback):
        return ConvertCallback(callback)
    raise TypeError(f"callback={callback!r}: give a BaseCallback (SB3's or bc3.callbacks'), a list "
                    "of them, or a function f(locals, globals) -> bool")


def _make_env(env):
    """An env object from an env or a Gymnasium id."""
    if isinstance(env, str):
        import gymnasium
        return gymnasium.make(env)
    return env


def _is_sb3_vec_env(env):
    """Whether `env` is a Stable-Baselines3 VecEnv (SB3 imported only if it is loaded)."""
    import sys
    vec_env = sys.modules.get("stable_baselines3.common.vec_env")
    return vec_env is not None and isinstance(env, vec_env.VecEnv)


def evaluate_policy(model, env, n_eval_episodes=10, deterministic=True, render=False, callback=None,
                    reward_threshold=None, return_episode_rewards=False, warn=True):
    """Runs `n_eval_episodes` episodes of `model.predict` on `env` (a Gymnasium env; an SB3
    VecEnv goes to SB3's own `evaluate_policy`). Returns `(mean, std)` of the returns, or the
    lists of returns and lengths with `return_episode_rewards`; raises AssertionError below
    `reward_threshold`, as SB3's. `callback(locals, globals)` runs after every step."""
    if _is_sb3_vec_env(env):
        from stable_baselines3.common.evaluation import evaluate_policy as sb3_evaluate
        return sb3_evaluate(model, env, n_eval_episodes, deterministic, render, callback,
                            reward_threshold, return_episode_rewards, warn)
    if hasattr(env, "num_envs"):
        raise NotImplementedError("evaluate_policy: bc3 evaluates on one Gymnasium env (or an SB3 "
                                  "VecEnv); Gymnasium's vector envs are not supported")
    if warn and not _monitored(env):
        warnings.warn("evaluate_policy: the env is not wrapped with a Monitor: the returns are "
                      "those of the env as given (a wrapper that changes rewards changes them)",
                      UserWarning, stacklevel=2)
    episode_rewards, episode_lengths = [], []
    for _ in range(int(n_eval_episodes)):
        obs, _ = env.reset()
        done, total, length = False, 0.0, 0
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            length += 1
            done = bool(terminated or truncated)
            if callback is not None:
                callback(locals(), globals())
            if render:
                env.render()
        episode_rewards.append(total)
        episode_lengths.append(length)
    mean, std = float(np.mean(episode_rewards)), float(np.std(episode_rewards))
    if reward_threshold is not None:
        assert mean > reward_threshold, f"mean reward below threshold: {mean:.2f} < {reward_threshold:.2f}"
    if return_episode_rewards:
        return episode_rewards, episode_lengths
    return mean, std


def _monitored(env):
    """Whether a Monitor-like wrapper (SB3's Monitor, Gymnasium's RecordEpisodeStatistics) wraps
    `env`."""
    while env is not None:
        if type(env).__name__ in ("Monitor", "RecordEpisodeStatistics"):
            return True
        env = getattr(env, "env", None)
    return False
