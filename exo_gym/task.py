"""The task on top of the plant: observation, reward, cost, termination and info.

The physics (:mod:`exo_gym.plant`) does not know any of this. Everything here is
evaluated at the end of a control period from the *true* state (reward, cost,
termination, info) and from the *sensed* state (observation; :mod:`exo_gym.sensing`).

Observation: eight entries, each ``(value - shift) / scale`` with one stored
``(scale, shift)`` pair per entry (:data:`OBS_FIELDS`; ``EnvConfig.observation_affine``),
clipped to the space's bounds (a saturated sensor).

Reward, with ``z = |e| / k_c`` and ``m`` the termination multiple::

    r = 1 - w_track min(z, 1) - w_barrier B(z) / B_cap
          - w_viol min(max(z - 1, 0) / (m - 1), 1) - w_effort a^2

where ``B(z) = -ln(1 - min(z^2, 0.99))`` is the barrier, capped at ``B_cap = ln 100``.
With the default weights (0.25, 0.25, 0.5, 0.01) r falls from 1 at z = 0 to 0.5 at the
bound and to 0 at termination, so it lies in [-w_effort, 1].

Cost (Safety-Gymnasium's convention of a separate constraint signal): ``cost = 1`` on a
step whose true error violates the bound, ``|e| >= k_c`` (the same test as
``info["constraint_violated"]``), else 0.

Termination: ``z > termination_multiple``, the rod hits an end stop, or the state is
non-finite. A non-finite state counts as ``z = inf``: the reward is finite (that of an
error beyond the termination multiple), and the engine makes that step's observation
finite (NaN entries 0, then every entry clipped to the box); ``info`` reports the true,
non-finite values. Finite trajectories are not touched by any of this.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from exo_gym.geometry import angle_of_rod, rod_kinematics
from exo_gym.records import struct_dtype
from exo_gym.signals import PHASOR_RESEED_PERIODS, phasor_advance, phasor_derivatives, phasor_seed, signal_derivatives

__all__ = ["INFO_DTYPE", "INFO_FIELDS", "INFO_KEYS", "OBS_FIELDS", "reference_at", "unpack_observation"]

#: Observation layout (float32), each entry normalised to order 1.
OBS_FIELDS: tuple[str, ...] = (
    "y_p",
    "y_p_dot",
    "p1",
    "p2",
    "y_p_ref",
    "y_p_ref_dot",
    "y_p_ref_ddot",
    "error",
)
N_OBS = len(OBS_FIELDS)

#: Per-step diagnostics, SI, true values (not what the sensors say) except ``y_p_measured``, in this order.
INFO_FIELDS: tuple[str, ...] = (
    "t",
    "y_p",
    "y_p_ref",
    "error",
    "theta",
    "theta_ref",
    "u_cmd",
    "u",
    "fault_h",
    "fault_delta",
    "constraint_violated",
    "y_p_ref_dot",
    "y_p_ref_ddot",
    "hit_stop",
    "cost",
    "valve_opening",
    "y_p_measured",
    "fault_valve_stuck",
    "fault_leak_growth",
    "sensor_fault_position",
    "sensor_fault_pressure_bore",
    "sensor_fault_pressure_rod",
    "nonfinite",
)
INFO_DTYPE = struct_dtype({name: np.float64 for name in INFO_FIELDS})
#: Info entries reported as bool, and as int (sensor-fault label bits: 1 bias, 2 drift, 4 freeze, 8 dropout).
INFO_BOOL: tuple[str, ...] = ("constraint_violated", "hit_stop", "fault_valve_stuck")
INFO_INT: tuple[str, ...] = ("sensor_fault_position", "sensor_fault_pressure_bore", "sensor_fault_pressure_rod")
#: Info keys the front ends report (``nonfinite``, the last field, is the engine's own guard).
INFO_KEYS: tuple[str, ...] = INFO_FIELDS[:-1]
#: The reported entries that are real numbers (neither :data:`INFO_BOOL` nor :data:`INFO_INT`).
INFO_REAL: tuple[str, ...] = tuple(k for k in INFO_KEYS if k not in INFO_BOOL and k not in INFO_INT)

_BARRIER_Z2_CAP = 0.99
_BARRIER_CAP = -math.log(1.0 - _BARRIER_Z2_CAP)


@nb.njit(cache=True, inline="always")
def reference_at(sig, t, cfg):  # pragma: no cover - compiled
    """(theta, y_ref, dy_ref, ddy_ref) of the reference at time t."""
    th, dth, ddth = signal_derivatives(sig.reference, t)
    y, dy, ddy = rod_kinematics(th, dth, ddth, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    return th, y, dy, ddy


@nb.njit(cache=True, error_model="numpy")
def _reference_exact(sig, t, cfg):  # pragma: no cover - compiled
    """:func:`reference_at` as a called function: the ``exact_sines`` path, compiled once."""
    return reference_at(sig, t, cfg)


@nb.njit(cache=True, inline="always")
def reference_now(st, k, t, sig, cfg):  # pragma: no cover - compiled
    """:func:`reference_at` at period k (``t = k dt``), its sinusoids advanced by rotation.

    ``st.ref_phasor`` holds the reference's sinusoids at the period ``st.ref_phasor_k``; one
    rotation by ``dt`` moves them to the next period. They are computed afresh with ``sin``
    and ``cos`` (:func:`exo_gym.signals.phasor_seed`) every
    :data:`~exo_gym.signals.PHASOR_RESEED_PERIODS` periods and whenever the record does not
    hold the previous period (a reset, a pinned signal, a repeated evaluation). Error: at most
    about 64 rotations' rounding, ~1e-14 of each term's amplitude (and of its derivatives';
    tested against ``sin``). With the config's ``exact_sines`` it is :func:`reference_at`.
    """
    if cfg.exact_sines != 0.0:
        return _reference_exact(sig, t, cfg)
    row = sig.reference
    ph = st.ref_phasor
    if k % PHASOR_RESEED_PERIODS == 0 or st.ref_phasor_k != k - 1:
        phasor_seed(row, t, cfg.dt_s, ph)
    else:
        phasor_advance(row, ph)
    st.ref_phasor_k = k
    th, dth, ddth = phasor_derivatives(row, ph)
    y, dy, ddy = rod_kinematics(th, dth, ddth, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    return th, y, dy, ddy


@nb.njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - compiled
    return min(hi, max(lo, v))


@nb.njit(cache=True, inline="always")
def write_observation(obs, meas, y_ref, dy_ref, ddy_ref, cfg):  # pragma: no cover - compiled
    """Normalised float32 observation from the sensed (y, v, P1, P2), clipped to the box."""
    vals = (meas[0], meas[1], meas[2], meas[3], y_ref, dy_ref, ddy_ref, meas[0] - y_ref)
    shift, scale, low, high = cfg.obs_shift, cfg.obs_scale, cfg.obs_low, cfg.obs_high
    for j in range(8):
        obs[j] = _clip((vals[j] - shift[j]) / scale[j], low[j], high[j])


@nb.njit(cache=True, inline="always")
def unpack_observation(ob, scale, shift):  # pragma: no cover - compiled
    """The observation in SI, in :data:`OBS_FIELDS` order: ``ob * scale + shift`` entry by entry.

    (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa], y_ref [m], dy_ref [m/s], ddy_ref [m/s^2], e [m]);
    the one place besides :func:`write_observation` that knows the layout.
    """
    return (
        ob[0] * scale[0] + shift[0],
        ob[1] * scale[1] + shift[1],
        ob[2] * scale[2] + shift[2],
        ob[3] * scale[3] + shift[3],
        ob[4] * scale[4] + shift[4],
        ob[5] * scale[5] + shift[5],
        ob[6] * scale[6] + shift[6],
        ob[7] * scale[7] + shift[7],
    )


@nb.njit(cache=True, inline="always")
def assess(st, k, t, sig, cfg, inf):  # pragma: no cover - compiled
    """Fill the true-state entries of ``inf`` at period k (time t = k dt); return (y_ref, dy_ref, ddy_ref, |e| / k_c)."""
    th_ref, y_ref, dy_ref, ddy_ref = reference_now(st, k, t, sig, cfg)
    y = st.y_m
    e = y - y_ref
    z = abs(e) / cfg.k_c_m
    finite = math.isfinite(y) and math.isfinite(st.v_m_s) and math.isfinite(st.p1_pa) and math.isfinite(st.p2_pa)
    inf.t = t
    inf.y_p = y
    inf.y_p_ref = y_ref
    inf.error = e
    inf.theta = angle_of_rod(y, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    inf.theta_ref = th_ref
    inf.constraint_violated = 1.0 if z >= 1.0 else 0.0
    inf.cost = inf.constraint_violated
    inf.y_p_ref_dot = dy_ref
    inf.y_p_ref_ddot = ddy_ref
    inf.valve_opening = st.valve
    inf.nonfinite = 0.0 if finite else 1.0
    return y_ref, dy_ref, ddy_ref, (z if finite else math.inf)


@nb.njit(cache=True, inline="always")
def reward_of(z, a, cfg):  # pragma: no cover - compiled
    """The reward of a step with normalised error z and clipped action a (module docstring)."""
    z2 = min(z * z, _BARRIER_Z2_CAP)
    return (
        1.0
        - cfg.w_track * min(z, 1.0)
        - cfg.w_barrier * (-math.log(1.0 - z2)) / _BARRIER_CAP
        - cfg.w_violation * min(max(z - 1.0, 0.0) / max(cfg.termination_multiple - 1.0, 1e-9), 1.0)
        - cfg.w_effort * a * a
    )


@nb.njit(cache=True, inline="always")
def is_terminal(z, hit, cfg):  # pragma: no cover - compiled
    """Termination: the error beyond its multiple of k_c, an end stop, or a non-finite state (z = inf)."""
    return (z > cfg.termination_multiple) or hit
