"""The v1 effects (orifice flow, seal friction, entrained air and hoses, the wearer's torque,
pressure lag, NAMUR dropout readings): hand calculations, identity, an independent integrator.

The hand calculations state the documented formula in the test (``exo_gym.plant``'s module
docstring, ``docs/realism.md``) and evaluate it at chosen points, or check a property that any
correct implementation has (oddness, limits, peaks, step responses). The independent integrator
is scipy's ``solve_ivp`` on a right-hand side written here from the docstring equations; it
imports nothing from :mod:`exo_gym.plant` or :mod:`exo_gym.geometry`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numba as nb
import numpy as np
import pytest
from engine_helpers import states
from scipy.integrate import solve_ivp

import exo_gym
from exo_gym.config import EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES
from exo_gym.env import ExoKneeEHAEnv
from exo_gym.faults import FaultSchedule, FaultWindow
from exo_gym.kernels import STATE_DTYPE
from exo_gym.params import VALVE_MODELS, ActuationParams, LimbParams, PlantParams, SensingParams
from exo_gym.plant import (
    ATMOSPHERIC_PA,
    capacitance,
    land_gain,
    orifice_root,
    resistance_activation,
    seal_friction,
    valve_flows,
    valve_opening2,
    wearer_torque,
)
from exo_gym.sensing import measure
from exo_gym.signals import Signal
from exo_gym.tiers import _V1_HARSH, _V1_REALISTIC, NAMUR_LOW_READING_PA, TIERS, TierConfig

DT = 5e-4
U_MAX = 800.0
G = 9.80665
CALM = {name: Signal() for name in DISTURBANCE_NAMES}
V1_IDS = (exo_gym.REALISTIC_V1_ENV_ID, exo_gym.HARSH_V1_ENV_ID)
CFG = EnvConfig().kernel_record()
GEO = EnvConfig().geometry


def rec1(params) -> np.ndarray:
    """A (1,) array holding the record of a parameter dataclass (compiled wrappers take ``rec[0]``)."""
    r = params.to_record()
    out = np.zeros(1, dtype=r.dtype)
    out[0] = r
    return out


@nb.njit(cache=True)
def _flows(x, p1, p2, plant):  # pragma: no cover - compiled
    return valve_flows(x, p1, p2, plant[0], land_gain(plant[0]))


@nb.njit(cache=True)
def _gain(plant):  # pragma: no cover - compiled
    return land_gain(plant[0])


@nb.njit(cache=True)
def _friction(v, plant):  # pragma: no cover - compiled
    return seal_friction(v, plant[0])


@nb.njit(cache=True)
def _capacitance(volume, p, plant):  # pragma: no cover - compiled
    return capacitance(volume, p, plant[0])


@nb.njit(cache=True)
def _activation(t, limb):  # pragma: no cover - compiled
    return resistance_activation(t, limb[0])


@nb.njit(cache=True)
def _wearer(y, v, t, dt, limb, cfg, reflex):  # pragma: no cover - compiled
    return wearer_torque(y, v, t, dt, limb[0], cfg[0], reflex)


@nb.njit(cache=True)
def _measure(st, sen, f, t, k, key, dt, first, meas, cfg):  # pragma: no cover - compiled
    r = measure(st[0], sen[0], f[0], t, k, key, dt, first, cfg[0])
    meas[0], meas[1], meas[2], meas[3] = r[0], r[1], r[2], r[3]
    return r[4], r[5], r[6]


def phi(dp: float, p_tr: float) -> float:
    """The documented regularised signed square root ``dp / (dp^2 + p_tr^2)^(1/4)``."""
    return dp / (dp * dp + p_tr * p_tr) ** 0.25


# --- geometry, written here from GeometryParams' docstring (no exo_gym.geometry) ------------------------------------


def knee_angle(y: float) -> float:
    l5, l6, l7 = GEO.l5_m, GEO.l6_m, GEO.l7_m
    return math.acos((l6 * l6 + l5 * l5 - (y + l7) ** 2) / (2 * l6 * l5)) + GEO.theta_offset_rad


def rod_jacobians(theta: float) -> tuple[float, float]:
    """(J = dy/dtheta, dJ/dtheta) of ``y = sqrt(l5^2 + l6^2 - 2 l5 l6 cos(theta - offset)) - l7``."""
    l5, l6 = GEO.l5_m, GEO.l6_m
    ph = theta - GEO.theta_offset_rad
    r = math.sqrt(l5 * l5 + l6 * l6 - 2 * l5 * l6 * math.cos(ph))
    j = l5 * l6 * math.sin(ph) / r
    return j, l5 * l6 * math.cos(ph) / r - j * j / r


# --- 1. hand calculations: orifice flow ---------------------------------------------------------------------------

ORIFICE = PlantParams(supply_pressure_pa=7e6, tank_pressure_pa=0.0)
KS = ORIFICE.valve_gain_m3_per_s
P_TR = ORIFICE.orifice_transition_pa


def test_orifice_flow_at_a_fixed_opening_is_the_square_root_law():
    x, ps, p1, p2 = 200.0, 7e6, 1e6, 3e6
    q1, q2 = _flows(x, p1, p2, rec1(ORIFICE))
    # the ideal turbulent orifice: Q = K x sqrt(dp), K such that K x sqrt(3.5 MPa) = ks x
    k_sqrt = KS / math.sqrt(3.5e6)
    assert q1 == pytest.approx(k_sqrt * x * math.sqrt(ps - p1), rel=3e-4)
    assert q2 == pytest.approx(k_sqrt * x * math.sqrt(p2), rel=3e-4)
    # the regularisation's stated error: phi / sqrt = (1 + (p_tr/dp)^2)^(-1/4), within (p_tr/dp)^2 / 4 of 1
    for dp in (6e6, 3e6, 1e6, 0.5e6):
        rel = 1.0 - orifice_root(dp, P_TR) / math.sqrt(dp)
        assert 0.0 < rel <= (P_TR / dp) ** 2 / 4
    # and exactly the documented regularised law
    k = KS / phi(3.5e6, P_TR)
    assert _gain(rec1(ORIFICE)) == pytest.approx(k, rel=1e-14)
    assert q1 == pytest.approx(k * x * phi(ps - p1, P_TR), rel=1e-14)
    assert q2 == pytest.approx(k * x * phi(p2, P_TR), rel=1e-14)
    # by hand: sqrt(6 / 3.5) = 1.3093073; the regularisation lifts it by (1 + (p_tr/3.5 MPa)^2)^(1/4)
    # / (1 + (p_tr/6 MPa)^2)^(1/4) - 1 = 1.35e-4, below its bound (p_tr / 3.5 MPa)^2 / 4 = 2.04e-4
    assert q1 / (KS * x) == pytest.approx(1.3093073414159542 * (1 + 1.3455e-4), rel=1e-7)
    assert abs(q1 / (KS * x * 1.3093073414159542) - 1) <= (P_TR / 3.5e6) ** 2 / 4


@pytest.mark.parametrize("x", [1.0, 37.5, 800.0])
def test_meter_in_flow_at_the_rated_land_drop_is_ks_u(x):
    pp = replace(ORIFICE, tank_pressure_pa=0.2e6)
    p1 = pp.supply_pressure_pa - pp.rated_land_drop_pa
    q1, _ = _flows(x, p1, 2e6, rec1(pp))
    assert q1 == pytest.approx(KS * x, rel=1e-14)
    # retracting: the meter-in land is the rod side's (supply to P2)
    p2 = pp.supply_pressure_pa - pp.rated_land_drop_pa
    _, q2 = _flows(-x, 1e6, p2, rec1(pp))
    assert q2 == pytest.approx(-KS * x, rel=1e-14)


def test_orifice_root_is_odd_continuous_and_linear_below_the_transition():
    assert orifice_root(0.0, P_TR) == 0.0
    for dp in (1.0, 1e2, 1e3, 1e4, 1e5, 1e6, 7e6):
        assert orifice_root(-dp, P_TR) == -orifice_root(dp, P_TR)
    # continuity through 0, the slope there 1 / sqrt(p_tr)
    assert abs(orifice_root(1e-6, P_TR)) < 1e-8
    slope = 1.0 / math.sqrt(P_TR)
    for dp in (1.0, 1e2, 1e3, 5e3):  # |dp| <= p_tr / 20: linear within (dp/p_tr)^2 / 4 <= 6.25e-4
        assert orifice_root(dp, P_TR) == pytest.approx(slope * dp, rel=(dp / P_TR) ** 2 / 4 + 1e-15)
    # a fine sweep through 0: monotone, no jump
    dps = np.linspace(-3 * P_TR, 3 * P_TR, 6001)
    vals = np.array([orifice_root(d, P_TR) for d in dps])
    assert np.all(np.diff(vals) > 0)
    assert np.abs(np.diff(vals)).max() < 1.01 * slope * (dps[1] - dps[0])
    # and the flow through a land stays continuous when its drop reverses (P1 crosses Ps)
    ps = ORIFICE.supply_pressure_pa
    q = np.array([_flows(100.0, ps + d, 2e6, rec1(ORIFICE))[0] for d in dps])
    assert np.all(np.diff(q) < 0) and q[3000] == 0.0


def test_orifice_flow_reverses_with_the_opening_through_the_other_lands():
    pp = replace(ORIFICE, tank_pressure_pa=0.2e6)
    k = KS / phi(3.5e6, P_TR)
    ps, pt, p1, p2 = 7e6, 0.2e6, 2.5e6, 1.5e6
    q1, q2 = _flows(-200.0, p1, p2, rec1(pp))
    assert q1 == pytest.approx(-200.0 * k * phi(p1 - pt, P_TR), rel=1e-14)  # bore chamber to tank
    assert q2 == pytest.approx(-200.0 * k * phi(ps - p2, P_TR), rel=1e-14)  # supply into the rod chamber
    assert q1 < 0 and q2 < 0
    qp1, qp2 = _flows(200.0, p1, p2, rec1(pp))
    assert qp1 > 0 and qp2 > 0 and qp1 != -q1  # other lands, other drops: not a mirror image
    assert _flows(0.0, p1, p2, rec1(pp)) == (0.0, 0.0)


# --- 1. hand calculations: seal friction ----------------------------------------------------------------------------

FRICTION = PlantParams(coulomb_friction_n=30.0, breakaway_friction_n=48.0, breakaway_velocity_m_s=0.015)


def test_breakaway_force_at_the_breakaway_velocity():
    fc, fb, vb = 30.0, 48.0, 0.015
    f = _friction(vb, rec1(FRICTION))
    # sqrt(2e) (F_brk - F_C) exp(-1/2) / sqrt(2) = F_brk - F_C; the Coulomb term F_C tanh(10)
    assert f == pytest.approx(fb, abs=fc * (1 - math.tanh(10.0)) + 1e-12)
    assert f == pytest.approx(fb - fc * (1 - math.tanh(10.0)), rel=1e-14)
    assert _friction(-vb, rec1(FRICTION)) == -f


def test_stribeck_curve_shape():
    fc, fb, vb = 30.0, 48.0, 0.015
    vs = np.linspace(0.0, 30 * vb, 6001)
    f = np.array([_friction(v, rec1(FRICTION)) for v in vs])
    assert f[0] == 0.0
    peak = vs[np.argmax(f)]
    assert abs(peak - vb) < 0.05 * vb  # the peak sits near v_brk (the tanh is not quite saturated)
    assert abs(f.max() - fb) < 1e-6  # the peak is F_brk (less the tanh's tail, 1e-7 N here)
    assert abs(f[-1] - fc) < 1e-9  # tends to F_C at large velocity
    after = (vs > 2 * vb) & (vs < 8 * vb)  # beyond, exp(-32) leaves F_C to the last bit
    assert np.all(np.diff(f[after]) < 0) and np.all(f[after] > fc)  # falls from the peak towards F_C
    assert np.all(np.diff(f[vs < 0.9 * vb]) > 0)
    for v in vs[::199]:
        assert _friction(-v, rec1(FRICTION)) == -_friction(v, rec1(FRICTION))
    # pure Coulomb (no breakaway): F_C tanh(10 v / v_brk), and nothing at all by default
    coulomb = PlantParams(coulomb_friction_n=fc, breakaway_velocity_m_s=vb)
    for v in (1e-4, vb / 10, vb, 0.3):
        assert _friction(v, rec1(coulomb)) == pytest.approx(fc * math.tanh(10 * v / vb), rel=1e-14)
        assert _friction(v, rec1(PlantParams())) == 0.0


# --- 1. hand calculations: bulk modulus and capacitance --------------------------------------------------------------


def beta_air(p: float, beta_l: float, alpha: float) -> float:
    """Isothermal entrained air: ``beta_L (1 + r pa/P) / (1 + r beta_L pa/P^2)``, ``r = alpha / (1 - alpha)``."""
    r = alpha / (1 - alpha)
    pa = 101325.0
    return beta_l * (1 + r * pa / p) / (1 + r * beta_l * pa / p**2)


@pytest.mark.parametrize("alpha", [0.001, 0.005, 0.02])
def test_effective_modulus_against_the_entrained_air_formula(alpha):
    beta_l, vol = 1.6e9, 90e-6
    pp = PlantParams(oil_bulk_modulus_pa=beta_l, air_fraction=alpha)
    assert ATMOSPHERIC_PA == 101325.0
    for p in (0.5e6, 1e6, 2e6, 10e6):
        beta = vol / _capacitance(vol, p, rec1(pp))
        assert beta == pytest.approx(beta_air(p, beta_l, alpha), rel=1e-13)
    # by hand (alpha = 0.005: r = 0.0050251, at 1 MPa r pa/P = 5.0917e-4, r beta_L pa/P^2 = 0.81467)
    if alpha == 0.005:
        assert vol / _capacitance(vol, 1e6, rec1(pp)) == pytest.approx(1.6e9 * 1.00050917 / 1.81467, rel=1e-5)
        assert vol / _capacitance(vol, 1e6, rec1(pp)) == pytest.approx(0.88215e9, rel=1e-5)
    # air softens the oil most at low pressure; the modulus rises with pressure towards beta_L
    ps = np.geomspace(0.5e6, 1e9, 60)
    betas = np.array([vol / _capacitance(vol, p, rec1(pp)) for p in ps])
    assert np.all(np.diff(betas) > 0) and np.all(betas < beta_l * (1 + 1e-12))
    assert betas[-1] == pytest.approx(beta_l, rel=1e-3)
    assert vol / _capacitance(vol, 100e6, rec1(pp)) == pytest.approx(beta_l, rel=alpha * 1.7e9 * 101325 / 1e16 + 1e-6)


def test_capacitance_with_hoses_and_the_v0_constant_modulus():
    vol, vh, beta_l, beta_h, alpha = 80e-6, 8e-6, 1.5e9, 2e9, 0.003
    pp = PlantParams(oil_bulk_modulus_pa=beta_l, air_fraction=alpha, hose_volume_m3=vh, hose_bulk_modulus_pa=beta_h)
    for p in (0.6e6, 3e6, 12e6):
        expected = (vol + vh) / beta_air(p, beta_l, alpha) + vh / beta_h
        assert _capacitance(vol, p, rec1(pp)) == pytest.approx(expected, rel=1e-13)
    # rigid hoses: only their oil volume; no oil modulus: the paper's constant beta_e
    rigid = PlantParams(oil_bulk_modulus_pa=beta_l, hose_volume_m3=vh)
    assert _capacitance(vol, 3e6, rec1(rigid)) == pytest.approx((vol + vh) / beta_l, rel=1e-14)
    v0 = PlantParams()
    assert _capacitance(vol, 3e6, rec1(v0)) == pytest.approx(vol / v0.bulk_modulus_pa, rel=1e-15)
    # a hose adds compliance: the capacitance exceeds the chamber's alone
    assert _capacitance(vol, 3e6, rec1(pp)) > vol / beta_air(3e6, beta_l, alpha) + vh / beta_h


# --- 1. hand calculations: the pressure transducer's lag -------------------------------------------------------------


def test_pressure_lag_step_response_through_the_compiled_measure_path():
    tau, p0, step1, step2 = 0.7e-3, 2e6, 3e6, -1e6
    sen = rec1(SensingParams(pressure_lag_s=tau))
    faults = rec1(FaultSchedule())
    st = np.zeros(1, dtype=STATE_DTYPE)
    st[0]["y_m"], st[0]["p1_pa"], st[0]["p2_pa"] = 0.09, p0, p0
    meas = np.zeros(4)
    _measure(st, sen, faults, 0.0, 0, np.uint64(5), DT, True, meas, CFG)
    assert meas[2] == p0 and meas[3] == p0  # starts settled
    st[0]["p1_pa"], st[0]["p2_pa"] = p0 + step1, p0 + step2  # a pressure step right after the first reading
    got = []
    for k in range(1, 41):
        _measure(st, sen, faults, k * DT, k, np.uint64(5), DT, False, meas, CFG)
        got.append(meas[2:].copy())
    got = np.array(got)
    n = np.arange(1, 41)
    decay = np.exp(-n * DT / tau)
    assert np.allclose(got[:, 0], p0 + step1 * (1 - decay), rtol=0, atol=1e-6)
    assert np.allclose(got[:, 1], p0 + step2 * (1 - decay), rtol=0, atol=1e-6)
    # after one time constant (rounded to periods) 1 - 1/e of the step: a first order, not a delay
    assert (got[0, 0] - p0) / step1 == pytest.approx(1 - math.exp(-DT / tau), rel=1e-9)


def test_pressure_lag_in_the_env_is_a_first_order_filter_of_the_true_pressure():
    tau = 0.5e-3
    env = ExoKneeEHAEnv(scenario="realistic-v1")
    e = env._engine
    opts = {"sensing": SensingParams(pressure_lag_s=tau), "faults": FaultSchedule(), "disturbances": CALM}
    env.reset(seed=3, options=opts)
    g = 1 - math.exp(-DT / tau)
    x = [states(e.b)[0]]
    obs = [e.b.meas[0].copy()]
    acts = 0.08 * np.sin(2 * np.pi * 15 * np.arange(400) * DT)
    for a in acts:
        env.step(np.array([a], dtype=np.float32))
        x.append(states(e.b)[0])
        obs.append(e.b.meas[0].copy())
    x, obs = np.array(x), np.array(obs)
    lag = x[0, 2:].copy()
    for k in range(1, len(x)):
        lag += g * (x[k, 2:] - lag)
        assert np.allclose(obs[k, 2:], lag, rtol=1e-12, atol=1e-6), k
    assert np.abs(obs[:, 2:] - x[:, 2:]).max() > 1e4  # the lag is visible (pressures move)


# --- 1. hand calculations: NAMUR reading during a dropout ------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["realistic-v1", "harsh-v1"])
def test_namur_reading_during_a_pressure_dropout(scenario):
    on, off = 40 * DT, 60 * DT
    faults = FaultSchedule(pressure_bore_dropout=(FaultWindow(on, off, 0.0),))
    env = gym.make("exo_gym/ExoKneeEHA-v0", scenario=scenario)
    obs, info = env.reset(seed=11, options={"faults": faults})
    sen = env.unwrapped._engine.b.sen[0]
    reading = float(sen["pressure_dropout_reading_pa"])
    assert NAMUR_LOW_READING_PA == pytest.approx(-0.625e6, rel=1e-15)  # (3.6 - 4) / 16 * 25 MPa
    if scenario == "realistic-v1":
        assert reading == NAMUR_LOW_READING_PA
    else:  # a broken loop's 3.2-3.6 mA
        assert (3.2 - 4.0) / 16.0 * 25e6 <= reading <= NAMUR_LOW_READING_PA
    delay = int(sen["observation_delay_steps"])  # harsh may delay every reading by a period
    rows, labels = [obs], [info["sensor_fault_pressure_bore"]]
    for _ in range(80):
        obs, _, te, tr, info = env.step(np.zeros(1, dtype=np.float32))
        assert not (te or tr)
        rows.append(obs)
        labels.append(info["sensor_fault_pressure_bore"])
    rows, labels = np.array(rows), np.array(labels)
    t = np.arange(81) * DT
    active = (t >= on) & (t <= off)
    assert active.sum() == 21 and np.array_equal(labels != 0, active)  # the label is not delayed
    seen = np.roll(active, delay)
    assert np.all(rows[seen, 2] == np.float32(reading / 1e7))  # e.g. -0.625 MPa / 1e7, not clipped to 0
    assert np.all(rows[~seen, 2] > 0.01) and np.all(rows[:, 3] > 0.01)  # the other readings are ordinary
    assert env.observation_space.low[2] <= reading / 1e7
    # the v0 tier reads 0 during the same dropout
    v0 = gym.make("exo_gym/ExoKneeEHA-v0", scenario=scenario.removesuffix("-v1"))
    v0.reset(seed=11, options={"faults": faults})
    delay0 = int(v0.unwrapped._engine.b.sen[0]["observation_delay_steps"])
    v0_rows = np.array([v0.step(np.zeros(1, dtype=np.float32))[0][2] for _ in range(80)])
    seen0 = np.roll(active, delay0)[1:]
    assert np.all(v0_rows[seen0] == 0.0) and np.all(v0_rows[~seen0] > 0.01)


# --- 1. hand calculations: the wearer's torque -----------------------------------------------------------------------


def test_resistance_activation_ramps():
    limb = rec1(LimbParams(resistance_torque_nm=10.0, resistance_on_s=1.0, resistance_off_s=3.0, resistance_ramp_s=0.2))
    for t, a in ((0.0, 0.0), (0.99, 0.0), (1.0, 0.0), (1.05, 0.25), (1.1, 0.5), (1.2, 1.0), (2.0, 1.0), (2.8, 1.0),
                 (2.9, 0.5), (2.95, 0.25), (3.0, 0.0), (3.5, 0.0)):  # fmt: skip
        assert _activation(t, limb) == pytest.approx(a, abs=1e-12), t


@pytest.mark.parametrize("theta_deg", [70.0, 95.0, 120.0])
def test_voluntary_resistance_fades_below_w_r(theta_deg):
    torque, wr = 12.0, 0.3
    limb = rec1(LimbParams(resistance_torque_nm=torque, resistance_velocity_rad_s=wr, resistance_on_s=0.0,
                           resistance_off_s=5.0, resistance_ramp_s=0.2))  # fmt: skip
    th = math.radians(theta_deg)
    l5, l6, l7 = GEO.l5_m, GEO.l6_m, GEO.l7_m
    y = math.sqrt(l5 * l5 + l6 * l6 - 2 * l5 * l6 * math.cos(th - GEO.theta_offset_rad)) - l7
    jac = rod_jacobians(th)[0]
    for w in (-3.0, -0.3, -0.01, 0.0, 1e-3, 0.05, 0.3, 1.0, 10.0):
        for t, a in ((1.0, 1.0), (0.1, 0.5)):
            tau, reflex = _wearer(y, w * jac, t, DT, limb, CFG, 0.0)
            assert reflex == 0.0
            assert tau == pytest.approx(-a * torque * w / math.sqrt(w * w + wr * wr), rel=1e-9, abs=1e-12), (w, t)
    # below w_r the resistance is proportional to the rate (a damper), above it saturates at R
    small = _wearer(y, 1e-3 * jac, 1.0, DT, limb, CFG, 0.0)[0]
    assert small == pytest.approx(-torque * 1e-3 / wr, rel=1e-5)
    assert _wearer(y, 50 * jac, 1.0, DT, limb, CFG, 0.0)[0] == pytest.approx(-torque, rel=1e-4)


def test_stretch_reflex_is_a_first_order_response_to_the_rate_above_threshold():
    gain, w_th, tau_r = 4.0, 0.6, 0.04
    limb = rec1(LimbParams(reflex_gain_nm_s_per_rad=gain, reflex_threshold_rad_s=w_th, reflex_tau_s=tau_r))
    th = math.radians(90.0)
    l5, l6, l7 = GEO.l5_m, GEO.l6_m, GEO.l7_m
    y = math.sqrt(l5 * l5 + l6 * l6 - 2 * l5 * l6 * math.cos(th - GEO.theta_offset_rad)) - l7
    jac = rod_jacobians(th)[0]
    for w in (2.0, -1.5):
        s, taus = 0.0, []
        for _ in range(400):
            tau, s = _wearer(y, w * jac, 0.0, DT, limb, CFG, s)
            taus.append(tau)
        n = np.arange(400)
        drive = math.copysign(abs(w) - w_th, w)
        # the torque of period n uses the state at its start: -K drive (1 - exp(-n dt / tau_r))
        assert np.allclose(taus, -gain * drive * (1 - np.exp(-n * DT / tau_r)), rtol=1e-9, atol=1e-12)
        assert s == pytest.approx(drive * (1 - math.exp(-400 * DT / tau_r)), rel=1e-9)
    # below the threshold the reflex does not fire, and a fired reflex decays
    assert _wearer(y, 0.5 * jac, 0.0, DT, limb, CFG, 0.0) == (0.0, 0.0)
    tau, s = _wearer(y, 0.0, 0.0, DT, limb, CFG, 1.0)
    assert tau == pytest.approx(-gain) and s == pytest.approx(math.exp(-DT / tau_r), rel=1e-12)


# --- 2. identity: v1 tiers with identity ranges are the v0 tiers -----------------------------------------------------


#: TierConfig's v1 fields: those declared from ``supply_pressure_pa`` on (its docstring's "v1 effects").
_NAMES = tuple(TierConfig.__dataclass_fields__)
V1_FIELDS = _NAMES[_NAMES.index("supply_pressure_pa") :]


def _identity(tier: str, v1_fields: dict) -> TierConfig:
    defaults = {k: TierConfig.__dataclass_fields__[k].default for k in v1_fields if k in V1_FIELDS}
    restored = {k: getattr(TIERS[tier], k) for k in v1_fields if k not in V1_FIELDS}  # v0 fields harsh-v1 overrides
    return replace(TIERS[f"{tier}-v1"], **defaults, **restored)


@pytest.mark.parametrize(("tier", "v1_fields"), [("realistic", _V1_REALISTIC), ("harsh", _V1_HARSH)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identity_v1_tier_reproduces_the_v0_tier_bit_for_bit(tier, v1_fields, seed):
    ident = _identity(tier, v1_fields)
    assert ident == TIERS[tier]  # every range back at v0's: what differs below is the v1 code path alone
    v1, v0 = ExoKneeEHAEnv(scenario=f"{tier}-v1", tier_config=ident), ExoKneeEHAEnv(scenario=tier)
    o1, i1 = v1.reset(seed=seed)
    o0, i0 = v0.reset(seed=seed)
    assert o1.tobytes() == o0.tobytes() and i1 == i0
    rng = np.random.default_rng(seed)
    episodes = 1
    for k in range(3000):
        a = rng.uniform(-0.05, 0.05, 1).astype(np.float32)
        o1, r1, t1, _, i1 = v1.step(a)
        o0, r0, t0, _, i0 = v0.step(a)
        assert o1.tobytes() == o0.tobytes(), k
        assert (r1, t1) == (r0, t0), k
        assert i1 == i0, (k, {key: (i1[key], i0[key]) for key in i1 if i1[key] != i0[key]})
        if t0:
            o1, i1 = v1.reset()
            o0, i0 = v0.reset()
            assert o1.tobytes() == o0.tobytes() and i1 == i0
            episodes += 1
    assert episodes > 1, "an episode should end (the next episode's draw is compared too)"
    b1, b0 = v1._engine.b, v0._engine.b
    assert np.array_equal(states(b1), states(b0))


# --- 3. an independent integrator: scipy on a right-hand side written here from the docstrings ----------------------


def passive_knee_nm(knee_deg: float, hip_deg: float) -> float:
    """Riener & Edrich (1999) passive elastic knee moment, ankle at 0 deg (LimbParams' docstring)."""
    return (
        math.exp(1.800 - 0.0352 * knee_deg + 0.0217 * hip_deg)
        - math.exp(-3.971 + 0.0495 * knee_deg - 0.0128 * hip_deg)
        - 4.820
        + math.exp(2.220 - 0.150 * knee_deg)
    )


class Reference:
    """The v1 plant of ``exo_gym.plant``'s docstring, state (y, v, P1, P2, spool opening), for solve_ivp.

    The spool follows the period's target with a first-order lag (``dx/dt = (u - x) / tau``); the
    wearer's torque is held over each period from the state at its start (``wearer_torque``'s
    docstring), the reflex state advanced exactly over the period. No end stops and no check or
    relief valves: the runs below assert that the env never reaches them.
    """

    def __init__(self, plant: np.ndarray, limb: np.ndarray, valve_tau_s: float):
        self.p = {k: float(plant[k]) for k in plant.dtype.names}
        self.l = {k: float(limb[k]) for k in limb.dtype.names}
        self.tau_v = valve_tau_s
        p = self.p
        self.p_tr = p["orifice_transition_pa"]
        self.k = p["valve_gain_m3_per_s"] / phi(p["rated_land_drop_pa"], self.p_tr)
        self.r = p["air_fraction"] / (1 - p["air_fraction"])

    def capacitance(self, vol: float, pr: float) -> float:
        p = self.p
        bl, vh = p["oil_bulk_modulus_pa"], p["hose_volume_m3"]
        beta = bl * (1 + self.r * 101325.0 / pr) / (1 + self.r * bl * 101325.0 / pr**2)
        return (vol + vh) / beta + vh / p["hose_bulk_modulus_pa"]

    def wearer(self, t: float, y: float, v: float, s: float) -> tuple[float, float]:
        lb = self.l
        w = v / rod_jacobians(knee_angle(y))[0]
        ramp = lb["resistance_ramp_s"]
        a = max(0.0, min(1.0, (t - lb["resistance_on_s"]) / ramp, (lb["resistance_off_s"] - t) / ramp))
        tau = -a * lb["resistance_torque_nm"] * w / math.hypot(w, lb["resistance_velocity_rad_s"])
        tau -= lb["reflex_gain_nm_s_per_rad"] * s
        drive = math.copysign(max(abs(w) - lb["reflex_threshold_rad_s"], 0.0), w)
        return tau, s + (1 - math.exp(-DT / lb["reflex_tau_s"])) * (drive - s)

    def rhs(self, t, z, u, tau_w):
        y, v, p1, p2, x = z
        p, lb = self.p, self.l
        s1, s2, ps, pt = p["area_bore_m2"], p["area_rod_m2"], p["supply_pressure_pa"], p["tank_pressure_pa"]
        if x >= 0:  # four lands: supply -> bore and rod -> tank, or bore -> tank and supply -> rod
            q1, q2 = self.k * x * phi(ps - p1, self.p_tr), self.k * x * phi(p2 - pt, self.p_tr)
        else:
            q1, q2 = self.k * x * phi(p1 - pt, self.p_tr), self.k * x * phi(ps - p2, self.p_tr)
        qi = p["internal_leak_coeff_m3_per_s_pa"] * (p1 - p2)
        dp1 = (q1 - s1 * v - qi) / self.capacitance(p["volume_bore_m3"] + s1 * y, p1)
        dp2 = (s2 * v - q2 + qi) / self.capacitance(p["volume_rod_m3"] - s2 * y, p2)
        fc, fb, vb = p["coulomb_friction_n"], p["breakaway_friction_n"], p["breakaway_velocity_m_s"]
        vst = math.sqrt(2) * vb
        friction = (
            p["friction_n_s_per_m"] * v
            + math.sqrt(2 * math.e) * (fb - fc) * math.exp(-((v / vst) ** 2)) * v / vst
            + fc * math.tanh(10 * v / vb)
        )
        th = knee_angle(y)
        j, dj = rod_jacobians(th)
        w = v / j
        tau = (
            lb["mass_kg"] * G * lb["com_distance_m"] * math.cos(th)
            + lb["passive_scale"] * passive_knee_nm(math.degrees(th), lb["hip_flexion_deg"])
            - lb["damping_nm_s_per_rad"] * w
            + tau_w
        )
        inertia = lb["inertia_kg_m2"]
        f_limb = -tau / j - inertia * dj * w * w / (j * j)
        dv = (p1 * s1 - p2 * s2 - friction - f_limb) / (p["mass_kg"] + inertia / (j * j))
        return [v, dv, dp1, dp2, (u - x) / self.tau_v]

    def run(self, x0, us) -> np.ndarray:
        """(y, v, P1, P2) after each period of the targets ``us``, from rest of the spool."""
        z = np.array([*x0, 0.0])
        s, out = 0.0, []
        atol = np.array([1e-13, 1e-11, 1e-4, 1e-4, 1e-9])
        for k, u in enumerate(us):
            t0 = k * DT
            tau_w, s = self.wearer(t0, z[0], z[1], s)
            sol = solve_ivp(self.rhs, (t0, t0 + DT), z, method="LSODA", rtol=1e-10, atol=atol, args=(u, tau_w))
            assert sol.success, sol.message
            z = sol.y[:, -1]
            out.append(z[:4].copy())
        return np.array(out)


VALVE_TAU = 1e-3


def drawn(tier: str, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A v1 tier's drawn (plant, limb) records of an episode."""
    env = ExoKneeEHAEnv(scenario=tier)
    env.reset(seed=seed)
    b = env._engine.b
    return b.plant[0].copy(), b.limb[0].copy()


def params_of(cls, record: np.ndarray, **changes):
    kw = {f: float(record[f]) for f in record.dtype.names}
    if "valve_model" in kw:
        kw["valve_model"] = VALVE_MODELS[int(kw["valve_model"])]
    return cls(**{**kw, **changes})


def open_loop(tier, actions, plant, limb, x0=None, n_substeps=2, seed=7):
    """The env on a pinned plant and limb: calm, no faults, perfect sensors, valve lag only; states per period."""
    env = ExoKneeEHAEnv(scenario=tier, n_substeps=n_substeps)  # unwrapped: stepping on after a termination
    opts = {
        "plant": plant, "limb": limb, "faults": FaultSchedule(), "disturbances": CALM, "sensing": SensingParams(),
        "actuation": ActuationParams(valve_tau_s=VALVE_TAU),
    }  # fmt: skip
    if x0 is not None:
        opts["initial_state"] = x0
    env.reset(seed=seed, options=opts)
    e = env._engine
    x_init, xs = states(e.b)[0], []
    for a in actions:
        env.step(np.array([a], dtype=np.float32))
        xs.append(states(e.b)[0])
    return e.b.plant[0].copy(), e.b.limb[0].copy(), x_init, np.array(xs)


@pytest.mark.parametrize("tier", ["realistic-v1", "harsh-v1"])
def test_env_agrees_with_an_independent_integrator_over_one_second(tier):
    """1 s open loop on a drawn v1 plant and wearer: the env's RK4 (2 substeps of 0.25 ms) against LSODA.

    The drawn plant's check valves are set to 10 kPa so that they stay shut (at the tier's 0.5 MPa
    the bore pressure of an extending rod sits just above it, (Ps + rho^2 (F/S2 + Pt)) / (1 + rho^3)
    = 0.56 MPa at no load, and a transient reaches it); the resistance window is moved into the
    second. Measured (seed 7): max |dy| 4.5e-9 m, |dv| 3.1e-7 m/s, |dP| 29 Pa (realistic-v1), 4.5e-9,
    2.0e-7, 16 Pa (harsh-v1): RK4's error, which jumps where the spool crosses 0 (the orifice law
    switches lands there: a kink in x) and drops 15-25x with 8 substeps. The reference itself:
    LSODA at rtol 1e-10 and Radau at rtol 1e-12 agree within 0.01 Pa (checked once; Radau takes 70 s).
    Tolerances: 3e-8 m, 2e-6 m/s, 150 Pa (about 5x the measured errors).
    """
    plant_rec, limb_rec = drawn(tier)
    plant = params_of(PlantParams, plant_rec, charge_pressure_pa=1e4)
    limb = params_of(LimbParams, limb_rec, resistance_on_s=0.3, resistance_off_s=0.9)
    assert plant.has_v1_effects and plant.supply_pressure_pa > 0 and limb.has_wearer_torque
    assert (limb.reflex_gain_nm_s_per_rad > 0) == (tier == "harsh-v1")
    k = np.arange(2000)
    actions = (-0.02 + 0.08 * np.sin(2 * np.pi * 2 * k * DT) + 0.024 * np.sin(2 * np.pi * 13 * k * DT + 1)).astype(
        np.float32
    )
    p_rec, l_rec, x_init, xs = open_loop(tier, actions, plant, limb)
    assert p_rec.tobytes() == plant.to_record().tobytes() and l_rec.tobytes() == limb.to_record().tobytes()
    # never at a stop or a valve (the reference has neither)
    assert np.all((xs[:, 0] > plant.stroke_min_m) & (xs[:, 0] < plant.stroke_max_m))
    assert np.all((xs[:, 2:] > plant.charge_pressure_pa) & (xs[:, 2:] < plant.relief_pressure_pa))
    zr = Reference(p_rec, l_rec, VALVE_TAU).run(x_init, U_MAX * actions.astype(np.float64))
    err = np.abs(xs - zr).max(axis=0)
    assert err[0] < 3e-8 and err[1] < 2e-6 and err[2] < 150 and err[3] < 150, err
    # and the motion is not trivial: centimetres, MPa, and the seal friction's and the wearer's ranges
    assert np.ptp(zr[:, 0]) > 0.015 and np.ptp(zr[:, 2]) > 2e6 and np.ptp(zr[:, 3]) > 4e6
    assert np.abs(zr[:, 1]).max() > 0.1 and np.mean(np.abs(zr[:, 1]) < 2 * plant.breakaway_velocity_m_s) > 0.01


# At a large opening the meter-in land's drop falls below p_tr while a chamber fills to Ps; there the
# orifice law is linear and stiff (lambda = K |x| / (sqrt(p_tr) C) = 3.0e4 /s at full opening on the rod
# side: h lambda = 7.5 for a 0.25 ms substep, past RK4's limit of 2.785). With a fixed 2 substeps a retract
# step a = -1 on realistic-v1 seed 7 was 0.76 MPa, 95 um and 8.4 mm/s off within 30 ms, and a stalled rod
# chamber settled 0.34 MPa short of Ps. The kernel now takes as many substeps as that stiffness needs
# (exo_gym.plant.orifice_substeps), so these cases pass at the env's default n_substeps = 2.


@pytest.mark.parametrize(
    ("a", "n_substeps"),
    [
        (0.4, 2),
        (-0.2, 2),
        (-0.4, 2),
        (1.0, 2),
        (-1.0, 2),
        (-1.0, 16),
    ],
)
def test_valve_step_from_rest_against_the_reference(a, n_substeps):
    """A step of the valve target from rest mid-stroke, 30 ms; tolerance 0.1 % of Ps and 1 um (k_c / 500)."""
    plant_rec, limb_rec = drawn("realistic-v1")
    plant = params_of(PlantParams, plant_rec, charge_pressure_pa=1e4)
    limb = params_of(LimbParams, limb_rec)
    actions = np.full(60, a, dtype=np.float32)
    x0 = (0.09, 0.0, 2e6 * plant.area_rod_m2 / plant.area_bore_m2, 2e6)
    p_rec, l_rec, x_init, xs = open_loop("realistic-v1", actions, plant, limb, x0=x0, n_substeps=n_substeps)
    assert np.all((xs[:, 0] > plant.stroke_min_m) & (xs[:, 0] < plant.stroke_max_m))
    assert np.all((xs[:, 2:] > plant.charge_pressure_pa) & (xs[:, 2:] < plant.relief_pressure_pa))
    zr = Reference(p_rec, l_rec, VALVE_TAU).run(x_init, U_MAX * actions.astype(np.float64))
    err = np.abs(xs - zr).max(axis=0)
    assert err[0] < 1e-6 and np.all(err[2:] < 1e-3 * plant.supply_pressure_pa), err


@pytest.mark.parametrize(
    ("a", "n_substeps"),
    [(-0.3, 2), (-1.0, 2), (-1.0, 8)],
)
def test_stalled_rod_chamber_rises_to_the_supply_pressure(a, n_substeps):
    plant_rec, limb_rec = drawn("realistic-v1")
    plant = params_of(PlantParams, plant_rec, internal_leak_coeff_m3_per_s_pa=0.0)
    x0 = (plant.stroke_min_m, 0.0, 0.6e6, 2e6)
    _, _, _, xs = open_loop(
        "realistic-v1", np.full(400, a, dtype=np.float32), plant, params_of(LimbParams, limb_rec), x0, n_substeps
    )
    assert np.all(xs[10:, 0] == plant.stroke_min_m)  # held at the stop (after lifting by < 1 um while the spool opens)
    assert np.abs(xs[:, 0] - plant.stroke_min_m).max() < 1e-6
    ps = plant.supply_pressure_pa
    assert np.all(xs[:, 3] < ps + 1.0)  # never above the supply
    assert abs(xs[-1, 3] - ps) < 1e3, ps - xs[-1, 3]


# --- 4. the front ends on the v1 tiers --------------------------------------------------------------------------------


# (gymnasium's and SB3's env checkers, and vector env = single env with autoresets, run on the v1 IDs with the
# v0 tiers in tests/exo_gym/test_realism.py)


# --- the second-order valve ------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _valve2(s, u0, r0, target, wn, zeta):  # pragma: no cover - compiled
    return valve_opening2(s, u0, r0, target, wn, zeta)


@pytest.mark.parametrize(
    ("u0", "r0", "target", "wn", "zeta"),
    [(0.0, 0.0, 200.0, 628.0, 0.7), (150.0, -4e4, -300.0, 1571.0, 0.5), (-50.0, 2e5, 10.0, 900.0, 0.95)],
)
def test_second_order_valve_against_its_ode(u0, r0, target, wn, zeta):
    """x'' + 2 zeta wn x' + wn^2 (x - target) = 0 from (u0, r0): the closed form against LSODA over 5 ms."""
    ts = np.linspace(0.0, 5e-3, 21)
    ref = solve_ivp(
        lambda t, z: [z[1], -2 * zeta * wn * z[1] - wn * wn * (z[0] - target)], (0.0, ts[-1]), [u0, r0],
        t_eval=ts, method="LSODA", rtol=1e-12, atol=1e-9,
    )  # fmt: skip
    got = np.array([_valve2(t, u0, r0, target, wn, zeta) for t in ts])
    scale = max(abs(u0), abs(target), abs(r0) / wn)
    assert np.abs(got[:, 0] - ref.y[0]).max() < 1e-7 * scale
    assert np.abs(got[:, 1] - ref.y[1]).max() < 1e-7 * scale * wn


def test_second_order_valve_in_the_env_overshoots_as_its_damping_says():
    """A held command from rest: the reported opening follows u (1 - e^(-a t)(cos bt + a/b sin bt)), peak 1 + e^(-pi zeta/sqrt(1-zeta^2))."""
    wn, zeta, a = 628.0, 0.5, 0.25
    env = ExoKneeEHAEnv(scenario="realistic-v1")
    env.reset(seed=3, options={
        "actuation": ActuationParams(valve_natural_frequency_rad_s=wn, valve_damping_ratio=zeta),
        "faults": FaultSchedule(), "sensing": SensingParams(),
    })  # fmt: skip
    opening = []
    for _ in range(40):
        _, _, te, tr, info = env.step(np.array([a], dtype=np.float32))
        assert not (te or tr)
        opening.append(info["valve_opening"])
    u = a * env.config.u_max
    t = DT * np.arange(1, 41)
    al, b = zeta * wn, wn * math.sqrt(1 - zeta * zeta)
    want = u * (1 - np.exp(-al * t) * (np.cos(b * t) + al / b * np.sin(b * t)))
    assert np.abs(np.array(opening) - want).max() < 1e-9 * u
    assert max(opening) == pytest.approx(u * (1 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))), rel=2e-2)


