"""`tensorboard_log=`: bc3.SAC, TD3 and BC3 write Stable-Baselines3's TensorBoard scalars, under
its tags, at its steps (`num_timesteps`, every `log_interval` episodes) and in its layout
(`<tensorboard_log>/<tb_log_name>_<N>`), live while `learn` runs. Read back with TensorBoard's
own reader; the expected values come from the run directory's episodes.csv and metrics.csv,
computed as SB3 computes them."""

import csv
import sys
import time

import gymnasium
import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import bc3.tensorboard
from bc3 import BC3, SAC, TD3
from bc3.tensorboard import TensorBoardLog, latest_run_id, run_log_dir

#: Small and fast; Pendulum-v1's episodes are 200 steps.
TINY = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}, "seed": 0}

#: What SB3's SAC writes to TensorBoard with a learned ent_coef.
SAC_TAGS = {"rollout/ep_rew_mean", "rollout/ep_len_mean", "time/fps", "train/actor_loss",
            "train/critic_loss", "train/ent_coef", "train/ent_coef_loss", "train/learning_rate"}


def tiny(cls, tmp_path, env=None, **kwargs):
    env = env or gymnasium.make("Pendulum-v1")
    return cls("MlpPolicy", env, tensorboard_log=tmp_path / "tb", bc3_out=tmp_path / "runs",
               **{**TINY, **kwargs})


def scalars(log_dir):
    """{tag: [(step, value), ...]} of every event file in `log_dir`, read by TensorBoard."""
    events = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(s.step, s.value) for s in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def expected_rollout(episodes, base, window, log_interval):
    """SB3's dumps: {num_timesteps: ep_rew_mean} at every log_interval-th episode after `base`,
    the mean over its deque of the last `window` episodes."""
    returns = [float(e["return"]) for e in episodes if int(e["step"]) > base]
    steps = [int(e["step"]) - base for e in episodes if int(e["step"]) > base]
    return {steps[i]: float(np.mean(returns[max(0, i + 1 - window):i + 1]))
            for i in range(len(steps)) if (i + 1) % log_interval == 0}


def test_sac_writes_sb3s_scalars_at_its_steps_and_directories(tmp_path):
    model = tiny(SAC, tmp_path, stats_window_size=3)
    model.learn(1000, log_interval=1)
    log = scalars(tmp_path / "tb" / "SAC_1")
    assert set(log) == SAC_TAGS  # not n_updates, episodes, time_elapsed, total_timesteps: SB3 excludes them
    episodes = rows(model.run_dir / "episodes.csv")
    want = expected_rollout(episodes, 0, 3, 1)
    assert list(want) == [200, 400, 600, 800, 1000]
    for tag in SAC_TAGS:
        assert [step for step, _ in log[tag]] == list(want), tag
    assert [v for _, v in log["rollout/ep_rew_mean"]] == pytest.approx(list(want.values()), rel=1e-6)
    assert {v for _, v in log["rollout/ep_len_mean"]} == {200.0}
    assert [v for _, v in log["train/learning_rate"]] == pytest.approx([3e-4] * 5)
    # train/: the last update logged by the episode's end, critic loss summed over both critics
    metrics = rows(model.run_dir / "metrics.csv")
    for step, critic_loss in log["train/critic_loss"]:
        row = [m for m in metrics if int(m["step"]) <= step][-1]
        assert int(row["update"]) == step - 100  # that update itself: one per step after warm-up
        assert critic_loss == pytest.approx(2 * float(row["critic_loss"]), rel=1e-6)
        assert dict(log["train/ent_coef"])[step] == pytest.approx(float(row["alpha"]), rel=1e-6)
        assert dict(log["train/actor_loss"])[step] == pytest.approx(float(row["actor_loss"]), rel=1e-6)
    assert all(fps > 0 for _, fps in log["time/fps"])

    # reset_num_timesteps=False continues SAC_1 and SB3's episode counter (every 2nd: 6 and 8)
    model.learn(600, log_interval=2, reset_num_timesteps=False)
    assert sorted(p.name for p in (tmp_path / "tb").iterdir()) == ["SAC_1"]
    log = scalars(tmp_path / "tb" / "SAC_1")
    episodes = rows(model.run_dir / "episodes.csv")
    want = expected_rollout(episodes, 0, 3, 1)
    assert [step for step, _ in log["rollout/ep_rew_mean"]] == [200, 400, 600, 800, 1000, 1200, 1600]
    assert log["rollout/ep_rew_mean"][-1][1] == pytest.approx(want[1600], rel=1e-6)
    assert [step for step, _ in log["train/critic_loss"]][-2:] == [1200, 1600]

    # reset_num_timesteps=True: a new directory, steps and the episode window from 0 again
    model.learn(400, log_interval=1)
    log = scalars(tmp_path / "tb" / "SAC_2")
    want = expected_rollout(rows(model.run_dir / "episodes.csv"), 1600, 3, 1)
    assert [step for step, _ in log["rollout/ep_rew_mean"]] == list(want) == [200, 400]
    assert [v for _, v in log["rollout/ep_rew_mean"]] == pytest.approx(list(want.values()), rel=1e-6)

    # another model in the same tensorboard_log: the next number, as SB3's get_latest_run_id
    tiny(SAC, tmp_path).learn(400, log_interval=1)
    assert sorted(p.name for p in (tmp_path / "tb").iterdir()) == ["SAC_1", "SAC_2", "SAC_3"]
    assert [step for step, _ in scalars(tmp_path / "tb" / "SAC_3")["time/fps"]] == [200, 400]


