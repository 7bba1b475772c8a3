"""Residual-action wrapper, residual SB3 VecEnv and residual policies."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import exo_gym
from baselines import make_controller
from exo_gym.sb3 import ExoKneeResidualSB3VecEnv
from exo_gym.wrappers import ResidualAction


def _base_alone(seed, ticks, scenario="paper"):
    env = gym.make(exo_gym.ENV_ID, scenario=scenario)
    ctrl = make_controller("blf-ftc", env)
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for _ in range(ticks):
        a, _ = ctrl.predict(obs)
        obs, r, te, tr, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("period", [1, 7])
def test_zero_residual_reproduces_base_bit_for_bit(period):
    ticks = 7 * 150
    ref_obs, ref_rew = _base_alone(3, ticks)
    env = gym.make(exo_gym.ENV_ID, scenario="paper")
    w = ResidualAction(env, make_controller("blf-ftc", env), scale=0.3, decision_period=period)
    obs, _ = w.reset(seed=3)
    assert np.array_equal(obs[:8], ref_obs[0])
    for k in range(ticks // period):
        obs, r, te, tr, info = w.step(np.zeros(1, np.float32))
        assert info["ticks"] == period and info["residual_action"] == 0.0
        assert info["applied_action"] == info["base_action"]
        assert np.array_equal(obs[:8], ref_obs[(k + 1) * period])
        assert r == pytest.approx(ref_rew[k * period : (k + 1) * period].mean(), abs=1e-12)


def test_residual_bounds_info_and_spaces():
    env = gym.make(exo_gym.ENV_ID, scenario="random")
    w = ResidualAction(env, make_controller("pid", env), scale=0.5, decision_period=3)
    obs, _ = w.reset(seed=0)
    assert w.observation_space.shape == (9,) and w.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        obs, r, te, tr, info = w.step(a)
        assert w.observation_space.contains(obs)
        expected = np.clip(np.float32(info["base_action"]) + np.float32(0.5) * a[0], -1, 1)
        assert info["applied_action"] == pytest.approx(float(expected), abs=1e-6)
        assert -1.0 <= info["applied_action"] <= 1.0
        assert -0.01 - 1e-9 <= r <= 1.0
        if te or tr:
            break


def test_no_base_applies_scaled_residual():
    env = gym.make(exo_gym.ENV_ID)
    w = ResidualAction(env, None, scale=1.0, decision_period=2)
    obs, _ = w.reset(seed=1)
    assert obs[8] == 0.0
    _, _, _, _, info = w.step(np.array([0.25], np.float32))
    assert info["base_action"] == 0.0 and info["applied_action"] == pytest.approx(0.25)
    assert info["u_cmd"] == pytest.approx(0.25 * env.unwrapped.config.u_max)


def test_residual_rejects_bad_input():
    env = gym.make(exo_gym.ENV_ID)
    with pytest.raises(ValueError, match="scale"):
        ResidualAction(env, None, scale=0.0)
    with pytest.raises(ValueError, match="decision_period"):
        ResidualAction(env, None, decision_period=0)
    w = ResidualAction(env, None)
    w.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        w.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="shape"):
        w.step(np.zeros(2, np.float32))


def test_residual_vecenv_matches_wrapper():
    period = 5
    venv = ExoKneeResidualSB3VecEnv(
        2, base_factory=lambda e: make_controller("blf-ftc", e), scale=0.2, decision_period=period, scenario="paper"
    )
    venv.seed(11)
    vobs = venv.reset()
    env = gym.make(exo_gym.ENV_ID, scenario="paper")
    w = ResidualAction(env, make_controller("blf-ftc", env), scale=0.2, decision_period=period)
    wobs, _ = w.reset(seed=12)
    assert np.array_equal(vobs[1], wobs)
    rng = np.random.default_rng(5)
    for _ in range(100):
        a = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        vobs, vr, vd, _ = venv.step(a)
        wobs, wr, te, tr, _ = w.step(a[1])
        assert np.array_equal(vobs[1], wobs)
        assert vr[1] == pytest.approx(wr, abs=1e-6)
        if te or tr:
            break


def test_residual_policy_with_zero_agent_equals_base():
    from exo_gym.residual import ResidualPolicy

    class Zero:
        def predict(self, obs, deterministic=True):
            return np.zeros((len(obs), 1), np.float32), None

    env = gym.make(exo_gym.ENV_ID, scenario="paper")
    pol = ResidualPolicy(Zero(), make_controller("blf-ftc", env), scale=0.5, decision_period=4)
    ref_obs, _ = _base_alone(2, 400)
    obs, _ = env.reset(seed=2)
    for k in range(400):
        a, _ = pol.predict(obs)
        obs, *_ = env.step(a)
        assert np.array_equal(obs, ref_obs[k + 1])


def test_residual_policy_carries_a_recurrent_agents_state_per_env():
    """RecurrentPPO-like agents: each env's LSTM state goes from decision to decision; episode_start resets it."""
    from types import SimpleNamespace

    from exo_gym.residual import ResidualPolicy

    class Counter:
        """h counts the decisions of an env's episode; the action reports the count it was given."""

        policy = SimpleNamespace(lstm_actor=SimpleNamespace(num_layers=1, hidden_size=2))

        def __init__(self):
            self.starts = []

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            h, c = state
            self.starts.append(np.asarray(episode_start).copy())
            h = np.where(np.asarray(episode_start)[None, :, None], 0.0, h) + 1.0
            return h[0, :, :1].astype(np.float32) * 1e-3, (h, c)

    agent = Counter()
    pol = ResidualPolicy(agent, None, scale=1.0, decision_period=2)
    obs = np.zeros((3, 8), np.float32)
    seen = []
    for k in range(8):
        start = np.array([k == 0, k == 0, k in (0, 4)])  # env 2 starts a new episode at tick 4
        a, _ = pol.predict(obs, episode_start=start)
        seen.append(a[:, 0].copy())
    seen = np.round(np.array(seen) * 1e3).astype(int)
    # decisions at ticks 0, 2, 4, 6: envs 0 and 1 count 1, 2, 3, 4; env 2 restarts at tick 4
    assert seen[::2].tolist() == [[1, 1, 1], [2, 2, 2], [3, 3, 1], [4, 4, 2]]
    assert [s.tolist() for s in agent.starts] == [[True] * 3, [False] * 3, [False, False, True], [False] * 3]
    pol.reset()
    a, _ = pol.predict(obs)
    assert np.round(a[:, 0] * 1e3).tolist() == [1, 1, 1] and agent.starts[-1].all()


