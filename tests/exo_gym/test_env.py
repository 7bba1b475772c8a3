"""The single Gymnasium env: API conformance, registration, seeding, info, rendering, faults."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import sysconfig
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from engine_helpers import make_engine, same, states
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import exo_gym
from exo_gym.env import ExoKneeEHAEnv
from exo_gym.faults import FaultSchedule, FaultWindow
from exo_gym.params import PlantParams

ENV_ID = "exo_gym/ExoKneeEHA-v0"
SCENARIOS = ("paper", "random")
SI_FLOAT_KEYS = ("t", "y_p", "y_p_ref", "error", "theta", "theta_ref", "u_cmd", "u", "fault_h", "fault_delta", "k_c")


def random_actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 1)).astype(np.float32)


def tracking_action(env: ExoKneeEHAEnv, obs: np.ndarray, gain: float = 100.0) -> np.ndarray:
    """A simple observation-only controller: velocity feedforward + P on the error.

    It inverts the valve law's flow gain for the desired velocity; enough to stay within
    the termination bound through the paper's faults (not within k_c).
    """
    si = env.observation_to_si(obs)
    p = env.nominal_params
    v_des = float(si["y_p_ref_dot"]) - gain * float(si["error"])
    area = p.area_bore_m2 if v_des >= 0 else p.area_rod_m2
    u = area * v_des / p.valve_gain_m3_per_s
    return np.array([u / env.config.u_max], dtype=np.float32)


def rollout(env: gym.Env, actions: np.ndarray, seed: int | None):
    """Step through actions, reset() without seed at episode ends; record everything."""
    obs, info = env.reset(seed=seed)
    record = [("reset", obs.copy(), 0.0, False, False, dict(info))]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        record.append(("step", obs.copy(), r, term, trunc, dict(info)))
        if term or trunc:
            obs, info = env.reset()
            record.append(("reset", obs.copy(), 0.0, False, False, dict(info)))
    return record


def assert_records_identical(r1, r2):
    assert len(r1) == len(r2)
    for a, b in zip(r1, r2, strict=True):
        assert a[0] == b[0]
        assert a[1].tobytes() == b[1].tobytes()
        assert a[2:5] == b[2:5]
        assert a[5] == b[5]


# --- conformance --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_gymnasium_and_sb3_env_checkers_pass_without_warnings(scenario, render_mode):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(ENV_ID, scenario=scenario, render_mode=render_mode)
        gym_check_env(env.unwrapped)
        sb3_check_env(env)
        env.close()


def test_registered_id_and_time_limit():
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == 20000
    assert exo_gym.ENV_ID == ENV_ID
    env = gym.make(ENV_ID, scenario="paper")
    assert isinstance(env.unwrapped, ExoKneeEHAEnv)
    assert env.unwrapped.config.scenario == "paper"
    assert env.spec.max_episode_steps == 20000
    assert env.observation_space.shape == (8,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (1,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    exo_gym.register_envs()  # idempotent
    assert gym.spec(ENV_ID).max_episode_steps == 20000


def test_default_scenario_is_random():
    assert gym.make(ENV_ID).unwrapped.config.scenario == "random"


# --- seeding --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_same_seed_gives_bit_identical_trajectories_across_resets(scenario):
    actions = random_actions(400, seed=1)
    r1 = rollout(gym.make(ENV_ID, scenario=scenario), actions, seed=42)
    r2 = rollout(gym.make(ENV_ID, scenario=scenario), actions, seed=42)
    n_resets = sum(rec[0] == "reset" for rec in r1)
    assert n_resets >= 3, "the random actions should end several episodes, exercising reset() without seed"
    assert_records_identical(r1, r2)


def test_reseeding_reproduces_a_fresh_env():
    actions = random_actions(150, seed=2)
    env = gym.make(ENV_ID)
    rollout(env, random_actions(300, seed=3), seed=5)  # some unrelated history
    assert_records_identical(rollout(env, actions, seed=42), rollout(gym.make(ENV_ID), actions, seed=42))


def _draw(env):
    b = env.unwrapped._engine.b
    return b.plant[0].copy(), b.sig[0].copy(), b.faults[0].copy()


def test_different_seeds_and_episodes_draw_differently():
    env_a, env_b = gym.make(ENV_ID, scenario="random"), gym.make(ENV_ID, scenario="random")
    env_a.reset(seed=0)
    env_b.reset(seed=1)
    pa, sa, _ = _draw(env_a)
    pb, sb, _ = _draw(env_b)
    assert not same(pa, pb)
    assert not same(sa, sb)
    # a reset without seed starts a new episode with a new draw
    env_a.reset()
    pa2, sa2, _ = _draw(env_a)
    assert not same(pa, pa2) and not same(sa, sa2)
    # and the paper scenario's plant does not depend on the seed, only its rand(1) leakage draws
    env_c, env_d = gym.make(ENV_ID, scenario="paper"), gym.make(ENV_ID, scenario="paper")
    env_c.reset(seed=0)
    env_d.reset(seed=1)
    assert all(same(x, y) for x, y in zip(_draw(env_c), _draw(env_d), strict=True))
    a = np.array([0.1], dtype=np.float32)
    assert env_c.step(a)[4]["y_p"] != env_d.step(a)[4]["y_p"]


def test_many_seeds_give_distinct_random_draws():
    env = gym.make(ENV_ID, scenario="random")
    masses = []
    for seed in range(20):
        env.reset(seed=seed)
        masses.append(env.unwrapped._engine.b.plant["mass_kg"][0])
    assert len(set(masses)) == 20


# --- observation and info -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_info_keys_types_and_constraint_flag(scenario):
    env = gym.make(ENV_ID, scenario=scenario)
    _, info0 = env.reset(seed=3)
    infos = [info0]
    for a in random_actions(300, seed=4):
        _, _, term, trunc, info = env.step(a)
        infos.append(info)
        if term or trunc:
            infos.append(env.reset()[1])
    for info in infos:
        for key in SI_FLOAT_KEYS:
            assert type(info[key]) is float, key
            assert math.isfinite(info[key]), key
        assert type(info["constraint_violated"]) is bool
        assert info["k_c"] == env.unwrapped.k_c == 5e-4
        assert info["constraint_violated"] == (abs(info["error"]) >= info["k_c"])
        assert info["error"] == pytest.approx(info["y_p"] - info["y_p_ref"], abs=1e-15)
        assert 0.0 < info["fault_h"] <= 1.0
    flags = {info["constraint_violated"] for info in infos}
    assert flags == {True, False}, "the rollout should visit both sides of the bound"
    # u_cmd is the clipped action times u_max; u is h u_cmd + delta
    step_infos = [i for i in infos if i["t"] > 0]
    for info in step_infos:
        assert abs(info["u_cmd"]) <= env.unwrapped.config.u_max
        assert info["u"] == pytest.approx(info["fault_h"] * info["u_cmd"] + info["fault_delta"], rel=1e-12, abs=1e-12)


def test_step_info_time_advances_by_dt():
    env = gym.make(ENV_ID, scenario="paper")
    obs, info = env.reset(seed=0)
    assert info["t"] == 0.0 and info["u_cmd"] == 0.0 and info["u"] == 0.0
    dt = env.unwrapped.dt
    for k in range(1, 20):
        obs, _, term, _, info = env.step(tracking_action(env.unwrapped, obs))
        assert not term
        assert info["t"] == k * dt


def test_observation_has_no_fault_values():
    """Same seed, different pinned faults: the observation at reset is bit-identical, info is not."""
    env = gym.make(ENV_ID, scenario="random")
    sched_h = FaultSchedule(effectiveness=(FaultWindow(0.0, 10.0, 0.3),), bias=(FaultWindow(0.0, 10.0, -7.0),))
    obs_none, info_none = env.reset(seed=11, options={"faults": FaultSchedule()})
    obs_h, info_h = env.reset(seed=11, options={"faults": sched_h})
    assert obs_none.shape == (8,) == env.observation_space.shape
    assert obs_none.tobytes() == obs_h.tobytes()
    assert (info_none["fault_h"], info_none["fault_delta"]) == (1.0, 0.0)
    assert (info_h["fault_h"], info_h["fault_delta"]) == (0.3, -7.0)
    # and the plant does react to the faults once stepped (so the pin did take effect)
    a = np.array([0.2], dtype=np.float32)
    assert env.step(a)[4]["u"] == pytest.approx(0.3 * 0.2 * 800 - 7.0, rel=1e-6)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_observation_to_si_inverts_the_normalisation(scenario):
    env = gym.make(ENV_ID, scenario=scenario)
    u = env.unwrapped
    obs, info = env.reset(seed=8)
    pairs = [(obs, info)]
    for a in random_actions(200, seed=9):
        obs, _, term, trunc, info = env.step(a)
        pairs.append((obs, info))
        if term or trunc:
            pairs.append(env.reset())
    for obs, info in pairs:
        assert env.observation_space.contains(obs)
        si = u.observation_to_si(obs)
        for key in ("y_p", "y_p_ref", "y_p_ref_dot", "y_p_ref_ddot"):
            assert float(si[key]) == pytest.approx(info[key], rel=1e-6, abs=1e-7), key
        if abs(obs[7]) < env.observation_space.high[7]:  # not saturated
            assert float(si["error"]) == pytest.approx(info["error"], rel=1e-6, abs=1e-10)
        # pressures against the kernel's own state
    b = u._engine.b
    si = u.observation_to_si(b.obs[0])
    assert np.allclose([si["y_p_dot"], si["p1"], si["p2"]], states(b)[0, 1:], rtol=1e-6, atol=1e-6)
    # batch form: the last axis is the observation
    stacked = np.stack([p[0] for p in pairs])
    si_b = u.observation_to_si(stacked)
    assert si_b["y_p"].shape == (len(pairs),)
    assert np.allclose(si_b["y_p"], [p[1]["y_p"] for p in pairs], rtol=1e-6)


# --- rendering -------------------------------------------------------------------------------------------------------


def test_render_rgb_array_returns_an_image_that_changes():
    env = gym.make(ENV_ID, scenario="paper", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    img0 = env.render()
    assert isinstance(img0, np.ndarray)
    assert img0.dtype == np.uint8 and img0.ndim == 3 and img0.shape[2] == 3
    assert img0.shape[0] > 50 and img0.shape[1] > 50
    assert img0.std() > 0
    for _ in range(400):
        obs, *_ = env.step(tracking_action(env.unwrapped, obs))
    img1 = env.render()
    assert img1.shape == img0.shape
    assert not np.array_equal(img0, img1)
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = ExoKneeEHAEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


# --- the paper's fault windows -------------------------------------------------------------------------------------


def test_paper_fault_windows_appear_in_info_at_the_papers_times():
    """h = 0.4 for interval starts t_k in [2, 3], delta = 5 for t_k in [4, 5] (closed), through gym.make.

    info refers to the step just taken, over [t - dt, t); the step index k has t_k = k dt.
    The controller keeps the episode alive, so it also runs into the 20000-step time limit.
    """
    env = gym.make(ENV_ID, scenario="paper")
    u = env.unwrapped
    dt = u.dt
    assert dt == 5e-4
    obs, info = env.reset(seed=0)
    h, d, t = [], [], []
    for k in range(20000):
        obs, r, term, trunc, info = env.step(tracking_action(u, obs))
        assert not term, f"terminated at step {k}"
        assert trunc == (k == 19999)
        h.append(info["fault_h"])
        d.append(info["fault_delta"])
        t.append(info["t"])
    h, d = np.array(h), np.array(d)
    k = np.arange(20000)
    assert np.array_equal(np.array(t), (k + 1) * dt)
    t_k = k * dt
    assert np.array_equal(h, np.where((t_k >= 2.0) & (t_k <= 3.0), 0.4, 1.0))
    assert np.array_equal(d, np.where((t_k >= 4.0) & (t_k <= 5.0), 5.0, 0.0))
    # the boundary steps, spelled out
    assert (h[3999], h[4000], h[6000], h[6001]) == (1.0, 0.4, 0.4, 1.0)
    assert (d[7999], d[8000], d[10000], d[10001]) == (0.0, 5.0, 5.0, 0.0)
    assert np.count_nonzero(h == 0.4) == 2001 and np.count_nonzero(d == 5.0) == 2001


def test_paper_initial_state_option_pins_the_literal_x1_8cm():
    env = gym.make(ENV_ID, scenario="paper")
    p = PlantParams()
    p1, p2 = p.initial_pressures_pa()
    obs, info = env.reset(seed=0, options={"initial_state": (0.08, 0.0, p1, p2)})
    assert info["y_p"] == 0.08
    assert info["constraint_violated"]  # the paper's x1(0) = 8 cm is not on its reference
    assert float(env.unwrapped.observation_to_si(obs)["y_p"]) == pytest.approx(0.08, abs=1e-8)


def test_reward_falls_with_the_error_from_1_through_half_at_the_bound_to_0_at_termination():
    """One step from states offset from the reference by e: the reward is a decreasing
    function of |e| with the documented anchor values (a zero action, so no effort term)."""
    offsets = np.linspace(0.0, 5e-3, 41)  # 0 .. 10 k_c
    e = make_engine(offsets.size, scenario="paper")
    cfg = e.config
    b = e.b
    b.state["y_m"] += offsets
    b.state["v_m_s"] = b.info["y_p_ref_dot"]  # move with the reference so the offset persists over the step
    e.step(np.zeros(offsets.size))
    z = np.abs(b.info["error"]) / cfg.k_c_m
    order = np.argsort(z)
    assert np.all(np.diff(b.reward[order]) <= 1e-12), "reward must not increase with the error"
    assert b.reward[order[0]] > 0.99
    near_bound = np.argmin(np.abs(z - 1.0))
    assert abs(z[near_bound] - 1.0) < 0.2 and 0.35 < b.reward[near_bound] < 0.65
    assert b.reward[order[-1]] < 0.05 and b.reward.min() >= 0.0


# --- registration (Gymnasium 1.x convention: importing the package registers; no start-up hook) ----------------


def test_register_envs_registers_every_id():
    gym.register_envs(exo_gym)  # the documented no-op that keeps the import
    assert set(exo_gym.ENV_IDS) == {
        ENV_ID, exo_gym.REALISTIC_ENV_ID, exo_gym.HARSH_ENV_ID, exo_gym.REALISTIC_V1_ENV_ID, exo_gym.HARSH_V1_ENV_ID,
        exo_gym.HARSH_V2_ENV_ID,
    }  # fmt: skip
    for env_id, scenario in exo_gym.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 20000 and spec.kwargs["scenario"] == scenario
        env = gym.make(env_id)
        assert env.unwrapped.config.scenario == scenario
        env.close()


def _python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter that sees this checkout and the installed packages but runs no ``.pth``.

    ``-S`` skips the site module, so no start-up hook of an older install in the same
    environment (an ``exo_gym.pth``) can register the envs behind the test's back; the
    site-packages directories and this checkout are put on ``PYTHONPATH`` instead.
    """
    repo = str(Path(exo_gym.__file__).resolve().parents[1])
    paths = [repo, sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(dict.fromkeys(paths)))
    return subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, timeout=300, env=env)


