"""The EHA dynamics: one compiled right-hand side and integrator over a batch axis.

This module is the only place the equations of motion are written. The single env
(:mod:`exo_gym.env`), the vector env (:mod:`exo_gym.vector`), the controllers' models
(:mod:`baselines`) and the tests all call it.

State ``x = (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa])``; paper Eqs. (1)-(4)::

    m y''  = P1 S1 - P2 S2 - c y' - fe(t) - fh(t)
    P1'    = beta / (V1 + S1 y) (Q1 - S1 y' - Qli - Cli (P1 - P2) - dle1)
    P2'    = beta / (V2 - S2 y) (S2 y' - Q2 + Qli + Cli (P1 - P2) - dle2)
    Q1 = ks u, Q2 = ks u / rho   if y' >= 0;   Q1 = rho ks u, Q2 = ks u   if y' < 0   (Eq. 3)
    u  = h(t) u_c + delta(t)                                                      (Eq. 4)

The project adds ideal anti-cavitation check valves and relief valves (deviation P1
in ``docs/deviations.md``): after every substep each chamber pressure is projected onto
``[P_charge, P_relief]`` (the check valve admits, or the relief valve spills, whatever
flow that takes). Without them the paper's positive-mean leakages drain both chambers
below zero absolute pressure within about one second.

Time discretisation: the commanded input, the fault values and the ``rand(1)`` draws of
the leakages are held over one control period ``dt`` (zero-order hold, evaluated at its
start); fe, fh and the sinusoidal leakage terms are evaluated at every RK4 stage. Each
control period is integrated by ``n_substeps`` classical RK4 steps. After every substep
the rod is projected onto its stroke (inelastic end stop: position clamped, velocity
into the stop zeroed, the ``hit_stop`` flag raised) and the pressures onto the valve
limits.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from exo_gym.faults import fault_values
from exo_gym.geometry import angle_of_rod, rod_kinematics
from exo_gym.params import PLANT_FIELDS
from exo_gym.signals import signal_derivatives, signal_value

__all__ = ["INFO_FIELDS", "OBS_FIELDS", "rhs", "rhs_vector", "step_row"]

# --- packed plant row (order of PlantParams fields) -------------------------------------
P_MASS, P_FRICTION, P_S1, P_S2, P_BETA, P_KS, P_V1, P_V2 = range(8)
P_YMIN, P_YMAX, P_PCHARGE, P_PRELIEF, P_CLI, P_P2INIT, P_VALVE = range(8, 15)
assert PLANT_FIELDS[P_VALVE] == "valve_model" and PLANT_FIELDS[P_CLI] == "internal_leak_coeff_m3_per_s_pa"
N_PLANT = len(PLANT_FIELDS)

# --- signal bank: one row per signal ----------------------------------------------------
S_REF, S_FE, S_FH, S_QLI, S_LE1, S_LE2 = range(6)
N_SIGNALS = 6

# --- shared configuration vector --------------------------------------------------------
(
    C_DT,
    C_NSUB,
    C_KC,
    C_UMAX,
    C_L5,
    C_L6,
    C_L7,
    C_OFFSET,
    C_TERM_MULT,
    C_W_TRACK,
    C_W_BARRIER,
    C_W_EFFORT,
    C_Y_MID,
    C_Y_HALF,
    C_V_SCALE,
    C_P_SCALE,
    C_A_SCALE,
    C_DELTA_MAX,
    C_W_VIOL,
) = range(19)
N_CFG = 19

#: Observation layout (float32), each entry normalised to order 1; see ``observation_to_si``.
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
#: Per-step diagnostics written by the kernel, SI units.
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
    "nonfinite",
)
(
    I_T,
    I_Y,
    I_YREF,
    I_ERR,
    I_THETA,
    I_THETA_REF,
    I_UCMD,
    I_U,
    I_H,
    I_DELTA,
    I_VIOL,
    I_YREF_DOT,
    I_YREF_DDOT,
    I_HIT,
    I_NONFINITE,
) = range(len(INFO_FIELDS))
N_INFO = len(INFO_FIELDS)

_BARRIER_Z2_CAP = 0.99
_BARRIER_CAP = -math.log(1.0 - _BARRIER_Z2_CAP)


# --- counter-based random stream (splitmix64) -------------------------------------------
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@nb.njit(cache=True, inline="always")
def mix64(z):  # pragma: no cover - compiled
    """splitmix64 finaliser of a uint64."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@nb.njit(cache=True, inline="always")
