"""bc3.SAC, TD3, DDPG and BC3: Stable-Baselines3 2.x's constructors, defaults and methods on
bc3's trainer. Every SB3 default and every mapped argument must land in the resolved bc3
config; every argument bc3 cannot honour must raise naming it; learn must add steps; predict,
save and load must behave as SB3's; SAC with SB3's defaults must learn Gymnasium's Pendulum-v1.
SB3 itself is not needed: its noise class is duck-typed and torch.nn classes are matched by name."""

import inspect
import tomllib

import gymnasium
import numpy as np
import pytest

from bc3 import BC3, DDPG, SAC, TD3

#: Small and fast: the networks and batch of the tests that train (the learning test aside).
TINY = {"policy_kwargs": {"net_arch": [8, 8]}, "batch_size": 16, "learning_starts": 50,
        "buffer_size": 5000}

#: SB3 2.x's defaults in its order, read from its source (sac/sac.py, td3/td3.py, ddpg/ddpg.py).
SB3_REPLAY = {"buffer_size": 1_000_000, "learning_starts": 100, "batch_size": 256, "tau": 0.005,
              "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "action_noise": None,
              "replay_buffer_class": None, "replay_buffer_kwargs": None,
              "optimize_memory_usage": False, "n_steps": 1}
SB3_TAIL = {"tensorboard_log": None, "policy_kwargs": None, "verbose": 0, "seed": None,
            "device": "auto", "_init_setup_model": True}
SB3_DEFAULTS = {
    SAC: {"learning_rate": 3e-4, **SB3_REPLAY, "ent_coef": "auto", "target_update_interval": 1,
          "target_entropy": "auto", "use_sde": False, "sde_sample_freq": -1,
          "use_sde_at_warmup": False, "stats_window_size": 100, **SB3_TAIL},
    TD3: {"learning_rate": 1e-3, **SB3_REPLAY, "policy_delay": 2, "target_policy_noise": 0.2,
          "target_noise_clip": 0.5, "stats_window_size": 100, **SB3_TAIL},
    DDPG: {"learning_rate": 1e-3, **SB3_REPLAY, **SB3_TAIL},
}


class NormalActionNoise:
    """SB3's NormalActionNoise as bc3 reads it (its `_mu` and `_sigma`)."""

    def __init__(self, mean, sigma):
        self._mu, self._sigma = mean, sigma


class OrnsteinUhlenbeckActionNoise(NormalActionNoise):
    _theta = 0.15


# torch.nn's classes as bc3 matches them: by class name.
Tanh = type("Tanh", (), {})
LeakyReLU = type("LeakyReLU", (), {})


def config(model):
    return tomllib.loads(model.bc3_config)


def tiny_sac(out, **kwargs):
    return SAC("MlpPolicy", gymnasium.make("Pendulum-v1"), seed=1, bc3_out=out, **{**TINY, **kwargs})


@pytest.mark.parametrize("cls", [SAC, TD3, DDPG])
def test_signatures_are_sb3s(cls):
    params = inspect.signature(cls).parameters
    positional = [n for n, p in params.items() if p.kind is p.POSITIONAL_OR_KEYWORD]
    assert positional[:2] == ["policy", "env"]
    assert positional[2:] == list(SB3_DEFAULTS[cls])  # so positional arguments bind as SB3's
    assert {n: params[n].default for n in positional[2:]} == SB3_DEFAULTS[cls]


def test_sac_defaults_are_what_the_config_records(out):
    model = SAC("MlpPolicy", "Pendulum-v1", seed=0, bc3_out=out)
    c = config(model)
    a, t = c["agent"], c["trainer"]
    assert (a["name"], a["actor"], a["members"], a["bagging"]) == ("sac", "stochastic", 2, "shared")
    assert (a["target_rule"], a["actor_rule"], a["actor_batch"]) == ("min", "min", "critic")
    assert a["hidden"] == [256, 256] and a["activation"] == "relu"
    assert a["actor_lr"] == a["critic_lr"] == a["alpha_lr"] == 3e-4
    assert (a["gamma"], a["tau"], a["batch_size"], a["policy_delay"]) == (0.99, 0.005, 256, 1)
    assert a["temperature"] == {"mode": "learned", "initial": 1.0}  # target entropy -act_dim
    assert (a["exploration_noise"], a["target_noise"], a["target_noise_clip"]) == (0.0, 0.0, 0.0)
    assert (t["learning_starts"], t["gradient_steps"], t["buffer_capacity"]) == (100, 1, 1_000_000)
    assert (t["eval_every"], t["video_every"], t["bias_every"], t["seed"]) == (0, 0, 0, 0)
    assert model.run_dir == out / "sb3" / "sac-Pendulum-v1-s0"


