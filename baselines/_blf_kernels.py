"""The compiled BLF law: its named records and the loop over a batch (used by :class:`baselines.blf.BLFController`).

One control step of one env is :func:`_blf_row` (backstepping on the barrier, the
disturbance observer, the NN or the x3-channel observer, the adaptive gain); with the
blf-chain options it also runs :func:`_state_observer` (position and velocity from the
sensed position) and :func:`_chain_model` (the x3 prediction through the nominal delay
and valve lag). :data:`_blf_kernel` pairs the serial loop with its threaded twin.
"""

from __future__ import annotations

import math

import numba as nb

from baselines._model import input_for, model_loads, x3_terms
from exo_gym._jit import BatchKernel
from exo_gym.geometry import angle_of_rod, rod_kinematics
from exo_gym.params import MAX_INPUT_DELAY_STEPS
from exo_gym.records import struct_dtype
from exo_gym.task import unpack_observation

__all__ = ["BLF_PARAMS_DTYPE", "BLF_STATE_DTYPE", "N_RBF", "N_RBF_INPUTS", "X3_MODES"]

N_RBF = 11
N_RBF_INPUTS = 5


#: Parameters of the BLF law, one named record shared by the batch (filled in ``BLFController``),
#: the RBF network's centres and inverse widths (controller units) among them.
BLF_PARAMS_DTYPE = struct_dtype(
    {name: float for name in (
        "k1", "k2", "k3", "ko", "kc", "scale", "dt", "cm", "x3_mode", "w3", "adaptive", "epsilon", "eta0",
        "eta_min", "eta_max", "nn_leakage", "nn_gain", "mu2_dot", "mu1_dot", "zmax", "umax",
        "chain", "chain_tau", "chain_delay", "deadband", "limb_inertia", "mass", "l5", "l6", "l7", "offset",
        "state_obs", "p_lag_g",
    )} | {"centres": (float, (N_RBF, N_RBF_INPUTS)), "inv_widths": (float, (N_RBF_INPUTS,))}
)  # fmt: skip
#: Internal state of the BLF law per env: observer integrator L, eta_hat, previous mu2, u_c, x3-observer
#: estimate, previous x3 and model prediction, an initialised flag, and the NN weights.
BLF_STATE_DTYPE = struct_dtype(
    {"l": float, "eta": float, "mu2": float, "uc": float, "d3": float, "x3": float, "model": float,
     "init": float, "psi": (float, (N_RBF,)), "uv": float, "tick": float,
     "u_hist": (float, (MAX_INPUT_DELAY_STEPS + 1,)), "yh": float, "vh": float, "bh": float, "ah": float,
     "p1s": float, "p2s": float}
)  # fmt: skip

#: x3-channel uncertainty handling: the paper's RBF NN, or a disturbance observer.
X3_MODES: tuple[str, ...] = ("nn", "observer")


@nb.njit(cache=True, inline="always")
def _blf_reset_row(st, prm):  # pragma: no cover - compiled
    st.l = 0.0
    st.mu2 = 0.0
    st.uc = 0.0
    st.d3 = 0.0
    st.x3 = 0.0
    st.model = 0.0
    st.init = 0.0
    st.psi[:] = 0.0
    st.eta = prm.eta0
    st.uv = 0.0
    st.tick = 0.0
    st.u_hist[:] = 0.0
    st.yh = 0.0
    st.vh = 0.0
    st.bh = 0.0
    st.ah = 0.0