def uniform(key, counter):  # pragma: no cover - compiled
    """Uniform float64 on [0, 1): element ``counter`` of the stream named by ``key``."""
    return float(mix64(key ^ mix64(np.uint64(counter))) >> _S11) * _INV53


#: Offset of the per-step leakage draws in an episode's stream (scenario draws use 0..).
STEP_STREAM = 1 << 20


# --- dynamics ---------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def loads_at(sig, t, r_li, r_le1, r_le2):  # pragma: no cover - compiled
    """(fe + fh [N], Qli, dle1, dle2 [m^3/s]) at time t with held leakage draws."""
    f_ext = signal_value(sig[S_FE], t, 0.0) + signal_value(sig[S_FH], t, 0.0)
    return (
        f_ext,
        signal_value(sig[S_QLI], t, r_li),
        signal_value(sig[S_LE1], t, r_le1),
        signal_value(sig[S_LE2], t, r_le2),
    )


@nb.njit(cache=True, inline="always")
def rhs_loaded(y, v, p1, p2, u, plant, f_ext, q_li, q_le1, q_le2):  # pragma: no cover - compiled
    """Time derivative (dy, dv, dP1, dP2) in SI for given external loads (see :func:`rhs`)."""
    s1 = plant[P_S1]
    s2 = plant[P_S2]
    beta = plant[P_BETA]
    ks = plant[P_KS]
    rho = s1 / s2
    # Valve law, paper Eq. (3): the flow gain depends on the direction of motion.
    forward = v >= 0.0 if plant[P_VALVE] == 0.0 else u >= 0.0
    if forward:
        q1 = ks * u
        q2 = ks * u / rho
    else:
        q1 = rho * ks * u
        q2 = ks * u
    q_int = q_li + plant[P_CLI] * (p1 - p2)
    dp1 = beta / (plant[P_V1] + s1 * y) * (q1 - s1 * v - q_int - q_le1)
    dp2 = beta / (plant[P_V2] - s2 * y) * (s2 * v - q2 + q_int - q_le2)
    dv = (p1 * s1 - p2 * s2 - plant[P_FRICTION] * v - f_ext) / plant[P_MASS]
    return v, dv, dp1, dp2


@nb.njit(cache=True, inline="always")
def rhs(t, y, v, p1, p2, u, plant, sig, r_li, r_le1, r_le2):  # pragma: no cover - compiled
    """Time derivative (dy, dv, dP1, dP2) in SI of the plant at time t [s].

    ``u`` is the applied valve input (after the fault), ``plant`` a packed
    :class:`~exo_gym.params.PlantParams` row, ``sig`` the packed signal bank, ``r_*`` the
    held uniform draws of the three leakages.
    """
    f_ext, q_li, q_le1, q_le2 = loads_at(sig, t, r_li, r_le1, r_le2)
    return rhs_loaded(y, v, p1, p2, u, plant, f_ext, q_li, q_le1, q_le2)


