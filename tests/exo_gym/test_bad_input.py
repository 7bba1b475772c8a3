"""Bad input is refused loudly; finite out-of-range actions are clipped; nothing ever turns NaN."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from engine_helpers import config_kwargs, make_engine, states
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import exo_gym
from exo_gym.env import ExoKneeEHAEnv
from exo_gym.faults import FaultSchedule, FaultWindow
from exo_gym.params import GeometryParams, PlantParams
from exo_gym.scenarios import RandomScenarioConfig
from exo_gym.signals import Signal, Sine

ENV_ID = "exo_gym/ExoKneeEHA-v0"


@pytest.fixture(scope="module")
def env():
    e = ExoKneeEHAEnv(scenario="paper")
    e.reset(seed=0)
    return e


# --- actions --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(env, bad):
    env.reset(seed=0)
    before = env._engine.b.state.copy()
    k_before = env._engine.b.k.copy()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))
    assert env._engine.b.state.tobytes() == before.tobytes(), "a refused action must not advance the plant"
    assert np.array_equal(env._engine.b.k, k_before)


@pytest.mark.parametrize(
    "bad",
    [np.zeros(2, np.float32), np.zeros((1, 1), np.float32), np.float32(0.1), 0.1, [], np.zeros(0), [[0.1]]],
    ids=["(2,)", "(1,1)", "np-scalar", "float", "empty-list", "(0,)", "nested-list"],
)
def test_wrong_shape_action_raises(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(bad)


@pytest.mark.parametrize("bad", ["abc", None, object()])
def test_non_numeric_action_raises_value_error(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(bad)


def test_list_and_float64_actions_are_accepted(env):
    env.reset(seed=0)
    env.step([0.1])
    env.step(np.array([0.1], dtype=np.float64))


@pytest.mark.parametrize(("big", "edge"), [(5.0, 1.0), (-5.0, -1.0), (1e30, 1.0), (-3e38, -1.0)])
def test_out_of_range_actions_are_clipped(big, edge):
    def trajectory(a):
        e = ExoKneeEHAEnv(scenario="random")
        obs, _ = e.reset(seed=21)
        out = [obs.tobytes()]
        for _ in range(30):
            obs, r, term, trunc, info = e.step(np.array([a], dtype=np.float32))
            out.append((obs.tobytes(), r, term, trunc, tuple(sorted(info.items()))))
            if term:
                break
        return out, info

    (t_big, info_big), (t_edge, _) = trajectory(big), trajectory(edge)
    assert t_big == t_edge
    assert info_big["u_cmd"] == edge * 800.0
    # control: an in-range action gives a different trajectory
    assert trajectory(0.5 * edge)[0] != t_edge


# --- constructor arguments -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["mass_kg", "area_bore_m2", "area_rod_m2", "volume_bore_m3", "volume_rod_m3", "bulk_modulus_pa"]
)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_plant_params_reject_non_positive(name, value):
    with pytest.raises(ValueError, match=name):
        dataclasses.replace(PlantParams(), **{name: value})


def test_plant_params_other_invariants():
    with pytest.raises(ValueError, match="friction_n_s_per_m"):
        PlantParams(friction_n_s_per_m=-1.0)
    with pytest.raises(ValueError, match="stroke_min_m"):
        PlantParams(stroke_min_m=0.2, stroke_max_m=0.1)
    with pytest.raises(ValueError, match="volume_rod_m3"):
        PlantParams(volume_rod_m3=6.5e-6)  # the paper's printed value
    with pytest.raises(ValueError, match="charge_pressure_pa"):
        PlantParams(charge_pressure_pa=30e6)
    with pytest.raises(ValueError, match="valve_model"):
        PlantParams(valve_model="spool")
    with pytest.raises(ValueError, match="l5|l1_m"):
        GeometryParams(l1_m=0.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"k_c_m": 0.0}, "k_c_m"),
        ({"k_c_m": -5e-4}, "k_c_m"),
        ({"k_c_m": math.nan}, "k_c_m"),
        ({"n_substeps": 0}, "n_substeps"),
        ({"n_substeps": -2}, "n_substeps"),
        ({"n_substeps": 2.5}, "n_substeps"),
        ({"control_period_s": 0.0}, "control_period_s"),
        ({"control_period_s": -1e-3}, "control_period_s"),
        ({"control_period_s": math.inf}, "control_period_s"),
        ({"u_max": 0.0}, "u_max"),
        ({"termination_multiple": 0.5}, "termination_multiple"),
        ({"delta_max": -1.0}, "delta_max"),
        ({"reward_weights": (1.0, -1.0, 0.0, 0.0)}, "reward_weights"),
        ({"reward_weights": (1.0, 1.0, 0.0)}, "reward_weights"),
        ({"scenario": "nope"}, "scenario"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
def test_env_constructor_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ExoKneeEHAEnv(**kwargs)
    if name != "render_mode":  # gym.make itself warns about an unknown render mode first
        with pytest.raises(ValueError, match=name):
            gym.make(ENV_ID, **kwargs)


def test_env_constructor_rejects_wrong_types():
    with pytest.raises(TypeError, match="plant"):
        ExoKneeEHAEnv(plant={"mass_kg": 15.0})
    with pytest.raises(TypeError, match="random_config"):
        ExoKneeEHAEnv(random_config=(0.8, 1.2))
    for bad in (1, "yes", None):
        with pytest.raises(TypeError, match="exact_sines"):
            ExoKneeEHAEnv(exact_sines=bad)


@pytest.mark.parametrize("h", [0.0, -0.2, 1.5, math.nan])
def test_fault_schedule_rejects_effectiveness_outside_unit_interval(h):
    with pytest.raises(ValueError, match="effectiveness"):
        FaultSchedule(effectiveness=(FaultWindow(2.0, 3.0, h),))


def test_fault_schedule_other_invariants():
    FaultSchedule(effectiveness=(FaultWindow(2.0, 3.0, 1.0),), bias=(FaultWindow(0.0, 1.0, -50.0),))  # valid edges
    with pytest.raises(ValueError, match="t_off_s < t_on_s"):
        FaultSchedule(bias=(FaultWindow(3.0, 2.0, 1.0),))
    with pytest.raises(ValueError, match="bias"):
        FaultSchedule(bias=(FaultWindow(0.0, math.inf, 1.0),))
    with pytest.raises(ValueError, match="at most 4"):
        FaultSchedule(effectiveness=tuple(FaultWindow(i, i + 0.5, 0.5) for i in range(5)))


@pytest.mark.parametrize("rng", [(0.0, 0.5), (-0.1, 0.5), (0.5, 1.2), (0.9, 0.3)])
def test_random_config_rejects_bad_effectiveness(rng):
    with pytest.raises(ValueError, match="effectiveness"):
        RandomScenarioConfig(effectiveness=rng)


@pytest.mark.parametrize(
    "name",
    [
        "mass_scale",
        "friction_scale",
        "bulk_modulus_scale",
        "disturbance_scale",
        "leakage_scale",
        "reference_frequency_hz",
        "bias_magnitude",
        "fault_onset_s",
        "fault_duration_s",
        "reference_limits_deg",
        "reference_center_deg",
    ],
)
def test_random_config_rejects_inverted_ranges(name):
    lo, hi = getattr(RandomScenarioConfig(), name)
    if lo == hi:
        pytest.skip("degenerate default")
    with pytest.raises(ValueError, match=f"{name}.*inverted"):
        RandomScenarioConfig(**{name: (hi, lo)})


def test_random_config_other_invariants():
    with pytest.raises(ValueError, match="max_effectiveness_windows"):
        RandomScenarioConfig(max_effectiveness_windows=5)
    with pytest.raises(ValueError, match="max_bias_windows"):
        RandomScenarioConfig(max_bias_windows=-1)
    with pytest.raises(ValueError, match="reference_limits_deg"):
        RandomScenarioConfig(reference_limits_deg=(40.0, 120.0))
    with pytest.raises(ValueError, match="reference_center_deg"):
        RandomScenarioConfig(reference_center_deg=(50.0, 100.0))
    with pytest.raises(ValueError, match="mass_scale"):
        RandomScenarioConfig(mass_scale=(0.8, math.nan))
    with pytest.raises(ValueError, match="reference_max_rate_deg_s"):
        RandomScenarioConfig(reference_max_rate_deg_s=0.0)


# --- reset options -------------------------------------------------------------------------------------------------


def test_unknown_reset_option_raises_naming_it(env):
    with pytest.raises(ValueError, match="bogus_key"):
        env.reset(seed=0, options={"bogus_key": 1, "faults": FaultSchedule()})


@pytest.mark.parametrize(
    ("options", "exc", "match"),
    [
        ({"faults": "h=0.4"}, TypeError, "faults"),
        ({"plant": 15.0}, TypeError, "plant"),
        ({"plant": PlantParams(stroke_max_m=0.13)}, ValueError, "stroke"),
        ({"reference": Signal(0.0)}, ValueError, "reference"),  # 0 rad: outside the linkage
        ({"reference": Signal(1.57, (Sine(1.0, 1.0),))}, ValueError, "reference"),  # leaves the stroke
        ({"disturbances": {"wind": Signal(1.0)}}, ValueError, "disturbances"),
        ({"disturbances": {"fe_n": 3.0}}, TypeError, "fe_n"),
        ({"initial_state": (0.09, 0.0, 1e6)}, ValueError, "initial_state"),
        ({"initial_state": (0.5, 0.0, 1e6, 1e6)}, ValueError, "initial_state"),
        ({"initial_state": (0.09, math.nan, 1e6, 1e6)}, ValueError, "initial_state"),
        ({"initial_state": (0.09, 0.0, -1.0, 1e6)}, ValueError, "initial_state"),
        ({"initial_state": (0.09, 1e300, 1e6, 1e6)}, ValueError, "initial_state"),  # would blow up at the first step
        ({"initial_state": (0.09, 0.0, 1e6, 3e7)}, ValueError, "relief"),
    ],
)
def test_bad_reset_option_values_raise(env, options, exc, match):
    with pytest.raises(exc, match=match):
        env.reset(seed=0, options=options)


# --- never NaN ------------------------------------------------------------------------------------------------------

_PATTERNS = ("random", "bang_bang", "alternating", "huge", "constant", "chirp")


def _action(pattern: str, k: int, rng: np.random.Generator, level: float) -> float:
    if pattern == "random":
        return float(rng.uniform(-1.5, 1.5))
    if pattern == "bang_bang":
        return 1.0 if (k // 25) % 2 == 0 else -1.0
    if pattern == "alternating":
        return 1.0 if k % 2 == 0 else -1.0
    if pattern == "huge":
        return float(rng.choice([1e30, -1e30, 3e38, -3e38, 0.0]))
    if pattern == "constant":
        return level
    return math.sin(0.001 * k * k)  # chirp


def _check_rollout(env: ExoKneeEHAEnv, seed: int, pattern: str, level: float, n_steps: int) -> int:
    rng = np.random.default_rng(seed)
    space = env.observation_space
    w_effort = env.config.reward_weights[3]
    obs, _ = env.reset(seed=seed)
    assert space.contains(obs)
    ends = 0
    for k in range(n_steps):
        obs, r, term, trunc, info = env.step(np.array([_action(pattern, k, rng, level)], dtype=np.float32))
        assert np.isfinite(obs).all() and space.contains(obs), (pattern, seed, k, obs)
        assert math.isfinite(r) and -w_effort - 1e-12 <= r <= 1.0, (pattern, seed, k, r)
        assert all(math.isfinite(v) for v in info.values() if isinstance(v, float))
        if term or trunc:
            ends += 1
            obs, _ = env.reset()
            assert space.contains(obs)
    return ends


# wide but valid random scenarios: much heavier/lighter plants, softer oil, strong faults
_WIDE = RandomScenarioConfig(
    mass_scale=(0.2, 4.0),
    friction_scale=(0.0, 3.0),
    bulk_modulus_scale=(0.1, 1.5),
    internal_leak_coeff_m3_per_s_pa=(0.0, 1e-11),
    disturbance_scale=(0.0, 20.0),
    leakage_scale=(0.0, 10.0),
    effectiveness=(0.01, 1.0),
    bias_magnitude=(0.0, 100.0),
    max_effectiveness_windows=4,
    max_bias_windows=4,
    fault_onset_s=(0.0, 0.2),
)
_ENVS = {
    "paper": ExoKneeEHAEnv(scenario="paper"),
    "random": ExoKneeEHAEnv(scenario="random"),
    "wide": ExoKneeEHAEnv(scenario="random", random_config=_WIDE, delta_max=100.0),
    "coarse": ExoKneeEHAEnv(scenario="random", random_config=_WIDE, control_period_s=0.01, n_substeps=1),
}


@settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.sampled_from(sorted(_ENVS)),
    seed=st.integers(0, 2**32 - 1),
    pattern=st.sampled_from(_PATTERNS),
    level=st.floats(-2.0, 2.0, allow_nan=False),
)
def test_property_no_step_returns_nan_or_leaves_the_space(which, seed, pattern, level):
    _check_rollout(_ENVS[which], seed, pattern, level, n_steps=300)


@pytest.mark.parametrize("which", sorted(_ENVS))
def test_long_abusive_rollouts_stay_finite(which):
    """Seeded loops, many episodes each (termination and reset exercised a lot)."""
    ends = 0
    for j, pattern in enumerate(_PATTERNS):
        ends += _check_rollout(_ENVS[which], 1000 + j, pattern, 0.7, n_steps=1500)
    assert ends > 20


@pytest.mark.parametrize("which", ["wide", "coarse"])
def test_batch_stepped_past_termination_stays_finite_and_bounded(which):
    """The env ends episodes early; the kernel itself must also survive being driven on and on."""
    config = _ENVS[which].config
    n = 12
    e = make_engine(n, keys=np.arange(n, dtype=np.uint64) * 7919 + 3, **config_kwargs(config))
    b = e.b
    bound = config.observation_bounds()
    rng = np.random.default_rng(5)
    p = config.plant
    a = np.zeros(n)
    for k in range(3000):
        for i in range(n):
            a[i] = _action(_PATTERNS[i % len(_PATTERNS)], k, rng, 0.9)
        e.step(np.clip(a, -1e300, 1e300))  # a non-finite state would set info.nonfinite (asserted below)
        x = states(b)
        assert np.isfinite(x).all() and np.isfinite(b.obs).all() and np.isfinite(b.reward).all(), k
        assert (x[:, 0] >= p.stroke_min_m).all() and (x[:, 0] <= p.stroke_max_m).all()
        assert (x[:, 2:] >= p.charge_pressure_pa).all() and (x[:, 2:] <= p.relief_pressure_pa).all()
        assert ((b.obs >= bound[0]) & (b.obs <= bound[1])).all()
    assert not b.info["nonfinite"].any()


# --- a reset that raises changes nothing; one argument check for every front end ----------------------

_FAILING = {"plant": PlantParams(mass_kg=20.0), "faults": "bad"}  # a valid option, then a bad one


def _steps(env, n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-0.05, 0.05, 1).astype(np.float32))
        out.append((obs.tobytes(), r, term, trunc, info))
    return out


def test_failed_reset_with_a_seed_leaves_no_trace():
    env, fresh = ExoKneeEHAEnv(), ExoKneeEHAEnv()
    with pytest.raises(TypeError, match="faults"):
        env.reset(seed=3, options=_FAILING)
    obs, info = env.reset(seed=3)
    obs_f, info_f = fresh.reset(seed=3)
    assert obs.tobytes() == obs_f.tobytes() and info == info_f
    assert env._engine.b.plant.tobytes() == fresh._engine.b.plant.tobytes()  # the valid 'plant' was not applied
    assert _steps(env, 20) == _steps(fresh, 20)


def test_failed_reset_does_not_consume_the_seed_or_touch_the_episode():
    env, fresh = ExoKneeEHAEnv(), ExoKneeEHAEnv()
    env.reset(seed=5)
    fresh.reset(seed=5)
    assert _steps(env, 10) == _steps(fresh, 10)
    state = env._engine.b.state.tobytes()
    with pytest.raises(TypeError, match="faults"):
        env.reset(options=_FAILING)
    with pytest.raises(TypeError, match="faults"):
        env.reset(seed=99, options=_FAILING)
    assert env._engine.b.state.tobytes() == state
    assert _steps(env, 10, seed=1) == _steps(fresh, 10, seed=1)  # the episode goes on as if nothing happened
    obs, info = env.reset()
    obs_f, info_f = fresh.reset()
    assert obs.tobytes() == obs_f.tobytes() and info == info_f  # the next episode of seed 5, in both
    assert _steps(env, 10, seed=2) == _steps(fresh, 10, seed=2)


def test_failed_vector_reset_leaves_no_trace():
    from exo_gym.vector import ExoKneeEHAVectorEnv

    venv, fresh = ExoKneeEHAVectorEnv(3), ExoKneeEHAVectorEnv(3)
    with pytest.raises(TypeError, match="faults"):
        venv.reset(seed=3, options=_FAILING)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((3, 1), np.float32))  # the failed reset did not count as one
    obs, _ = venv.reset(seed=3)
    obs_f, _ = fresh.reset(seed=3)
    assert obs.tobytes() == obs_f.tobytes()
    a = np.full((3, 1), 0.01, np.float32)
    venv.step(a)
    fresh.step(a)
    with pytest.raises(TypeError, match="faults"):
        venv.reset(seed=8, options=_FAILING)
    for _ in range(5):
        assert venv.step(a)[0].tobytes() == fresh.step(a)[0].tobytes()
    assert venv.reset()[0].tobytes() == fresh.reset()[0].tobytes()


def test_failed_sb3_reset_keeps_the_seed():
    """SB3 keeps seeds and options until a reset succeeds: the seed is not consumed by a failed one."""
    from exo_gym.sb3 import ExoKneeSB3VecEnv

    venv, fresh = ExoKneeSB3VecEnv(2), ExoKneeSB3VecEnv(2)
    venv.seed(3)
    fresh.seed(3)
    venv.set_options(_FAILING)
    with pytest.raises(TypeError, match="faults"):
        venv.reset()
    venv.set_options(None)
    assert venv.reset().tobytes() == fresh.reset().tobytes()
    assert venv._engine.b.plant.tobytes() == fresh._engine.b.plant.tobytes()


def test_vector_env_step_before_reset_and_render_mode():
    from exo_gym.vector import ExoKneeEHAVectorEnv

    with pytest.raises(gym.error.ResetNeeded):
        ExoKneeEHAVectorEnv(2).step(np.zeros((2, 1), np.float32))
    for mode in ("human", "rgb_array", "ascii"):
        with pytest.raises(ValueError, match="render_mode"):
            ExoKneeEHAVectorEnv(2, render_mode=mode)
    assert ExoKneeEHAVectorEnv(2, render_mode=None).render_mode is None


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": -1}, "num_envs"),
        ({"num_envs": 2.0}, "num_envs"),
        ({"num_envs": 2, "max_episode_steps": None}, "max_episode_steps"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode"),
        ({"num_envs": 2, "k_c_m": -1.0}, "k_c_m"),
        ({"num_envs": 2, "info_keys": ("bogus",)}, "info_keys"),
    ],
)
def test_sb3_vecenv_rejects_bad_arguments_naming_them(kwargs, name):
    from exo_gym.sb3 import ExoKneeSB3VecEnv

    with pytest.raises(ValueError, match=name):
        ExoKneeSB3VecEnv(**kwargs)


_NOT_REAL = {
    "complex": [0.5 + 1j],
    "string": ["0.5"],
    "bool": [True],
    "object": np.array([object()]),
}


@pytest.mark.parametrize("kind", sorted(_NOT_REAL))
def test_non_real_actions_are_refused_by_every_front_end(kind):
    from exo_gym.sb3 import ExoKneeSB3VecEnv
    from exo_gym.vector import ExoKneeEHAVectorEnv

    single = _NOT_REAL[kind]
    env = ExoKneeEHAEnv()
    env.reset(seed=0)
    state = env._engine.b.state.tobytes()
    with pytest.raises(ValueError, match="action"):
        env.step(single)
    assert env._engine.b.state.tobytes() == state
    with pytest.raises(ValueError, match="action"):
        gym.make(ENV_ID).unwrapped.step(single)
    batch = np.array([single, single], dtype=np.asarray(single).dtype)  # (2, 1)
    venv = ExoKneeEHAVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        venv.step(batch)
    with pytest.raises(ValueError, match="action"):
        venv.step(batch[:, 0])  # the (n,) layout too
    sb3 = ExoKneeSB3VecEnv(2)
    sb3.reset()
    with pytest.raises(ValueError, match="action"):
        sb3.step(batch)


def test_numpy_scalars_are_accepted_as_numbers():
    env = ExoKneeEHAEnv(k_c_m=np.float32(5e-4), n_substeps=np.int64(2), u_max=np.float64(800.0))
    assert type(env.config.k_c_m) is float and env.config.k_c_m == pytest.approx(5e-4)
    assert type(env.config.n_substeps) is int
    _, info = env.reset(seed=0)
    assert type(info["k_c"]) is float
    p = PlantParams(mass_kg=np.float32(15))
    assert type(p.mass_kg) is float and p.mass_kg == 15.0
    assert p.to_record()["mass_kg"] == 15.0
    env.reset(seed=0, options={"plant": p})
    assert env._engine.b.plant["mass_kg"][0] == 15.0


def test_option_errors_name_the_option():
    from exo_gym.vector import ExoKneeEHAVectorEnv

    env = ExoKneeEHAEnv()
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(seed=0, options={"initial_state": ("a", 1, 2, 3)})
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options=42)
    venv = ExoKneeEHAVectorEnv(2)
    with pytest.raises(ValueError, match="initial_state"):
        venv.reset(seed=0, options={"initial_state": ("a", 1, 2, 3)})
    with pytest.raises(ValueError, match="options"):
        venv.reset(seed=0, options=42)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed="3")


def test_every_corner_of_the_accepted_initial_state_box_steps_finite():
    """The initial_state check refuses what would blow up, and everything it accepts integrates."""
    env = gym.make(exo_gym.ENV_ID, scenario="paper")
    cfg = env.unwrapped.config
    p = cfg.plant
    v_max = float(cfg.observation_bounds()[1, 1]) * cfg.velocity_scale_m_s
    for y in (p.stroke_min_m, p.stroke_max_m):
        for v in (-v_max, v_max):
            for p1 in (0.0, p.relief_pressure_pa):
                for p2 in (0.0, p.relief_pressure_pa):
                    env.reset(seed=0, options={"initial_state": (y, v, p1, p2)})
                    for a in (1.0, -1.0) * 10:
                        obs, _, te, tr, info = env.step(np.array([a], np.float32))
                        assert np.isfinite(obs).all() and np.isfinite(info["y_p"])
                        if te or tr:
                            break
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(seed=0, options={"initial_state": (p.stroke_min_m, 1.01 * v_max, 1e6, 1e6)})


# --- tier ranges within what their draws may be; a non-finite state ends the episode ----------------------------


@pytest.mark.parametrize(
    ("kwargs", "target"),
    [
        ({"valve_deadband_frac": (0.6, 0.9)}, "ActuationParams.valve_deadband_frac, which refuses 0.6"),
        ({"valve_deadband_frac": (0.4, 0.6)}, "ActuationParams.valve_deadband_frac, which refuses 0.6"),
        ({"hip_flexion_deg": (200.0, 300.0)}, "LimbParams.hip_flexion_deg, which refuses 200.0"),
        ({"hip_flexion_deg": (1e4, 1e4)}, "LimbParams.hip_flexion_deg, which refuses 10000.0"),
        ({"hip_flexion_deg": (100.0, 151.0)}, "LimbParams.hip_flexion_deg, which refuses 151.0"),
    ],
)
def test_a_tier_range_with_a_value_its_draw_would_refuse_is_refused(kwargs, target):
    from exo_gym.tiers import TierConfig

    (name,) = kwargs
    with pytest.raises(ValueError, match=f"TierConfig.{name}=.* is drawn into {target}"):
        TierConfig(**kwargs)
    TierConfig(valve_deadband_frac=(0.0, 0.5), hip_flexion_deg=(0.0, 150.0))  # the limits themselves are valid


def _blow_up_limb():
    """LimbParams that pass validation and make the state non-finite at the first step."""
    from exo_gym.params import LimbParams

    return LimbParams(mass_kg=5.0, com_distance_m=0.2, inertia_kg_m2=0.1, passive_scale=1e6)


def test_a_non_finite_state_terminates_the_episode_with_a_finite_observation_and_reward():
    env = gym.make(ENV_ID, scenario="realistic")
    env.reset(seed=0, options={"limb": _blow_up_limb()})
    obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert terminated and not truncated
    assert np.isfinite(obs).all() and env.observation_space.contains(obs)
    assert math.isfinite(reward)
    obs, _ = env.reset(seed=0)  # the next episode is an ordinary one
    assert np.isfinite(env.step(np.zeros(1, np.float32))[0]).all()


@pytest.mark.parametrize("how", ["realistic limb", "ideal plant"])
def test_a_non_finite_state_terminates_only_its_own_env_in_a_vector_env(how):
    from exo_gym.vector import ExoKneeEHAVectorEnv

    if how == "realistic limb":
        venv = ExoKneeEHAVectorEnv(num_envs=2, scenario="realistic")
        venv.reset(seed=[0, 1])
        venv.reset(seed=[0, 1], options={"limb": _blow_up_limb(), "reset_mask": np.array([True, False])})
    else:  # the ideal stepping loop: a velocity as if the plant had blown up
        venv = ExoKneeEHAVectorEnv(num_envs=2)
        venv.reset(seed=[0, 1])
        venv._engine.b.state["v_m_s"][0] = np.nan
    e = venv._engine
    obs, reward, term, trunc, _ = venv.step(np.zeros(2))
    assert term.tolist() == [True, False] and np.isfinite(obs).all() and np.isfinite(reward).all()
    assert ((obs >= venv.single_observation_space.low) & (obs <= venv.single_observation_space.high)).all()
    assert np.array_equal(obs, e.b.obs) and np.array_equal(term, e.b.terminated)
    assert e.pending.tolist() == [True, False]
    obs, reward, term, _, _ = venv.step(np.zeros(2))  # NEXT_STEP autoreset of env 0: a fresh, finite episode
    assert not term.any() and np.isfinite(obs).all() and e.b.k[0] == 0
    assert np.isfinite(e.b.state["v_m_s"]).all()
    venv.close()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("layout", ["column", "flat", "strided"])
def test_the_vector_env_checks_float_actions_in_one_compiled_pass(dtype, layout):
    from exo_gym._validate import validate_actions, validate_actions_into

    base = np.array([[0.25], [-0.5], [0.125], [1.5]], dtype=dtype)
    a = {"column": base, "flat": base[:, 0], "strided": np.repeat(base[:, 0], 2)[::2]}[layout]
    out = np.full(4, np.nan)
    validate_actions_into(a, out)
    assert out.dtype == np.float64 and np.array_equal(out, validate_actions(a, 4))
    for bad in (np.nan, np.inf, -np.inf):
        b = a.copy()
        b[2] = bad
        with pytest.raises(ValueError, match="action must be finite"):
            validate_actions_into(b, out)
    with pytest.raises(ValueError, match=r"action must have shape \(4, 1\) or \(4,\)"):
        validate_actions_into(a[:3], out)
    validate_actions_into([0, 1, 2, 3], out)  # ints and lists: numpy's checks, the same result
    assert np.array_equal(out, [0.0, 1.0, 2.0, 3.0])


def test_a_refused_vector_step_changes_nothing():
    from exo_gym.vector import ExoKneeEHAVectorEnv

    venv = ExoKneeEHAVectorEnv(3)
    venv.reset(seed=0)
    venv.step(np.zeros((3, 1), dtype=np.float32))
    e = venv._engine
    before = (e.b.state.tobytes(), e.b.k.copy(), e.pending.copy(), e.info_arrays()["t"].copy())
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(np.array([[0.0], [np.nan], [0.0]], dtype=np.float32))
    assert e.b.state.tobytes() == before[0] and np.array_equal(e.b.k, before[1])
    assert np.array_equal(e.pending, before[2]) and np.array_equal(e.info_arrays()["t"], before[3])
