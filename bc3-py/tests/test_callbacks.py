"""`learn(callback=...)`: SB3's callback protocol on bc3's trainer. The protocol's calls come in
SB3's order and number; a callback acts on the training agent itself (what it saves is what
predicts at that step) without changing the run; False stops before that step's update with the
run continuable; an exception propagates with the last checkpoint intact; bc3's own
EvalCallback, CheckpointCallback and stopping callbacks behave as SB3's. With SB3 installed,
its own callbacks run unchanged (skipped where it is not)."""

import csv
import os
import signal
import threading
import time

import gymnasium
import numpy as np
import pytest

from bc3 import SAC, TD3
from bc3.callbacks import (BaseCallback, CallbackList, CheckpointCallback, EvalCallback,
                           EveryNTimesteps, StopTrainingOnMaxEpisodes,
                           StopTrainingOnRewardThreshold)

TINY = {"policy_kwargs": {"net_arch": [8, 8]}, "batch_size": 16, "learning_starts": 50,
        "buffer_size": 5000, "seed": 0}


class Recorder(BaseCallback):
    """Records every protocol call, and at each step what the model says inside the callback."""

    def __init__(self, stop_at=None, probe=None):
        super().__init__()
        self.calls, self.steps, self.probes, self.rollout_starts = [], [], [], []
        self.stop_at, self.probe = stop_at, probe

    def _on_training_start(self):
        self.calls.append("training_start")

    def _on_rollout_start(self):
        self.calls.append("rollout_start")
        self.rollout_starts.append(self.model.num_timesteps)

    def _on_step(self):
        self.calls.append("step")
        self.steps.append((self.n_calls, self.num_timesteps, self.model.num_timesteps))
        if self.probe is not None:
            self.probes.append(self.probe(self))
        return self.n_calls != self.stop_at

    def _on_rollout_end(self):
        self.calls.append("rollout_end")

    def _on_training_end(self):
        self.calls.append("training_end")


def test_the_protocol_is_called_in_sb3s_order_and_number(out):
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    recorder = Recorder()
    model.learn(120, callback=recorder)
    assert recorder.calls[0] == "training_start" and recorder.calls[-1] == "training_end"
    assert recorder.calls[1:-1] == ["rollout_start", "step", "rollout_end"] * 120
    assert recorder.steps == [(n, n, n) for n in range(1, 121)]
    assert recorder.rollout_starts == list(range(120))  # before each rollout's step, as SB3
    assert recorder.model is model and recorder.logger is model.logger
    # A second learn adds steps; with reset_num_timesteps=False the count goes on.
    again = Recorder()
    model.learn(30, callback=again, reset_num_timesteps=False)
    assert [s[1] for s in again.steps] == list(range(121, 151))


def test_a_callback_acting_on_the_model_leaves_the_run_unchanged(out):
    """Deterministic predicts and saves from inside the callback at every step: the same
    updates' scalars as a run without one (same seed)."""
    plain = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out / "plain", **TINY).learn(150)

    def probe(cb):
        action, _ = cb.model.predict(cb.locals["new_obs"][0], deterministic=True)
        return action

    busy = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out / "busy", **TINY)
    busy.learn(150, callback=Recorder(probe=probe))
    read = lambda m: (m.run_dir / "metrics.csv").read_text()  # noqa: E731
    assert read(busy) == read(plain)
    assert (busy.run_dir / "episodes.csv").read_text() == (plain.run_dir / "episodes.csv").read_text()


def test_what_a_callback_saves_is_the_training_agent_at_that_step(out, tmp_path):
    """CheckpointCallback's files, loaded, act as the model did inside the callback at that
    step, and differ from step to step (the agent trains between them)."""
    saved_dir = tmp_path / "saved"
    obs = np.array([0.3, -0.9, 0.5])
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    recorder = Recorder(probe=lambda cb: cb.model.predict(obs, deterministic=True)[0])
    model.learn(200, callback=[CheckpointCallback(70, saved_dir, name_prefix="ck"), recorder])
    saved = sorted(p.name for p in saved_dir.iterdir())
    assert saved == ["ck_140_steps.bc3model", "ck_70_steps.bc3model"]
    actions = {}
    for steps in (70, 140):
        loaded = SAC.load(saved_dir / f"ck_{steps}_steps")
        actions[steps] = loaded.predict(obs, deterministic=True)[0]
        np.testing.assert_array_equal(actions[steps], recorder.probes[steps - 1])
    assert not np.array_equal(actions[70], actions[140])


def test_false_stops_before_that_steps_update_and_the_run_continues(out):
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    model.learn(500, callback=Recorder(stop_at=80))
    assert model.num_timesteps == 80
    # Updates after steps 51..79: the stopping step's own update is not done (SB3's order).
    assert model._agent._learner.updates == 29
    model.learn(20)
    assert model.bc3_timesteps == 100


