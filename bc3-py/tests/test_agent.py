"""bc3.Agent: presets, TOML configs and overrides; learn on a Python env and on a native task;
the run directory bc3-bench reads; save/load; resume; Ctrl-C and SIGTERM."""

import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import gymnasium
import numpy as np
import pytest

import bc3

from conftest import QUICK_SAC, REPO

FAST = {"trainer.learning_starts": 200, "trainer.eval_every": 500, "trainer.eval_episodes": 2,
        "agent.hidden": [16, 16], "agent.batch_size": 32}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sac_learns_gymnasium_pendulum_through_the_bridge(seed, out):
    """The quick SAC config on Gymnasium's own (Python) Pendulum-v1, 10k steps: natively it
    reaches about -160 to -200; the bar is a mean evaluation return >= -400 over 10 episodes."""
    agent = bc3.Agent(QUICK_SAC, gymnasium.make("Pendulum-v1"), seed=seed, out=out)
    agent.learn(10_000, progress_bar=False)
    final = agent.last_learn["final_eval"]
    assert agent.num_timesteps == 10_000
    assert final is not None and final >= -400, f"seed {seed}: final evaluation {final}"


def test_run_directory_is_the_cli_one(out):
    agent = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), seed=4, out=out, overrides=FAST)
    agent.learn(1000, progress_bar=False)
    d = agent.run_dir
    assert d == out / "sac" / "sac-Pendulum-v1-s4"
    for f in ["config.toml", "metrics.csv", "eval.csv", "episodes.csv", "summary.json",
              "run.rrd", "checkpoints/last.bc3"]:
        assert (d / f).is_file(), f
    config = (d / "config.toml").read_text()
    assert 'env = "Pendulum-v1"' in config and "total_steps = 1000" in config
    assert "hidden = [\n    16,\n    16,\n]" in config or "hidden = [16, 16]" in config
    # A second Agent on the same directory starts from the checkpoint; learn continues it.
    again = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), seed=4, out=out, overrides=FAST)
    assert again.num_timesteps == 1000
    again.learn(1500, progress_bar=False)
    assert again.num_timesteps == 1500
    evals = (d / "eval.csv").read_text().strip().splitlines()
    assert [line.split(",")[0] for line in evals[1:]] == ["500", "1000", "1500"]


def test_native_task_and_cli_resume(out):
    """A task name trains natively; the CLI resumes the directory learn wrote."""
    agent = bc3.Agent("td3", "Pendulum-v1", seed=1, out=out, overrides=FAST)
    agent.learn(600, progress_bar=False, rerun="off")
    d = agent.run_dir
    assert d.name == "td3-Pendulum-v1-s1"
    cli = os.environ.get("BC3_BENCH")
    if cli:
        r = subprocess.run([cli, "train", "--resume", str(d), "--steps", "800", "--quiet",
                            "--rerun", "off"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert "800 steps" in r.stdout
        r = subprocess.run([cli, "plot", str(d.parent), "--out", str(out / "figure")],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert (out / "figure.png").is_file() and (out / "figure.md").is_file()


def test_save_load_predicts_identically(out, tmp_path):
    env = gymnasium.make("Pendulum-v1")
    agent = bc3.Agent("sac", env, seed=2, out=out, overrides=FAST).learn(700, progress_bar=False)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 3))
    want, state = agent.predict(obs, deterministic=True)
    assert state is None and want.shape == (16, 1) and want.dtype == np.float32
    assert np.all(np.abs(want) <= 2.0)
    path = agent.save(tmp_path / "pendulum-sac")
    assert path.suffix == ".bc3model"
    loaded = bc3.Agent.load(tmp_path / "pendulum-sac")
    got, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(got, want)
    one, _ = loaded.predict(obs[0])
    np.testing.assert_array_equal(one, want[0])
    # A damaged file is refused, naming it.
    broken = tmp_path / "broken.bc3model"
    broken.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError, match="broken.bc3model is not an intact bc3 model file.*truncated"):
        bc3.Agent.load(broken)
    # With an env the loaded agent trains again.
    trained = bc3.Agent.load(path, env=env, out=tmp_path / "again").learn(300, progress_bar=False)
    assert trained.num_timesteps == 300


