"""The README's "From Python" snippet runs as printed (at fewer env steps) and writes what its
comments say."""

import os
import re

import bc3

from conftest import REPO


def readme_snippet():
    text = (REPO / "README.md").read_text()
    section = text.split("## From Python", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the section should hold one Python block"
    return blocks[0]


def test_readme_python_snippet_runs(tmp_path, monkeypatch):
    code = readme_snippet()
    assert "agent.learn(20_000)" in code
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(code.replace("agent.learn(20_000)", "agent.learn(1_500)"), "README.md", "exec"), scope)
    assert (tmp_path / "runs/sac/sac-Pendulum-v1-s0/config.toml").is_file()
    assert (tmp_path / "sac-pendulum.bc3model").is_file()
    assert scope["action"].shape == (1,)
    assert scope["hopper"].observation_space.shape == (11,)
    assert "members = 7" in scope["native"].config
    loaded = bc3.Agent.load("sac-pendulum")
    assert (loaded.predict(scope["env"].reset(seed=1)[0])[0] == scope["action"]).all()
    assert os.listdir(tmp_path / "runs") == ["sac"]  # the native agent wrote nothing yet