def test_a_tier_with_second_order_ranges_draws_them_and_the_v1_tiers_keep_the_first_order_lag():
    tc = replace(
        TIERS["realistic-v1"], valve_tau_s=(0.0, 0.0), valve_natural_frequency_rad_s=(628.0, 1571.0),
        valve_damping_ratio=(0.5, 0.8),
    )  # fmt: skip
    for tier, config, second in (("realistic-v1", tc, True), ("realistic-v1", None, False), ("harsh-v1", None, False)):
        env = gym.make("exo_gym/ExoKneeEHA-v0", scenario=tier, tier_config=config)
        for seed in range(5):
            env.reset(seed=seed)
            act = env.unwrapped._engine.b.act[0]
            if second:
                assert 628.0 <= act["valve_natural_frequency_rad_s"] <= 1571.0 and act["valve_tau_s"] == 0.0
                assert 0.5 <= act["valve_damping_ratio"] <= 0.8
            else:
                assert act["valve_natural_frequency_rad_s"] == 0.0 and act["valve_tau_s"] > 0.0


def test_a_second_order_valve_takes_no_first_order_lag_or_slew():
    with pytest.raises(ValueError, match="second-order valve"):
        ActuationParams(valve_natural_frequency_rad_s=628.0, valve_tau_s=1e-3)
    with pytest.raises(ValueError, match="valve_damping_ratio"):
        ActuationParams(valve_natural_frequency_rad_s=628.0, valve_damping_ratio=1.0)
    with pytest.raises(ValueError, match="second-order valve"):
        TierConfig(valve_natural_frequency_rad_s=(600.0, 900.0))  # the default first-order lag is still drawn