def test_td3_ddpg_bc3_defaults(out):
    td3, ddpg, bc3_model = (cls("MlpPolicy", "Pendulum-v1", bc3_out=out) for cls in (TD3, DDPG, BC3))
    a = config(td3)["agent"]
    assert (a["actor"], a["members"]) == ("deterministic", 2)
    assert (a["target_rule"], a["actor_rule"]) == ("min", "first")
    assert a["hidden"] == [400, 300] and a["actor_lr"] == a["critic_lr"] == 1e-3
    assert (a["policy_delay"], a["target_noise"], a["target_noise_clip"]) == (2, 0.2, 0.5)
    assert a["exploration_noise"] == 0.0 and a["temperature"] == {"mode": "fixed", "alpha": 0.0}
    assert config(td3)["trainer"]["learning_starts"] == 100
    a = config(ddpg)["agent"]
    assert (a["name"], a["members"], a["policy_delay"], a["target_noise"]) == ("ddpg", 1, 1, 0.0)
    assert a["hidden"] == [400, 300] and a["actor_lr"] == 1e-3
    a = config(bc3_model)["agent"]
    assert (a["name"], a["members"], a["bagging"]) == ("bc3", 5, "independent")
    assert (a["target_rule"], a["actor_rule"], a["actor_lr"]) == ("mean", "mean", 1e-4)
    assert a["temperature"] == {"mode": "fixed", "alpha": 0.02} and a["batch_size"] == 256


def test_every_mapped_argument_lands_in_the_config(out):
    model = SAC("MlpPolicy", "Pendulum-v1", learning_rate=lambda progress: 5e-4, buffer_size=5000,
                learning_starts=7, batch_size=64, tau=0.01, gamma=0.95, train_freq=(1, "step"),
                gradient_steps=3, ent_coef="auto_0.3", target_entropy=-2.5, seed=11, bc3_out=out,
                policy_kwargs={"net_arch": {"pi": [32, 16], "qf": [32, 16]}, "n_critics": 3,
                               "activation_fn": Tanh, "log_std_init": -2.0})
    c = config(model)
    a, t = c["agent"], c["trainer"]
    assert a["actor_lr"] == a["critic_lr"] == a["alpha_lr"] == 5e-4
    assert (a["batch_size"], a["tau"], a["gamma"]) == (64, 0.01, 0.95)
    assert (a["hidden"], a["members"], a["activation"]) == ([32, 16], 3, "tanh")
    assert a["temperature"] == {"mode": "learned", "initial": 0.3, "target_entropy": -2.5}
    assert (t["buffer_capacity"], t["learning_starts"]) == (5000, 7)
    assert (t["gradient_steps"], t["seed"]) == (3, 11)
    fixed = SAC("MlpPolicy", "Pendulum-v1", ent_coef=0.05, gradient_steps=-1, bc3_out=out)
    assert config(fixed)["agent"]["temperature"] == {"mode": "fixed", "alpha": 0.05}
    assert config(fixed)["trainer"]["gradient_steps"] == 1
    td3 = TD3("MlpPolicy", "Pendulum-v1", action_noise=NormalActionNoise(np.zeros(1), 0.3 * np.ones(1)),
              policy_delay=3, target_policy_noise=0.1, target_noise_clip=0.3, bc3_out=out)
    a = config(td3)["agent"]
    assert (a["exploration_noise"], a["policy_delay"]) == (0.3, 3)
    assert (a["target_noise"], a["target_noise_clip"]) == (0.1, 0.3)
    bagged = BC3("MlpPolicy", "Pendulum-v1", target_rule="redq(2)", actor_rule="min",
                 policy_kwargs={"n_critics": 7}, ent_coef="auto", bc3_out=out)
    a = config(bagged)["agent"]
    assert (a["members"], a["target_rule"], a["actor_rule"]) == (7, "redq(2)", "min")
    assert a["temperature"]["mode"] == "learned"