def test_an_exception_in_a_callback_propagates_and_the_checkpoint_stays(out):
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY).learn(60)

    class Boom(BaseCallback):
        def _on_step(self):
            if self.n_calls == 25:
                raise KeyError("boom at 25")
            return True

    with pytest.raises(KeyError, match="boom at 25"):
        model.learn(100, callback=Boom())
    assert model.bc3_timesteps == 60  # the checkpoint of the learn before
    model.learn(10)
    assert model.bc3_timesteps == 70


def test_eval_callback_saves_the_best_and_stops_on_the_reward_threshold(out, tmp_path):
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # the first evaluation reaches it
    evaluate = EvalCallback(gymnasium.make("Pendulum-v1"), callback_on_new_best=stop,
                            n_eval_episodes=2, eval_freq=60, log_path=tmp_path,
                            best_model_save_path=tmp_path, verbose=0, warn=False)
    model.learn(1000, callback=evaluate)
    assert model.num_timesteps == 60
    assert evaluate.best_mean_reward == evaluate.last_mean_reward > -1e9
    logged = np.load(tmp_path / "evaluations.npz")
    assert logged["timesteps"].tolist() == [60]
    assert logged["results"].shape == (1, 2) and logged["ep_lengths"].tolist() == [[200, 200]]
    assert np.isclose(logged["results"].mean(), evaluate.best_mean_reward)
    assert SAC.load(tmp_path / "best_model").predict(np.zeros(3))[0].shape == (1,)


def test_locals_give_sb3s_names_and_episode_ends(out):
    seen = []

    def on_step(locals_, globals_):
        seen.append({k: locals_[k] for k in ("new_obs", "rewards", "dones", "infos", "actions")})
        return True

    model = TD3("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    model.learn(210, callback=on_step)
    assert len(seen) == 210
    assert seen[0]["new_obs"].shape == (1, 3) and seen[0]["actions"].shape == (1, 1)
    assert [i for i, s in enumerate(seen) if s["dones"][0]] == [199]
    end = seen[199]["infos"][0]
    assert end["TimeLimit.truncated"] is True and end["terminal_observation"].shape == (3,)
    assert end["episode"]["l"] == 200
    assert np.isclose(end["episode"]["r"], sum(float(s["rewards"][0]) for s in seen[:200]), atol=1e-3)
    assert len(model.ep_info_buffer) == 1 and model.ep_info_buffer[0]["l"] == 200
    # A native task's infos carry its Gymnasium info names.
    native = []
    SAC("MlpPolicy", "Hopper-v5", bc3_out=out, **TINY).learn(
        3, callback=lambda l, g: native.append(l["infos"][0]) or True)
    assert "x_position" in native[0], native[0]


def test_max_episodes_every_n_timesteps_and_a_function_returning_false(out):
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    model.learn(5000, callback=StopTrainingOnMaxEpisodes(max_episodes=2))
    assert model.num_timesteps == 400
    inner = Recorder()
    model.learn(100, callback=CallbackList([EveryNTimesteps(25, inner)]))
    assert [s[1] for s in inner.steps] == [25, 50, 75, 100]
    model.learn(100, callback=lambda l, g: l["self"].num_timesteps < 7)
    assert model.num_timesteps == 7


def test_callback_records_reach_the_tensorboard_log(out, tmp_path):
    pytest.importorskip("tensorboardX")
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    class Record(BaseCallback):
        def _on_step(self):
            self.logger.record("custom/calls", self.n_calls)
            self.logger.record("custom/hidden", 1.0, exclude="tensorboard")
            if self.n_calls % 40 == 0:
                self.logger.dump(self.num_timesteps)
            return True

    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, tensorboard_log=tmp_path, **TINY)
    model.learn(80, callback=Record())
    events = EventAccumulator(str(tmp_path / "SAC_1"))
    events.Reload()
    assert "custom/hidden" not in events.Tags()["scalars"]
    assert [(e.step, e.value) for e in events.Scalars("custom/calls")] == [(40, 40.0), (80, 80.0)]


def test_what_callbacks_record_is_dumped_every_log_interval_episodes(out, tmp_path):
    """SB3's `_dump_logs`: no dump by hand, the values go to TensorBoard at each
    `log_interval`-th episode end (Pendulum's are at 200, 400, ... steps)."""
    pytest.importorskip("tensorboardX")
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    class Record(BaseCallback):
        def _on_step(self):
            self.logger.record("custom/calls", self.n_calls)
            return True

    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, tensorboard_log=tmp_path, **TINY)
    model.learn(650, callback=Record(), log_interval=2)
    events = EventAccumulator(str(tmp_path / "SAC_1"))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("custom/calls")] == [(400, 400.0)]


