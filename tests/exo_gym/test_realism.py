"""The realistic chain (valve, delay, sensors, limb, new faults) and the tiers.

Each element is checked against an independent statement of what it should do (an
analytic response, a hand computation, a replica of a documented filter) or against
the same run without it; the tiers against their configured ranges and the
determinism contracts of the ideal scenarios.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numba as nb
import numpy as np
import pytest
from engine_helpers import make_engine, same, single_trajectory, states, vector_trajectory
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import exo_gym
from exo_gym.config import EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES
from exo_gym.env import ExoKneeEHAEnv
from exo_gym.faults import FAULT_KINDS, N_WINDOWS, SENSOR_CHANNELS, SENSOR_MODES, FaultSchedule, FaultWindow
from exo_gym.geometry import rod_from_angle
from exo_gym.params import MAX_INPUT_DELAY_STEPS, ActuationParams, LimbParams, PlantParams, SensingParams
from exo_gym.plant import dead_band, limb_load, valve_opening
from exo_gym.scenarios import TIERS
from exo_gym.signals import Signal

DT = 5e-4
U_MAX = 800.0
PP = PlantParams()
CALM = {name: Signal() for name in DISTURBANCE_NAMES}
#: Rod at rest mid-stroke, pressure forces balanced (no load once the disturbances are calm).
REST = (0.09, 0.0, 4e6 * PP.area_rod_m2 / PP.area_bore_m2, 4e6)
TIER_IDS = (exo_gym.REALISTIC_ENV_ID, exo_gym.HARSH_ENV_ID, exo_gym.REALISTIC_V1_ENV_ID, exo_gym.HARSH_V1_ENV_ID)
CHANNEL_COLUMN = {"position": 0, "pressure_bore": 2, "pressure_rod": 3}  # in the sensed (y, v, P1, P2)
MODE_BIT = {"bias": 1, "drift": 2, "freeze": 4, "dropout": 8}


def run(actions, *, x0=REST, faults=None, sensing=None, actuation=None, limb=None, plant=None, seed=0):
    """The paper scenario with calm disturbances on the chain path; record every step.

    Row 0 is the reset, row k the step that ends at t = k dt (it started at (k - 1) dt).
    Returns the info entries as arrays, the sensed (y, v, P1, P2) as ``meas``, the true
    state as ``x`` and the rewards.
    """
    env = ExoKneeEHAEnv(scenario="paper")  # unwrapped: stepping on after a termination is allowed
    opts = {"faults": faults or FaultSchedule(), "disturbances": CALM, "sensing": sensing or SensingParams()}
    for name, v in (("actuation", actuation), ("limb", limb), ("plant", plant), ("initial_state", x0)):
        if v is not None:
            opts[name] = v
    e = env._engine
    _, info = env.reset(seed=seed, options=opts)
    assert e.b.state["chain"][0] == 1.0
    infos, meas, xs, rewards = [info], [e.b.meas[0].copy()], [states(e.b)[0]], [0.0]
    for a in actions:
        _, r, _, _, info = env.step(np.array([a], dtype=np.float32))
        infos.append(info)
        meas.append(e.b.meas[0].copy())
        xs.append(states(e.b)[0])
        rewards.append(r)
    out = {key: np.array([i[key] for i in infos]) for key in infos[0]}
    out.update(meas=np.array(meas), x=np.array(xs), reward=np.array(rewards))
    return out


def sine_actions(n, amplitude=0.02, hz=20.0):
    k = np.arange(n)
    return (amplitude * np.sin(2 * np.pi * hz * k * DT)).astype(np.float32).astype(np.float64)


# --- the identity chain is the ideal kernel -------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["random", "paper"])
@pytest.mark.parametrize("seed", [0, 7])
def test_identity_chain_reproduces_the_ideal_kernel(scenario, seed):
    """The chain with identity parameters is the ideal plant: the same to the last bits of the loads.

    The two paths differ only in how they evaluate the load signals' sinusoids (the ideal
    integrator rotates them, the chain calls ``sin`` at each stage time; about 1e-13 of their
    amplitude): every step ends the same way, the positions agree to 1e-10 m.
    """
    identity = {"actuation": ActuationParams(), "sensing": SensingParams(), "limb": LimbParams()}
    chain, ideal = ExoKneeEHAEnv(scenario=scenario), ExoKneeEHAEnv(scenario=scenario)
    obs_c, info_c = chain.reset(seed=seed, options=identity)
    obs_i, info_i = ideal.reset(seed=seed)
    assert chain._engine.b.state["chain"][0] == 1.0 and ideal._engine.b.state["chain"][0] == 0.0
    assert obs_c.tobytes() == obs_i.tobytes() and info_c == info_i
    rng = np.random.default_rng(seed)
    worst_y = 0.0
    for k in range(1500):
        a = rng.uniform(-0.06, 0.06, 1).astype(np.float32)
        oc, rc, tc, _, ic = chain.step(a)
        oi, ri, ti, _, ii = ideal.step(a)
        np.testing.assert_allclose(oc, oi, rtol=0, atol=1e-6, err_msg=str(k))
        assert tc == ti and rc == pytest.approx(ri, abs=1e-9), k
        for key in ic:
            if isinstance(ic[key], float):
                assert ic[key] == pytest.approx(ii[key], rel=1e-7, abs=1e-10), (k, key)
            else:
                assert ic[key] == ii[key], (k, key)
        worst_y = max(worst_y, abs(ic["y_p"] - ii["y_p"]))
    assert worst_y <= 1e-10
    np.testing.assert_allclose(states(chain._engine.b), states(ideal._engine.b), rtol=1e-9, atol=1e-10)


# --- valve: lag, slew limit, dead band --------------------------------------------------------------------------------


def test_valve_opening_is_the_exact_first_order_lag():
    tau, u0, target = 2e-3, -3.0, 11.0
    for s in np.linspace(0.0, 0.02, 41):
        assert valve_opening(s, u0, target, tau, 0.0) == pytest.approx(
            target - (target - u0) * math.exp(-s / tau), abs=1e-12
        )
    # exact, so it composes: two half periods are one period
    half = valve_opening(2.5e-4, u0, target, tau, 0.0)
    assert valve_opening(2.5e-4, half, target, tau, 0.0) == pytest.approx(
        valve_opening(5e-4, u0, target, tau, 0.0), abs=1e-12
    )
    assert valve_opening(0.01, 4.0, 4.0, tau, 0.0) == 4.0
    assert valve_opening(1e-4, u0, target, 0.0, 0.0) == target  # both zero: the identity


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_valve_slew_limit_is_a_ramp_and_joins_the_lag_smoothly(sign):
    rate = 8e4  # valve units / s
    u0, target = 0.0, sign * 400.0
    for s in np.linspace(0.0, 0.01, 101):  # pure slew: a ramp, then the target
        expected = sign * min(rate * s, 400.0)
        assert valve_opening(s, u0, target, 0.0, rate) == pytest.approx(expected, abs=1e-9)
    tau = 1e-3
    s1 = (400.0 - rate * tau) / rate  # slew until the lag's own slope falls below the limit
    ss = np.linspace(0.0, 0.02, 4001)
    x = np.array([valve_opening(s, u0, target, tau, rate) for s in ss])
    slope = np.diff(x) / np.diff(ss)
    assert np.all(np.abs(slope) <= rate * (1 + 1e-9))
    ramp = ss <= s1
    assert np.allclose(x[ramp], sign * rate * ss[ramp], rtol=0, atol=1e-9)
    after = ss > s1
    assert np.allclose(x[after], target - sign * rate * tau * np.exp(-(ss[after] - s1) / tau), rtol=0, atol=1e-9)
    assert valve_opening(s1, u0, target, tau, rate) == pytest.approx(sign * (400.0 - rate * tau), abs=1e-9)
    # a small step is not slew-limited: the plain lag
    assert valve_opening(3e-4, 0.0, sign * 10.0, tau, rate) == pytest.approx(
        sign * 10.0 * (1 - math.exp(-0.3)), abs=1e-12
    )


@pytest.mark.parametrize("delay", [0, 3])
def test_valve_lag_step_response_end_to_end(delay):
    tau, a = 2e-3, 0.01
    r = run(np.full(60, a), actuation=ActuationParams(valve_tau_s=tau, input_delay_steps=delay))
    u = float(np.float32(a)) * U_MAX
    k = np.arange(61)
    expected = np.where(k >= delay, u * (1 - np.exp(-np.maximum(k - delay, 0) * DT / tau)), 0.0)
    assert np.allclose(r["valve_opening"], expected, rtol=1e-9, atol=1e-12)
    assert np.array_equal(r["u"][1:], np.where(k[1:] > delay, u, 0.0))  # the target the spool follows
    assert r["valve_opening"][-1] > 0.99 * u and r["valve_opening"][5 + delay] < 0.8 * u  # it really lags


def test_valve_slew_limit_end_to_end_ramps_up_and_down():
    act = ActuationParams(valve_rate_limit_fs_per_s=100.0)  # 100 full scales / s = 40 units per period
    actions = np.r_[np.full(15, 0.5), np.full(25, -0.5)]
    r = run(actions, actuation=act)
    step = 100.0 * U_MAX * DT
    k = np.arange(41)
    up = np.minimum(step * k, 400.0)
    down = np.maximum(400.0 - step * (k - 15), -400.0)
    expected = np.where(k <= 15, up, down)
    assert np.allclose(r["valve_opening"], expected, rtol=0, atol=1e-9)
    assert r["valve_opening"][10] == pytest.approx(400.0) and r["valve_opening"][35] == pytest.approx(-400.0)


def test_dead_band_function():
    assert dead_band(5.0, 0.0) == 5.0
    assert dead_band(5.0, 8.0) == 0.0 and dead_band(-8.0, 8.0) == 0.0
    assert dead_band(20.0, 8.0) == 12.0 and dead_band(-20.0, 8.0) == -12.0
    xs = np.linspace(-50, 50, 1001)
    ys = np.array([dead_band(x, 8.0) for x in xs])
    assert np.all(np.diff(ys) >= 0) and np.all(np.abs(ys) <= np.abs(xs))


@pytest.mark.parametrize(("a", "y0"), [(0.05, 0.06), (-0.03, 0.12)], ids=["extending", "retracting"])
def test_dead_band_end_to_end(a, y0):
    """Inside the band the rod does not move; outside, flow continuity with the shifted opening."""
    width = 0.01 * U_MAX
    act = ActuationParams(valve_deadband_frac=0.01)
    x0 = (y0, 0.0, 4e6 * PP.area_rod_m2 / PP.area_bore_m2, 4e6)
    inside = run(np.full(400, 0.9 * width / U_MAX * np.sign(a)), actuation=act, x0=x0)
    assert np.abs(inside["x"][:, 0] - y0).max() < 1e-12 and np.abs(inside["x"][:, 1]).max() < 1e-10
    control = run(np.full(400, 0.9 * width / U_MAX * np.sign(a)), x0=x0)  # without the band it moves
    assert np.abs(control["x"][-1, 0] - y0) > 1e-4
    r = run(np.full(800, a), actuation=act, x0=x0)
    u = float(np.float32(a)) * U_MAX
    area = PP.area_bore_m2 if u > 0 else PP.area_rod_m2
    v_expected = PP.valve_gain_m3_per_s * (u - math.copysign(width, u)) / area
    assert np.allclose(r["x"][-200:, 1], v_expected, rtol=2e-3)
    assert not r["hit_stop"].any()


# --- command delay --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0, 1, 4, MAX_INPUT_DELAY_STEPS])
def test_command_delay_shifts_the_applied_input_by_whole_periods(delay):
    rng = np.random.default_rng(delay)
    actions = rng.uniform(-0.03, 0.03, 80).astype(np.float32).astype(np.float64)
    r = run(actions, actuation=ActuationParams(input_delay_steps=delay))
    u_cmd = r["u_cmd"][1:]
    assert np.array_equal(u_cmd, actions * U_MAX)  # the actions are float32 values already
    expected = np.r_[np.zeros(delay), u_cmd[: len(u_cmd) - delay]]
    assert np.array_equal(r["u"][1:], expected)
    # and the plant sees exactly the undelayed run fed with the shifted commands
    shifted = run(np.r_[np.zeros(delay), actions[: len(actions) - delay]])
    assert same(r["x"], shifted["x"])


# --- sensing: noise, quantisation, offsets, velocity estimate, delay --------------------------------------------------


def test_position_noise_statistics():
    n, sigma = 4000, 2e-6
    r = run(sine_actions(n), sensing=SensingParams(position_noise_m=sigma))
    err = r["y_p_measured"][1:] - r["y_p"][1:]
    assert abs(err.mean()) < 4 * sigma / math.sqrt(n)
    assert err.std() == pytest.approx(sigma, rel=0.05)
    assert abs(np.mean(np.abs(err) <= sigma) - 0.6827) < 0.03  # Gaussian
    rho = np.corrcoef(err[:-1], err[1:])[0, 1]
    assert abs(rho) < 4 / math.sqrt(n)  # independent per sample
    # an offset shifts the mean and leaves the spread
    r2 = run(sine_actions(n), sensing=SensingParams(position_noise_m=sigma, position_offset_m=3e-5))
    err2 = r2["y_p_measured"][1:] - r2["y_p"][1:]
    assert abs(err2.mean() - 3e-5) < 4 * sigma / math.sqrt(n)
    assert err2.std() == pytest.approx(sigma, rel=0.05)
    assert same(r["x"], r2["x"])  # sensing never touches the plant


@pytest.mark.parametrize("offset", [0.0, 1.3e-5])
def test_position_quantisation_without_noise(offset):
    q = 1e-5
    r = run(
        sine_actions(2000, amplitude=0.05, hz=5.0),
        sensing=SensingParams(position_resolution_m=q, position_offset_m=offset),
    )
    m, y = r["y_p_measured"], r["y_p"]
    steps = m / q
    assert np.abs(steps - np.round(steps)).max() < 1e-6  # on the grid
    assert np.abs(m - (y + offset)).max() <= q / 2 * (1 + 1e-9)  # rounded to the nearest level
    assert len(np.unique(np.round(steps))) > 50  # the rod crossed many levels
    assert np.array_equal(r["meas"][:, 0], m)


def test_pressure_noise_and_offsets():
    n, sigma = 4000, 1e4
    sen = SensingParams(pressure_noise_pa=sigma, pressure_offset_bore_pa=5e4, pressure_offset_rod_pa=-3e4)
    r = run(sine_actions(n), sensing=sen)
    e1 = r["meas"][1:, 2] - r["x"][1:, 2]
    e2 = r["meas"][1:, 3] - r["x"][1:, 3]
    for err, off in ((e1, 5e4), (e2, -3e4)):
        assert abs(err.mean() - off) < 4 * sigma / math.sqrt(n)
        assert err.std() == pytest.approx(sigma, rel=0.05)
    assert abs(np.corrcoef(e1, e2)[0, 1]) < 4 / math.sqrt(n)  # independent channels
    assert np.array_equal(r["meas"][:, 0], r["x"][:, 0]) and np.array_equal(r["meas"][:, 1], r["x"][:, 1])


def test_velocity_estimate_is_a_low_pass_of_the_backward_difference():
    """Replica of the documented filter on the recorded positions, and the analytic lag on a ramp."""
    fc = 80.0
    r = run(np.full(600, 0.03), sensing=SensingParams(velocity_filter_hz=fc))
    alpha = 1.0 - math.exp(-2 * math.pi * fc * DT)
    y = r["x"][:, 0]
    v_est = np.empty_like(y)
    v_est[0] = r["x"][0, 1]
    for k in range(1, len(y)):
        v_est[k] = v_est[k - 1] + alpha * ((y[k] - y[k - 1]) / DT - v_est[k - 1])
    assert np.allclose(r["meas"][:, 1], v_est, rtol=1e-9, atol=1e-12)
    true_v = r["x"][:, 1]
    assert (r["meas"][1:5, 1] < true_v[1:5]).all()  # it lags the rod accelerating from rest
    assert r["meas"][-1, 1] == pytest.approx(true_v[-1], rel=1e-3)  # and settles on the steady velocity


def test_velocity_estimate_lag_on_a_known_ramp():
    """A rod at rest read through a drifting position sensor: a ramp of slope s in the reading.

    The estimate's step response is the first-order lag ``s (1 - exp(-2 pi f_c (t - t_on)))``.
    """
    fc, slope = 50.0, 1e-3
    on, off = 20 * DT, 400 * DT
    faults = FaultSchedule(position_drift=(FaultWindow(on, off, slope),))
    r = run(np.zeros(420), faults=faults, sensing=SensingParams(velocity_filter_hz=fc))
    t = r["t"]
    inside = (t >= on) & (t <= off)
    expected = slope * (1 - np.exp(-2 * math.pi * fc * (t[inside] - on)))
    assert np.allclose(r["meas"][inside, 1], expected, rtol=1e-6, atol=1e-9)
    assert np.abs(r["meas"][t < on, 1]).max() < 1e-8
    assert np.abs(r["x"][:, 1]).max() < 1e-10  # the rod itself never moved


@pytest.mark.parametrize("delay", [1, 3])
def test_observation_delay_shifts_every_reading(delay):
    r = run(sine_actions(60), sensing=SensingParams(observation_delay_steps=delay))
    ideal = run(sine_actions(60))
    assert same(r["x"], ideal["x"])
    expected = np.r_[np.repeat(ideal["meas"][:1], delay, axis=0), ideal["meas"][: 61 - delay]]
    assert np.array_equal(r["meas"], expected)


# --- faults of the chain ---------------------------------------------------------------------------------------------

_SENSOR_VALUES = {"position": {"bias": 1e-4, "drift": 2e-2}, "pressure": {"bias": 2e5, "drift": 5e6}}


@pytest.mark.parametrize("mode", SENSOR_MODES)
@pytest.mark.parametrize("channel", SENSOR_CHANNELS)
def test_sensor_fault_appears_exactly_in_its_window(channel, mode):
    on, off = 20 * DT, 60 * DT  # on the grid: the closed window holds 41 readings
    value = _SENSOR_VALUES["position" if channel == "position" else "pressure"].get(mode, 0.0)
    faults = FaultSchedule(**{f"{channel}_{mode}": (FaultWindow(on, off, value),)})
    actions = sine_actions(100, amplitude=0.03)
    r = run(actions, faults=faults)
    clean = run(actions)
    assert same(r["x"], clean["x"])  # a sensor fault never touches the plant
    t = r["t"]
    active = (t >= on) & (t <= off)
    assert active.sum() == 41
    for ch in SENSOR_CHANNELS:
        label = r[f"sensor_fault_{ch}"]
        assert np.array_equal(label, np.where(active, MODE_BIT[mode], 0) if ch == channel else np.zeros_like(label))
    col = CHANNEL_COLUMN[channel]
    got, ref = r["meas"][:, col], clean["meas"][:, col]
    assert np.array_equal(got[~active], ref[~active])
    scale = np.abs(ref).max()
    if mode == "bias":
        assert np.allclose(got[active], ref[active] + value, rtol=0, atol=1e-14 * scale)
    elif mode == "drift":
        assert np.allclose(got[active], ref[active] + value * (t[active] - on), rtol=0, atol=1e-14 * scale)
        assert abs(got[active][-1] - ref[active][-1]) > 0.9 * value * (off - on)
    elif mode == "freeze":
        assert np.all(got[active] == ref[active][0])
        assert np.ptp(ref[active]) > 0  # the true reading moved meanwhile
    else:
        assert np.all(got[active] == 0.0)
    others = [c for c in range(4) if c != col and not (col == 0 and c == 1)]  # velocity is true (no filter)
    assert np.array_equal(r["meas"][:, others], clean["meas"][:, others])


def test_valve_stuck_holds_the_opening_over_its_window():
    act = ActuationParams(valve_tau_s=1e-3)
    on, off = 40 * DT, 80 * DT
    actions = sine_actions(150, amplitude=0.05)
    r = run(actions, actuation=act, faults=FaultSchedule(valve_stuck=(FaultWindow(on, off, 0.0),)))
    ref = run(actions, actuation=act)
    t0 = np.r_[np.nan, np.arange(150) * DT]  # start of the step of each row
    stuck = (t0 >= on) & (t0 <= off)
    assert stuck.sum() == 41 and np.array_equal(r["fault_valve_stuck"], stuck)
    first = np.flatnonzero(stuck)[0]
    before = np.arange(len(t0)) < first
    assert np.array_equal(r["valve_opening"][before], ref["valve_opening"][before])
    assert same(r["x"][before], ref["x"][before])
    held = r["valve_opening"][first - 1]
    assert np.all(r["valve_opening"][stuck] == held)
    assert np.ptp(ref["valve_opening"][stuck]) > 1.0  # the free spool moved meanwhile
    last = np.flatnonzero(stuck)[-1]
    assert r["valve_opening"][last + 1] != held  # and it follows again
    assert not np.allclose(r["x"][last:, 0], ref["x"][last:, 0], rtol=0, atol=1e-9)


def test_leak_growth_ramps_linearly_then_stays():
    on, off, value = 20 * DT, 60 * DT, 2e-12
    r = run(np.zeros(120), faults=FaultSchedule(leak_growth=(FaultWindow(on, off, value),)))
    ref = run(np.zeros(120))
    t0 = np.r_[0.0, np.arange(120) * DT]  # the reset row reports no growth
    expected = np.where(t0 >= on, value * np.minimum(1.0, (t0 - on) / (off - on)), 0.0)
    expected[0] = 0.0
    assert np.allclose(r["fault_leak_growth"], expected, rtol=1e-12, atol=0)
    assert np.all(r["fault_leak_growth"][t0 >= off] == value)
    grow = np.flatnonzero(t0 > on)[0]
    assert same(r["x"][:grow], ref["x"][:grow])
    assert np.abs(r["x"][-1, 2:] - ref["x"][-1, 2:]).max() > 1.0  # the leak moves the pressures [Pa]


def test_full_leak_growth_equals_a_leakier_plant():
    value = 1e-12
    actions = sine_actions(200)
    grown = run(actions, faults=FaultSchedule(leak_growth=(FaultWindow(0.0, 0.0, value),)))
    leaky = run(actions, plant=PlantParams(internal_leak_coeff_m3_per_s_pa=value))
    assert same(grown["x"], leaky["x"])


# --- the limb ---------------------------------------------------------------------------------------------------------


@nb.njit(cache=False)
def _limb_load(y, v, limb, cfg):  # pragma: no cover - compiled
    return limb_load(y, v, limb[0], cfg[0])


def _riener_edrich_knee_nm(knee_deg, hip_deg, ankle_deg=0.0):
    """Passive elastic knee moment of Riener & Edrich (1999), Eq. for M_K, angles in degrees."""
    return (
        math.exp(1.800 - 0.0352 * knee_deg - 0.0460 * ankle_deg + 0.0217 * hip_deg)
        - math.exp(-3.971 + 0.0495 * knee_deg - 0.0004 * ankle_deg - 0.0128 * hip_deg)
        - 4.820
        + math.exp(2.220 - 0.150 * knee_deg)
    )


@pytest.mark.parametrize("theta_deg", [60.0, 90.0, 120.0])
def test_limb_load_matches_a_hand_computed_torque(theta_deg):
    g = 9.80665
    mass, r_com, damping, hip = 4.2, 0.25, 1.5, 80.0
    cfg = EnvConfig().kernel_record()
    theta = math.radians(theta_deg)
    h = 1e-5
    y = float(rod_from_angle(theta))
    jac = float(rod_from_angle(theta + h) - rod_from_angle(theta - h)) / (2 * h)
    h2 = 1e-3
    djac = float(rod_from_angle(theta + h2) - 2 * rod_from_angle(theta) + rod_from_angle(theta - h2)) / h2**2
    for v in (0.0, 0.03, -0.05):
        dtheta = v / jac
        tau = mass * g * r_com * math.cos(theta) + _riener_edrich_knee_nm(theta_deg, hip) - damping * dtheta
        no_inertia = LimbParams(
            mass_kg=mass, com_distance_m=r_com, damping_nm_s_per_rad=damping, passive_scale=1.0, hip_flexion_deg=hip
        )
        rec = np.zeros(1, dtype=no_inertia.to_record().dtype)
        rec[0] = no_inertia.to_record()
        force, m_refl = _limb_load(y, v, rec, cfg)
        assert m_refl == 0.0
        assert force == pytest.approx(-tau / jac, rel=1e-7)
        inertia = 0.35
        rec["inertia_kg_m2"] = inertia
        force_i, m_refl_i = _limb_load(y, v, rec, cfg)
        assert m_refl_i == pytest.approx(inertia / jac**2, rel=1e-7)
        assert force_i == pytest.approx(-tau / jac - inertia * djac * dtheta**2 / jac**2, rel=1e-6)
    # the gravity term changes sign across the vertical shank
    grav = LimbParams(mass_kg=mass, com_distance_m=r_com)
    rec = np.zeros(1, dtype=grav.to_record().dtype)
    rec[0] = grav.to_record()
    f_grav = _limb_load(y, 0.0, rec, cfg)[0]
    assert f_grav == pytest.approx(-mass * g * r_com * math.cos(theta) / jac, rel=1e-7, abs=1e-9)


def test_limb_pinned_by_option_loads_the_rod():
    limb = LimbParams(mass_kg=4.2, com_distance_m=0.25, inertia_kg_m2=0.1, damping_nm_s_per_rad=1.0, passive_scale=1.0)
    loaded = run(np.zeros(200), limb=limb)
    free = run(np.zeros(200))
    assert np.abs(free["x"][:, 0] - REST[0]).max() < 1e-12
    assert np.abs(loaded["x"][-1, 0] - REST[0]) > 1e-6  # the unbalanced limb moves the resting rod


# --- the tiers through the public API -------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", TIER_IDS)
def test_gymnasium_and_sb3_env_checkers_pass_for_the_tiers(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Gymnasium tells a v0 or v1 user that a later version exists; each is kept on purpose (its numbers stay reproducible)
        warnings.filterwarnings(
            "ignore", message=".*is out of date.*upgrading to version `v[12]`", category=DeprecationWarning
        )
        env = gym.make(env_id)
        gym_check_env(env.unwrapped)
        sb3_check_env(env)
        env.close()


@pytest.mark.parametrize("env_id", TIER_IDS)
def test_vector_sub_env_matches_single_env_on_the_tiers(env_id):
    n_envs, steps = 3, 300
    actions = np.random.default_rng(2).uniform(-1, 1, (steps, n_envs, 1)).astype(np.float32)
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", max_episode_steps=120)
    assert venv.unwrapped.config.scenario == gym.spec(env_id).kwargs["scenario"]
    vec = vector_trajectory(venv, 40, actions)
    assert vec["term"].sum() + vec["trunc"].sum() > n_envs, "episodes should end (autoreset exercised)"
    for i in range(n_envs):
        single = single_trajectory(40 + i, actions[:, i], env_id=env_id, max_episode_steps=120)
        for key in vec:
            diff = np.flatnonzero((vec[key][:, i] != single[key]).reshape(len(single[key]), -1).any(axis=1))
            ends = {
                "vector ends": np.flatnonzero(vec["term"][:, i] | vec["trunc"][:, i]),
                "single ends": np.flatnonzero(single["term"] | single["trunc"]),
                "vector terms": np.flatnonzero(vec["term"][:, i]),
            }
            assert diff.size == 0, (i, key, diff[:5], vec[key][diff[:5], i], single[key][diff[:5]], ends)


@pytest.mark.parametrize(
    ("env_id", "scenario"),
    [(exo_gym.REALISTIC_ENV_ID, None), (exo_gym.HARSH_ENV_ID, None), (exo_gym.ENV_ID, "paper-harsh")],
)
def test_same_seed_same_trajectory_on_the_tiers(env_id, scenario):
    kwargs = {} if scenario is None else {"scenario": scenario}
    actions = np.random.default_rng(4).uniform(-1, 1, (500, 1)).astype(np.float32)

    def rollout():
        env = gym.make(env_id, **kwargs)
        obs, info = env.reset(seed=42)
        rec = [(obs.tobytes(), info)]
        for a in actions:
            obs, r, te, tr, info = env.step(a)
            rec.append((obs.tobytes(), r, te, tr, info))
            if te or tr:
                obs, info = env.reset()
                rec.append((obs.tobytes(), info))
        return rec

    r1, r2 = rollout(), rollout()
    assert len(r1) > len(actions) + 2  # several episodes
    assert r1 == r2


def _within(values, lo_hi, rel=1e-12):
    lo, hi = lo_hi
    tol = rel * max(abs(lo), abs(hi))
    return bool(np.all(np.asarray(values) >= lo - tol) and np.all(np.asarray(values) <= hi + tol))


def _windows(f, kind):
    w = f[kind]
    return w[np.isfinite(w[:, 0])]


@pytest.mark.parametrize("tier", ["realistic", "harsh"])
def test_tier_draws_lie_within_the_tier_config(tier):
    tc = TIERS[tier]
    n = 200
    b = make_engine(n, keys=np.arange(1, n + 1, dtype=np.uint64) * np.uint64(0x9E3779B1), scenario=tier).b
    assert (b.state["chain"] == 1.0).all()
    act, sen, limb = b.act, b.sen, b.limb
    for name in ("valve_tau_s", "valve_rate_limit_fs_per_s", "valve_deadband_frac"):
        assert _within(act[name], getattr(tc, name)), name
    delays = act["input_delay_steps"]
    assert np.array_equal(delays, np.round(delays)) and set(delays) == set(
        range(tc.input_delay_steps[0], tc.input_delay_steps[1] + 1)
    )
    for name in (
        "position_resolution_m",
        "position_noise_m",
        "position_offset_m",
        "velocity_filter_hz",
        "pressure_noise_pa",
    ):
        assert _within(sen[name], getattr(tc, name)), name
    for name in ("pressure_offset_bore_pa", "pressure_offset_rod_pa"):
        assert _within(sen[name], tc.pressure_offset_pa), name
    assert not np.array_equal(sen["pressure_offset_bore_pa"], sen["pressure_offset_rod_pa"])
    obs_delays = sen["observation_delay_steps"]
    assert set(obs_delays) == set(range(tc.observation_delay_steps[0], tc.observation_delay_steps[1] + 1))
    # the limb from the body: mass fraction of the body, centre of mass and gyration along the shank
    lo = lambda r: r[0]  # noqa: E731
    hi = lambda r: r[1]  # noqa: E731
    assert _within(
        limb["mass_kg"],
        (lo(tc.limb_mass_fraction) * lo(tc.body_mass_kg), hi(tc.limb_mass_fraction) * hi(tc.body_mass_kg)),
    )
    shank = (lo(tc.limb_length_fraction) * lo(tc.body_height_m), hi(tc.limb_length_fraction) * hi(tc.body_height_m))
    assert _within(limb["com_distance_m"], (lo(tc.limb_com_fraction) * shank[0], hi(tc.limb_com_fraction) * shank[1]))
    gyration = np.sqrt(limb["inertia_kg_m2"] / limb["mass_kg"])
    assert _within(
        gyration, (lo(tc.limb_gyration_fraction) * shank[0], hi(tc.limb_gyration_fraction) * shank[1]), rel=1e-9
    )
    assert _within(
        limb["com_distance_m"] / gyration,
        (
            lo(tc.limb_com_fraction) / hi(tc.limb_gyration_fraction),
            hi(tc.limb_com_fraction) / lo(tc.limb_gyration_fraction),
        ),
        rel=1e-9,
    )
    for name, rng_ in (
        ("damping_nm_s_per_rad", tc.knee_damping_nm_s_per_rad),
        ("passive_scale", tc.passive_scale),
        ("hip_flexion_deg", tc.hip_flexion_deg),
    ):
        assert _within(limb[name], rng_), name
    # the tier's own faults
    sensor_kinds = [f"{c}_{m}" for c in SENSOR_CHANNELS for m in SENSOR_MODES]
    counts, kinds_seen = [], set()
    stuck_counts, leak_counts = [], []
    for f in b.faults:
        FaultSchedule.from_record(f)  # a valid schedule
        count = 0
        for kind in sensor_kinds:
            for on, off, value in _windows(f, kind):
                count += 1
                kinds_seen.add(kind)
                mode = kind.rsplit("_", 1)[1]
                assert _within(on, tc.fault_onset_s)
                dur = {"freeze": tc.freeze_duration_s, "dropout": tc.dropout_duration_s}.get(mode, tc.fault_duration_s)
                assert _within(off - on, dur, rel=1e-9), kind
                if mode in ("bias", "drift"):
                    pos = kind.startswith("position")
                    mag = {("bias", True): tc.position_bias_m, ("bias", False): tc.pressure_bias_pa,
                           ("drift", True): tc.position_drift_m_s, ("drift", False): tc.pressure_drift_pa_s}[(mode, pos)]  # fmt: skip
                    assert _within(abs(value), mag), kind
                else:
                    assert value == 0.0
        counts.append(count)
        stuck = _windows(f, "valve_stuck")
        stuck_counts.append(len(stuck))
        for on, off, _ in stuck:
            assert _within(on, tc.fault_onset_s) and _within(off - on, tc.valve_stuck_duration_s, rel=1e-9)
        leak = _windows(f, "leak_growth")
        leak_counts.append(len(leak))
        for on, off, value in leak:
            assert _within(on, tc.fault_onset_s) and _within(off - on, tc.leak_growth_ramp_s, rel=1e-9)
            assert _within(value, tc.leak_growth_m3_per_s_pa)
    assert set(counts) == set(range(tc.sensor_faults[0], tc.sensor_faults[1] + 1))
    assert set(stuck_counts) == set(range(tc.valve_stuck_faults[0], tc.valve_stuck_faults[1] + 1))
    assert set(leak_counts) == set(range(tc.leak_growth_faults[0], tc.leak_growth_faults[1] + 1))
    if tier == "harsh":
        assert set(counts) == {1, 2, 3}
        assert kinds_seen == set(sensor_kinds)  # every channel and mode is drawn
    else:
        assert set(counts) == {0} and not kinds_seen
    assert len(FAULT_KINDS) == 16 and N_WINDOWS >= 3


@pytest.mark.parametrize("tier", ["realistic", "harsh"])
def test_tier_draw_keeps_the_random_draw(tier):
    """The tier draws on its own counter range: plant, signals and h/delta faults are the random scenario's."""
    rnd, tr = ExoKneeEHAEnv(scenario="random"), ExoKneeEHAEnv(scenario=tier)
    for seed in (0, 1, 2, 3):
        for episode in range(2):
            if episode == 0:
                rnd.reset(seed=seed)
                tr.reset(seed=seed)
            else:
                rnd.reset()
                tr.reset()
            a, b = rnd._engine.b, tr._engine.b
            assert same(a.plant, b.plant) and same(a.sig, b.sig)
            assert same(a.faults["effectiveness"], b.faults["effectiveness"])
            assert same(a.faults["bias"], b.faults["bias"])
            assert b.state["chain"][0] == 1.0 and a.state["chain"][0] == 0.0
            assert not same(b.act, ActuationParams().to_record()[None])  # the chain was drawn
            assert b.limb["mass_kg"][0] > 0.0


@pytest.mark.parametrize("tier", ["realistic", "harsh"])
def test_paper_tier_keeps_the_papers_episode(tier):
    paper, tr = ExoKneeEHAEnv(scenario="paper"), ExoKneeEHAEnv(scenario=f"paper-{tier}")
    paper.reset(seed=5)
    tr.reset(seed=5)
    a, b = paper._engine.b, tr._engine.b
    assert same(a.plant, b.plant) and same(a.sig, b.sig)
    assert same(a.faults["effectiveness"], b.faults["effectiveness"]) and same(a.faults["bias"], b.faults["bias"])
    ref = ExoKneeEHAEnv(scenario=tier)
    ref.reset(seed=5)
    assert same(b.act, ref._engine.b.act) and same(b.sen, ref._engine.b.sen) and same(b.limb, ref._engine.b.limb)