@nb.njit(cache=True, inline="always")
def integrate_period(x, t0, dt, nsub, u, plant, sig, r0, r1, r2):  # pragma: no cover - compiled
    """Advance state row ``x`` in place over one control period; return hit_stop.

    The loads are evaluated once per distinct stage time (2 nsub + 1 per period).
    """
    hs = dt / nsub
    y, v, p1, p2 = x[0], x[1], x[2], x[3]
    ymin = plant[P_YMIN]
    ymax = plant[P_YMAX]
    pch = plant[P_PCHARGE]
    prl = plant[P_PRELIEF]
    hit = False
    fa, la, lb, lc = loads_at(sig, t0, r0, r1, r2)
    for s in range(nsub):
        t = t0 + s * hs
        fm, ma, mb, mc = loads_at(sig, t + 0.5 * hs, r0, r1, r2)
        fz, za, zb, zc = loads_at(sig, t + hs, r0, r1, r2)
        k1y, k1v, k1a, k1b = rhs_loaded(y, v, p1, p2, u, plant, fa, la, lb, lc)
        k2y, k2v, k2a, k2b = rhs_loaded(
            y + 0.5 * hs * k1y, v + 0.5 * hs * k1v, p1 + 0.5 * hs * k1a, p2 + 0.5 * hs * k1b, u, plant, fm, ma, mb, mc
        )
        k3y, k3v, k3a, k3b = rhs_loaded(
            y + 0.5 * hs * k2y, v + 0.5 * hs * k2v, p1 + 0.5 * hs * k2a, p2 + 0.5 * hs * k2b, u, plant, fm, ma, mb, mc
        )
        k4y, k4v, k4a, k4b = rhs_loaded(
            y + hs * k3y, v + hs * k3v, p1 + hs * k3a, p2 + hs * k3b, u, plant, fz, za, zb, zc
        )
        c = hs / 6.0
        y += c * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
        v += c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        p1 += c * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        p2 += c * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        if y <= ymin:
            y = ymin
            v = max(v, 0.0)
            hit = True
        elif y >= ymax:
            y = ymax
            v = min(v, 0.0)
            hit = True
        # ideal anti-cavitation check valves and relief valves (deviation P1)
        p1 = min(max(p1, pch), prl)
        p2 = min(max(p2, pch), prl)
        fa, la, lb, lc = fz, za, zb, zc
    x[0], x[1], x[2], x[3] = y, v, p1, p2
    return hit


@nb.njit(cache=True, inline="always")
def reference_at(sig, t, cfg):  # pragma: no cover - compiled
    """(theta, y_ref, dy_ref, ddy_ref) of the reference at time t."""
    th, dth, ddth = signal_derivatives(sig[S_REF], t)
    y, dy, ddy = rod_kinematics(th, dth, ddth, cfg[C_L5], cfg[C_L6], cfg[C_L7], cfg[C_OFFSET])
    return th, y, dy, ddy


@nb.njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - compiled
    return min(hi, max(lo, v))


@nb.njit(cache=True, inline="always")
def write_observation(obs, x, y_ref, dy_ref, ddy_ref, cfg, bound):  # pragma: no cover - compiled
    """Normalised float32 observation of one env, clipped to the space's bounds."""
    ym = cfg[C_Y_MID]
    yh = cfg[C_Y_HALF]
    vs = cfg[C_V_SCALE]
    ps = cfg[C_P_SCALE]
    vals = (
        (x[0] - ym) / yh,
        x[1] / vs,
        x[2] / ps,
        x[3] / ps,
        (y_ref - ym) / yh,
        dy_ref / vs,
        ddy_ref / cfg[C_A_SCALE],
        (x[0] - y_ref) / cfg[C_KC],
    )
    for j in range(8):
        obs[j] = _clip(vals[j], bound[0, j], bound[1, j])


