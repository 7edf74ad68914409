"""What a run directory and the Python side report is what ran: a resumed run's config.toml
holds the checkpoint's settings (which win over the new agent's), an env's exception from the
run's very last reset is raised, and warnings reach Python's `warnings` module (which a notebook
shows; stderr it does not)."""

import json
import tomllib
import warnings

import pytest

import bc3

from test_bad_env import SMALL, ToyEnv


class ResetFails(ToyEnv):
    """A ToyEnv (50-step episodes) whose `fail_at`-th reset raises."""

    def __init__(self, fail_at):
        super().__init__()
        self.fail_at, self.resets = fail_at, 0

    def reset(self, *, seed=None, options=None):
        self.resets += 1
        if self.resets == self.fail_at:
            raise RuntimeError(f"reset {self.resets} broke")
        return super().reset(seed=seed, options=options)


def config_of(agent):
    with open(agent.run_dir / "config.toml", "rb") as f:
        return tomllib.load(f)


def test_a_resumed_runs_config_is_the_checkpoints(out):
    first = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)
    first.learn(600, progress_bar=False, rerun="off")
    assert config_of(first)["trainer"]["learning_starts"] == 300
    # The same run directory, asked for other trainer settings: the checkpoint's win, and the
    # file says so (it used to record the new agent's, which never ran).
    changed = dict(SMALL, **{"trainer.learning_starts": 100, "trainer.checkpoint_every": 250})
    again = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=0, out=out, overrides=changed)
    assert again.run_dir == first.run_dir
    again.learn(800, progress_bar=False, rerun="off")
    trainer = config_of(again)["trainer"]
    assert trainer["learning_starts"] == 300, trainer
    assert trainer["checkpoint_every"] == 500, trainer
    assert trainer["total_steps"] == 800, trainer


def test_an_exception_in_the_last_reset_is_raised(out):
    # 500 steps are 10 episodes of 50: the 11th reset follows the run's last step.
    env = ResetFails(fail_at=11)
    agent = bc3.Agent("sac", env, eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)
    with pytest.raises(RuntimeError, match="reset 11 broke"):
        agent.learn(500, progress_bar=False, rerun="off")
    assert env.resets == 11
    # The run itself finished: its files are there.
    assert (agent.run_dir / "summary.json").is_file()
    assert agent.num_timesteps == 500


def test_warnings_go_through_pythons_warnings_module(out):
    agent = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)
    with pytest.warns(UserWarning, match=r"learning_starts = 300 >= trainer.total_steps = 200"):
        agent.learn(200, progress_bar=False, rerun="off")
    # A filter that turns warnings into errors stops the call before anything runs.
    other = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=1, out=out, overrides=SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(UserWarning, match="no gradient update will run"):
            other.learn(100, progress_bar=False, rerun="off")
    assert other.num_timesteps == 0


def test_a_saved_model_says_what_produced_it(out, tmp_path):
    agent = bc3.Agent("sac", ToyEnv(), eval_env=ToyEnv(), seed=0, out=out, overrides=SMALL)
    agent.learn(400, progress_bar=False, rerun="off")
    assert agent.saved_by is None
    loaded = bc3.Agent.load(agent.save(tmp_path / "toy"))
    by = loaded.saved_by
    assert by["bc3_version"] == bc3.__version__
    assert by["kernel_code_path"] not in ("", "unknown"), by
    assert by["cpu"] not in ("", "unknown"), by
    commit = by["build_commit"].removesuffix("+dirty")
    assert commit == "unknown" or (len(commit) == 40 and all(c in "0123456789abcdef" for c in commit)), by
    # The summary of the run names the same code path, part by part.
    summary = json.loads((agent.run_dir / "summary.json").read_text())
    assert [p["provenance"]["kernel_code_path"] for p in summary["parts"]] == [by["kernel_code_path"]]