REFUSED = [
    (SAC, {"policy": "CnnPolicy"}, NotImplementedError, "policy"),
    (SAC, {"learning_rate": lambda progress: 1e-3 * progress}, NotImplementedError, "learning_rate"),
    (SAC, {"train_freq": 4}, NotImplementedError, "train_freq"),
    (SAC, {"train_freq": (1, "episode")}, NotImplementedError, "train_freq"),
    (SAC, {"train_freq": (1, "epoch")}, ValueError, "train_freq"),
    (SAC, {"gradient_steps": 0}, ValueError, "gradient_steps"),
    (SAC, {"action_noise": NormalActionNoise(0.0, 0.1)}, NotImplementedError, "action_noise"),
    (TD3, {"action_noise": OrnsteinUhlenbeckActionNoise(0.0, 0.1)}, NotImplementedError, "action_noise"),
    (TD3, {"action_noise": NormalActionNoise(0.5, 0.1)}, NotImplementedError, "action_noise"),
    (TD3, {"action_noise": object()}, NotImplementedError, "action_noise"),
    (SAC, {"replay_buffer_class": object}, NotImplementedError, "replay_buffer_class"),
    (SAC, {"replay_buffer_kwargs": {"handle_timeout_termination": False}}, NotImplementedError,
     "replay_buffer_kwargs"),
    (SAC, {"optimize_memory_usage": True}, NotImplementedError, "optimize_memory_usage"),
    (TD3, {"n_steps": 3}, NotImplementedError, "n_steps"),
    (SAC, {"use_sde": True}, NotImplementedError, "use_sde"),
    (SAC, {"target_update_interval": 2}, NotImplementedError, "target_update_interval"),
    (SAC, {"ent_coef": "sometimes"}, ValueError, "ent_coef"),
    (SAC, {"ent_coef": "auto_0"}, ValueError, "ent_coef"),
    (SAC, {"verbose": 3}, NotImplementedError, "verbose"),
    (SAC, {"device": "mps"}, NotImplementedError, "device"),
    (SAC, {"gamma": 1.5}, ValueError, "gamma"),
    (SAC, {"buffer_size": 10}, ValueError, "buffer_size"),
    (SAC, {"policy_kwargs": {"net_arch": {"pi": [64], "qf": [32]}}}, NotImplementedError, "net_arch"),
    (SAC, {"policy_kwargs": {"net_arch": []}}, NotImplementedError, "net_arch"),
    (SAC, {"policy_kwargs": {"activation_fn": LeakyReLU}}, NotImplementedError, "activation_fn"),
    (SAC, {"policy_kwargs": {"optimizer_kwargs": {"eps": 1e-5}}}, NotImplementedError,
     "optimizer_kwargs"),
    (SAC, {"policy_kwargs": {"optimizer_class": LeakyReLU}}, NotImplementedError, "optimizer_class"),
    (SAC, {"policy_kwargs": {"features_extractor_class": Tanh}}, NotImplementedError,
     "features_extractor_class"),
    (SAC, {"policy_kwargs": {"no_such_key": 1}}, TypeError, "no_such_key"),
    (TD3, {"policy_kwargs": {"log_std_init": -3}}, TypeError, "log_std_init"),
    (SAC, {"no_such_argument": 1}, TypeError, "no_such_argument"),
    (DDPG, {"policy_delay": 2}, TypeError, "policy_delay"),
    (BC3, {"target_rule": "median-of-nothing"}, ValueError, "target_rule"),
]


@pytest.mark.parametrize("cls, kwargs, error, name", REFUSED,
                         ids=[f"{c.__name__}-{n}" for c, _, _, n in REFUSED])
def test_refused_arguments_raise_naming_them(cls, kwargs, error, name, out):
    kwargs = {"policy": "MlpPolicy", **kwargs}
    with pytest.raises(error, match=name):
        cls(env="Pendulum-v1", bc3_out=out, **kwargs)
    assert not (out / "sb3").exists() or not any((out / "sb3").iterdir()), "a refused model wrote a run"


