"""Scripted controllers: interface, batching, full paper episodes, the blf-ftc bound."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from baselines import CONTROLLERS, make_controller, run_episode
from baselines._model import x3_terms_py
from baselines.runner import PAPER_WINDOWS, window_metrics
from exo_gym.disturbances import SIGNAL_BANK_DTYPE
from exo_gym.plant import rhs_vector

ENV_ID = "exo_gym/ExoKneeEHA-v0"


@pytest.fixture(scope="module")
def paper_env():
    env = gym.make(ENV_ID, scenario="paper")
    yield env
    env.close()


@pytest.fixture(scope="module")
def paper_records(paper_env):
    return {name: run_episode(make_controller(name, paper_env), paper_env, seed=0) for name in CONTROLLERS}


def test_registry_names():
    assert CONTROLLERS == ["blf-ftc-paper", "blf-ftc", "blf", "pid", "blf-chain"]


def test_unknown_controller_lists_choices(paper_env):
    with pytest.raises(ValueError, match="valid choices.*blf-ftc"):
        make_controller("lqr", paper_env)


def test_bad_override_is_named(paper_env):
    with pytest.raises(ValueError, match="k3"):
        make_controller("blf-ftc", paper_env, k3=-1.0)
    with pytest.raises(ValueError, match="x3_mode"):
        make_controller("blf-ftc", paper_env, x3_mode="magic")


def test_model_terms_match_plant_rhs(paper_env):
    """g3 + g4 u reproduces dx3/dt of the nominal RHS in both directions of motion."""
    p = paper_env.unwrapped.nominal_params
    row = p.to_record()
    sig = np.zeros((), dtype=SIGNAL_BANK_DTYPE)
    for v in (0.2, -0.2):
        state = np.array([0.09, v, 3e6, 2e6])
        x3, g3, g4p, g4n = x3_terms_py(*state, row)
        for u in (150.0, -150.0):
            dx = rhs_vector(0.0, state, u, row, sig)
            x3dot = (p.area_bore_m2 * dx[2] - p.area_rod_m2 * dx[3]) / p.mass_kg
            g4 = g4p if u > 0 else g4n
            assert x3dot == pytest.approx(g3 + g4 * u, rel=1e-9)
        assert x3 == pytest.approx((3e6 * p.area_bore_m2 - 2e6 * p.area_rod_m2) / p.mass_kg)
    # the valve gain is direction dependent (model notes 3e): retracting is rho times stronger
    _, _, g4_ext, _ = x3_terms_py(0.09, 0.2, 3e6, 2e6, row)
    _, _, g4_ret, _ = x3_terms_py(0.09, -0.2, 3e6, 2e6, row)
    assert g4_ret == pytest.approx(p.area_ratio * g4_ext)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_full_paper_episode_is_finite(paper_records, name):
    rec = paper_records[name]
    for key in ("error", "u", "u_cmd", "y_p"):
        assert np.isfinite(rec[key]).all(), key
    assert np.isfinite(rec["action"][1:]).all()
    assert (np.abs(rec["action"][1:]) <= 1.0).all()
    assert rec["n_steps"] >= 1


def test_blf_ftc_holds_the_bound_in_every_window(paper_records):
    rec = paper_records["blf-ftc"]
    assert rec["n_steps"] == 20000 and not rec["terminated"]
    assert np.max(np.abs(rec["error"])) < rec["k_c"]
    for _, *w in PAPER_WINDOWS:
        m = window_metrics(rec, *w)
        assert m["violations"] == 0 and m["n_steps"] > 0


def test_blf_without_ftc_degrades_in_the_bias_window(paper_records):
    m_ftc = window_metrics(paper_records["blf-ftc"], *PAPER_WINDOWS[3][1:])
    m_blf = window_metrics(paper_records["blf"], *PAPER_WINDOWS[3][1:])
    assert m_blf["max_abs_error_m"] >= 2.0 * m_ftc["max_abs_error_m"]
    # and the h = 0.4 fault pushes it past the bound (paper Fig. 8: "degraded during [2, 3]")
    m_h = window_metrics(paper_records["blf"], *PAPER_WINDOWS[1][1:])
    assert m_h["violations"] > 0


def test_paper_law_as_printed_diverges_early(paper_records):
    """Documented in docs/controllers.md: the printed law leaves the bound within milliseconds."""
    rec = paper_records["blf-ftc-paper"]
    assert rec["terminated"] and rec["t"][-1] < 2.0


def test_pid_tracks_within_a_few_bounds(paper_records):
    rec = paper_records["pid"]
    assert not rec["terminated"]
    assert np.sqrt(np.mean(rec["error"] ** 2)) < 2.0 * rec["k_c"]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_batched_and_single_calls_agree(name):
    """N single-env controllers and one batched controller give identical actions."""
    n, steps = 3, 150
    envs = [gym.make(ENV_ID, scenario="random") for _ in range(n)]
    obs = np.stack([e.reset(seed=10 + i)[0] for i, e in enumerate(envs)])
    batched = make_controller(name, envs[0])
    singles = [make_controller(name, e) for e in envs]
    for _ in range(steps):
        a_b, _ = batched.predict(obs)
        assert a_b.shape == (n, 1) and a_b.dtype == np.float32
        a_s = np.stack([c.predict(o)[0] for c, o in zip(singles, obs, strict=True)])
        assert a_s.shape == (n, 1)
        np.testing.assert_array_equal(a_b, a_s)
        obs = np.stack([e.step(a)[0] for e, a in zip(envs, a_s, strict=True)])
    assert np.abs(a_s).max() > 0


def test_episode_start_resets_only_those_envs(paper_env):
    c = make_controller("blf-ftc", paper_env)
    obs0, _ = paper_env.reset(seed=0)
    obs = np.stack([obs0, obs0])
    fresh = make_controller("blf-ftc", paper_env)
    for _ in range(20):
        c.predict(obs)
    state_before = c.internal_state
    a, _ = c.predict(obs, episode_start=np.array([True, False]))
    a_fresh, _ = fresh.predict(obs0)
    assert a[0, 0] == a_fresh[0]
    assert not np.array_equal(c.internal_state[1], state_before[1]) or a[1, 0] != a_fresh[0]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_predict_rows_advances_only_those_rows(name, paper_env):
    obs0, _ = paper_env.reset(seed=0)
    obs = np.stack([obs0, obs0, obs0])
    c, twin = make_controller(name, paper_env), make_controller(name, paper_env)
    for _ in range(5):
        c.predict(obs)
        twin.predict(obs)
    rows = np.array([False, True, False])
    before = c.internal_state
    a_rows = c.predict_rows(obs, rows)
    a_all, _ = twin.predict(obs)
    assert a_rows[1, 0] == a_all[1, 0]  # the row's action is the one a tick gives it
    after = c.internal_state
    assert after[[0, 2]].tobytes() == before[[0, 2]].tobytes()  # the others untouched
    assert after[1].tobytes() == twin.internal_state[1].tobytes()
    # and the next full tick of the kept rows is the one they would have had
    np.testing.assert_array_equal(c.predict(obs)[0][[0, 2]], a_all[[0, 2]])


def test_wrong_shapes_are_rejected(paper_env):
    c = make_controller("pid", paper_env)
    with pytest.raises(ValueError, match="observation must have shape"):
        c.predict(np.zeros(7))
    with pytest.raises(ValueError, match="observation must have shape"):
        c.predict(np.zeros((2, 3, 8)))
    with pytest.raises(ValueError, match="episode_start"):
        c.predict(np.zeros((2, 8)), episode_start=np.ones(3, dtype=bool))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_evaluate_policy_accepts_controller(name):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gym.make(ENV_ID, scenario="paper", max_episode_steps=200)
    ctrl = make_controller(name, env)
    mean, std = evaluate_policy(ctrl, env, n_eval_episodes=1)
    assert np.isfinite(mean) and mean > (0.0 if name != "blf-ftc-paper" else -1e9)
    venv = make_vec_env(ENV_ID, n_envs=2, env_kwargs={"scenario": "paper", "max_episode_steps": 200})
    mean2, _ = evaluate_policy(make_controller(name, env), venv, n_eval_episodes=2)
    assert np.isfinite(mean2)
    env.close()
    venv.close()


def test_blf_chain_is_blf_ftc_on_the_ideal_tiers_and_knows_only_nominal_ranges():
    import gymnasium as gym

    from baselines.controllers import CHAIN_GAINS, nominal_chain

    env = gym.make("exo_gym/ExoKneeEHA-v0", scenario="random")
    obs, _ = env.reset(seed=3)
    a, b = make_controller("blf-chain", env), make_controller("blf-ftc", env)
    for _ in range(300):
        ua, _ = a.predict(obs)
        ub, _ = b.predict(obs)
        assert ua == ub
        obs, *_ = env.step(ua)
    real = gym.make("exo_gym/ExoKneeEHA-Realistic-v0")
    c = make_controller("blf-chain", real)
    nom = nominal_chain(real.unwrapped.config)
    tc = real.unwrapped.config.tier_config
    assert tc.valve_tau_s[0] <= c.options["chain_model_tau_s"] == nom["chain_model_tau_s"] <= tc.valve_tau_s[1]
    assert c.options["k3"] == CHAIN_GAINS["realistic"]["k3"]
    assert 0.2 < nom["limb_inertia_kg_m2"] < 0.7  # the midpoint wearer (docs/realism.md)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_refuses_a_foreign_env_with_the_same_value_error(name):
    with pytest.raises(ValueError, match="exo_gym ExoKneeEHA env"):
        make_controller(name, gym.make("Pendulum-v1"))