@pytest.mark.parametrize("cls, tags", [
    (TD3, SAC_TAGS - {"train/ent_coef", "train/ent_coef_loss"}),  # SB3's TD3 has no ent_coef
    (BC3, SAC_TAGS - {"train/ent_coef_loss"}),                      # fixed ent_coef: no loss
])
def test_each_family_writes_the_tags_sb3s_writes(cls, tags, tmp_path):
    model = tiny(cls, tmp_path)
    model.learn(400, log_interval=1, tb_log_name="run")
    log = scalars(tmp_path / "tb" / "run_1")
    assert set(log) == tags
    assert [step for step, _ in log["train/learning_rate"]] == [200, 400]
    if cls is BC3:
        assert [v for _, v in log["train/ent_coef"]] == pytest.approx([0.02, 0.02])


class _Watching(gymnasium.Wrapper):
    """An env that, at step `at`, waits up to 10 s for `log_dir` to hold ep_rew_mean scalars
    and keeps the steps it found: what the log held while learn was still running."""

    def __init__(self, env, log_dir, at):
        super().__init__(env)
        self.log_dir, self.at, self.steps, self.seen = log_dir, at, 0, []

    def step(self, action):
        self.steps += 1
        deadline = time.monotonic() + 10
        while self.steps == self.at and not self.seen and time.monotonic() < deadline:
            time.sleep(0.2)  # lets the logging thread run
            self.seen = [s for s, _ in scalars(self.log_dir).get("rollout/ep_rew_mean", [])]
        return self.env.step(action)


def test_scalars_are_written_while_learn_runs(tmp_path):
    # 10-step episodes, so that the trainer's buffered episodes.csv reaches the disk mid-run
    env = _Watching(gymnasium.make("Pendulum-v1", max_episode_steps=10), tmp_path / "tb" / "SAC_1", 4000)
    model = tiny(SAC, tmp_path, env=env)
    model.learn(4500, log_interval=1)
    assert env.seen and max(env.seen) < 4000, "nothing was logged before learn returned"
    assert [s for s, _ in scalars(tmp_path / "tb" / "SAC_1")["rollout/ep_rew_mean"]] == list(range(10, 4501, 10))


class _Breaking(gymnasium.Wrapper):
    """Pendulum that raises at step 650, after three episodes."""

    steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps == 650:
            raise RuntimeError("the env broke")
        return self.env.step(action)


def test_an_error_in_learn_still_writes_the_episodes_before_it(tmp_path):
    model = tiny(SAC, tmp_path, env=_Breaking(gymnasium.make("Pendulum-v1")))
    with pytest.raises(RuntimeError, match="the env broke"):
        model.learn(1000, log_interval=1)
    assert [s for s, _ in scalars(tmp_path / "tb" / "SAC_1")["rollout/ep_rew_mean"]] == [200, 400, 600]


def test_no_writer_raises_importerror_naming_the_fix(tmp_path, monkeypatch):
    for module in ("tensorboardX", "torch", "torch.utils", "torch.utils.tensorboard"):
        monkeypatch.setitem(sys.modules, module, None)  # `import` of these raises ImportError
    with pytest.raises(ImportError, match="pip install tensorboardX"):
        tiny(SAC, tmp_path)
    assert not (tmp_path / "runs" / "sb3").exists() or not any((tmp_path / "runs" / "sb3").iterdir())


def test_run_numbers_follow_sb3s_get_latest_run_id(tmp_path):
    assert latest_run_id(tmp_path / "missing", "SAC") == 0
    for name in ("SAC_1", "SAC_3", "SAC_x", "SAC_extra_9", "TD3_7"):
        (tmp_path / name).mkdir()
    assert latest_run_id(tmp_path, "SAC") == 3 and latest_run_id(tmp_path, "SAC_extra") == 9
    assert run_log_dir(tmp_path, "SAC", True) == tmp_path / "SAC_4"
    assert run_log_dir(tmp_path, "SAC", False) == tmp_path / "SAC_3"
    assert run_log_dir(tmp_path, "DDPG", False) == tmp_path / "DDPG_0"  # as SB3: nothing to continue


class _Writer:
    """A SummaryWriter that keeps its scalars as (tag, step, value)."""

    def __init__(self, log_dir, filename_suffix=""):
        self.scalars = []

    def add_scalar(self, tag, value, step):
        self.scalars.append((tag, step, value))

    def flush(self):
        pass

    def close(self):
        pass


def test_an_episode_waits_for_the_updates_up_to_its_end(tmp_path, monkeypatch):
    monkeypatch.setattr(bc3.tensorboard, "POLL_SECONDS", 3600)  # polls by hand only, then stop()
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_text("step,update,critic_loss\n")
    (run / "episodes.csv").write_text("step,return,length\n200,-5.0,200\n40")  # a line half written
    log = TensorBoardLog(run, tmp_path / "tb", base=0, start=0, log_interval=1, window=100,
                         train_values=lambda row: {"train/critic_loss": float(row["critic_loss"])},
                         writer_class=_Writer)
    log.start()
    writer = log._writer
    log._poll(final=False)
    assert writer.scalars == []  # the update rows up to step 200 are not on disk yet
    with open(run / "metrics.csv", "a") as f:
        f.write("190,90,1.5\n200,100,2.5\n")
    with open(run / "episodes.csv", "a") as f:
        f.write("0,-7.0,200\n")
    log._poll(final=False)
    first = [("rollout/ep_len_mean", 200, 200.0), ("rollout/ep_rew_mean", 200, -5.0),
             ("train/critic_loss", 200, 2.5)]
    assert [x for x in writer.scalars if x[0] != "time/fps"] == first  # 400 waits for its updates
    log.stop()  # the final read takes it, with the last update logged
    assert [x for x in writer.scalars if x[0] != "time/fps"] == first + [
        ("rollout/ep_len_mean", 400, 200.0), ("rollout/ep_rew_mean", 400, -6.0),
        ("train/critic_loss", 400, 2.5)]
