"""The plant as CasADi expressions: continuous dynamics, one control period, observation, Jacobians.

This module re-states, as symbolic expressions, the arithmetic of the compiled kernels of
:mod:`exo_gym.plant` (``derivatives``, ``valve_opening``, ``dead_band``, ``limb_load``,
``integrate_period``, ``integrate_period_chain``) and of the command delay of
:mod:`exo_gym.sensing`, in the same order of operations, so that one control period of
:attr:`SymbolicModel.F` agrees with the kernel to rounding (the tests compare them on
random states of every tier). It is for model-based controllers and estimators (MPC,
EKF, safety filters): the style follows safe-control-gym's ``SymbolicModel``.

State. The ideal model (``chain=False``) has ``x = (y [m], v [m/s], P1 [Pa], P2 [Pa])``.
The chain model (``chain=True``) appends the spool opening [valve units] and, for a
command delay of ``d`` periods, a buffer of the last ``d`` commands, newest first:
``x = (y, v, P1, P2, valve, u_{k-1}, ..., u_{k-d})``. The input is the commanded valve
input ``u_c`` [valve units] (the env's action times ``u_max``).

Parameters. One vector ``p`` with named entries (:attr:`SymbolicModel.param_names`):
the numeric fields of :class:`~exo_gym.params.PlantParams`, :class:`~exo_gym.params.ActuationParams`
and :class:`~exo_gym.params.LimbParams` (prefixed ``plant.``, ``act.``, ``limb.``), the
linkage (``geom.l5_m`` ...), the five disturbance signals of the signal bank
(``sig.fe_n[0..10]`` in the packed row layout of :mod:`exo_gym.signals`), the period's
held uniform draws of the leakages (``rand.li``, ``rand.le1``, ``rand.le2``), the actuator
faults held over the period (``fault.h``, ``fault.delta``), the internal-leakage growth
(``fault.extra_cli``) and the stuck-valve flag (``fault.stuck``). Build it with
:meth:`SymbolicModel.nominal_params` (what a controller may know: nominal plant, the
given chain and limb, no disturbance signals, healthy actuator) or
:meth:`SymbolicModel.params_from_env` (privileged: the episode's true draw read from the
engine's records).

Functions (each a ``casadi.Function``):

``f(x, u, t, p) -> xdot``
    continuous dynamics at time ``t`` (for the chain: the spool opening held at the state's
    value, the delay buffer frozen; the lag and delay are discrete-time effects of ``F``);
``F(x, u, t0, p) -> (x_next, hit)``
    one control period from ``t0`` exactly as the kernel integrates it: ``n_substeps``
    classical RK4 steps, loads at the stage times, the command, faults and leakage draws
    held over the period, the end-stop and pressure projections after every substep;
``g(x, p) -> y``
    the noise-free sensed reading (y + offset, v, P1 + offset, P2 + offset); the sensing
    noise, quantisation, velocity filter and sensor faults are not in it;
``dF(x, u, t0, p) -> (A, B)``, ``df(x, u, t, p) -> (A, B)``
    Jacobians of ``F`` and ``f`` with respect to ``x`` and ``u``.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numba as nb
import numpy as np

try:
    import casadi as ca
except ImportError as exc:  # pragma: no cover - optional dependency
    raise ImportError("exo_gym.symbolic needs casadi: pip install 'exo-gym[mpc]'") from exc

from exo_gym.config import EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES
from exo_gym.faults import fault_values, leak_growth, valve_stuck
from exo_gym.params import VALVE_MODELS, ActuationParams, LimbParams, PlantParams
from exo_gym.plant import (
    _ORIFICE_H_LAMBDA,
    _P_FLOOR_PA,
    _SQRT_2,
    _SQRT_2E,
    ATMOSPHERIC_PA,
    GRAVITY_M_S2,
    MAX_ORIFICE_SUBSTEPS,
)
from exo_gym.rng import STEP_STREAM, uniform
from exo_gym.signals import N_SINES, SIGNAL_WIDTH

__all__ = ["SymbolicModel", "param_names"]

_DEG = math.pi / 180.0


def _numeric_fields(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


_PLANT = _numeric_fields(PlantParams)
_ACT = [n for n in _numeric_fields(ActuationParams) if n != "input_delay_steps"]
_LIMB = _numeric_fields(LimbParams)
#: The plant fields whose positive value turns a v1 effect on (exo_gym.plant.has_v1).
_V1_PLANT = [
    "supply_pressure_pa", "coulomb_friction_n", "breakaway_friction_n", "oil_bulk_modulus_pa", "hose_volume_m3",
    "hose_bulk_modulus_pa",
]  # fmt: skip
_GEOM = ["l5_m", "l6_m", "l7_m", "theta_offset_rad"]
_FAULT = ["h", "delta", "extra_cli", "stuck"]


def param_names() -> list[str]:
    """Names of the entries of the parameter vector ``p``, in order."""
    names = [f"plant.{n}" for n in _PLANT] + [f"act.{n}" for n in _ACT] + [f"limb.{n}" for n in _LIMB]
    names += [f"geom.{n}" for n in _GEOM] + ["cfg.u_max"]
    names += [f"sig.{s}[{j}]" for s in DISTURBANCE_NAMES for j in range(SIGNAL_WIDTH)]
    names += ["rand.li", "rand.le1", "rand.le2"] + [f"fault.{n}" for n in _FAULT]
    return names


def _record_value(rec: Any, name: str) -> float:
    v = rec[name]
    return float(VALVE_MODELS.index(v)) if isinstance(v, str) else float(v)


class _P:
    """Attribute access to the named entries of the symbolic parameter vector."""

    def __init__(self, p: Any, names: list[str]) -> None:
        self._p = p
        self._at = {n: i for i, n in enumerate(names)}

    def __getitem__(self, name: str) -> Any:
        return self._p[self._at[name]]

    def row(self, signal: str) -> list[Any]:
        return [self[f"sig.{signal}[{j}]"] for j in range(SIGNAL_WIDTH)]


# --- the kernel's arithmetic, symbolically ---------------------------------------------------
def _signal(row: list[Any], t: Any, r: Any) -> Any:
    """exo_gym.signals.signal_value (a zero amplitude adds an exact zero, as the kernel's skip)."""
    s = row[0] + row[SIGNAL_WIDTH - 1] * r
    for k in range(N_SINES):
        s = s + row[1 + 3 * k] * ca.sin(row[2 + 3 * k] * t + row[3 + 3 * k])
    return s


def _loads(P: _P, t: Any) -> tuple[Any, Any, Any, Any]:
    f_ext = _signal(P.row("fe_n"), t, 0.0) + _signal(P.row("fh_n"), t, 0.0)
    return (
        f_ext,
        _signal(P.row("q_li_m3_s"), t, P["rand.li"]),
        _signal(P.row("q_le1_m3_s"), t, P["rand.le1"]),
        _signal(P.row("q_le2_m3_s"), t, P["rand.le2"]),
    )


def _derivatives(y, v, p1, p2, u, P: _P, f_ext, q_li, q_le1, q_le2, cli, mass):  # noqa: ANN001, ANN202
    s1 = P["plant.area_bore_m2"]
    s2 = P["plant.area_rod_m2"]
    beta = P["plant.bulk_modulus_pa"]
    ks = P["plant.valve_gain_m3_per_s"]
    rho = s1 / s2
    forward = ca.if_else(P["plant.valve_model"] == 0.0, v >= 0.0, u >= 0.0)
    q1 = ca.if_else(forward, ks * u, rho * ks * u)
    q2 = ca.if_else(forward, ks * u / rho, ks * u)
    q_int = q_li + cli * (p1 - p2)
    dp1 = beta / (P["plant.volume_bore_m3"] + s1 * y) * (q1 - s1 * v - q_int - q_le1)
    dp2 = beta / (P["plant.volume_rod_m3"] - s2 * y) * (s2 * v - q2 + q_int - q_le2)
    dv = (p1 * s1 - p2 * s2 - P["plant.friction_n_s_per_m"] * v - f_ext) / mass
    return v, dv, dp1, dp2


def _passive_knee_moment(theta_deg, hip_deg):  # noqa: ANN001, ANN202
    return (
        ca.exp(1.800 - 0.0352 * theta_deg + 0.0217 * hip_deg)
        - ca.exp(-3.971 + 0.0495 * theta_deg - 0.0128 * hip_deg)
        - 4.820
        + ca.exp(2.220 - 0.150 * theta_deg)
    )


def _kinematics(y, P: _P):  # noqa: ANN001, ANN202
    """(theta [rad], J = dy/dtheta [m/rad], J' [m/rad^2]) of rod position y: exo_gym.geometry's arithmetic."""
    l5, l6, l7, off = (P[f"geom.{n}"] for n in _GEOM)
    c = (l6 * l6 + l5 * l5 - (y + l7) * (y + l7)) / (2.0 * l6 * l5)
    th = ca.acos(ca.fmin(1.0, ca.fmax(-1.0, c))) + off
    phi = th - off
    b = 2.0 * l5 * l6
    r = ca.sqrt(l5 * l5 + l6 * l6 - b * ca.cos(phi))
    jac = b * ca.sin(phi) * 1.0 / (2.0 * r)
    djac = b * (ca.cos(phi) * 1.0 * 1.0 + ca.sin(phi) * 0.0) / (2.0 * r) - jac * jac / r
    return th, jac, djac


def _limb_load(y, v, P: _P, tau_w=None):  # noqa: ANN001, ANN202
    """exo_gym.plant.limb_load (``tau_w`` None) or limb_load_v1: (force opposing the rod [N], reflected mass [kg])."""
    th, jac, djac = _kinematics(y, P)
    dth = v / jac
    tau = (
        P["limb.mass_kg"] * GRAVITY_M_S2 * P["limb.com_distance_m"] * ca.cos(th)
        + P["limb.passive_scale"] * _passive_knee_moment(th / _DEG, P["limb.hip_flexion_deg"])
        - P["limb.damping_nm_s_per_rad"] * dth
    )
    if tau_w is not None:
        tau = ca.if_else(_has_wearer(P), tau + tau_w, tau)
    inv_j2 = 1.0 / (jac * jac)
    return -tau / jac - P["limb.inertia_kg_m2"] * djac * dth * dth * inv_j2, P["limb.inertia_kg_m2"] * inv_j2


def _has_wearer(P: _P) -> Any:
    return ca.logic_or(P["limb.resistance_torque_nm"] > 0.0, P["limb.reflex_gain_nm_s_per_rad"] > 0.0)


def _positive_or_one(x):  # noqa: ANN001, ANN202
    """``x`` where positive, else 1: a divisor in a branch the kernel skips when ``x`` is 0."""
    return ca.if_else(x > 0.0, x, 1.0)


def _wearer_torque(y, v, t, dt, P: _P, reflex):  # noqa: ANN001, ANN202
    """exo_gym.plant.wearer_torque: (the wearer's knee torque [N m] over the period from t, the reflex state after it)."""
    _, jac, _ = _kinematics(y, P)
    w = v / jac
    big_r = P["limb.resistance_torque_nm"]
    wr = _positive_or_one(P["limb.resistance_velocity_rad_s"])
    ramp = _positive_or_one(P["limb.resistance_ramp_s"])
    act = ca.fmax(
        0.0, ca.fmin(ca.fmin(1.0, (t - P["limb.resistance_on_s"]) / ramp), (P["limb.resistance_off_s"] - t) / ramp)
    )
    tau = ca.if_else(big_r > 0.0, 0.0 - act * big_r * w / ca.sqrt(w * w + wr * wr), 0.0)
    gain = P["limb.reflex_gain_nm_s_per_rad"]
    tau = ca.if_else(gain > 0.0, tau - gain * reflex, tau)
    drive = ca.fmax(ca.fabs(w) - P["limb.reflex_threshold_rad_s"], 0.0)
    drive = ca.if_else(w < 0.0, -drive, drive)
    tau_r = _positive_or_one(P["limb.reflex_tau_s"])
    reflex_next = ca.if_else(gain > 0.0, reflex + (1.0 - ca.exp(-dt / tau_r)) * (drive - reflex), reflex)
    return tau, reflex_next


def _orifice_root(dp, p_tr):  # noqa: ANN001, ANN202
    return dp / ca.sqrt(ca.sqrt(dp * dp + p_tr * p_tr))


def _land_gain(P: _P) -> Any:
    """exo_gym.plant.land_gain: ``ks / phi(dP_r)`` [m^3/s per valve unit per Pa^0.5]."""
    return P["plant.valve_gain_m3_per_s"] / _orifice_root(
        P["plant.rated_land_drop_pa"], P["plant.orifice_transition_pa"]
    )


def _seal_friction(v, P: _P):  # noqa: ANN001, ANN202
    """exo_gym.plant.seal_friction [N]."""
    vb = P["plant.breakaway_velocity_m_s"]
    fc = P["plant.coulomb_friction_n"]
    f = ca.if_else(fc > 0.0, fc * ca.tanh(v * 10.0 / vb), 0.0)
    fs = P["plant.breakaway_friction_n"] - fc
    r = v / (_SQRT_2 * vb)
    return ca.if_else(fs > 0.0, f + _SQRT_2E * fs * ca.exp(-r * r) * r, f)


def _capacitance(volume, p, P: _P):  # noqa: ANN001, ANN202
    """exo_gym.plant.capacitance: dV/dP [m^3/Pa] of a chamber of geometric volume ``volume`` at pressure p."""
    vh = P["plant.hose_volume_m3"]
    oil = P["plant.oil_bulk_modulus_pa"]
    a = P["plant.air_fraction"]
    pe = ca.fmax(p, _P_FLOOR_PA)
    q = a / (1.0 - a) * ATMOSPHERIC_PA / pe
    aerated = ca.if_else(a > 0.0, oil * (1.0 + q) / (1.0 + q * oil / pe), oil)
    beta = ca.if_else(oil > 0.0, aerated, P["plant.bulk_modulus_pa"])
    c = (volume + vh) / beta
    hose = P["plant.hose_bulk_modulus_pa"]
    return ca.if_else(hose > 0.0, c + vh / _positive_or_one(hose), c)


def _has_v1(P: _P) -> Any:
    on = [P[f"plant.{n}"] > 0.0 for n in _V1_PLANT]
    out = on[0]
    for c in on[1:]:
        out = ca.logic_or(out, c)
    return out


def _derivatives_v1(y, v, p1, p2, x, P: _P, f_ext, q_li, q_le1, q_le2, cli, mass, k):  # noqa: ANN001, ANN202
    """exo_gym.plant.derivatives_v1: orifice flow (if Ps > 0), seal friction, capacitance."""
    s1 = P["plant.area_bore_m2"]
    s2 = P["plant.area_rod_m2"]
    ps, pt, ptr = P["plant.supply_pressure_pa"], P["plant.tank_pressure_pa"], P["plant.orifice_transition_pa"]
    kx = k * x
    q1_o = ca.if_else(x >= 0.0, kx * _orifice_root(ps - p1, ptr), kx * _orifice_root(p1 - pt, ptr))
    q2_o = ca.if_else(x >= 0.0, kx * _orifice_root(p2 - pt, ptr), kx * _orifice_root(ps - p2, ptr))
    ks = P["plant.valve_gain_m3_per_s"]
    rho = s1 / s2
    forward = ca.if_else(P["plant.valve_model"] == 0.0, v >= 0.0, x >= 0.0)
    q1_p = ca.if_else(forward, ks * x, rho * ks * x)
    q2_p = ca.if_else(forward, ks * x / rho, ks * x)
    orifice = ps > 0.0
    q1 = ca.if_else(orifice, q1_o, q1_p)
    q2 = ca.if_else(orifice, q2_o, q2_p)
    q_int = q_li + cli * (p1 - p2)
    dp1 = (q1 - s1 * v - q_int - q_le1) / _capacitance(P["plant.volume_bore_m3"] + s1 * y, p1, P)
    dp2 = (s2 * v - q2 + q_int - q_le2) / _capacitance(P["plant.volume_rod_m3"] - s2 * y, p2, P)
    dv = (p1 * s1 - p2 * s2 - P["plant.friction_n_s_per_m"] * v - _seal_friction(v, P) - f_ext) / mass
    return v, dv, dp1, dp2


def _has_limb(P: _P) -> Any:
    return ca.logic_or(
        ca.logic_or(P["limb.mass_kg"] > 0.0, P["limb.inertia_kg_m2"] > 0.0),
        ca.logic_or(P["limb.passive_scale"] > 0.0, P["limb.damping_nm_s_per_rad"] > 0.0),
    )


def _valve_opening(s, u0, target, tau, rate):  # noqa: ANN001, ANN202
    """exo_gym.plant.valve_opening as nested if_else (the divisions guarded where unused)."""
    d = target - u0
    sgn = ca.if_else(d > 0.0, 1.0, -1.0)
    ad = ca.fabs(d)
    tau_s = ca.if_else(tau == 0.0, 1.0, tau)
    rate_s = ca.if_else(rate == 0.0, 1.0, rate)
    pure_slew = ca.if_else(rate == 0.0, target, ca.if_else(ad <= rate * s, target, u0 + sgn * rate * s))
    lag = target - d * ca.exp(-s / tau_s)
    s1 = (ad - rate * tau) / rate_s
    slew_lag = ca.if_else(s <= s1, u0 + sgn * rate * s, target - sgn * rate * tau * ca.exp(-(s - s1) / tau_s))
    lagged = ca.if_else(ca.logic_or(rate == 0.0, ad <= rate * tau), lag, slew_lag)
    return ca.if_else(d == 0.0, target, ca.if_else(tau == 0.0, pure_slew, lagged))


def _dead_band(u, width):  # noqa: ANN001, ANN202
    return ca.if_else(width == 0.0, u, ca.if_else(u > width, u - width, ca.if_else(u < -width, u + width, 0.0)))


def _project(y, v, p1, p2, P: _P):  # noqa: ANN001, ANN202
    ymin = P["plant.stroke_min_m"]
    ymax = P["plant.stroke_max_m"]
    lo = y <= ymin
    hi = ca.logic_and(ca.logic_not(lo), y >= ymax)
    y2 = ca.if_else(lo, ymin, ca.if_else(hi, ymax, y))
    v2 = ca.if_else(lo, ca.fmax(v, 0.0), ca.if_else(hi, ca.fmin(v, 0.0), v))
    pch = P["plant.charge_pressure_pa"]
    prl = P["plant.relief_pressure_pa"]
    return y2, v2, ca.fmin(ca.fmax(p1, pch), prl), ca.fmin(ca.fmax(p2, pch), prl), ca.logic_or(lo, hi)


class SymbolicModel:
    """CasADi model of the EHA knee (see the module docstring).

    Args:
        config: the env's configuration (``env.unwrapped.config``): control period,
            substeps, ``u_max``, the linkage.
        chain: include the realistic chain (spool state, dead band, limb, leakage growth,
            stuck valve, delay buffer); ``False``: the ideal plant of ``integrate_period``.
        input_delay_steps: the command delay ``d`` [control periods] built into the state
            (``chain=True`` only; a structural choice, since it sets the state's size).
        v1: include the v1 tiers' effects (``chain=True`` only): orifice flow, seal friction,
            the air's and hoses' capacitance, and the wearer's torque with the stretch
            reflex's state appended to ``x`` (``"reflex"`` [rad/s], last). Each is the
            identity where its parameters are at their defaults, as in the kernel, so a
            v1 model also runs the v0 tiers (more slowly). The second-order spool is not
            modelled (no tier draws it): parameters with ``act.valve_natural_frequency_rad_s
            > 0`` are refused.

    Attributes:
        nx, nu, ny, n_p: sizes of the state, input, observation and parameter vector.
        x_sym, u_sym, t_sym, p_sym: the CasADi symbols.
        state_names, param_names: what each entry means.
        f, F, g, df, dF: the ``casadi.Function`` objects of the module docstring.
    """

    def __init__(
        self, config: EnvConfig | None = None, *, chain: bool = False, input_delay_steps: int = 0, v1: bool = False
    ) -> None:
        self.config = config or EnvConfig()
        self.chain = bool(chain)
        d = int(input_delay_steps)
        if d < 0 or (d > 0 and not self.chain):
            raise ValueError("input_delay_steps > 0 needs chain=True (and must be non-negative)")
        if v1 and not self.chain:
            raise ValueError("v1=True needs chain=True (the v1 effects act on the realistic chain)")
        self.delay = d
        self.v1 = bool(v1)
        self.dt = float(self.config.control_period_s)
        self.n_substeps = int(self.config.n_substeps)
        self.state_names = ["y_m", "v_m_s", "p1_pa", "p2_pa"]
        if self.chain:
            self.state_names += ["valve"] + [f"u_cmd[k-{j + 1}]" for j in range(d)]
        if self.v1:
            self.state_names += ["reflex"]
        self.param_names = param_names()
        self.nx, self.nu, self.ny, self.n_p = len(self.state_names), 1, 4, len(self.param_names)
        #: the entries params_from_env reads again every period: the leakage draws, then the fault values
        self._per_period = np.array(
            [self.param_names.index(n) for n in ("rand.li", "rand.le1", "rand.le2", "fault.h", "fault.delta",
                                                 "fault.extra_cli", "fault.stuck")]
        )  # fmt: skip
        self.x_sym = ca.SX.sym("x", self.nx)
        self.u_sym = ca.SX.sym("u", 1)
        self.t_sym = ca.SX.sym("t", 1)
        self.p_sym = ca.SX.sym("p", self.n_p)
        self._P = _P(self.p_sym, self.param_names)
        x, u, t, p = self.x_sym, self.u_sym, self.t_sym, self.p_sym
        xdot = self._continuous(x, u, t)
        x_next, hit = self._period(x, u, t, self.n_substeps)
        y_obs = self._observe(x)
        self.f = ca.Function("f", [x, u, t, p], [xdot], ["x", "u", "t", "p"], ["xdot"])
        self.F = ca.Function("F", [x, u, t, p], [x_next, hit], ["x", "u", "t0", "p"], ["x_next", "hit"])
        self.g = ca.Function("g", [x, p], [y_obs], ["x", "p"], ["y"])
        self.df = ca.Function(
            "df", [x, u, t, p], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)], ["x", "u", "t", "p"], ["A", "B"]
        )
        self.dF = ca.Function(
            "dF", [x, u, t, p], [ca.jacobian(x_next, x), ca.jacobian(x_next, u)], ["x", "u", "t0", "p"], ["A", "B"]
        )
        self.dg = ca.Function("dg", [x, p], [ca.jacobian(y_obs, x)], ["x", "p"], ["C"])
        self._periods: dict[int, Any] = {self.n_substeps: self.F}

    def period(self, n_substeps: int) -> Any:
        """``F`` with ``n_substeps`` RK4 substeps (built once per count).

        The kernel raises the count above the configuration's when the orifice law is stiff
        (:meth:`substeps`); ``F`` has the configuration's count, which the closed loop of
        ``blf-chain`` on realistic-v1 never exceeded.
        """
        n = int(n_substeps)
        if not 1 <= n <= MAX_ORIFICE_SUBSTEPS:
            raise ValueError(f"n_substeps must be in 1..{MAX_ORIFICE_SUBSTEPS}, got {n_substeps!r}")
        if n not in self._periods:
            x, u, t = self.x_sym, self.u_sym, self.t_sym
            x_next, hit = self._period(x, u, t, n)
            self._periods[n] = ca.Function(
                f"F{n}", [x, u, t, self.p_sym], [x_next, hit], ["x", "u", "t0", "p"], ["x_next", "hit"]
            )
        return self._periods[n]

    def substeps(self, x: Any, u: float, p: Any) -> int:
        """The RK4 substeps the kernel takes for this period (``exo_gym.plant.orifice_substeps``; numeric).

        ``x`` the state, ``u`` the commanded input, ``p`` a parameter vector. The
        configuration's count unless the v1 orifice law is stiff at this state.
        """
        n = self.n_substeps
        pv = dict(zip(self.param_names, np.asarray(p, dtype=float).ravel(), strict=True))
        if not self.v1 or pv["plant.supply_pressure_pa"] <= 0.0:
            return n
        x = np.asarray(x, dtype=float).ravel()
        cmd = x[4 + self.delay] if self.delay > 0 else float(u)
        target = pv["fault.h"] * cmd + pv["fault.delta"]
        plant = {k.removeprefix("plant."): v for k, v in pv.items() if k.startswith("plant.")}
        ptr = plant["orifice_transition_pa"]

        def root(dp: float) -> float:
            return dp / math.sqrt(math.sqrt(dp * dp + ptr * ptr))

        k = plant["valve_gain_m3_per_s"] / root(plant["rated_land_drop_pa"])
        return int(_orifice_substeps(n, self.dt, k, max(abs(x[4]), abs(target)), x[0], x[2], x[3], plant))

    # -- the expressions ---------------------------------------------------------------------------
    def _applied(self, x: Any, u: Any) -> Any:
        """The valve target of the period: ``h * (delayed command) + delta``."""
        P = self._P
        cmd = x[4 + self.delay] if self.delay > 0 else u
        return P["fault.h"] * cmd + P["fault.delta"]

    def _stage(self, t: Any, s: Any, y, v, p1, p2, valve0, target, k=None, tau_w=None):  # noqa: ANN001, ANN202
        """exo_gym.plant._stage: the chain's derivatives at stage time t (``k``, ``tau_w``: the v1 model's)."""
        P = self._P
        f_ext, q_li, q_le1, q_le2 = _loads(P, t)
        u_max = P["cfg.u_max"]
        opening = ca.if_else(
            P["fault.stuck"] != 0.0,
            valve0,
            _valve_opening(s, valve0, target, P["act.valve_tau_s"], P["act.valve_rate_limit_fs_per_s"] * u_max),
        )
        q_in = _dead_band(opening, P["act.valve_deadband_frac"] * u_max)
        mass = P["plant.mass_kg"]
        f_limb, m_refl = _limb_load(y, v, P, tau_w if self.v1 else None)
        limb = _has_limb(P)
        if self.v1:
            limb = ca.logic_or(limb, _has_wearer(P))
        f_ext = ca.if_else(limb, f_ext + f_limb, f_ext)
        mass = ca.if_else(limb, mass + m_refl, mass)
        cli = P["plant.internal_leak_coeff_m3_per_s_pa"] + P["fault.extra_cli"]
        v0 = _derivatives(y, v, p1, p2, q_in, P, f_ext, q_li, q_le1, q_le2, cli, mass)
        if not self.v1:
            return v0
        v1 = _derivatives_v1(y, v, p1, p2, q_in, P, f_ext, q_li, q_le1, q_le2, cli, mass, k)
        on = _has_v1(P)
        return tuple(ca.if_else(on, a, b) for a, b in zip(v1, v0, strict=True))

    def _continuous(self, x: Any, u: Any, t: Any) -> Any:
        P = self._P
        if not self.chain:
            f_ext, q_li, q_le1, q_le2 = _loads(P, t)
            rhs = _derivatives(
                x[0], x[1], x[2], x[3], self._applied(x, u), P, f_ext, q_li, q_le1, q_le2,
                P["plant.internal_leak_coeff_m3_per_s_pa"], P["plant.mass_kg"],
            )  # fmt: skip
            return ca.vertcat(*rhs)
        # the spool at its current opening (s = 0 of a period): the lag acts through F
        k = _land_gain(P) if self.v1 else None
        tau_w = _wearer_torque(x[0], x[1], t, self.dt, P, x[self.nx - 1])[0] if self.v1 else None
        rhs = self._stage(t, 0.0, x[0], x[1], x[2], x[3], x[4], x[4], k, tau_w)
        return ca.vertcat(*rhs, ca.SX.zeros(self.nx - 4))

    def _period(self, x: Any, u: Any, t0: Any, n_substeps: int) -> tuple[Any, Any]:
        P = self._P
        hs = self.dt / n_substeps
        y, v, p1, p2 = x[0], x[1], x[2], x[3]
        target = self._applied(x, u)
        hit = ca.SX(0.0)
        if not self.chain:
            cli = P["plant.internal_leak_coeff_m3_per_s_pa"]
            m = P["plant.mass_kg"]
            la = _loads(P, t0)
            for s in range(n_substeps):
                t = t0 + s * hs
                lm = _loads(P, t + 0.5 * hs)
                lz = _loads(P, t + hs)
                k1 = _derivatives(y, v, p1, p2, target, P, *la, cli, m)
                k2 = _derivatives(
                    y + 0.5 * hs * k1[0], v + 0.5 * hs * k1[1], p1 + 0.5 * hs * k1[2], p2 + 0.5 * hs * k1[3],
                    target, P, *lm, cli, m,
                )  # fmt: skip
                k3 = _derivatives(
                    y + 0.5 * hs * k2[0], v + 0.5 * hs * k2[1], p1 + 0.5 * hs * k2[2], p2 + 0.5 * hs * k2[3],
                    target, P, *lm, cli, m,
                )  # fmt: skip
                k4 = _derivatives(
                    y + hs * k3[0], v + hs * k3[1], p1 + hs * k3[2], p2 + hs * k3[3], target, P, *lz, cli, m
                )
                y, v, p1, p2 = self._rk4_update((y, v, p1, p2), k1, k2, k3, k4, hs)
                y, v, p1, p2, h = _project(y, v, p1, p2, P)
                hit = ca.logic_or(hit, h)
                la = lz
            return ca.vertcat(y, v, p1, p2), hit
        valve0 = x[4]
        h2 = 0.5 * hs
        k = tau_w = reflex = None
        if self.v1:
            k = _land_gain(P)
            tau_w, reflex = _wearer_torque(y, v, t0, self.dt, P, x[self.nx - 1])
            tau_w = ca.if_else(_has_wearer(P), tau_w, 0.0)
            reflex = ca.if_else(_has_wearer(P), reflex, x[self.nx - 1])
        for j in range(n_substeps):
            s = j * hs
            t = t0 + s
            k1 = self._stage(t, s, y, v, p1, p2, valve0, target, k, tau_w)
            k2 = self._stage(
                t + h2, s + h2, y + h2 * k1[0], v + h2 * k1[1], p1 + h2 * k1[2], p2 + h2 * k1[3], valve0, target,
                k, tau_w,
            )  # fmt: skip
            k3 = self._stage(
                t + h2, s + h2, y + h2 * k2[0], v + h2 * k2[1], p1 + h2 * k2[2], p2 + h2 * k2[3], valve0, target,
                k, tau_w,
            )  # fmt: skip
            k4 = self._stage(
                t + hs, s + hs, y + hs * k3[0], v + hs * k3[1], p1 + hs * k3[2], p2 + hs * k3[3], valve0, target,
                k, tau_w,
            )  # fmt: skip
            y, v, p1, p2 = self._rk4_update((y, v, p1, p2), k1, k2, k3, k4, hs)
            y, v, p1, p2, h = _project(y, v, p1, p2, P)
            hit = ca.logic_or(hit, h)
        u_max = P["cfg.u_max"]
        valve1 = ca.if_else(
            P["fault.stuck"] != 0.0,
            valve0,
            _valve_opening(self.dt, valve0, target, P["act.valve_tau_s"], P["act.valve_rate_limit_fs_per_s"] * u_max),
        )
        buf = [u] + [x[5 + j] for j in range(self.delay - 1)] if self.delay > 0 else []
        extra = [reflex] if self.v1 else []
        return ca.vertcat(y, v, p1, p2, valve1, *buf, *extra), hit

    @staticmethod
    def _rk4_update(z, k1, k2, k3, k4, hs):  # noqa: ANN001, ANN205
        c = hs / 6.0
        return tuple(z[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4))

    def _observe(self, x: Any) -> Any:
        return ca.vertcat(x[0], x[1], x[2], x[3])

    # -- parameter vectors -----------------------------------------------------------------------
    def param_vector(self, **values: float) -> np.ndarray:
        """A parameter vector from named entries (``param_vector(**{"fault.h": 0.5})``); the rest zero."""
        p = np.zeros(self.n_p)
        at = {n: i for i, n in enumerate(self.param_names)}
        for name, v in values.items():
            if name not in at:
                raise KeyError(f"unknown parameter {name!r}")
            p[at[name]] = v
        return p

    def _fill(
        self,
        plant: Any,
        act: Any,
        limb: Any,
        sig: Any | None,
        h: float = 1.0,
        delta: float = 0.0,
        extra_cli: float = 0.0,
        stuck: bool = False,
        rand: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> np.ndarray:
        vals: dict[str, float] = {}
        for n in _PLANT:
            vals[f"plant.{n}"] = _record_value(plant, n)
        for n in _ACT:
            vals[f"act.{n}"] = _record_value(act, n)
        for n in _LIMB:
            vals[f"limb.{n}"] = _record_value(limb, n)
        g = self.config.geometry
        for n in _GEOM:
            vals[f"geom.{n}"] = float(getattr(g, n))
        vals["cfg.u_max"] = float(self.config.u_max)
        if sig is not None:
            for s in DISTURBANCE_NAMES:
                for j in range(SIGNAL_WIDTH):
                    vals[f"sig.{s}[{j}]"] = float(sig[s][j])
        vals.update({"rand.li": rand[0], "rand.le1": rand[1], "rand.le2": rand[2]})
        vals.update({"fault.h": h, "fault.delta": delta, "fault.extra_cli": extra_cli, "fault.stuck": float(stuck)})
        if vals["act.valve_natural_frequency_rad_s"] > 0.0:
            raise ValueError(
                "act.valve_natural_frequency_rad_s > 0: the second-order spool is not in the symbolic model"
            )
        if not self.v1:
            on = [n for n in _V1_PLANT if vals[f"plant.{n}"] > 0.0]
            on += [n for n in ("resistance_torque_nm", "reflex_gain_nm_s_per_rad") if vals[f"limb.{n}"] > 0.0]
            if on:
                raise ValueError(
                    f"these parameters have v1 effects ({', '.join(on)}): build SymbolicModel(..., chain=True, v1=True)"
                )
        return self.param_vector(**vals)

    def nominal_params(
        self,
        actuation: ActuationParams | None = None,
        limb: LimbParams | None = None,
        *,
        plant: PlantParams | None = None,
        h: float = 1.0,
        delta: float = 0.0,
    ) -> np.ndarray:
        """What a controller may know: a nominal plant (default the configuration's), the given chain and limb.

        No disturbance signals and no leakage draws (the model of :mod:`baselines._model`),
        a healthy actuator unless ``h`` and ``delta`` say otherwise. On a v1 tier pass the
        plant at the tier's nominal v1 values (``baselines.mpc.nominal_design``).
        """

        class _Rec(dict):
            pass

        def rec(obj: Any) -> dict:
            return _Rec({f.name: getattr(obj, f.name) for f in fields(obj)})

        return self._fill(
            rec(plant or self.config.plant), rec(actuation or ActuationParams()), rec(limb or LimbParams()), None, h,
            delta,
        )  # fmt: skip

    def params_from_env(
        self, env: Any, i: int = 0, *, k: int | None = None, episode: np.ndarray | None = None
    ) -> np.ndarray:
        """Privileged: the true parameters of env ``i``'s episode for the period ``k`` (default: the current one).

        Reads the engine's records (``env.unwrapped._engine.b``): the drawn plant, chain,
        limb and signals, the period's leakage draws and fault values (h, delta, leakage
        growth, stuck valve), as the kernel's stepping loop (``kernels._stepping_loop``) computes them.

        ``episode``: an earlier result of this call for the same env and episode. Only the
        entries that change from period to period (the leakage draws and the fault values)
        are then read again, into a copy of it; the rest of an episode's draw is fixed at its
        reset. The result is the same as without it, at a fraction of the cost (the records'
        fields are not walked again).
        """
        eng = getattr(env, "unwrapped", env)._engine
        b, c = eng.b, eng.cfg[0]
        k = int(b.k[i]) if k is None else int(k)
        t0 = k * float(c["dt_s"])
        h, d, extra, stuck = _faults_at(b.faults[i : i + 1], t0, float(c["delta_max"]))
        if not self.chain:
            extra, stuck = 0.0, False
        base = STEP_STREAM + 3 * k
        rand = tuple(float(_uniform(b.keys[i], np.int64(base + j))) for j in range(3))
        if episode is None:
            return self._fill(b.plant[i], b.act[i], b.limb[i], b.sig[i], h, d, extra, stuck, rand)
        p = np.array(episode, dtype=float)
        if p.shape != (self.n_p,):
            raise ValueError(f"episode must be a parameter vector of shape ({self.n_p},), got shape {p.shape}")
        p[self._per_period] = (*rand, h, d, extra, float(stuck))
        return p

    def state_from_env(self, env: Any, i: int = 0) -> np.ndarray:
        """Privileged: env ``i``'s true state in this model's layout (spool, command buffer, reflex included).

        The buffer holds the commands the env received in the last ``d`` periods, newest first
        (zero before the episode's start), as :func:`exo_gym.sensing.delayed_command` keeps them.
        """
        b = getattr(env, "unwrapped", env)._engine.b
        st = b.state[i]
        x = [st["y_m"], st["v_m_s"], st["p1_pa"], st["p2_pa"]]
        if self.chain:
            k, n = int(b.k[i]), st["u_hist"].shape[0]
            x += [st["valve"]] + [st["u_hist"][(k - j) % n] if k - j >= 0 else 0.0 for j in range(1, self.delay + 1)]
        if self.v1:
            x.append(st["reflex"])
        return np.array(x, dtype=float)


def _orifice_substeps(nsub: int, dt: float, k: float, x_abs: float, y: float, p1: float, p2: float, plant: dict) -> int:
    """exo_gym.plant.orifice_substeps in Python, on a dict of the plant's fields."""
    if x_abs <= 0.0:
        return nsub
    ps, pt, ptr = plant["supply_pressure_pa"], plant["tank_pressure_pa"], plant["orifice_transition_pa"]
    dp = 0.25 * max(0.0, min(ps - p1, ps - p2, p1 - pt, p2 - pt))
    q = dp * dp + ptr * ptr
    slope = (0.5 * dp * dp + ptr * ptr) / (q * math.sqrt(math.sqrt(q)))
    beta = plant["oil_bulk_modulus_pa"] if plant["oil_bulk_modulus_pa"] > 0.0 else plant["bulk_modulus_pa"]
    vh = plant["hose_volume_m3"]
    wall = vh / plant["hose_bulk_modulus_pa"] if plant["hose_bulk_modulus_pa"] > 0.0 else 0.0
    c1 = (plant["volume_bore_m3"] + plant["area_bore_m2"] * y + vh) / beta + wall
    c2 = (plant["volume_rod_m3"] - plant["area_rod_m2"] * y + vh) / beta + wall
    lam = k * x_abs * slope / max(min(c1, c2), 1e-18)
    n = int(math.ceil(dt * lam / _ORIFICE_H_LAMBDA))
    return min(MAX_ORIFICE_SUBSTEPS, max(nsub, n))


@nb.njit(cache=True)
def _faults_at(f, t0, delta_max):  # pragma: no cover - compiled
    """(h, delta, leakage growth, stuck) of a (1,) fault record at t0, as the kernel's stepping loop computes them."""
    h, d = fault_values(f[0], t0, delta_max)
    return h, d, leak_growth(f[0], t0), valve_stuck(f[0], t0)


@nb.njit(cache=True)
def _uniform(key, counter):  # pragma: no cover - compiled
    return uniform(key, counter)