@pytest.mark.parametrize("sb3", [False, True])
def test_log_every_n_timesteps_writes_sb3s_rollout_scalars(sb3, out, tmp_path):
    """`LogEveryNTimesteps` (bc3's, and SB3's where installed) calls `model.dump_logs()`:
    `rollout/ep_rew_mean` over the episodes so far, at every n-th step (both give the same)."""
    pytest.importorskip("tensorboardX")
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    if sb3:
        log_every = pytest.importorskip("stable_baselines3.common.callbacks").LogEveryNTimesteps
    else:
        from bc3.callbacks import LogEveryNTimesteps as log_every
    returns = []
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, tensorboard_log=tmp_path, **TINY)
    keep = lambda l, g: returns.extend(i["episode"]["r"] for i in l["infos"] if "episode" in i) or True  # noqa: E731
    model.learn(450, callback=[keep, log_every(n_steps=200)])
    events = EventAccumulator(str(tmp_path / "SAC_1"))
    events.Reload()
    logged = [(e.step, e.value) for e in events.Scalars("rollout/ep_rew_mean")]
    # At step 200 the first episode has just ended, but (as in SB3) on_step comes before the
    # episode reaches ep_info_buffer: the mean is first written at 400, over that one episode.
    assert [step for step, _ in logged] == [400]
    np.testing.assert_allclose(logged[0][1], returns[0], rtol=1e-6)
    assert "time/fps" in events.Tags()["scalars"]


def test_ctrl_c_inside_a_callback_stops_with_a_checkpoint(out):
    """A signal's handler runs inside the callback (the calling thread's Python code): the run
    still stops at that step with its checkpoint, and KeyboardInterrupt is raised."""
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.n_calls == 70:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs here, in the callback
            return True

    with pytest.raises(KeyboardInterrupt):
        model.learn(500, callback=Interrupt())
    assert model.bc3_timesteps == 70
    model.learn(30, reset_num_timesteps=False)
    assert model.bc3_timesteps == 100


def test_the_agent_is_lent_only_while_a_callback_runs(out):
    """While a callback runs (and waits), any thread may use the model, one at a time; between
    callbacks, while the trainer runs, another thread gets the busy error."""
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    inside, outside, started = [], [], threading.Event()

    def poll_between_callbacks():
        if not started.wait(timeout=60):
            return
        for _ in range(100_000):
            try:
                model.predict(np.zeros(3))
            except RuntimeError as e:
                outside.append(str(e))
                return

    poller = threading.Thread(target=poll_between_callbacks, daemon=True)
    poller.start()

    class Probe(BaseCallback):
        def _on_step(self):
            if self.n_calls == 10:
                helper = threading.Thread(target=lambda: inside.append(model.predict(np.zeros(3))[0]))
                helper.start()
                helper.join()
                started.set()
            return True

    model.learn(3000, callback=Probe())
    poller.join(timeout=60)
    assert len(inside) == 1 and inside[0].shape == (1,)
    assert len(outside) == 1 and "busy" in outside[0], outside


def test_sb3s_own_callbacks_run_unchanged(out, tmp_path):
    sb3 = pytest.importorskip("stable_baselines3.common.callbacks")
    from stable_baselines3.common.monitor import Monitor

    class Mine(sb3.BaseCallback):
        def _on_step(self):
            self.logger.record("custom/n", self.n_calls)
            return True

    from stable_baselines3.common.logger import configure

    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))  # SB3's own logger
    stop = sb3.StopTrainingOnRewardThreshold(reward_threshold=-1e9)
    evaluate = sb3.EvalCallback(Monitor(gymnasium.make("Pendulum-v1")), callback_on_new_best=stop,
                                n_eval_episodes=2, eval_freq=90, best_model_save_path=tmp_path,
                                verbose=0)
    checkpoint = sb3.CheckpointCallback(40, tmp_path / "ck")
    model.learn(1000, callback=sb3.CallbackList([checkpoint, Mine(), evaluate]))
    assert model.num_timesteps == 90
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["rl_model_40_steps.zip",
                                                                  "rl_model_80_steps.zip"]
    assert SAC.load(tmp_path / "ck" / "rl_model_80_steps.zip").predict(np.zeros(3))[0].shape == (1,)
    assert (tmp_path / "best_model.bc3model").is_file()
    # EvalCallback's dump at step 90 wrote its values and Mine's through SB3's logger.
    rows = list(csv.DictReader(open(tmp_path / "log" / "progress.csv")))
    assert [(r["custom/n"], r["time/total_timesteps"]) for r in rows] == [("90", "90")]
    assert float(rows[0]["eval/mean_reward"]) == evaluate.last_mean_reward
    # bc3's native Pendulum continues its episode across learns (SB3 would reset it): the
    # episode that began at step 0 ends 110 steps into this learn.
    model.learn(1000, callback=sb3.StopTrainingOnMaxEpisodes(max_episodes=1))
    assert model.num_timesteps == 110
