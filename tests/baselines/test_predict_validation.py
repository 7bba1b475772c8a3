"""BatchController.predict rejects bad input and then leaves its state unchanged."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import exo_gym
from baselines import CONTROLLERS, make_controller


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_observation_raises_and_changes_nothing(name, bad):
    env = gym.make(exo_gym.ENV_ID)
    obs, _ = env.reset(seed=3)
    batch = np.stack([obs, obs])
    ctrl, twin = make_controller(name, env), make_controller(name, env)
    for c in (ctrl, twin):
        c.predict(batch)
    before = ctrl.internal_state
    poisoned = batch.copy()
    poisoned[1, 4] = bad
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(poisoned)
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(poisoned, episode_start=np.array([True, True]))  # no reset either
    np.testing.assert_array_equal(ctrl.internal_state, before)
    a, _ = ctrl.predict(batch)
    b, _ = twin.predict(batch)
    np.testing.assert_array_equal(a, b)
    assert np.isfinite(a).all()
    # a rejected batch of a new size does not reallocate the state either
    with pytest.raises(ValueError):
        ctrl.predict(np.full((3, 8), bad))
    assert ctrl.internal_state.shape[0] == 2


@pytest.mark.parametrize("obs", [np.array(["0.5"] * 8), np.full(8, 0.5 + 1j), np.ones(8, dtype=bool)])
def test_non_numeric_observation_raises(obs):
    ctrl = make_controller("blf-ftc", gym.make(exo_gym.ENV_ID))
    with pytest.raises(ValueError, match="numeric"):
        ctrl.predict(obs)


def test_huge_finite_observations_are_accepted():
    """The fast finiteness test (a finite sum) must not refuse finite entries whose sum overflows."""
    env = gym.make(exo_gym.ENV_ID)
    ctrl = make_controller("pid", env)
    a, _ = ctrl.predict(np.full((2, 8), 1e308))
    assert a.shape == (2, 1) and np.isfinite(a).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_non_finite_entry_of_a_strided_view_is_refused(dtype):
    """The fast test reads a non-contiguous batch (every other row of a larger array) entry by entry too."""
    env = gym.make(exo_gym.ENV_ID)
    obs, _ = env.reset(seed=1)
    big = np.tile(obs.astype(dtype), (6, 2))[:, :8]  # rows of 16 entries, of which the view keeps 8
    view = big[::2]
    assert not view.flags.c_contiguous
    ctrl = make_controller("blf-ftc", env)
    a, _ = ctrl.predict(view)
    assert a.shape == (3, 1)
    big[4, 5] = np.nan
    with pytest.raises(ValueError, match=r"rows \[2\]"):
        ctrl.predict(view)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_float32_and_float64_observations_give_the_same_bits(name):
    """float32 observations reach the compiled loop as they are; widening them first changes nothing."""
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    c32, c64 = make_controller(name, venv), make_controller(name, venv)
    obs, _ = venv.reset(seed=8)
    assert obs.dtype == np.float32
    for _ in range(200):
        a32, _ = c32.predict(obs)
        a64, _ = c64.predict(obs.astype(np.float64))
        assert a32.tobytes() == a64.tobytes()
        obs = venv.step(a32)[0]
    assert c32.internal_state.tobytes() == c64.internal_state.tobytes() and np.abs(a32).max() > 0