def test_refused_env_device_and_methods(out):
    two = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("Pendulum-v1")] * 2)
    with pytest.raises(NotImplementedError, match="num_envs=2"):
        SAC("MlpPolicy", two)
    try:
        SAC("MlpPolicy", "Pendulum-v1", device="cuda", bc3_out=out)  # a build with the CUDA backend
    except ValueError as e:
        assert "device='cuda'" in str(e)
        assert not any((out / "sb3").iterdir()), "a refused model left its run directory"
    model = SAC("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    with pytest.raises(TypeError, match="callback=42"):
        model.learn(10, callback=42)
    path = model.save(out / "m")
    with pytest.raises(NotImplementedError, match="learning_rate"):
        SAC.load(path, learning_rate=1e-4)
    with pytest.raises(ValueError, match="sac model: load it with SAC.load"):
        TD3.load(path)


def test_learn_adds_steps_and_counts_as_sb3(out, capsys):
    model = tiny_sac(out, verbose=1)
    model.learn(300)
    model.learn(300)  # reset_num_timesteps=True: SB3's counter restarts, training continues
    assert model.num_timesteps == 300 and model.bc3_timesteps == 600
    assert model._agent._learner.updates == 600 - 50
    model.learn(300, reset_num_timesteps=False)
    assert model.num_timesteps == 600 and model.bc3_timesteps == 900
    on_disk = tomllib.loads((model.run_dir / "config.toml").read_text())
    assert on_disk["trainer"]["total_steps"] == 900 and on_disk["agent"]["hidden"] == [8, 8]
    assert on_disk["trainer"]["learning_starts"] == 50 and on_disk["trainer"]["eval_every"] == 0
    table = capsys.readouterr().out.split("Using flex device\n", 1)[1]
    assert table.count("| train/") == 3 and "|    total_timesteps | 600" in table
    assert "ep_rew_mean" in table and "n_updates       | 850" in table
    added = tiny_sac(out)
    added.learn(300, reset_num_timesteps=False)
    added.learn(300, reset_num_timesteps=False)
    assert added.num_timesteps == 600 and added.run_dir.name == "sac-Pendulum-v1-s1_2"


def test_predict_shapes_state_and_stochastic_default(out):
    model = tiny_sac(out).learn(200)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 3)).astype(np.float32)
    single, state = model.predict(obs[0], state="kept")
    assert single.shape == (1,) and single.dtype == np.float32 and state == "kept"
    batch, state = model.predict(obs)
    assert batch.shape == (5, 1) and state is None and np.all(np.abs(batch) <= 2.0)
    assert not np.array_equal(model.predict(obs)[0], model.predict(obs)[0])  # SB3: deterministic=False
    mean, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], mean)
    assert np.array_equal(model.policy.predict(obs, deterministic=True)[0], mean)
    td3 = TD3("MlpPolicy", "Pendulum-v1", bc3_out=out, **TINY)
    assert np.array_equal(td3.predict(obs)[0], td3.predict(obs)[0])  # TD3 ignores deterministic, as SB3


def test_save_load_round_trip(out, tmp_path):
    model = tiny_sac(out).learn(200)
    obs = np.random.default_rng(1).uniform(-1, 1, size=(8, 3))
    want, _ = model.predict(obs, deterministic=True)
    path = model.save(tmp_path / "sac_pendulum")
    assert path == tmp_path / "sac_pendulum.bc3model" and path.is_file()
    loaded = SAC.load(tmp_path / "sac_pendulum", custom_objects={"learning_rate": 0.0})
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], want)
    assert loaded.get_env() is None
    with pytest.raises(ValueError, match="env"):
        loaded.learn(10)
    again = SAC.load(path, env=gymnasium.make("Pendulum-v1"), bc3_out=out)
    assert np.array_equal(again.predict(obs, deterministic=True)[0], want)
    again.learn(100)
    assert again.num_timesteps == 100 and again.run_dir.parent == out / "sb3"


def test_set_env_requires_the_same_spaces(out):
    model = tiny_sac(out)
    with pytest.raises(ValueError, match="observation_space"):
        model.set_env(gymnasium.make("MountainCarContinuous-v0"))
    before = model.predict(np.zeros(3), deterministic=True)[0]
    env = gymnasium.make("Pendulum-v1")
    model.set_env(env)  # before training: the same weights on the new env
    given = model.get_env()  # a DummyVecEnv over it where SB3 is loaded, as SB3's get_env
    assert (given.envs[0] if hasattr(given, "envs") else given) is env
    assert np.array_equal(model.predict(np.zeros(3), deterministic=True)[0], before)
    model.learn(150)
    model.set_env(gymnasium.make("Pendulum-v1"))  # after: the run continues from its checkpoint
    model.learn(150, reset_num_timesteps=False)
    assert model.num_timesteps == 300 and model.bc3_timesteps == 300


def test_deferred_setup_and_temporary_run_dir():
    model = SAC("MlpPolicy", "Pendulum-v1", _init_setup_model=False, bc3_out=None, **TINY)
    with pytest.raises(RuntimeError, match="_setup_model"):
        model.predict(np.zeros(3))
    model.batch_size = 32  # as with SB3, attributes set before _setup_model count
    model._setup_model()
    assert config(model)["agent"]["batch_size"] == 32
    run_dir = model.run_dir
    assert run_dir.is_dir() and "bc3-sb3-" in run_dir.name
    del model
    import gc

    gc.collect()
    assert not run_dir.exists()