# --- harsh-v2: harsh-v1 with shorter stuck-valve windows -------------------------------------------------------------


def test_harsh_v2_is_harsh_v1_with_stuck_valve_windows_of_at_most_50_ms():
    """Same seed: every record of a harsh-v1 episode without a stuck valve is identical; a stuck window is shorter."""
    v1, v2 = gym.make("exo_gym/ExoKneeEHA-Harsh-v1"), gym.make("exo_gym/ExoKneeEHA-Harsh-v2")
    assert v2.unwrapped.config.is_v1 and v2.unwrapped.config.tier_name == "harsh-v2"
    with_stuck = without = 0
    for seed in range(1000, 1030):
        v1.reset(seed=seed)
        v2.reset(seed=seed)
        b1, b2 = v1.unwrapped._engine.b, v2.unwrapped._engine.b
        w1, w2 = b1.faults[0]["valve_stuck"], b2.faults[0]["valve_stuck"]
        on = np.isfinite(w1[:, 0])
        assert np.array_equal(on, np.isfinite(w2[:, 0]))  # the same windows exist ...
        if on.any():
            with_stuck += 1
            assert np.array_equal(w1[on, 0], w2[on, 0])  # ... with the same onsets
            d1, d2 = w1[on, 1] - w1[on, 0], w2[on, 1] - w2[on, 0]
            assert np.all(d2 <= 0.05 + 1e-12) and np.all(d2 >= 0.01) and np.all(d2 <= d1)
        else:
            without += 1
            for name in ("plant", "act", "limb", "sig", "faults", "state", "keys"):
                assert getattr(b1, name).tobytes() == getattr(b2, name).tobytes(), name
    assert with_stuck > 5 and without > 5