@nb.njit(cache=True, inline="always")
def _blf_row(ob, st, prm, scale, shift, plant, loads):  # pragma: no cover - compiled
    """One control step of one env; returns the normalised action in [-1, 1] (``loads``: :func:`model_loads`)."""
    s = prm.scale
    dt = prm.dt
    k1 = prm.k1
    k2 = prm.k2
    k3 = prm.k3
    ko = prm.ko
    kc = prm.kc
    cm = prm.cm
    # measured signals, SI
    y, v, p1, p2, y_ref, dyd, ddyd, e_meas = unpack_observation(ob, scale, shift)
    if prm.state_obs > 0.0:  # filter the sensed position, estimate the velocity (_state_observer)
        y, v = _state_observer(st, prm, y, v, dt, st.init == 0.0)
    if prm.p_lag_g > 0.0:  # invert the transducers' nominal first-order lag (exact in discrete time)
        p1, p2 = _unlag_pressures(st, prm.p_lag_g, p1, p2, st.init == 0.0)
    x3_si, g3_si, g4p_si, g4n_si = x3_terms(y, v, p1, p2, plant, loads)
    if prm.limb_inertia > 0.0:  # the nominal limb's inertia reflected on the rod: m -> m + I / J(y)^2
        th = angle_of_rod(y, prm.l5, prm.l6, prm.l7, prm.offset)
        _, jac, _ = rod_kinematics(th, 1.0, 0.0, prm.l5, prm.l6, prm.l7, prm.offset)
        jac = max(jac, 1e-3)  # the linkage's dead point lies outside the stroke; guard an estimate that left it
        ratio = prm.mass / (prm.mass + prm.limb_inertia / (jac * jac))
        x3_si *= ratio
        g3_si *= ratio
        g4p_si *= ratio
        g4n_si *= ratio
        cm = cm * ratio
    # controller units (s per metre; s = 100: cm)
    x1 = s * y
    x2 = s * v
    x3 = s * x3_si
    g3 = s * g3_si
    g4p = s * g4p_si
    g4n = s * g4n_si
    if prm.state_obs > 0.0:
        e1 = s * (y - y_ref)
        st.ah = x3_si - cm * v
    else:
        e1 = s * e_meas
    first = st.init == 0.0

    # step 1: BLF on e1
    mu1 = -k1 * e1 + s * dyd
    e2 = x2 - mu1
    z = e1 / kc
    zmax = prm.zmax
    if z > zmax:
        z = zmax
    elif z < -zmax:
        z = -zmax
    barrier = z / (kc * (1.0 - z * z))  # e1 / (kc^2 - e1^2), clipped near the bound

    # step 2: nonlinear disturbance observer (23)-(26)
    mu1dot = 0.0
    if prm.mu1_dot != 0.0:  # explicit mu1-dot: the observer estimates only -g1 - g2
        mu1dot = -k1 * (x2 - s * dyd) + s * ddyd
    f_hat = st.l + ko * e2
    mu2 = -barrier - k2 * e2 + cm * x2 - f_hat + mu1dot
    e3 = x3 - mu2

    # step 3
    mu2dot = 0.0
    if prm.mu2_dot != 0.0 and not first:
        mu2dot = (mu2 - st.mu2) / dt
    comp = 0.0
    if prm.x3_mode == 0.0:  # RBF NN, X = [x1, x2, e1, e2, mu2]
        # each weight's Euler update (at the current signals, like the other integrators below)
        # follows its use in the same pass, so the activations need no buffer
        centres = prm.centres
        inv_widths = prm.inv_widths
        xi = prm.nn_gain
        lam = prm.nn_leakage
        for j in range(N_RBF):
            d0 = (x1 - centres[j, 0]) * inv_widths[0]
            d1 = (x2 - centres[j, 1]) * inv_widths[1]
            d2 = (e1 - centres[j, 2]) * inv_widths[2]
            d3 = (e2 - centres[j, 3]) * inv_widths[3]
            d4 = (mu2 - centres[j, 4]) * inv_widths[4]
            om = math.exp(-(d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4))
            comp += st.psi[j] * om
            st.psi[j] += dt * xi * (om * e3 - lam * st.psi[j])
    else:  # disturbance observer on the x3 channel: D = dx3/dt - g3 - g4 u_c
        if not first:
            d_meas = (x3 - st.x3) / dt - st.model
            st.d3 += prm.w3 * dt * (d_meas - st.d3)
        comp = st.d3
    gamma = -k3 * e3 - e2 - g3 - comp + mu2dot
    eta = st.eta if prm.adaptive != 0.0 else 1.0
    u_c = eta * input_for(gamma, g4p, g4n)
    umax = prm.umax
    if not math.isfinite(u_c):
        u_c = 0.0
    u_c = min(umax, max(-umax, u_c))

    # Euler updates of the integrators, evaluated at the current signals
    st.l += dt * (-ko * (x3 - cm * x2 - mu1dot + f_hat))
    if prm.adaptive != 0.0:
        eta_new = st.eta + dt * (-e3 * gamma - prm.epsilon * st.eta)
        st.eta = min(prm.eta_max, max(prm.eta_min, eta_new))
    st.mu2 = mu2
    st.uc = u_c
    st.x3 = x3
    if prm.chain != 0.0:
        st.model = _chain_model(st, prm, g3, g4p, g4n, u_c, dt)
        if u_c > 0.0:  # inverse of the valve's dead band: the flow-effective input is u_c
            u_c = min(umax, u_c + prm.deadband)
        elif u_c < 0.0:
            u_c = max(-umax, u_c - prm.deadband)
    else:
        g4_used = g4p if u_c >= 0.0 else g4n
        st.model = g3 + g4_used * u_c
    st.init = 1.0
    return u_c / umax