def evaluate(model, episodes=10):
    """SB3's evaluate_policy: the mean return of deterministic episodes."""
    env = gymnasium.make("Pendulum-v1")
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=1000 + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            total, done = total + reward, terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def test_sac_with_sb3_defaults_learns_gymnasium_pendulum(tmp_path):
    """SB3's own example with its defaults (256 x 256, batch 256, learning_starts 100): SB3
    reaches about -150 to -200 in 10k steps; the bar is a mean return >= -400 over 10 episodes."""
    model = SAC("MlpPolicy", gymnasium.make("Pendulum-v1"), seed=0, bc3_out=tmp_path)
    model.learn(10_000)
    assert model.num_timesteps == 10_000
    assert evaluate(model) >= -400


def test_a_vector_env_of_one_is_trained_on_as_its_env(out):
    """Gymnasium's SyncVectorEnv of one env: bc3 steps that env (the same transitions), and
    get_env gives back the vector env, as SB3's does."""
    vec = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("Pendulum-v1")])
    model = SAC("MlpPolicy", vec, bc3_out=out, **TINY).learn(120)
    assert model.get_env() is vec and model.env is vec.envs[0]
    assert model.num_timesteps == 120
    assert 'env = "Pendulum-v1"' in model.bc3_config


def test_sb3s_make_vec_env_of_one_is_taken_and_wrappers_refused(out):
    env_util = pytest.importorskip("stable_baselines3.common.env_util")
    from stable_baselines3.common.vec_env import VecNormalize

    vec = env_util.make_vec_env("Pendulum-v1", n_envs=1)
    model = SAC("MlpPolicy", vec, bc3_out=out, **TINY).learn(60)
    assert model.get_env() is vec and model.num_timesteps == 60
    for refused in (env_util.make_vec_env("Pendulum-v1", n_envs=2), VecNormalize(vec)):
        with pytest.raises(NotImplementedError, match="VecNormalize"):
            SAC("MlpPolicy", refused, bc3_out=out, **TINY)


@pytest.mark.parametrize("cls", [SAC, TD3])
def test_get_and_set_parameters_move_a_policy_between_models(cls, out, tmp_path):
    """get_parameters gives the networks as arrays; set_parameters on a fresh model of the same
    shape makes it act as the trained one; every bad input is refused naming it, changing
    nothing."""
    trained = cls("MlpPolicy", "Pendulum-v1", bc3_out=out, seed=1, **TINY).learn(150)
    params = trained.get_parameters()
    assert list(params) == ["policy"]
    policy = params["policy"]
    assert {n.split(".")[0] for n in policy} == {"actor", "critic"}
    assert all(a.dtype == np.float32 for a in policy.values())
    # burn's [in, out] layers: 3 observations to 8 units; the 2 critics stacked ([K, in, out]),
    # reading the observation and the action.
    assert policy["actor.net.layers.0.weight"].shape == (3, 8)
    assert policy["critic.layers.0.weight"].shape == (2, 4, 8)
    obs = np.array([[0.1, 0.9, -0.3], [-0.7, 0.2, 1.5], [1.0, 0.0, 0.0]])
    fresh = cls("MlpPolicy", "Pendulum-v1", bc3_out=out, seed=2, **TINY)
    assert not np.array_equal(fresh.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0])
    fresh.set_parameters(params)
    np.testing.assert_array_equal(fresh.predict(obs, deterministic=True)[0],
                                  trained.predict(obs, deterministic=True)[0])
    for name, array in fresh.get_parameters()["policy"].items():
        np.testing.assert_array_equal(array, policy[name])
    # From a saved model's file, and a partial set with exact_match=False.
    other = cls("MlpPolicy", "Pendulum-v1", bc3_out=out, seed=3, **TINY)
    other.set_parameters(trained.save(tmp_path / "trained"))
    np.testing.assert_array_equal(other.predict(obs, deterministic=True)[0],
                                  trained.predict(obs, deterministic=True)[0])
    name = sorted(policy)[0]
    other.set_parameters({"policy": {name: np.zeros_like(policy[name])}}, exact_match=False)
    assert not other.get_parameters()["policy"][name].any()
    # Refused, and nothing changed.
    before = fresh.get_parameters()["policy"]
    bad = [({"policy": {**policy, "actor.nope": np.zeros(2)}}, ValueError, "actor.nope"),
           ({"policy": {**policy, name: np.zeros((5, 5))}}, ValueError, "shape"),
           ({"policy": {**policy, name: np.full(policy[name].shape, np.nan)}}, ValueError, "NaN"),
           ({"policy": {name: policy[name]}}, ValueError, "exact_match"),
           ({**params, "actor.optimizer": {}}, NotImplementedError, "actor.optimizer"),
           (42, TypeError, "int")]
    for given, error, says in bad:
        with pytest.raises(error, match=says):
            fresh.set_parameters(given)
    for n, array in fresh.get_parameters()["policy"].items():
        np.testing.assert_array_equal(array, before[n])

