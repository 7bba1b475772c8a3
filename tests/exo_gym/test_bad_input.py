"""Bad input is refused loudly; finite out-of-range actions are clipped; nothing ever turns NaN."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_gym.batch import Batch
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
    before = env._batch.x.copy()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))
    assert np.array_equal(env._batch.x, before), "a refused action must not advance the plant"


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
    b = Batch(n, config)
    b.base_keys[:] = np.arange(n, dtype=np.uint64) * 7919 + 3
    b.reset(np.ones(n, dtype=bool))
    rng = np.random.default_rng(5)
    p = config.plant
    a = np.zeros(n)
    for k in range(3000):
        for i in range(n):
            a[i] = _action(_PATTERNS[i % len(_PATTERNS)], k, rng, 0.9)
        b.step(np.clip(a, -1e300, 1e300))
        assert np.isfinite(b.x).all() and np.isfinite(b.obs).all() and np.isfinite(b.reward).all(), k
        assert (b.x[:, 0] >= p.stroke_min_m).all() and (b.x[:, 0] <= p.stroke_max_m).all()
        assert (b.x[:, 2:] >= p.charge_pressure_pa).all() and (b.x[:, 2:] <= p.relief_pressure_pa).all()
        assert ((b.obs >= b.bound[0]) & (b.obs <= b.bound[1])).all()
    b.check_finite()