def test_presets_configs_and_overrides(out):
    env = gymnasium.make("Pendulum-v1")
    for preset in bc3.PRESETS:
        agent = bc3.Agent(preset, env, out=out)
        # bc3-text-alpha is BC3 with the paper text's temperature: its agent is named bc3.
        assert f'name = "{preset.removesuffix("-text-alpha")}"' in agent.config
    table1 = bc3.Agent(REPO / "configs/controlled/sac-table1-hopper.toml", "Hopper-v5", out=out)
    assert 'env = "Hopper-v5"' in table1.config
    k7 = bc3.Agent("bc3", env, out=out, overrides={"agent.members": 7, "agent.target_rule": "mean"})
    assert "members = 7" in k7.config
    with pytest.raises(ValueError, match="members"):
        bc3.Agent("bc3", env, out=out, overrides={"agent.members": 0})
    with pytest.raises(ValueError, match="unknown field|memberz"):
        bc3.Agent("bc3", env, out=out, overrides={"agent.memberz": 3})
    with pytest.raises(ValueError, match="neither a preset"):
        bc3.Agent("sacc", env, out=out)


def test_predict_refuses_a_wrong_observation(out):
    agent = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), out=out)
    with pytest.raises(ValueError, match="3"):
        agent.predict(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        agent.predict(np.array([0.0, np.nan, 0.0]))


def test_calls_during_a_learn_in_another_thread_are_refused_not_deadlocked(out):
    agent = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), seed=5, out=out, overrides=FAST)
    worker = threading.Thread(target=agent.learn, args=(5000,), kwargs={"progress_bar": False})
    config = out / "sac" / "sac-Pendulum-v1-s5" / "config.toml"
    worker.start()
    deadline = time.time() + 60
    while not config.exists() and time.time() < deadline:
        time.sleep(0.01)
    with pytest.raises(RuntimeError, match="busy in another thread"):
        agent.predict(np.zeros(3))
    worker.join()
    assert agent.num_timesteps == 5000
    agent.predict(np.zeros(3))


# No periodic checkpoint: the only one is what the stop writes on its way out.
STOP_OVERRIDES = {"trainer.checkpoint_every": 0, "trainer.learning_starts": 100,
                  "trainer.eval_every": 0, "agent.hidden": [16, 16]}

# The child handles Ctrl-C as a Python started from a terminal does: a shell that runs the test
# suite as a background job (`cmd &` without job control, nohup, some CI runners) starts it with
# SIGINT ignored, and Python then installs no KeyboardInterrupt handler.
SCRIPT = f"""
import signal, sys, gymnasium, bc3
signal.signal(signal.SIGINT, signal.default_int_handler)
agent = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), seed=0, out=sys.argv[1],
                  overrides={STOP_OVERRIDES!r})
print("ready", flush=True)
agent.learn(1_000_000, progress_bar=False)
"""


def _stop_with(sig, out):
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready", p.communicate()
    time.sleep(3)  # well into the updates
    assert p.poll() is None, p.communicate()
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    resumed = bc3.Agent("sac", gymnasium.make("Pendulum-v1"), seed=0, out=out,
                        overrides=STOP_OVERRIDES)
    return p.returncode, err, resumed.num_timesteps


def test_ctrl_c_checkpoints_and_raises_keyboard_interrupt(out):
    code, err, steps = _stop_with(signal.SIGINT, out)
    # Python ends on an uncaught KeyboardInterrupt by re-raising SIGINT on itself.
    assert code == -signal.SIGINT and "KeyboardInterrupt" in err, (code, err)
    assert steps > 100  # the checkpoint the stop wrote (there is no periodic one)


def test_sigterm_checkpoints_and_exits_75(out):
    code, err, steps = _stop_with(signal.SIGTERM, out)
    assert code == bc3.EXIT_STOPPED, err
    assert "stopped by SIGTERM" in err
    assert steps > 100


def test_example_trains_a_custom_env(tmp_path):
    example = REPO / "examples" / "python" / "train_custom_env.py"
    r = subprocess.run([sys.executable, str(example), "--steps", "3000", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "final evaluation return" in r.stdout
    assert pathlib.Path(tmp_path, "target-reach").is_dir()