@nb.njit(cache=True, inline="always")
def observe_row(i, x, k, sig, cfg, bound, obs, info, u_cmd, u, h, d, hit):  # pragma: no cover - compiled
    """Write env ``i``'s observation and info at its current time; return |e| / k_c."""
    t = k[i] * cfg[C_DT]
    th_ref, y_ref, dy_ref, ddy_ref = reference_at(sig[i], t, cfg)
    write_observation(obs[i], x[i], y_ref, dy_ref, ddy_ref, cfg, bound)
    e = x[i, 0] - y_ref
    z = abs(e) / cfg[C_KC]
    finite = math.isfinite(x[i, 0]) and math.isfinite(x[i, 1]) and math.isfinite(x[i, 2]) and math.isfinite(x[i, 3])
    inf = info[i]
    inf[I_T] = t
    inf[I_Y] = x[i, 0]
    inf[I_YREF] = y_ref
    inf[I_ERR] = e
    inf[I_THETA] = angle_of_rod(x[i, 0], cfg[C_L5], cfg[C_L6], cfg[C_L7], cfg[C_OFFSET])
    inf[I_THETA_REF] = th_ref
    inf[I_UCMD] = u_cmd
    inf[I_U] = u
    inf[I_H] = h
    inf[I_DELTA] = d
    inf[I_VIOL] = 1.0 if z >= 1.0 else 0.0
    inf[I_YREF_DOT] = dy_ref
    inf[I_YREF_DDOT] = ddy_ref
    inf[I_HIT] = 1.0 if hit else 0.0
    inf[I_NONFINITE] = 0.0 if finite else 1.0
    return z if finite else math.inf


@nb.njit(cache=True, inline="always")
def step_row(i, x, k, plant, sig, faults, keys, cfg, bound, action, obs, reward, terminated, info):  # pragma: no cover
    """Advance env ``i`` of a batch by one control period and fill its outputs.

    The action is clipped to [-1, 1] (callers reject non-finite actions before).
    Reward, with ``z = |e| / k_c`` and ``m`` the termination multiple::

        r = 1 - w_track min(z, 1) - w_barrier B(z) / B_cap
              - w_viol min(max(z - 1, 0) / (m - 1), 1) - w_effort a^2

    where ``B(z) = -ln(1 - min(z^2, 0.99))`` is the barrier, capped at ``B_cap = ln 100``.
    With the default weights (0.25, 0.25, 0.5, 0.01) r falls from 1 at z = 0 to 0.5 at
    the bound and to 0 at termination, so it lies in [-w_effort, 1]. Terminated when
    ``z > termination_multiple``, the rod hits an end stop, or the state is non-finite.
    """
    dt = cfg[C_DT]
    t0 = k[i] * dt
    a = _clip(action[i], -1.0, 1.0)
    h, d = fault_values(faults[i], t0, cfg[C_DELTA_MAX])
    u_cmd = cfg[C_UMAX] * a
    u = h * u_cmd + d
    base = STEP_STREAM + 3 * k[i]
    r0 = uniform(keys[i], base)
    r1 = uniform(keys[i], base + 1)
    r2 = uniform(keys[i], base + 2)
    hit = integrate_period(x[i], t0, dt, int(cfg[C_NSUB]), u, plant[i], sig[i], r0, r1, r2)
    k[i] += 1
    z = observe_row(i, x, k, sig, cfg, bound, obs, info, u_cmd, u, h, d, hit)
    z2 = min(z * z, _BARRIER_Z2_CAP)
    reward[i] = (
        1.0
        - cfg[C_W_TRACK] * min(z, 1.0)
        - cfg[C_W_BARRIER] * (-math.log(1.0 - z2)) / _BARRIER_CAP
        - cfg[C_W_VIOL] * min(max(z - 1.0, 0.0) / max(cfg[C_TERM_MULT] - 1.0, 1e-9), 1.0)
        - cfg[C_W_EFFORT] * a * a
    )
    terminated[i] = (z > cfg[C_TERM_MULT]) or hit


def rhs_vector(t: float, state: np.ndarray, u: float, plant: np.ndarray, sig: np.ndarray, rand3=(0.0, 0.0, 0.0)):
    """Python-callable ``rhs(t, x, u, params) -> dx`` (python-control style) for scipy and tests.

    Calls the compiled :func:`rhs`; ``state`` is (y, dy/dt, P1, P2) SI.
    """
    return np.array(rhs(t, state[0], state[1], state[2], state[3], u, plant, sig, *rand3))
