"""Scenario draws (``paper`` and ``random``), reset options and fault-schedule semantics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from engine_helpers import config_kwargs, make_engine, same, states

from exo_gym import plant as P
from exo_gym.disturbances import DISTURBANCE_NAMES, paper_disturbances
from exo_gym.engine import _reset_all
from exo_gym.env import ExoKneeEHAEnv
from exo_gym.faults import FAULT_DTYPE, FAULT_KINDS, FaultSchedule, FaultWindow, paper_faults
from exo_gym.params import PlantParams
from exo_gym.references import paper_reference
from exo_gym.scenarios import RandomScenarioConfig
from exo_gym.signals import N_SINES, Signal, Sine

ENV_ID = "exo_gym/ExoKneeEHA-v0"
N_DRAWS = 400


def draw_batch(rc: RandomScenarioConfig, n: int = N_DRAWS, first_key: int = 1):
    keys = np.arange(first_key, first_key + n, dtype=np.uint64) * np.uint64(0x9E3779B1)
    return make_engine(n, keys=keys, scenario="random", random_config=rc).b


def within(values, lo_hi, tol=0.0) -> bool:
    lo, hi = lo_hi
    values = np.asarray(values)
    return bool(np.all(values >= lo - tol) and np.all(values <= hi + tol))


def amplitudes(row):
    return np.array([row[1 + 3 * q] for q in range(N_SINES)])


def omegas(row):
    return np.array([row[2 + 3 * q] for q in range(N_SINES)])


NARROW = RandomScenarioConfig(
    mass_scale=(1.5, 1.6),
    friction_scale=(0.2, 0.3),
    bulk_modulus_scale=(0.5, 0.55),
    internal_leak_coeff_m3_per_s_pa=(1e-13, 2e-13),
    disturbance_scale=(3.0, 4.0),
    leakage_scale=(0.1, 0.2),
    reference_center_deg=(95.0, 97.0),
    reference_limits_deg=(70.0, 125.0),
    reference_frequency_hz=(0.3, 0.4),
    reference_max_rate_deg_s=60.0,
    reference_max_accel_deg_s2=300.0,
    max_effectiveness_windows=4,
    effectiveness=(0.1, 0.2),
    max_bias_windows=3,
    bias_magnitude=(6.0, 7.0),
    fault_onset_s=(1.0, 2.0),
    fault_duration_s=(0.5, 0.6),
)


@pytest.mark.parametrize("rc", [RandomScenarioConfig(), NARROW], ids=["default", "narrow"])
def test_random_draws_respect_the_configured_ranges(rc):
    b = draw_batch(rc)
    n = b.k.shape[0]
    nominal = PlantParams().to_record()
    plant = b.plant
    assert within(plant["mass_kg"] / nominal["mass_kg"], rc.mass_scale, 1e-12)
    assert within(plant["friction_n_s_per_m"] / nominal["friction_n_s_per_m"], rc.friction_scale, 1e-12)
    assert within(plant["bulk_modulus_pa"] / nominal["bulk_modulus_pa"], rc.bulk_modulus_scale, 1e-12)
    assert within(plant["internal_leak_coeff_m3_per_s_pa"], rc.internal_leak_coeff_m3_per_s_pa)
    drawn = ("mass_kg", "friction_n_s_per_m", "bulk_modulus_pa", "internal_leak_coeff_m3_per_s_pa")
    untouched = [f for f in plant.dtype.names if f not in drawn]
    assert len(untouched) == len(plant.dtype.names) - 4
    for f in untouched:
        assert np.array_equal(plant[f], np.full(n, nominal[f])), f
    # the draws really spread over the ranges (not stuck at one end)
    mass_f = plant["mass_kg"] / nominal["mass_kg"]
    span = rc.mass_scale[1] - rc.mass_scale[0]
    assert mass_f.min() < rc.mass_scale[0] + 0.05 * span and mass_f.max() > rc.mass_scale[1] - 0.05 * span

    # disturbances and leakages: the paper's signal times one factor, frequencies kept
    paper = paper_disturbances()
    for name in DISTURBANCE_NAMES:
        rows = b.sig[name]
        ref_row = paper[name].to_row()
        rng_ = rc.disturbance_scale if name in ("fe_n", "fh_n") else rc.leakage_scale
        if ref_row[0] != 0:
            factor = rows[:, 0] / ref_row[0]
        else:
            factor = rows[:, 1] / ref_row[1]
        assert within(factor, rng_, 1e-12), name
        for q in range(N_SINES):
            assert np.allclose(rows[:, 1 + 3 * q], factor * ref_row[1 + 3 * q], rtol=1e-12, atol=0), name
            assert np.array_equal(rows[:, 2 + 3 * q], np.full(n, ref_row[2 + 3 * q])), name
        assert np.allclose(rows[:, -1], factor * ref_row[-1], rtol=1e-12, atol=0), name

    # reference: inside the limits over 10 s, centre and frequencies in range, rate/accel bounded
    t = np.linspace(0.0, 10.0, 20001)
    ref_rows = b.sig["reference"]
    for row in ref_rows:
        sig = Signal.from_row(row)
        deg = np.degrees(sig(t))
        assert within(deg, rc.reference_limits_deg, 1e-9)
        assert within(math.degrees(sig.offset), rc.reference_center_deg, 1e-9)
        assert len(sig.sines) == 3
        assert within(omegas(row) / (2 * math.pi), rc.reference_frequency_hz, 1e-12)
        rate = np.degrees(sum(s.amplitude * s.omega_rad_s * np.cos(s.omega_rad_s * t + s.phase_rad) for s in sig.sines))
        accel = np.degrees(
            sum(-s.amplitude * s.omega_rad_s**2 * np.sin(s.omega_rad_s * t + s.phase_rad) for s in sig.sines)
        )
        assert np.abs(rate).max() <= rc.reference_max_rate_deg_s * (1 + 1e-9)
        assert np.abs(accel).max() <= rc.reference_max_accel_deg_s2 * (1 + 1e-9)

    # faults
    counts_h, counts_d, signs = [], [], set()
    for f in b.faults:
        sched = FaultSchedule.from_record(f)  # re-validates: h in (0, 1], t_off >= t_on
        counts_h.append(len(sched.effectiveness))
        counts_d.append(len(sched.bias))
        for w in sched.effectiveness:
            assert within(w.value, rc.effectiveness)
            assert within(w.t_on_s, rc.fault_onset_s) and within(w.t_off_s - w.t_on_s, rc.fault_duration_s, 1e-12)
        for w in sched.bias:
            assert within(abs(w.value), rc.bias_magnitude)
            assert within(w.t_on_s, rc.fault_onset_s) and within(w.t_off_s - w.t_on_s, rc.fault_duration_s, 1e-12)
            signs.add(math.copysign(1.0, w.value))
    assert set(counts_h) == set(range(rc.max_effectiveness_windows + 1))
    assert set(counts_d) == set(range(rc.max_bias_windows + 1))
    assert signs == {1.0, -1.0}


def test_random_config_without_faults_draws_none():
    b = draw_batch(RandomScenarioConfig(max_effectiveness_windows=0, max_bias_windows=0), n=50)
    for f in b.faults:
        assert FaultSchedule.from_record(f) == FaultSchedule()
        assert same(f, FaultSchedule().to_record())


def test_env_reset_draw_equals_batch_draw():
    """The env is a batch of one keyed from its np_random: its draw is one of the same family."""
    env = gym.make(ENV_ID, scenario="random")
    env.reset(seed=4)
    eb = env.unwrapped._engine.b
    b = make_engine(1, keys=eb.base_keys, **config_kwargs(env.unwrapped.config)).b
    assert same(b.plant, eb.plant) and same(b.sig, eb.sig) and same(b.faults, eb.faults)
    assert same(b.state, eb.state) and same(b.obs, eb.obs) and same(b.info, eb.info)
    # and a second, unseeded episode is the next episode of the same base key
    env.reset()
    e = make_engine(1, keys=eb.base_keys, **config_kwargs(env.unwrapped.config))
    e.b.episodes[0] = 1
    _reset_all(1, np.ones(1, dtype=bool), e.b, e.templates, e.cfg)
    assert same(e.b.plant, eb.plant) and same(e.b.sig, eb.sig) and same(e.b.faults, eb.faults)


def test_initial_state_is_on_the_reference_with_matched_acceleration():
    """y(0) = y_ref(0), v(0) = dy_ref(0), and the pressure force gives dv/dt(0) = ddy_ref(0)."""
    b = draw_batch(RandomScenarioConfig(), n=100)
    x = states(b)
    checked = 0
    for i in range(x.shape[0]):
        info = b.info[i]
        assert info["t"] == 0.0 and info["error"] == 0.0
        assert x[i, 0] == info["y_p_ref"] and x[i, 1] == info["y_p_ref_dot"]
        if x[i, 2] > b.plant[i]["charge_pressure_pa"]:  # the balance is exact unless P1 was held at the charge level
            d = P.rhs_vector(0.0, x[i], 0.0, b.plant[i], b.sig[i], (0.0, 0.0, 0.0))
            assert d[1] == pytest.approx(info["y_p_ref_ddot"], abs=1e-9)
            checked += 1
    assert checked > 50


# --- paper scenario --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_paper_scenario_has_exactly_the_papers_faults_and_signals(seed):
    env = gym.make(ENV_ID, scenario="paper")
    env.reset(seed=seed)
    b = env.unwrapped._engine.b
    sched = FaultSchedule.from_record(b.faults[0])
    assert sched == FaultSchedule(effectiveness=(FaultWindow(2.0, 3.0, 0.4),), bias=(FaultWindow(4.0, 5.0, 5.0),))
    assert sched == paper_faults()
    assert same(b.plant[0], PlantParams().to_record())
    assert np.array_equal(b.sig[0]["reference"], paper_reference().to_row())
    for name in DISTURBANCE_NAMES:
        assert np.array_equal(b.sig[0][name], paper_disturbances()[name].to_row())
    assert b.state["chain"][0] == 0.0  # the ideal kernel
    env.reset()  # the next episode is the same scenario
    assert FaultSchedule.from_record(b.faults[0]) == paper_faults()


def test_paper_signals_match_the_printed_formulas():
    t = np.linspace(0, 4, 4001)
    ref = np.degrees(paper_reference()(t))
    assert np.allclose(ref, 43.2 * np.cos(np.pi * t) / np.pi + 64.8 * np.sin(2 * np.pi * t) / np.pi + 90, atol=1e-10)
    d = paper_disturbances()
    assert np.allclose(d["fe_n"](t), 1.5 * np.sin(2 * np.pi * t) + 0.5 * np.cos(np.pi * t) + 2, atol=1e-12)
    assert np.allclose(d["fh_n"](t), 2 * np.sin(2 * np.pi * t) + 3 * np.cos(np.pi * t) + 1.5, atol=1e-12)
    r = 0.37
    assert np.allclose(d["q_li_m3_s"](t, r), 1e-6 * (0.2 * np.pi * np.sin(2.5 * np.pi * t) + 1.5 * r), atol=1e-18)
    assert np.allclose(d["q_le1_m3_s"](t, r), 1e-6 * (1.2 * np.sin(1.5 * np.pi * t) + 2 * r), atol=1e-18)
    assert np.allclose(d["q_le2_m3_s"](t, r), 1e-6 * (2 * np.cos(np.pi * t) + r), atol=1e-18)


# --- reset options ---------------------------------------------------------------------------------------------------

PINNED = FaultSchedule(
    effectiveness=(FaultWindow(0.0, 0.01, 0.5), FaultWindow(0.005, 0.008, 0.7)),
    bias=(FaultWindow(0.004, 0.02, -3.0), FaultWindow(0.012, 0.015, 1.0)),
)


def test_reset_option_faults_pins_this_episode_only():
    env = ExoKneeEHAEnv(scenario="random")
    ref_env = ExoKneeEHAEnv(scenario="random")
    _, info = env.reset(seed=3, options={"faults": PINNED})
    ref_env.reset(seed=3)
    b, rb = env._engine.b, ref_env._engine.b
    assert same(b.faults[0], PINNED.to_record())
    assert not same(rb.faults[0], PINNED.to_record())
    # the rest of the draw is untouched by the pin
    assert same(b.plant, rb.plant) and same(b.sig, rb.sig)
    assert (info["fault_h"], info["fault_delta"]) == (0.5, 0.0)
    dt = env.dt
    hs, ds = [], []
    for _ in range(60):
        _, _, term, _, info = env.step(np.array([0.02], dtype=np.float32))
        assert not term
        hs.append(info["fault_h"])
        ds.append(info["fault_delta"])
    t_k = np.arange(60) * dt
    h_exp, d_exp = PINNED.values(t_k, env.config.delta_max)
    assert np.array_equal(hs, h_exp) and np.array_equal(ds, d_exp)
    assert set(hs) == {0.5, 1.0} and set(ds) == {0.0, -3.0, -2.0}
    # the next episode draws again, exactly as an unpinned env's next episode
    env.reset()
    ref_env.reset()
    assert same(b.faults, rb.faults) and same(b.plant, rb.plant)


def test_reset_option_faults_in_the_paper_scenario_removes_the_faults():
    env = ExoKneeEHAEnv(scenario="paper")
    env.reset(seed=0, options={"faults": FaultSchedule()})
    assert FaultSchedule.from_record(env._engine.b.faults[0]) == FaultSchedule()
    env.reset()
    assert FaultSchedule.from_record(env._engine.b.faults[0]) == paper_faults()


def test_reset_options_plant_reference_disturbances():
    env = ExoKneeEHAEnv(scenario="random")
    heavy = PlantParams(mass_kg=30.0)
    ref = paper_reference()
    calm = {name: Signal() for name in DISTURBANCE_NAMES}
    obs, info = env.reset(seed=1, options={"plant": heavy, "reference": ref, "disturbances": calm})
    b = env._engine.b
    assert same(b.plant[0], heavy.to_record())
    assert np.array_equal(b.sig[0]["reference"], ref.to_row())
    assert not any(b.sig[0][name].any() for name in DISTURBANCE_NAMES)
    assert info["theta_ref"] == pytest.approx(float(ref(0.0)), abs=1e-15)
    assert info["error"] == 0.0  # the initial state is recomputed on the pinned reference
    for k in range(1, 6):
        _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
        assert info["theta_ref"] == pytest.approx(float(ref(k * env.dt)), abs=1e-12)


def test_reset_option_initial_state():
    env = ExoKneeEHAEnv(scenario="paper")
    x0 = (0.1, 0.01, 3e6, 4e6)
    obs, info = env.reset(seed=0, options={"initial_state": x0})
    assert tuple(states(env._engine.b)[0]) == x0
    si = env.observation_to_si(obs)
    assert float(si["p1"]) == pytest.approx(3e6, rel=1e-6) and float(si["p2"]) == pytest.approx(4e6, rel=1e-6)
    assert info["y_p"] == 0.1 and info["t"] == 0.0


# --- FaultSchedule.values semantics --------------------------------------------------------------------------------


def test_fault_values_closed_windows_min_h_and_clipped_bias_sum():
    sched = FaultSchedule(
        effectiveness=(FaultWindow(1.0, 3.0, 0.6), FaultWindow(2.0, 4.0, 0.3), FaultWindow(2.5, 2.6, 0.9)),
        bias=(FaultWindow(1.0, 3.0, 6.0), FaultWindow(2.0, 4.0, 7.0), FaultWindow(3.5, 5.0, -2.0)),
    )
    t = np.array([0.0, 0.999, 1.0, 1.5, 2.0, 2.55, 3.0, 3.0001, 3.5, 4.0, 4.5, 5.0, 5.0001])
    h, d = sched.values(t, delta_max=10.0)
    assert h.tolist() == [1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 1.0, 1.0, 1.0]
    assert d.tolist() == [0.0, 0.0, 6.0, 6.0, 10.0, 10.0, 10.0, 7.0, 5.0, 5.0, -2.0, -2.0, 0.0]
    # without a bound the overlap is the plain sum
    _, d_inf = sched.values(2.5)
    assert float(d_inf) == 13.0
    _, d_neg = FaultSchedule(bias=(FaultWindow(0, 1, -8.0), FaultWindow(0, 1, -8.0))).values(0.5, delta_max=10.0)
    assert float(d_neg) == -10.0
    assert np.shape(sched.values(1.0)[0]) == ()
    assert sched.values(np.zeros((2, 3)))[0].shape == (2, 3)


def test_fault_schedule_record_round_trip():
    assert FaultSchedule.from_record(PINNED.to_record()) == PINNED
    assert FaultSchedule.from_record(FaultSchedule().to_record()) == FaultSchedule()
    every_kind = FaultSchedule(
        **{kind: (FaultWindow(0.5 + j, 1.0 + j, 0.25 * (j + 1)),) for j, kind in enumerate(FAULT_KINDS)}
    )
    rec = every_kind.to_record()
    assert rec.dtype == FAULT_DTYPE and len(FAULT_KINDS) == 16
    assert FaultSchedule.from_record(rec) == every_kind
    for j, kind in enumerate(FAULT_KINDS):
        assert rec[kind][0].tolist() == [0.5 + j, 1.0 + j, 0.25 * (j + 1)]
        assert np.isinf(rec[kind][1:, :2]).all()  # unused windows never start


def test_env_delta_max_bounds_the_applied_bias():
    env = ExoKneeEHAEnv(scenario="paper", delta_max=2.0)
    sched = FaultSchedule(bias=(FaultWindow(0.0, 1.0, 5.0), FaultWindow(0.0, 1.0, 5.0)))
    env.reset(seed=0, options={"faults": sched})
    _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert info["fault_delta"] == 2.0 and info["u"] == 2.0


def test_signal_row_round_trip():
    s = Signal(0.3, (Sine(1.0, 2.0, 0.5), Sine(-0.2, 7.0)), rand_amplitude=0.1)
    assert Signal.from_row(s.to_row()) == s
    with pytest.raises(ValueError, match="at most"):
        Signal(0.0, tuple(Sine(1.0, 1.0) for _ in range(N_SINES + 1)))
