"""Stable-Baselines3's constructor arguments, their defaults, and how each becomes a key of
bc3's run config (or is refused, naming it): the argument half of `bc3.sb3` (docs/sb3.md has
the table)."""

import itertools
import operator
import pathlib

import numpy as np

from .envs import KNOWN_IDS, make

#: SB3 2.x's off-policy arguments after `learning_rate`, in its order, with its defaults.
_REPLAY_ARGUMENTS = (
    ("buffer_size", 1_000_000),
    ("learning_starts", 100),
    ("batch_size", 256),
    ("tau", 0.005),
    ("gamma", 0.99),
    ("train_freq", 1),
    ("gradient_steps", 1),
    ("action_noise", None),
    ("replay_buffer_class", None),
    ("replay_buffer_kwargs", None),
    ("optimize_memory_usage", False),
    ("n_steps", 1),
)

#: SB3 2.x's last arguments, shared by every algorithm.
_TAIL_ARGUMENTS = (
    ("tensorboard_log", None),
    ("policy_kwargs", None),
    ("verbose", 0),
    ("seed", None),
    ("device", "auto"),
    ("_init_setup_model", True),
)

#: bc3's own keyword-only arguments: where run directories go, and the trainer's threads.
_BC3_ARGUMENTS = (("bc3_out", "runs"), ("bc3_threads", 0))

#: Arguments bc3 honours at one value only: (the values it takes, why).
_SINGLE_VALUED = {
    "replay_buffer_class": ((None,), "bc3's replay buffer is its own (uniform, in Rust); HER and "
                            "custom buffers are not supported"),
    "replay_buffer_kwargs": ((None, {}), "bc3's replay buffer takes no options"),
    "optimize_memory_usage": ((False,), "bc3's buffer stores next observations; there is no "
                              "memory-optimised variant"),
    "n_steps": ((1,), "bc3's trainer bootstraps one-step targets only"),
    "use_sde": ((False,), "bc3 has no gSDE (state-dependent exploration)"),
    "target_update_interval": ((1,), "bc3 updates the target critics after every gradient step"),
}

#: torch.nn activation classes by name -> bc3's `agent.activation`.
_ACTIVATIONS = {"ReLU": "relu", "Tanh": "tanh", "SiLU": "silu"}

#: The policy_kwargs keys of SB3's TD3Policy; SACPolicy adds the gSDE ones.
_POLICY_KWARGS = frozenset({
    "net_arch", "activation_fn", "features_extractor_class", "features_extractor_kwargs",
    "normalize_images", "optimizer_class", "optimizer_kwargs", "n_critics",
    "share_features_extractor",
})
_SDE_POLICY_KWARGS = frozenset({"use_sde", "log_std_init", "use_expln", "clip_mean"})

#: policy_kwargs honoured at SB3's default only (by class name, so that torch need not be imported).
_POLICY_CLASSES = {
    "features_extractor_class": ("FlattenExtractor", "bc3's networks read the flat observation"),
    "optimizer_class": ("Adam", "bc3 trains with Adam"),
}


def _integer(argument, value):
    """`value` as an int (numpy integers too), else a TypeError naming the argument."""
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{argument}={value!r}: expected an integer") from None


def _require(argument, value, supported, reason):
    """Raises NotImplementedError naming `argument` unless `value` is one bc3 honours."""
    if not any(value is s or value == s for s in supported):
        raise NotImplementedError(f"{argument}={value!r} is not supported by bc3: {reason} "
                                  f"(leave it at {supported[0]!r})")


def _constant_learning_rate(value):
    """A float learning rate, or SB3's schedule (a function of the progress remaining, 1 -> 0)
    when it is constant: bc3's Adam runs at one rate for the whole run."""
    if not callable(value):
        return float(value)
    rates = [float(value(progress)) for progress in (1.0, 0.5, 0.0)]
    if len(set(rates)) > 1:
        raise NotImplementedError(
            f"learning_rate: a schedule that changes ({rates[0]} at the start, {rates[-1]} at the "
            "end) is not supported: bc3 trains at one rate; pass a float")
    return rates[0]