def test_module_prefix_makes_the_env_in_a_fresh_interpreter():
    r = _python(
        "import sys, gymnasium as gym\n"
        "assert 'exo_gym' not in sys.modules\n"
        "env = gym.make('exo_gym:exo_gym/ExoKneeEHA-v0')\n"
        "import exo_gym\n"
        f"assert exo_gym.__file__ == {exo_gym.__file__!r}, exo_gym.__file__\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps)\n"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["ExoKneeEHAEnv", "20000"]


def test_without_import_or_prefix_the_id_is_unknown():
    """Documents the convention: nothing registers the envs at interpreter start-up."""
    r = _python("import gymnasium as gym\ngym.make('exo_gym/ExoKneeEHA-v0')\n")
    assert r.returncode != 0
    assert "NameNotFound" in r.stderr or "Namespace exo_gym not found" in r.stderr, r.stderr[-2000:]
    # and the package ships no start-up hook that would change this once installed
    repo = Path(exo_gym.__file__).resolve().parents[1]
    assert not (repo / "exo_gym.pth").exists() and not (repo / "_exo_gym_autoregister.py").exists()
    pyproject = (repo / "pyproject.toml").read_text()
    assert ".pth" not in pyproject and "gymnasium.envs" not in pyproject


@pytest.mark.parametrize("env_id", ["exo_gym/ExoKneeEHA-v0", "exo_gym/ExoKneeEHA-Harsh-v0"])
def test_cost_is_one_exactly_on_constraint_violations(env_id):
    """Safety-Gymnasium convention: info["cost"] = 1.0 where |e| >= k_c, else 0.0 (single and vector env)."""
    env = gym.make(env_id)
    obs, info = env.reset(seed=11)
    costs, viol = [info["cost"]], [info["constraint_violated"]]
    rng = np.random.default_rng(0)
    for _ in range(400):
        obs, r, te, tr, info = env.step(rng.uniform(-0.4, 0.4, 1).astype(np.float32))
        costs.append(info["cost"])
        viol.append(info["constraint_violated"])
        assert info["cost"] == (1.0 if abs(info["error"]) >= info["k_c"] else 0.0)
        if te or tr:
            break
    assert set(costs) <= {0.0, 1.0} and np.array_equal(np.array(costs) == 1.0, np.array(viol))
    assert sum(costs) > 0, "random actions should violate the bound at least once"
    venv = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for _ in range(50):
        _, _, _, _, vinfo = venv.step(rng.uniform(-0.4, 0.4, (4, 1)).astype(np.float32))
        assert np.array_equal(vinfo["cost"] == 1.0, vinfo["constraint_violated"])
