"""The sensing chain and the command's transport delay: what the controller sees and when it acts.

Sensing (:class:`~exo_gym.params.SensingParams`, faults of :mod:`exo_gym.faults`), per
control period, in this order:

1. position: ``y + offset + noise + fault offset``, quantised to the resolution, then
   held if a freeze is active (at its value at onset) or zero during a dropout;
2. velocity: the true velocity if ``velocity_filter_hz = 0``; else the backward
   difference of the sensed position through a first-order low-pass,
   ``v <- v + alpha (dy_s / dt - v)`` with ``alpha = 1 - exp(-2 pi f_c dt)`` (it sees
   the position's quantisation, noise and faults);
3. pressures: ``P + offset + noise + fault offset``, then freeze / dropout;
4. the reading enters a ring buffer and the observation takes the one from
   ``observation_delay_steps`` periods ago.

At reset the velocity filter starts at the true velocity (settled) and the ring buffer
is filled with the first reading. Noise: Gaussian, independent per sample, from the
episode's stream (:data:`exo_gym.rng.SENSOR_STREAM`).

Command delay (:class:`~exo_gym.params.ActuationParams`): the command computed in
period k is applied in period ``k + input_delay_steps``; before the first command
arrives the valve target is 0.
"""

from __future__ import annotations

import math

import numba as nb

from exo_gym.faults import sensor_fault
from exo_gym.geometry import angle_of_rod, rod_kinematics
from exo_gym.rng import SENSOR_STREAM, normal

__all__ = ["delayed_command", "measure"]


@nb.njit(cache=True, inline="always")
def delayed_command(st, act, u_cmd, k):  # pragma: no cover - compiled
    """The command to apply in period k (0-based) given the one computed now; updates the buffer."""
    d = int(act.input_delay_steps)
    if d == 0:
        return u_cmd
    n = st.u_hist.shape[0]
    st.u_hist[k % n] = u_cmd
    return st.u_hist[(k - d) % n] if k >= d else 0.0


@nb.njit(cache=True, inline="always")
def _channel(
    value, noise_std, key, counter, offset, q, fault_offset, frozen, dropped, st, c, dropout
):  # pragma: no cover
    r = value + offset + fault_offset
    if noise_std > 0.0:
        r += noise_std * normal(key, counter)
    if q > 0.0:
        r = q * math.floor(r / q + 0.5)
    if frozen:
        if st.frozen_on[c] == 0.0:
            st.frozen[c] = r
            st.frozen_on[c] = 1.0
        r = st.frozen[c]
    else:
        st.frozen_on[c] = 0.0
    if dropped:
        r = dropout
    return r


@nb.njit(cache=True, inline="always")
def _encoder_rod(y, sen, key, counter, cfg):  # pragma: no cover - compiled
    """The rod position a knee encoder implies: the angle of y, plus offset and noise, quantised, mapped back."""
    th = angle_of_rod(y, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad) + sen.encoder_offset_rad
    if sen.encoder_noise_rad > 0.0:
        th += sen.encoder_noise_rad * normal(key, counter)
    q = sen.encoder_resolution_rad
    if q > 0.0:
        th = q * math.floor(th / q + 0.5)
    return rod_kinematics(th, 0.0, 0.0, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)[0]


@nb.njit(cache=True, error_model="numpy")
def measure(st, sen, f, t, k, key, dt, first, cfg):  # pragma: no cover - compiled
    """Sense the state record ``st`` at time t (period index k).

    Returns the delayed reading (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa]) and the label bits of
    the three channels' active sensor faults (position, P1, P2). It returns the reading rather
    than writing into a row of the caller's array: an array passed to a called function keeps
    an atomic reference-count pair per env in the stepping loop, which its threads contend for.
    """
    base = SENSOR_STREAM + 8 * k
    po, pfz, pdr, lp = sensor_fault(f.position_bias, f.position_drift, f.position_freeze, f.position_dropout, t)
    ao, afz, adr, la = sensor_fault(
        f.pressure_bore_bias, f.pressure_bore_drift, f.pressure_bore_freeze, f.pressure_bore_dropout, t
    )
    bo, bfz, bdr, lb = sensor_fault(
        f.pressure_rod_bias, f.pressure_rod_drift, f.pressure_rod_freeze, f.pressure_rod_dropout, t
    )
    if first:
        for c in range(3):
            st.frozen_on[c] = 0.0
    y = st.y_m
    if sen.encoder_resolution_rad > 0.0 or sen.encoder_noise_rad > 0.0 or sen.encoder_offset_rad != 0.0:
        y = _encoder_rod(y, sen, key, base + 6, cfg)
    ys = _channel(
        y, sen.position_noise_m, key, base, sen.position_offset_m, sen.position_resolution_m, po, pfz, pdr, st, 0, 0.0
    )
    p1, p2 = st.p1_pa, st.p2_pa
    if sen.pressure_lag_s > 0.0:
        if first:
            st.p1_lag, st.p2_lag = p1, p2
        else:
            g = 1.0 - math.exp(-dt / sen.pressure_lag_s)
            st.p1_lag += g * (p1 - st.p1_lag)
            st.p2_lag += g * (p2 - st.p2_lag)
        p1, p2 = st.p1_lag, st.p2_lag
    drop = sen.pressure_dropout_reading_pa
    p1s = _channel(
        p1, sen.pressure_noise_pa, key, base + 2, sen.pressure_offset_bore_pa, 0.0, ao, afz, adr, st, 1, drop
    )
    p2s = _channel(p2, sen.pressure_noise_pa, key, base + 4, sen.pressure_offset_rod_pa, 0.0, bo, bfz, bdr, st, 2, drop)
    hold = pdr and sen.hold_velocity_on_dropout != 0.0
    if sen.velocity_filter_hz == 0.0:
        vs = st.v_m_s
    elif first:
        vs = st.v_m_s
        st.v_est = vs
    elif hold:  # an invalid frame: the estimate holds and the last valid reading is kept
        vs = st.v_est
    else:
        alpha = 1.0 - math.exp(-2.0 * math.pi * sen.velocity_filter_hz * dt)
        st.v_est += alpha * ((ys - st.y_prev_meas) / dt - st.v_est)
        vs = st.v_est
    if not hold:
        st.y_prev_meas = ys
    hist = st.meas_hist
    n = hist.shape[0]
    d = int(sen.observation_delay_steps)
    if first:
        for j in range(n):
            hist[j, 0], hist[j, 1], hist[j, 2], hist[j, 3] = ys, vs, p1s, p2s
    row = k % n
    hist[row, 0], hist[row, 1], hist[row, 2], hist[row, 3] = ys, vs, p1s, p2s
    old = (k - d) % n  # before k = d this slot still holds the first reading (n > d)
    return hist[old, 0], hist[old, 1], hist[old, 2], hist[old, 3], lp, la, lb