def _gradient_steps(train_freq, gradient_steps):
    """bc3's updates per env step: train_freq must be one step (bc3's trainer updates after
    every env step), so gradient_steps=-1 ("as many as env steps") is one."""
    n, unit = train_freq if isinstance(train_freq, tuple) else (train_freq, "step")
    unit = getattr(unit, "value", unit)
    if unit not in ("step", "episode"):
        raise ValueError(f"train_freq={train_freq!r}: the unit must be 'step' or 'episode'")
    if (_integer("train_freq", n), unit) != (1, "step"):
        raise NotImplementedError(
            f"train_freq={train_freq!r} is not supported: bc3's trainer updates after every env "
            "step; use train_freq=1 and set gradient_steps for the update-to-data ratio")
    steps = _integer("gradient_steps", gradient_steps)
    if steps == -1:
        return 1
    if steps < 1:
        raise ValueError(f"gradient_steps={gradient_steps}: bc3 needs >= 1 update per env step (or -1)")
    return steps


def _exploration_noise(action_noise, act_dim):
    """bc3's `exploration_noise` for SB3's NormalActionNoise (or any object with `_mu` and
    `_sigma`): SB3 adds the noise to the action rescaled to [-1, 1] and clips to [-1, 1], and
    bc3's noise std is in the same units (the action half-range), clipped the same way, so sigma
    maps as it is; it must be zero-mean and the same in every dimension."""
    if action_noise is None:
        return 0.0
    name = type(action_noise).__name__
    if hasattr(action_noise, "_theta") or "OrnsteinUhlenbeck" in name:
        raise NotImplementedError(
            f"action_noise={name}: bc3 has Gaussian exploration noise only; use NormalActionNoise")
    if not (hasattr(action_noise, "_mu") and hasattr(action_noise, "_sigma")):
        raise NotImplementedError(
            f"action_noise={name}: bc3 takes NormalActionNoise (an object with _mu and _sigma) only")
    mu = np.asarray(action_noise._mu, dtype=np.float64).ravel()
    sigma = np.asarray(action_noise._sigma, dtype=np.float64).ravel()
    if mu.size not in (1, act_dim) or sigma.size not in (1, act_dim):
        raise ValueError(f"action_noise: mean/sigma of {mu.size}/{sigma.size} values for an "
                         f"action of {act_dim}")
    if np.any(mu != 0.0):
        raise NotImplementedError(f"action_noise: mean {mu.tolist()} is not supported: bc3's "
                                  "exploration noise is zero-mean")
    if np.any(sigma != sigma[0]):
        raise NotImplementedError(f"action_noise: sigma {sigma.tolist()} differs between "
                                  "dimensions; bc3's exploration noise has one std")
    return float(sigma[0])


def _temperature(ent_coef, target_entropy):
    """bc3's `agent.temperature` for SB3's `ent_coef` ("auto", "auto_<initial>", or a float)
    and `target_entropy` ("auto" is -act_dim, bc3's default; a fixed ent_coef ignores it, as
    SB3 does)."""
    if isinstance(ent_coef, str) and ent_coef.startswith("auto"):
        initial = float(ent_coef.split("_")[1]) if "_" in ent_coef else 1.0
        if not initial > 0.0:
            raise ValueError(f"ent_coef={ent_coef!r}: the initial value must be > 0")
        temperature = {"mode": "learned", "initial": initial}
        if target_entropy != "auto":
            temperature["target_entropy"] = float(target_entropy)
        return temperature
    try:
        alpha = float(ent_coef)
    except (TypeError, ValueError):
        raise ValueError(f"ent_coef={ent_coef!r}: expected 'auto', 'auto_<initial>' or a float") from None
    if target_entropy != "auto":
        float(target_entropy)  # SB3 converts it even when unused; a bad string fails alike
    return {"mode": "fixed", "alpha": alpha}


def _activation(activation_fn):
    """bc3's `agent.activation` for a torch.nn activation class, read by its name."""
    name = getattr(activation_fn, "__name__", None) if isinstance(activation_fn, type) else None
    if name not in _ACTIVATIONS:
        raise NotImplementedError(
            f"policy_kwargs['activation_fn']={activation_fn!r} is not supported: bc3 has "
            f"{', '.join('torch.nn.' + n for n in _ACTIVATIONS)} (pass the class)")
    return _ACTIVATIONS[name]


def _hidden(net_arch):
    """bc3's `agent.hidden` for SB3's net_arch: a list, or dict(pi=..., qf=...) with the same
    widths (bc3's actor and critics share one width list)."""
    if isinstance(net_arch, dict):
        if set(net_arch) != {"pi", "qf"}:
            raise ValueError(f"policy_kwargs['net_arch']={net_arch!r}: a dict takes the keys 'pi' and 'qf'")
        if list(net_arch["pi"]) != list(net_arch["qf"]):
            raise NotImplementedError(
                f"policy_kwargs['net_arch']={net_arch!r}: bc3's actor and critics have the same "
                "hidden widths; give one list")
        net_arch = net_arch["pi"]
    widths = [_integer("policy_kwargs['net_arch']", w) for w in net_arch]
    if not widths or min(widths) < 1:
        raise NotImplementedError(f"policy_kwargs['net_arch']={net_arch!r}: bc3 needs one or more "
                                  "hidden layers of positive width")
    return widths