@nb.njit(cache=True, inline="always")
def _state_observer(st, prm, y_meas, v_meas, dt, first):  # pragma: no cover - compiled
    """Third-order observer of (y, v, acceleration bias) from the sensed position; returns (y_hat, v_hat).

    ``y' = v + l1 r``, ``v' = a + b + l2 r``, ``b' = l3 r`` with the innovation
    ``r = y_meas - y_hat``, the model acceleration ``a = x3 - (c/m) v`` of the previous
    step, and all three poles at ``-w`` (``l1 = 3 w``, ``l2 = 3 w^2``, ``l3 = w^3``).
    """
    if first:
        st.yh = y_meas
        st.vh = v_meas
        st.bh = 0.0
        return y_meas, v_meas
    w = prm.state_obs
    r = y_meas - st.yh
    st.yh += dt * (st.vh + 3.0 * w * r)
    st.vh += dt * (st.ah + st.bh + 3.0 * w * w * r)
    st.bh += dt * w * w * w * r
    return st.yh, st.vh


@nb.njit(cache=True, inline="always")
def _unlag_pressures(st, g, p1, p2, first):  # pragma: no cover - compiled
    """The pressures behind a first-order transducer lag ``s+ = s + g (P - s)``: ``P = s + (s+ - s) / g``."""
    if first:
        q1, q2 = p1, p2
    else:
        q1 = st.p1s + (p1 - st.p1s) / g
        q2 = st.p2s + (p2 - st.p2s) / g
    st.p1s = p1
    st.p2s = p2
    return q1, q2


@nb.njit(cache=True, inline="always")
def _chain_model(st, prm, g3, g4p, g4n, u_c, dt):  # pragma: no cover - compiled
    """The x3 model of the coming period through the nominal chain: delay, then first-order valve lag.

    The observer compares dx3/dt with this prediction; without it a fast observer reads
    the chain's own lag as a disturbance and fights it.
    """
    n = st.u_hist.shape[0]
    k = int(st.tick)
    d = int(prm.chain_delay)
    st.u_hist[k % n] = u_c
    u_in = st.u_hist[(k - d) % n] if k >= d else 0.0
    st.tick += 1.0
    a = math.exp(-dt / prm.chain_tau) if prm.chain_tau > 0.0 else 0.0
    uv_end = u_in + (st.uv - u_in) * a
    uv_mean = 0.5 * (st.uv + uv_end)
    st.uv = uv_end
    return g3 + (g4p if uv_mean >= 0.0 else g4n) * uv_mean


@nb.njit(cache=True, error_model="numpy")
def _blf_rows(lo, hi, obs, state, reset, prm, scale, shift, plant, sig0, act):  # pragma: no cover
    # The row reads the NN's centres and widths through the params record ``prm``, not through
    # arrays passed in: an array argument of an inlined helper used inside its loops keeps an
    # atomic reference-count pair per row, which the threads of the threaded twin contend for
    # (the loop took 68 ns an env, 47 without).
    p = prm[0]
    loads = model_loads(sig0[0])
    for i in range(lo, hi):
        if reset[i]:
            _blf_reset_row(state[i], p)
        act[i] = _blf_row(obs[i], state[i], p, scale, shift, plant[0], loads)


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _blf_threaded(n, chunks, obs, state, reset, prm, scale, shift, plant, sig0, act):  # pragma: no cover
    for j in nb.prange(chunks):
        lo, hi = j * n // chunks, (j + 1) * n // chunks
        _blf_rows(lo, hi, obs, state, reset, prm, scale, shift, plant, sig0, act)


_blf_kernel = BatchKernel(_blf_rows, _blf_threaded)
