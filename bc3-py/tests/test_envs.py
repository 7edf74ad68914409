"""bc3.make: every task passes Gymnasium's env checker and, on the same seed and actions,
gives the observations, rewards and flags of gymnasium.make to the bit."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import bc3

# Steps per (task, action dtype): enough for several episodes of the terminating tasks.
STEPS = 400


def _checker_warnings(env):
    """The messages Gymnasium's env checker warns with on `env` (it raises on errors)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return sorted({str(w.message) for w in caught})


@pytest.mark.parametrize("env_id", bc3.KNOWN_IDS)
def test_check_env(env_id):
    """check_env passes, warning about nothing that Gymnasium's own env does not warn about
    (its MuJoCo tasks' unbounded observation spaces draw a warning on both)."""
    ours = _checker_warnings(bc3.make(env_id))
    theirs = _checker_warnings(gymnasium.make(env_id).unwrapped)
    assert ours == theirs


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("env_id", bc3.KNOWN_IDS)
def test_same_as_gymnasium_to_the_bit(env_id, dtype):
    ours, theirs = bc3.make(env_id), gymnasium.make(env_id)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    space = theirs.action_space
    rng = np.random.default_rng(7)
    resets = 0
    o1, _ = ours.reset(seed=3)
    o2, _ = theirs.reset(seed=3)
    for t in range(STEPS):
        assert o1.dtype == o2.dtype, f"{env_id} step {t}: obs dtype {o1.dtype} vs {o2.dtype}"
        np.testing.assert_array_equal(o1, o2, err_msg=f"{env_id} step {t}: observation")
        action = rng.uniform(space.low, space.high).astype(dtype)
        o1, r1, term1, trunc1, _ = ours.step(action)
        o2, r2, term2, trunc2, _ = theirs.step(action)
        assert r1 == r2, f"{env_id} step {t}: reward {r1!r} vs Gymnasium {r2!r}"
        assert (term1, trunc1) == (term2, trunc2), f"{env_id} step {t}: flags"
        if term1 or trunc1:
            # No seed: the next start state comes from the same np_random stream.
            o1, _ = ours.reset()
            o2, _ = theirs.reset()
            resets += 1
    np.testing.assert_array_equal(o1, o2)


def test_unknown_id_names_the_known_ones():
    with pytest.raises(gymnasium.error.Error, match="Hopper-v5"):
        bc3.make("Hopper-v4")


def test_resets_follow_the_seed():
    env = bc3.make("Hopper-v5")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