def _check_policy_kwargs(policy_kwargs, allowed):
    """Refuses policy_kwargs that SB3's policy does not take (TypeError, as SB3) or that bc3
    cannot honour. The gSDE-only ones (log_std_init, use_expln, clip_mean) act only with
    use_sde=True, which bc3 refuses, so, as in SB3 without gSDE, they change nothing; so do
    normalize_images on vector observations and share_features_extractor with the (weightless)
    flatten extractor."""
    unknown = sorted(set(policy_kwargs) - allowed)
    if unknown:
        raise TypeError(f"policy_kwargs: the policy takes no argument {', '.join(map(repr, unknown))}")
    for key, (name, reason) in _POLICY_CLASSES.items():
        value = policy_kwargs.get(key)
        if value is not None and getattr(value, "__name__", None) != name:
            raise NotImplementedError(f"policy_kwargs[{key!r}]={value!r} is not supported: {reason} "
                                      f"({name} only)")
    for key in ("features_extractor_kwargs", "optimizer_kwargs"):
        _require(f"policy_kwargs[{key!r}]", policy_kwargs.get(key), (None, {}),
                 "bc3's extractor and Adam take no options")
    _require("policy_kwargs['use_sde']", policy_kwargs.get("use_sde", False), (False,),
             _SINGLE_VALUED["use_sde"][1])


def _reserve_run_dir(out, stem):
    """A new directory `<out>/sb3/<stem>`, else `<stem>_2`, `_3`, ...: SB3 never resumes by
    itself, and bc3's trainer resumes from a checkpoint it finds, so each model gets its own."""
    parent = pathlib.Path(out) / "sb3"
    parent.mkdir(parents=True, exist_ok=True)
    for n in itertools.count(1):
        path = parent / (stem if n == 1 else f"{stem}_{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue


def _resolve_env(env):
    """`(env object, native id or None)`: a Gymnasium id bc3 has natively trains with no Python
    in the loop (its `bc3.make` twin gives the spaces and `get_env`); another id is made with
    `gymnasium.make`, as SB3 does; an env object is stepped through Python."""
    if env is None:
        raise ValueError("env=None: bc3 needs an env to build the networks (SAC.load(path) "
                         "without an env predicts)")
    if isinstance(env, str):
        if env in KNOWN_IDS:
            return make(env), env
        import gymnasium

        return gymnasium.make(env), None
    if hasattr(env, "num_envs"):
        single = _only_env_of(env)
        if single is not None:
            return single, None
        raise NotImplementedError(
            f"env: a vectorized env ({type(env).__name__}, num_envs={env.num_envs}) is not "
            "supported: bc3 steps one Gymnasium env in this process (a DummyVecEnv or "
            "SyncVectorEnv of one env is taken as that env); pass one env (e.g. vec_env.envs[0]), "
            "or n_envs=1 without VecEnv wrappers such as VecNormalize")
    return env, None


def _only_env_of(vec_env):
    """The one env of an in-process vector env of one (SB3's `DummyVecEnv`, Gymnasium's
    `SyncVectorEnv`): bc3 steps it itself, the same transitions the vector env would give.
    None for anything else: more envs, envs in subprocesses, a VecEnv wrapper (VecNormalize
    changes observations and rewards)."""
    in_process = type(vec_env).__name__ in ("DummyVecEnv", "SyncVectorEnv")
    envs = getattr(vec_env, "envs", None)
    if in_process and vec_env.num_envs == 1 and isinstance(envs, (list, tuple)) and len(envs) == 1:
        return envs[0]
    return None


def _device(device):
    """bc3's device for SB3's: "auto" and "cpu" are bc3's CPU backend (flex); "cuda[:N]",
    "wgpu[:N]" and bc3's own names pass through (the extension refuses one it was built
    without)."""
    name = str(device)
    if name in ("auto", "cpu"):
        return "flex"
    if name in ("flex", "ndarray") or name.split(":")[0] in ("cuda", "wgpu"):
        return name
    raise NotImplementedError(f"device={device!r} is not supported: use 'auto', 'cpu', or a bc3 "
                              "device ('cuda', 'wgpu') in a build with that backend")