@pytest.mark.parametrize("horizon", [7, 9])  # the episode ends mid-step (7) and on a step's last tick (9)
def test_residual_vecenv_terminal_observation_carries_the_base_action_on_it_as_the_wrapper(horizon):
    period = 3
    kw = dict(scale=0.2, decision_period=period, scenario="random")
    venv = ExoKneeResidualSB3VecEnv(
        3, base_factory=lambda e: make_controller("blf-ftc", e), max_episode_steps=horizon, **kw
    )
    venv.seed(20)
    venv.reset()
    env = gym.make(exo_gym.ENV_ID, scenario="random", max_episode_steps=horizon)
    w = ResidualAction(env, make_controller("blf-ftc", env), scale=kw["scale"], decision_period=period)
    w.reset(seed=21)
    rng = np.random.default_rng(1)
    for _ in range(2 * horizon):
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        vobs, _, vd, infos = venv.step(a)
        wobs, _, te, tr, _ = w.step(a[1])
        if te or tr:
            assert vd[1] and infos[1]["TimeLimit.truncated"] == tr
            assert np.array_equal(infos[1]["terminal_observation"], wobs)  # all 9 entries, the base action too
            wobs, _ = w.reset()
        assert np.array_equal(vobs[1], wobs)


def test_residual_outside_its_box_is_clipped_as_env_actions_are():
    env = gym.make(exo_gym.ENV_ID)
    w = ResidualAction(env, None, scale=0.05, decision_period=1)
    w.reset(seed=0)
    _, _, _, _, info = w.step(np.array([10.0], np.float32))
    assert info["residual_action"] == 1.0 and info["applied_action"] == pytest.approx(0.05)


def test_the_named_residual_wrapper_is_rebuilt_from_its_spec():
    from gymnasium.utils.env_checker import check_env

    from baselines.residual import ResidualOnController

    w = ResidualOnController(gym.make(exo_gym.ENV_ID), base="blf-ftc", scale=0.1, decision_period=3)
    with warnings.catch_warnings():  # check_env suggests the unwrapped env; the wrapper is the point here
        warnings.filterwarnings("ignore", message=".*different from the unwrapped")
        check_env(w)  # includes Gymnasium's re-creation from the spec
    twin = w.spec.make()
    assert isinstance(twin, ResidualOnController) and twin.base is not w.base
    assert np.array_equal(twin.reset(seed=5)[0], w.reset(seed=5)[0])
