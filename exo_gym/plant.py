"""The EHA dynamics: one compiled right-hand side and integrator over a batch axis.

This module is the only place the equations of motion are written. The engine
(:mod:`exo_gym.engine`), the controllers' models (:mod:`baselines`) and the tests all
call it. It knows nothing of observations, rewards or episodes (:mod:`exo_gym.task`).

State ``(y [m], dy/dt [m/s], P1 [Pa], P2 [Pa])``; paper Eqs. (1)-(4)::

    m y''  = P1 S1 - P2 S2 - c y' - fe(t) - fh(t)
    P1'    = beta / (V1 + S1 y) (Q1 - S1 y' - Qli - Cli (P1 - P2) - dle1)
    P2'    = beta / (V2 - S2 y) (S2 y' - Q2 + Qli + Cli (P1 - P2) - dle2)
    Q1 = ks u, Q2 = ks u / rho   if y' >= 0;   Q1 = rho ks u, Q2 = ks u   if y' < 0   (Eq. 3)
    u  = h(t) u_c + delta(t)                                                      (Eq. 4)

The project adds ideal anti-cavitation check valves and relief valves (deviation P1
in ``docs/deviations.md``): after every substep each chamber pressure is projected onto
``[P_charge, P_relief]``. Without them the paper's positive-mean leakages drain both
chambers below zero absolute pressure within about one second.

The realistic tiers add (``docs/realism.md``), each the identity at its default:

* the valve: ``u`` is the spool's *target*; the spool opening follows it with a
  first-order lag and a slew-rate limit, solved exactly within the period
  (:func:`valve_opening`), and the flow sees the opening through a dead band;
* the limb (:func:`limb_load`): the shank's gravity, passive elastic moment and damping
  as a force on the rod through the moment arm ``J = dy/dtheta``, and its inertia as
  the reflected mass ``I / J^2``;
* internal-leakage growth: an increase of Cli (a fault, :mod:`exo_gym.faults`).

The v1 tiers add (``docs/realism.md``, "v1 tiers"), each the identity at its default, so
that the v0 tiers run the same arithmetic bit for bit (:func:`derivatives_v1`):

* orifice flow (:func:`valve_flows`): a zero-lapped four-land servo valve between the
  supply pressure ``Ps`` and the tank ``Pt``. With ``K = ks / phi(dP_r)`` (``dP_r`` the
  rated drop per land, 3.5 MPa) and ``phi(dp) = dp / (dp^2 + p_tr^2)^(1/4)``::

      x >= 0:  Q1 = K x phi(Ps - P1),   Q2 = K x phi(P2 - Pt)
      x <  0:  Q1 = K x phi(P1 - Pt),   Q2 = K x phi(Ps - P2)

  (Q1 into the bore chamber, Q2 out of the rod chamber, x the spool opening in valve
  units after the dead band). At a meter-in drop of ``dP_r`` the meter-in flow is the
  paper's ``ks u``; the paper's law is this one with the meter-in land held at its rated
  drop and the meter-out flow following by continuity. ``phi`` is the signed square root
  regularised below the transition pressure ``p_tr`` (linear there, smooth for RK4);
* seal friction (:func:`seal_friction`), Simscape's smooth Stribeck form on top of the
  viscous term: ``F = sqrt(2e) (F_brk - F_C) exp(-(v/v_St)^2) v/v_St + F_C tanh(v/v_C)``,
  ``v_St = sqrt(2) v_brk``, ``v_C = v_brk / 10``;
* an effective bulk modulus (:func:`capacitance`) that falls with pressure by the
  entrained air (isothermal) and a hose volume with wall compliance on each side: the
  chamber's hydraulic capacitance is ``(V + V_h) / beta(P) + V_h / beta_h`` with
  ``beta(P) = beta_L (1 + r pa/P) / (1 + r beta_L pa / P^2)``, ``r = alpha / (1 - alpha)``;
* the wearer's active torque (:func:`wearer_torque`): voluntary resistance and a
  velocity-dependent stretch reflex, held over the control period like the command;
* a second-order spool (:func:`valve_opening2`, natural frequency and damping ratio) in
  place of the first-order lag, solved exactly within the period.

Time discretisation: the commanded input, the fault values and the ``rand(1)`` draws of
the leakages are held over one control period ``dt`` (zero-order hold, evaluated at its
start); fe, fh, the sinusoidal leakage terms, the valve opening and the limb load are
evaluated at every RK4 stage. Each control period is integrated by ``n_substeps``
classical RK4 steps. After every substep the rod is projected onto its stroke
(inelastic end stop: position clamped, velocity into the stop zeroed, the ``hit_stop``
flag raised) and the pressures onto the valve limits.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from exo_gym.disturbances import SIGNAL_BANK_DTYPE
from exo_gym.geometry import angle_of_rod, rod_kinematics
from exo_gym.params import PlantParams
from exo_gym.signals import (
    PHASOR_RESEED_PERIODS,
    phasor_restep,
    phasor_seed,
    phasor_value,
    signal_value,
)

__all__ = [
    "ATMOSPHERIC_PA", "GRAVITY_M_S2", "capacitance", "derivatives_of", "derivatives_v1", "has_limb",
    "integrate_period", "limb_load", "orifice_root", "project", "rhs", "rhs_vector", "rk4_substep", "seal_friction",
    "stage_loads", "start_period_loads", "valve_flows", "valve_law_flows", "valve_opening", "valve_opening2",
    "wearer_torque",
]  # fmt: skip

#: Standard gravity [m/s^2].
GRAVITY_M_S2 = 9.80665
_DEG = math.pi / 180.0
#: Atmospheric pressure [Pa]: the entrained air's fraction is stated there.
ATMOSPHERIC_PA = 101325.0
_SQRT_2E = math.sqrt(2.0 * math.e)
_SQRT_2 = math.sqrt(2.0)
#: Floor of the pressure in the air model [Pa] (an RK4 stage may overshoot below the charge pressure).
_P_FLOOR_PA = 1e3


@nb.njit(cache=True, inline="always")
def loads_at(sig, t, r_li, r_le1, r_le2):  # pragma: no cover - compiled
    """(fe + fh [N], Qli, dle1, dle2 [m^3/s]) at time t with held leakage draws."""
    f_ext = signal_value(sig.fe_n, t, 0.0) + signal_value(sig.fh_n, t, 0.0)
    return (
        f_ext,
        signal_value(sig.q_li_m3_s, t, r_li),
        signal_value(sig.q_le1_m3_s, t, r_le1),
        signal_value(sig.q_le2_m3_s, t, r_le2),
    )


@nb.njit(cache=True, error_model="numpy")
def _loads_exact(sig, t, r_li, r_le1, r_le2):  # pragma: no cover - compiled
    """:func:`loads_at` as a called function: the integrators' ``exact_sines`` path, compiled once."""
    return loads_at(sig, t, r_li, r_le1, r_le2)


@nb.njit(cache=True, inline="always")
def _seed_loads(sig, ph, t, step):  # pragma: no cover - compiled
    """Start the load signals' rotated sinusoids at time t on a grid of ``step`` [s] (signals.phasor_seed)."""
    phasor_seed(sig.fe_n, t, step, ph[0])
    phasor_seed(sig.fh_n, t, step, ph[1])
    phasor_seed(sig.q_li_m3_s, t, step, ph[2])
    phasor_seed(sig.q_le1_m3_s, t, step, ph[3])
    phasor_seed(sig.q_le2_m3_s, t, step, ph[4])


@nb.njit(cache=True, inline="always")
def _restep_loads(sig, ph, step):  # pragma: no cover - compiled
    """Keep the load signals' sinusoids where they are; change their grid to spacing ``step`` [s]."""
    phasor_restep(sig.fe_n, step, ph[0])
    phasor_restep(sig.fh_n, step, ph[1])
    phasor_restep(sig.q_li_m3_s, step, ph[2])
    phasor_restep(sig.q_le1_m3_s, step, ph[3])
    phasor_restep(sig.q_le2_m3_s, step, ph[4])


@nb.njit(cache=True, inline="always")
def _loads_now(sig, ph, r_li, r_le1, r_le2, advance):  # pragma: no cover - compiled
    """:func:`loads_at` from the rotated sinusoids: at their grid time, or with ``advance`` one grid step on (moved there)."""
    f_ext = phasor_value(sig.fe_n, ph[0], 0.0, advance) + phasor_value(sig.fh_n, ph[1], 0.0, advance)
    return (
        f_ext,
        phasor_value(sig.q_li_m3_s, ph[2], r_li, advance),
        phasor_value(sig.q_le1_m3_s, ph[3], r_le1, advance),
        phasor_value(sig.q_le2_m3_s, ph[4], r_le2, advance),
    )


@nb.njit(cache=True, inline="always")
def start_period_loads(st, sig, k, t0, hs, exact):  # pragma: no cover - compiled
    """Ready the load signals for period k from t0 [s] with substeps of ``hs`` [s] (see :func:`integrate_period`).

    Seeds the rotated sinusoids (``st.load_phasor``) with ``sin`` at the first period, every
    :data:`~exo_gym.signals.PHASOR_RESEED_PERIODS` periods and whenever the record was not
    advanced to period k by the previous one (``st.phasor_k``); nothing with ``exact``.
    Returns whether it seeded them.
    """
    seed = not exact and (k % PHASOR_RESEED_PERIODS == 0 or st.phasor_k != k)
    if seed:
        _seed_loads(sig, st.load_phasor, t0, 0.5 * hs)
    return seed


@nb.njit(cache=True, inline="always")
def stage_loads(sig, ph, t0, hs, s, r0, r1, r2, exact):  # pragma: no cover - compiled
    """The loads (f_ext [N], Qli, dle1, dle2 [m^3/s]) at stage time s of a period: t0 + s hs / 2, s = 0 .. 2 nsub.

    Taken once each, in the order of s (the rotation moves the sinusoids one half substep on
    at each s > 0); with ``exact``, by ``sin`` at that time.
    """
    if exact:
        t = t0 + (max(s - 1, 0) // 2) * hs
        return _loads_exact(sig, t + (0.0 if s == 0 else (0.5 * hs if s % 2 == 1 else hs)), r0, r1, r2)
    return _loads_now(sig, ph, r0, r1, r2, s != 0)


@nb.njit(cache=True, inline="always")
def valve_law_flows(u, plant):  # pragma: no cover - compiled
    """(Q1, Q2) [m^3/s] of the ideal valve at command u, for forward and for backward motion (paper Eq. 3).

    Returns ``(Q1 forward, Q2 forward, Q1 backward, Q2 backward)``: the flow gain depends on
    the direction of motion, which :func:`derivatives_with_flows` picks per stage.
    """
    ks = plant.valve_gain_m3_per_s
    rho = plant.area_bore_m2 / plant.area_rod_m2
    return ks * u, ks * u / rho, rho * ks * u, ks * u


@nb.njit(cache=True, inline="always")
def derivatives_of(
    y, v, p1, p2, u, q1f, q2f, q1b, q2b, s1, s2, beta, vol1, vol2, friction, valve_model, f_ext, q_li, q_le1, q_le2,
    cli, mass,
):  # fmt: skip  # pragma: no cover - compiled
    """The ideal plant's time derivative (dy, dv, dP1, dP2) in SI, every input a number (paper Eqs. 1-3).

    ``q1f, q2f, q1b, q2b`` [m^3/s] are the valve law's flows at command u for forward and
    backward motion (:func:`valve_law_flows`); ``s1, s2`` the areas [m^2], ``beta`` the bulk
    modulus [Pa], ``vol1, vol2`` the chambers' volumes at y = 0 [m^3], ``friction`` the
    viscous coefficient [N s/m], ``valve_model`` the plant's valve-law flag (0: the flow gain
    follows the direction of motion, else the command's sign), ``f_ext`` [N] and the
    leakages [m^3/s] the loads, ``cli`` [m^3/(s Pa)] the internal leakage coefficient,
    ``mass`` [kg]. The same code runs on one env (:func:`derivatives_with_flows`) and on
    lanes of envs (the vector env's ideal stepping loop): a choice, never a branch, so that
    the compiler can vectorise it.
    """
    # Valve law, paper Eq. (3): the flow gain depends on the direction of motion.
    forward = v >= 0.0 if valve_model == 0.0 else u >= 0.0
    q1 = q1f if forward else q1b
    q2 = q2f if forward else q2b
    q_int = q_li + cli * (p1 - p2)
    dp1 = beta / (vol1 + s1 * y) * (q1 - s1 * v - q_int - q_le1)
    dp2 = beta / (vol2 - s2 * y) * (s2 * v - q2 + q_int - q_le2)
    dv = (p1 * s1 - p2 * s2 - friction * v - f_ext) / mass
    return v, dv, dp1, dp2


@nb.njit(cache=True, inline="always")
def derivatives_with_flows(y, v, p1, p2, u, flows, plant, f_ext, q_li, q_le1, q_le2, cli, mass):  # pragma: no cover
    """:func:`derivatives` with the valve law's flows at u already taken (:func:`valve_law_flows`).

    The integrator of a period with one command takes them once a period instead of once a stage.
    """
    return derivatives_of(
        y, v, p1, p2, u, flows[0], flows[1], flows[2], flows[3], plant.area_bore_m2, plant.area_rod_m2,
        plant.bulk_modulus_pa, plant.volume_bore_m3, plant.volume_rod_m3, plant.friction_n_s_per_m,
        plant.valve_model, f_ext, q_li, q_le1, q_le2, cli, mass,
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def derivatives(y, v, p1, p2, u, plant, f_ext, q_li, q_le1, q_le2, cli, mass):  # pragma: no cover - compiled
    """Time derivative (dy, dv, dP1, dP2) in SI for given loads, leakage coefficient and moving mass."""
    return derivatives_with_flows(
        y, v, p1, p2, u, valve_law_flows(u, plant), plant, f_ext, q_li, q_le1, q_le2, cli, mass
    )


@nb.njit(cache=True, inline="always")
def orifice_root(dp, p_tr):  # pragma: no cover - compiled
    """Regularised signed square root ``dp / (dp^2 + p_tr^2)^(1/4)`` [Pa^0.5] of a land's drop dp [Pa]."""
    return dp / math.sqrt(math.sqrt(dp * dp + p_tr * p_tr))


@nb.njit(cache=True, inline="always")
def valve_flows(x, p1, p2, plant, k):  # pragma: no cover - compiled
    """(Q1 into the bore chamber, Q2 out of the rod chamber) [m^3/s] of the zero-lapped valve at opening x.

    ``k`` is the land gain ``ks / phi(dP_r)`` [m^3/s per valve unit per Pa^0.5].
    """
    ps = plant.supply_pressure_pa
    pt = plant.tank_pressure_pa
    ptr = plant.orifice_transition_pa
    if x >= 0.0:
        return k * x * orifice_root(ps - p1, ptr), k * x * orifice_root(p2 - pt, ptr)
    return k * x * orifice_root(p1 - pt, ptr), k * x * orifice_root(ps - p2, ptr)


@nb.njit(cache=True, inline="always")
def land_gain(plant):  # pragma: no cover - compiled
    """``ks / phi(dP_r)``: the land gain that passes ``ks u`` at the rated land drop."""
    return plant.valve_gain_m3_per_s / orifice_root(plant.rated_land_drop_pa, plant.orifice_transition_pa)


#: Largest RK4 step of the orifice law's fastest pressure mode, as a multiple of its time constant
#: (RK4's real-axis stability limit is 2.785).
_ORIFICE_H_LAMBDA = 1.5
#: Most substeps one control period may take for the orifice law's stiffness.
MAX_ORIFICE_SUBSTEPS = 64


@nb.njit(cache=True, inline="always")
def orifice_substeps(nsub, dt, k, x_abs, y, p1, p2, plant):  # pragma: no cover - compiled
    """RK4 substeps for a period whose spool opening stays within ``x_abs`` [valve units].

    The fastest pressure mode of a chamber behind an open land relaxes at
    ``lambda = K |x| phi'(dp) / C`` [1/s], with ``phi'(dp) = (dp^2/2 + p_tr^2) / (dp^2 + p_tr^2)^(5/4)``
    (``p_tr^(-1/2)`` at a vanishing drop). It is bounded with the smallest of the four land
    drops at the period's start, quartered (the drops move within the period), and the air-free
    oil's capacitance (the smallest); the substep keeps ``h lambda <= 1.5``. In closed loop
    (``blf-chain`` on realistic-v1) every period kept the default 2; under full-scale random
    actions the mean was 5.1 and the largest 20.
    """
    if x_abs <= 0.0:
        return nsub
    ps, pt, ptr = plant.supply_pressure_pa, plant.tank_pressure_pa, plant.orifice_transition_pa
    dp = 0.25 * max(0.0, min(ps - p1, ps - p2, p1 - pt, p2 - pt))
    q = dp * dp + ptr * ptr
    slope = (0.5 * dp * dp + ptr * ptr) / (q * math.sqrt(math.sqrt(q)))
    beta = plant.oil_bulk_modulus_pa if plant.oil_bulk_modulus_pa > 0.0 else plant.bulk_modulus_pa
    vh = plant.hose_volume_m3
    wall = vh / plant.hose_bulk_modulus_pa if plant.hose_bulk_modulus_pa > 0.0 else 0.0
    c1 = (plant.volume_bore_m3 + plant.area_bore_m2 * y + vh) / beta + wall
    c2 = (plant.volume_rod_m3 - plant.area_rod_m2 * y + vh) / beta + wall
    lam = k * x_abs * slope / max(min(c1, c2), 1e-18)
    n = int(math.ceil(dt * lam / _ORIFICE_H_LAMBDA))
    return min(MAX_ORIFICE_SUBSTEPS, max(nsub, n))


@nb.njit(cache=True, inline="always")
def seal_friction(v, plant):  # pragma: no cover - compiled
    """Coulomb and Stribeck friction of the seals [N] at rod velocity v (the viscous part is separate)."""
    vb = plant.breakaway_velocity_m_s
    fc = plant.coulomb_friction_n
    f = fc * math.tanh(v * 10.0 / vb) if fc > 0.0 else 0.0
    fs = plant.breakaway_friction_n - fc
    if fs > 0.0:
        r = v / (_SQRT_2 * vb)
        f += _SQRT_2E * fs * math.exp(-r * r) * r
    return f


@nb.njit(cache=True, inline="always")
def capacitance(volume, p, plant):  # pragma: no cover - compiled
    """Hydraulic capacitance dV/dP [m^3/Pa] of a chamber of geometric ``volume`` [m^3] at pressure p [Pa]."""
    vh = plant.hose_volume_m3
    beta = plant.oil_bulk_modulus_pa
    if beta > 0.0:
        a = plant.air_fraction
        if a > 0.0:
            pe = max(p, _P_FLOOR_PA)
            q = a / (1.0 - a) * ATMOSPHERIC_PA / pe
            beta = beta * (1.0 + q) / (1.0 + q * beta / pe)
    else:
        beta = plant.bulk_modulus_pa
    c = (volume + vh) / beta
    if plant.hose_bulk_modulus_pa > 0.0:
        c += vh / plant.hose_bulk_modulus_pa
    return c


@nb.njit(cache=True, inline="always")
def derivatives_v1(y, v, p1, p2, x, plant, f_ext, q_li, q_le1, q_le2, cli, mass, k):  # pragma: no cover
    """:func:`derivatives` with the v1 effects: orifice flow (if ``Ps > 0``), seal friction, capacitance.

    ``x`` is the flow-effective spool opening [valve units]; ``k`` the land gain (:func:`land_gain`).
    """
    s1 = plant.area_bore_m2
    s2 = plant.area_rod_m2
    if plant.supply_pressure_pa > 0.0:
        q1, q2 = valve_flows(x, p1, p2, plant, k)
    else:
        ks = plant.valve_gain_m3_per_s
        rho = s1 / s2
        forward = v >= 0.0 if plant.valve_model == 0.0 else x >= 0.0
        q1 = ks * x if forward else rho * ks * x
        q2 = ks * x / rho if forward else ks * x
    q_int = q_li + cli * (p1 - p2)
    dp1 = (q1 - s1 * v - q_int - q_le1) / capacitance(plant.volume_bore_m3 + s1 * y, p1, plant)
    dp2 = (s2 * v - q2 + q_int - q_le2) / capacitance(plant.volume_rod_m3 - s2 * y, p2, plant)
    dv = (p1 * s1 - p2 * s2 - plant.friction_n_s_per_m * v - seal_friction(v, plant) - f_ext) / mass
    return v, dv, dp1, dp2


@nb.njit(cache=True, inline="always")
def has_v1(plant):  # pragma: no cover - compiled
    """Whether any v1 hydraulic effect is on (else the v0 arithmetic runs, bit for bit)."""
    return (
        plant.supply_pressure_pa > 0.0 or plant.coulomb_friction_n > 0.0 or plant.breakaway_friction_n > 0.0
        or plant.oil_bulk_modulus_pa > 0.0 or plant.hose_volume_m3 > 0.0 or plant.hose_bulk_modulus_pa > 0.0
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def rhs(t, y, v, p1, p2, u, plant, sig, r_li, r_le1, r_le2):  # pragma: no cover - compiled
    """Time derivative (dy, dv, dP1, dP2) in SI of the paper's plant at time t [s].

    ``u`` is the applied valve input (after the fault), ``plant`` a
    :data:`~exo_gym.params.PLANT_DTYPE` record, ``sig`` a signal-bank record, ``r_*``
    the held uniform draws of the three leakages. No limb and an ideal valve.
    """
    f_ext, q_li, q_le1, q_le2 = loads_at(sig, t, r_li, r_le1, r_le2)
    return derivatives(
        y, v, p1, p2, u, plant, f_ext, q_li, q_le1, q_le2, plant.internal_leak_coeff_m3_per_s_pa, plant.mass_kg
    )


@nb.njit(cache=True, inline="always")
def passive_knee_moment(theta_deg, hip_deg):  # pragma: no cover - compiled
    """Passive elastic knee moment [N m], flexion positive (Riener & Edrich 1999, ankle at 0 deg)."""
    return (
        math.exp(1.800 - 0.0352 * theta_deg + 0.0217 * hip_deg)
        - math.exp(-3.971 + 0.0495 * theta_deg - 0.0128 * hip_deg)
        - 4.820
        + math.exp(2.220 - 0.150 * theta_deg)
    )


@nb.njit(cache=True, error_model="numpy")
def _linkage_trig(y, cfg):  # pragma: no cover - compiled
    """(theta, J, J', cos(theta)) of rod position y by the linkage's cosines and sines (``exact_sines``).

    A called function, not inlined: the compatibility path is compiled once.
    """
    th = angle_of_rod(y, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    _, jac, djac = rod_kinematics(th, 1.0, 0.0, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    return th, jac, djac, math.cos(th)


@nb.njit(cache=True, inline="always")
def _limb_torque(y, limb, cfg, v):  # pragma: no cover - compiled
    """(passive knee torque tau [N m], J, J', theta') of the limb at rod state (y, v).

    The linkage's angle phi = theta - offset has ``cos(phi) = c`` (the law of cosines of
    :func:`~exo_gym.geometry.angle_of_rod`, clipped to [-1, 1]) and ``sin(phi) = sqrt(1 - c^2)``
    (0 <= phi <= pi), so J, J' and gravity's ``cos(theta)`` follow from c by algebra: one
    arccosine (for the passive moment's angle) instead of an arccosine, two cosines and a sine.
    The same values to rounding; with the config's ``exact_sines`` the trigonometric form.
    """
    l5, l6 = cfg.l5_m, cfg.l6_m
    if cfg.exact_sines != 0.0:
        th, jac, djac, cos_th = _linkage_trig(y, cfg)
    else:
        c = (l6 * l6 + l5 * l5 - (y + cfg.l7_m) * (y + cfg.l7_m)) / (2.0 * l6 * l5)
        c = min(1.0, max(-1.0, c))
        th = math.acos(c) + cfg.theta_offset_rad
        sn = math.sqrt(1.0 - c * c)
        b = 2.0 * l5 * l6
        r = math.sqrt(l5 * l5 + l6 * l6 - b * c)
        jac = b * sn / (2.0 * r)
        djac = b * c / (2.0 * r) - jac * jac / r
        cos_th = c * cfg.cos_theta_offset - sn * cfg.sin_theta_offset
    dth = v / jac
    tau = (
        limb.mass_kg * GRAVITY_M_S2 * limb.com_distance_m * cos_th
        + limb.passive_scale * passive_knee_moment(th / _DEG, limb.hip_flexion_deg)
        - limb.damping_nm_s_per_rad * dth
    )
    return tau, jac, djac, dth


@nb.njit(cache=True, inline="always")
def _limb_force(tau, jac, djac, dth, limb):  # pragma: no cover - compiled
    """(force opposing the rod [N], reflected mass [kg]) of a knee torque tau at moment arm J."""
    inv_j2 = 1.0 / (jac * jac)
    return -tau / jac - limb.inertia_kg_m2 * djac * dth * dth * inv_j2, limb.inertia_kg_m2 * inv_j2


@nb.njit(cache=True, inline="always")
def limb_load(y, v, limb, cfg):  # pragma: no cover - compiled
    """(force opposing the rod [N], reflected mass [kg]) of the limb at rod state (y, v).

    With theta(y), ``J = dy/dtheta`` and ``J' = dJ/dtheta`` from the linkage, the knee's
    torque balance ``I theta'' = J F_rod + tau`` with ``tau = m g r cos(theta) + M_p -
    b theta'``, ``theta' = v / J`` and ``y'' = J theta'' + J' theta'^2`` gives, on the rod,
    ``(m_rod + I / J^2) y'' = ... - f`` with ``f = -tau / J - I J' theta'^2 / J^2``.
    """
    tau, jac, djac, dth = _limb_torque(y, limb, cfg, v)
    return _limb_force(tau, jac, djac, dth, limb)


@nb.njit(cache=True, inline="always")
def limb_load_v1(y, v, limb, cfg, tau_w):  # pragma: no cover - compiled
    """:func:`limb_load` with the wearer's active torque ``tau_w`` [N m, flexion positive] on the knee."""
    tau, jac, djac, dth = _limb_torque(y, limb, cfg, v)
    return _limb_force(tau + tau_w, jac, djac, dth, limb)


@nb.njit(cache=True, inline="always")
def has_wearer(limb):  # pragma: no cover - compiled
    """Whether the wearer acts on the knee (voluntary resistance or stretch reflex)."""
    return limb.resistance_torque_nm > 0.0 or limb.reflex_gain_nm_s_per_rad > 0.0


@nb.njit(cache=True, inline="always")
def resistance_activation(t, limb):  # pragma: no cover - compiled
    """Voluntary activation a(t) in [0, 1]: linear ramps of ``resistance_ramp_s`` inside the window."""
    r = limb.resistance_ramp_s
    return max(0.0, min(1.0, (t - limb.resistance_on_s) / r, (limb.resistance_off_s - t) / r))


@nb.njit(cache=True, inline="always")
def wearer_torque(y, v, t, dt, limb, cfg, reflex):  # pragma: no cover - compiled
    """(the wearer's knee torque [N m] over the period starting at t, the reflex state after it).

    Voluntary resistance ``-a(t) R w / sqrt(w^2 + w_r^2)`` at knee rate ``w``, plus the stretch
    reflex ``-K s``, where the reflex state ``s`` [rad/s] follows the rate beyond the threshold,
    ``sign(w) max(|w| - w_th, 0)``, through a first-order lag of ``reflex_tau_s`` (exact over
    the period; the torque of this period uses the state at its start).
    """
    th = angle_of_rod(y, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    _, jac, _ = rod_kinematics(th, 1.0, 0.0, cfg.l5_m, cfg.l6_m, cfg.l7_m, cfg.theta_offset_rad)
    w = v / jac
    tau = 0.0
    if limb.resistance_torque_nm > 0.0:
        wr = limb.resistance_velocity_rad_s
        tau -= resistance_activation(t, limb) * limb.resistance_torque_nm * w / math.sqrt(w * w + wr * wr)
    if limb.reflex_gain_nm_s_per_rad > 0.0:
        tau -= limb.reflex_gain_nm_s_per_rad * reflex
        drive = max(abs(w) - limb.reflex_threshold_rad_s, 0.0)
        if w < 0.0:
            drive = -drive
        reflex += (1.0 - math.exp(-dt / limb.reflex_tau_s)) * (drive - reflex)
    return tau, reflex


@nb.njit(cache=True, inline="always")
def has_limb(limb):  # pragma: no cover - compiled
    """Whether the limb record loads the knee at all (the default record does not)."""
    return limb.mass_kg > 0.0 or limb.inertia_kg_m2 > 0.0 or limb.passive_scale > 0.0 or limb.damping_nm_s_per_rad > 0.0


@nb.njit(cache=True, inline="always")
def valve_opening(s, u0, target, tau, rate):  # pragma: no cover - compiled
    """Spool opening [valve units] ``s`` seconds after a period starts at ``u0``, aiming at ``target``.

    First-order lag of time constant ``tau`` [s] with the slew rate limited to ``rate``
    [valve units/s]; ``tau = 0`` is a pure slew, ``rate = 0`` no limit, both 0 the identity.
    Exact for a target held over the period.
    """
    d = target - u0
    if d == 0.0:
        return target
    sgn = 1.0 if d > 0.0 else -1.0
    if tau == 0.0:
        if rate == 0.0:
            return target
        return target if abs(d) <= rate * s else u0 + sgn * rate * s
    if rate == 0.0 or abs(d) <= rate * tau:
        return target - d * math.exp(-s / tau)
    s1 = (abs(d) - rate * tau) / rate  # end of the slew phase
    if s <= s1:
        return u0 + sgn * rate * s
    return target - sgn * rate * tau * math.exp(-(s - s1) / tau)


@nb.njit(cache=True, inline="always")
def valve_opening2(s, u0, r0, target, wn, zeta):  # pragma: no cover - compiled
    """(opening [valve units], its rate [units/s]) ``s`` seconds into a period of a second-order spool.

    ``x'' + 2 zeta wn x' + wn^2 (x - target) = 0`` from ``(u0, r0)``, solved exactly for the target
    held over the period (underdamped, 0 < zeta < 1).
    """
    if s == 0.0:
        return u0, r0
    a = zeta * wn
    b = wn * math.sqrt(1.0 - zeta * zeta)
    d = u0 - target
    e = math.exp(-a * s)
    c = math.cos(b * s)
    sn = math.sin(b * s)
    return target + e * (d * c + (r0 + a * d) / b * sn), e * (r0 * c - (a * r0 + wn * wn * d) / b * sn)


@nb.njit(cache=True, inline="always")
def dead_band(u, width):  # pragma: no cover - compiled
    """Flow-effective opening of an overlapped spool: zero within +-width, shifted outside."""
    if width == 0.0:
        return u
    if u > width:
        return u - width
    if u < -width:
        return u + width
    return 0.0


@nb.njit(cache=True, inline="always")
def integrate_period(st, k, t0, dt, nsub, u, plant, sig, r0, r1, r2, exact):  # pragma: no cover - compiled
    """Advance state record ``st`` over control period k (from t0 = k dt) with an ideal valve and no limb; return hit_stop.

    The loads are evaluated once per distinct stage time (2 nsub + 1 per period), their
    sinusoids advanced from one stage time to the next by rotation (``st.load_phasor``,
    :func:`exo_gym.signals.phasor_seed`): computed with ``sin`` at the first period, every
    :data:`~exo_gym.signals.PHASOR_RESEED_PERIODS` periods and whenever the record was not
    advanced to period k by the previous call (``st.phasor_k``). With ``exact`` (the
    config's ``exact_sines``) they are ``sin`` at each stage time instead, the first
    kernel's arithmetic bit for bit. Each substep is :func:`rk4_substep` then the end stops
    and pressure limits (:func:`project`), the code the vector env's ideal stepping loop runs
    on lanes of envs.
    """
    hs = dt / nsub
    y, v, p1, p2 = st.y_m, st.v_m_s, st.p1_pa, st.p2_pa
    ymin = plant.stroke_min_m
    ymax = plant.stroke_max_m
    pch = plant.charge_pressure_pa
    prl = plant.relief_pressure_pa
    cli = plant.internal_leak_coeff_m3_per_s_pa
    m = plant.mass_kg
    hit = False
    flows = valve_law_flows(u, plant)  # one command a period
    ph = st.load_phasor
    start_period_loads(st, sig, k, t0, hs, exact)
    f0 = a0 = b0 = c0 = f1 = a1 = b1 = c1 = f2 = a2 = b2 = c2 = 0.0
    for j in range(nsub):
        # the loads at the substep's three stage times (start, mid-step, end), the start's
        # being the previous end's; one call site, so that their code exists once
        for s in range(0 if j == 0 else 2 * j + 1, 2 * j + 3):
            fa, la, lb, lc = stage_loads(sig, ph, t0, hs, s, r0, r1, r2, exact)
            if s == 2 * j:
                f0, a0, b0, c0 = fa, la, lb, lc
            elif s == 2 * j + 1:
                f1, a1, b1, c1 = fa, la, lb, lc
            else:
                f2, a2, b2, c2 = fa, la, lb, lc
        y, v, p1, p2 = rk4_substep(
            y, v, p1, p2, hs, u, flows[0], flows[1], flows[2], plant.area_bore_m2, plant.area_rod_m2,
            plant.bulk_modulus_pa, plant.volume_bore_m3, plant.volume_rod_m3, plant.friction_n_s_per_m,
            plant.valve_model, cli, m, f0, a0, b0, c0, f1, a1, b1, c1, f2, a2, b2, c2,
        )  # fmt: skip
        y, v, p1, p2, hit = project(y, v, p1, p2, ymin, ymax, pch, prl, hit)
        f0, a0, b0, c0 = f2, a2, b2, c2
    st.y_m, st.v_m_s, st.p1_pa, st.p2_pa = y, v, p1, p2
    st.valve = u
    st.phasor_k = -1.0 if exact else k + 1
    return hit


@nb.njit(cache=True, inline="always")
def rk4_stage_state(q, hs, y, v, p1, p2, ky, kv, ka, kb):  # pragma: no cover - compiled
    """Classical RK4 stage ``q`` (0-3) of a step of length ``hs`` [s]: (h, y, v, P1, P2) where it is evaluated.

    ``h`` is the stage's offset into the step (0, hs/2, hs/2, hs); the state is the step's start
    plus h times the previous stage's slope ``(ky, kv, ka, kb)``. Shared by every RK4 integrator.
    """
    first = q == 0
    h = 0.0 if first else (hs if q == 3 else 0.5 * hs)
    return (
        h, y if first else y + h * ky, v if first else v + h * kv, p1 if first else p1 + h * ka,
        p2 if first else p2 + h * kb,
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def rk4_slope_sums(q, sy, sv, sa, sb, ky, kv, ka, kb):  # pragma: no cover - compiled
    """The sums k1 + 2 k2 + 2 k3 + k4 (left to right) after stage ``q``'s slope ``(ky, kv, ka, kb)``."""
    first = q == 0
    w = 2.0 if q == 1 or q == 2 else 1.0
    return (
        ky if first else sy + w * ky, kv if first else sv + w * kv, ka if first else sa + w * ka,
        kb if first else sb + w * kb,
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def rk4_substep(
    y, v, p1, p2, hs, u, q_ks_u, q2f, q1b, s1, s2, beta, vol1, vol2, friction, valve_model, cli, mass,
    f0, a0, b0, c0, f1, a1, b1, c1, f2, a2, b2, c2,
):  # fmt: skip  # pragma: no cover - compiled
    """One classical RK4 step of length ``hs`` [s] of the ideal plant (:func:`derivatives_of`); return (y, v, P1, P2).

    The loads (f_ext [N], Qli, dle1, dle2 [m^3/s]) are held per stage time: ``f0, a0, b0,
    c0`` at the step's start, ``f1..c1`` at mid-step (stages 2 and 3), ``f2..c2`` at its
    end. The four stages are one loop, so that the derivatives' code exists once; the
    compiler unrolls it. Free of branches and calls, so the vector env's stepping loop runs
    it on lanes of envs (8 to an AVX-512 register) with the same arithmetic as one env.
    ``q_ks_u`` is the valve law's Ks u, which is both Q1 forward and Q2 backward
    (:func:`valve_law_flows`), ``q2f`` and ``q1b`` the other two flows; the 30 arguments
    are as many as a call numba can inline takes.
    """
    ky = kv = ka = kb = 0.0  # the previous stage's slope
    sy = sv = sa = sb = 0.0  # k1 + 2 k2 + 2 k3 + k4, summed left to right
    for q in range(4):
        first = q == 0
        last = q == 3
        _, ys, vs, p1s, p2s = rk4_stage_state(q, hs, y, v, p1, p2, ky, kv, ka, kb)
        fa = f0 if first else (f2 if last else f1)
        la = a0 if first else (a2 if last else a1)
        lb = b0 if first else (b2 if last else b1)
        lc = c0 if first else (c2 if last else c1)
        ky, kv, ka, kb = derivatives_of(
            ys, vs, p1s, p2s, u, q_ks_u, q2f, q1b, q_ks_u, s1, s2, beta, vol1, vol2, friction, valve_model,
            fa, la, lb, lc, cli, mass,
        )  # fmt: skip
        sy, sv, sa, sb = rk4_slope_sums(q, sy, sv, sa, sb, ky, kv, ka, kb)
    c = hs / 6.0
    return y + c * sy, v + c * sv, p1 + c * sa, p2 + c * sb


@nb.njit(cache=True, inline="always")
def project(y, v, p1, p2, ymin, ymax, pch, prl, hit):  # pragma: no cover - compiled
    """End stops (inelastic) and the check and relief valves (deviation P1); ``hit`` becomes True at a stop.

    Written as choices, not branches (the same results), so that it vectorises with
    :func:`rk4_substep`.
    """
    low = y <= ymin
    high = (y >= ymax) & (not low)  # & and |, not and / or: no short circuit, no branch
    y = ymin if low else (ymax if high else y)
    v = max(v, 0.0) if low else (min(v, 0.0) if high else v)
    hit = hit | low | high
    p1 = min(max(p1, pch), prl)
    p2 = min(max(p2, pch), prl)
    return y, v, p1, p2, hit


@nb.njit(cache=True, inline="always")
def _flow_opening(s, st, u, stuck, act, cfg):  # pragma: no cover - compiled
    """The spool's flow-effective opening [valve units] ``s`` seconds into the period (lag or second order, dead band)."""
    if stuck:
        opening = st.valve
    elif act.valve_natural_frequency_rad_s > 0.0:
        opening = valve_opening2(
            s, st.valve, st.valve_rate, u, act.valve_natural_frequency_rad_s, act.valve_damping_ratio
        )[0]
    else:
        opening = valve_opening(s, st.valve, u, act.valve_tau_s, act.valve_rate_limit_fs_per_s * cfg.u_max)
    return dead_band(opening, act.valve_deadband_frac * cfg.u_max)


@nb.njit(cache=True, inline="always")
def _stage(
    y, v, p1, p2, q_in, cli, plant, limb, cfg, f_ext, q_li, q_le1, q_le2, v1, k, wearer, tau_w
):  # pragma: no cover
    """Derivatives of the full model (limb; v1 effects if ``v1``) at a stage with flow-effective opening ``q_in``.

    ``f_ext, q_li, q_le1, q_le2`` are the loads at the stage's time, ``k`` the land gain,
    ``tau_w`` the wearer's torque (used if ``wearer``; else the v0 limb load runs).
    """
    mass = plant.mass_kg
    if wearer or has_limb(limb):  # one inlined copy of the limb (the v0 limb: a wearer's torque of 0 + 0.0)
        f_limb, m_refl = limb_load_v1(y, v, limb, cfg, tau_w if wearer else 0.0)
        f_ext = f_ext + f_limb
        mass = mass + m_refl
    if v1:
        return derivatives_v1(y, v, p1, p2, q_in, plant, f_ext, q_li, q_le1, q_le2, cli, mass, k)
    return derivatives(y, v, p1, p2, q_in, plant, f_ext, q_li, q_le1, q_le2, cli, mass)


@nb.njit(cache=True, error_model="numpy")
def integrate_period_chain(
    st, k_period, t0, dt, nsub, u, stuck, extra_cli, plant, act, limb, sig, cfg, r0, r1, r2, exact
):  # pragma: no cover
    """:func:`integrate_period` with the realistic valve, limb and leakage growth; return hit_stop.

    With orifice flow the period takes as many RK4 substeps as the orifice law's stiffness
    needs (:func:`orifice_substeps`), at least ``nsub``. The loads' sinusoids are advanced
    by rotation as in :func:`integrate_period`, on this period's grid of half substeps (a
    period whose substep count differs from the previous one's re-grids them: a sine and a
    cosine per term, ``st.phasor_step``); with ``exact``, ``sin`` at each stage time.
    """
    y, v, p1, p2 = st.y_m, st.v_m_s, st.p1_pa, st.p2_pa
    cli = plant.internal_leak_coeff_m3_per_s_pa + extra_cli
    hit = False
    v1 = has_v1(plant)
    k = 0.0
    if plant.supply_pressure_pa > 0.0:
        k = land_gain(plant)
        nsub = orifice_substeps(nsub, dt, k, max(abs(st.valve), abs(u)), y, p1, p2, plant)
    hs = dt / nsub
    wearer = has_wearer(limb)
    tau_w = 0.0
    if wearer:
        tau_w, st.reflex = wearer_torque(y, v, t0, dt, limb, cfg, st.reflex)
    ph = st.load_phasor
    fa = la = lb = lc = 0.0
    q_in = 0.0
    if not exact:
        if k_period % PHASOR_RESEED_PERIODS == 0 or st.phasor_k != k_period:
            _seed_loads(sig, ph, t0, 0.5 * hs)
            st.phasor_step = 0.5 * hs
        elif st.phasor_step != 0.5 * hs:
            _restep_loads(sig, ph, 0.5 * hs)
            st.phasor_step = 0.5 * hs
    for j in range(nsub):
        s = j * hs
        t = t0 + s
        # the four RK4 stages as one loop, so that the stage's code exists once (compile time);
        # the loads move on to the next stage time (mid-step, end) at stages 2 and 4
        ky = kv = ka = kb = 0.0  # the previous stage's slope
        sy = sv = sa = sb = 0.0  # k1 + 2 k2 + 2 k3 + k4, summed left to right
        for q in range(4):
            h, ys, vs, p1s, p2s = rk4_stage_state(q, hs, y, v, p1, p2, ky, kv, ka, kb)
            if exact:  # at each stage time as t0 + j hs + h (the mid-step twice: the same value)
                if q != 2:
                    fa, la, lb, lc = _loads_exact(sig, t + h, r0, r1, r2)
            elif q == 1 or q == 3 or (q == 0 and j == 0):  # the period's start, then each next stage time
                fa, la, lb, lc = _loads_now(sig, ph, r0, r1, r2, q != 0)
            if q != 2:  # stages 2 and 3 share their time (mid-step), so their opening
                q_in = _flow_opening(s + h, st, u, stuck, act, cfg)
            ky, kv, ka, kb = _stage(ys, vs, p1s, p2s, q_in, cli, plant, limb, cfg, fa, la, lb, lc, v1, k, wearer, tau_w)
            sy, sv, sa, sb = rk4_slope_sums(q, sy, sv, sa, sb, ky, kv, ka, kb)
        c = hs / 6.0
        y += c * sy
        v += c * sv
        p1 += c * sa
        p2 += c * sb
        y, v, p1, p2, hit = project(
            y, v, p1, p2, plant.stroke_min_m, plant.stroke_max_m, plant.charge_pressure_pa,
            plant.relief_pressure_pa, hit,
        )  # fmt: skip
    if stuck:
        st.valve_rate = 0.0
    elif act.valve_natural_frequency_rad_s > 0.0:
        st.valve, st.valve_rate = valve_opening2(
            dt, st.valve, st.valve_rate, u, act.valve_natural_frequency_rad_s, act.valve_damping_ratio
        )
    else:
        st.valve = valve_opening(dt, st.valve, u, act.valve_tau_s, act.valve_rate_limit_fs_per_s * cfg.u_max)
    st.y_m, st.v_m_s, st.p1_pa, st.p2_pa = y, v, p1, p2
    st.phasor_k = -1.0 if exact else k_period + 1
    return hit


@nb.njit(cache=True)
def _rhs_py(t, y, v, p1, p2, u, plant, sig, r0, r1, r2):  # pragma: no cover - compiled
    return rhs(t, y, v, p1, p2, u, plant[()], sig[()], r0, r1, r2)


def rhs_vector(
    t: float,
    state: np.ndarray,
    u: float,
    plant: PlantParams | np.ndarray,
    sig: np.ndarray,
    rand3: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Python-callable ``rhs(t, x, u, params) -> dx`` (python-control style) for scipy and tests.

    Calls the compiled :func:`rhs`; ``state`` is (y, dy/dt, P1, P2) SI, ``plant`` a
    :class:`~exo_gym.params.PlantParams` or its record, ``sig`` a signal-bank record.
    """
    rec = plant.to_record() if isinstance(plant, PlantParams) else np.asarray(plant)
    sig = np.asarray(sig, dtype=SIGNAL_BANK_DTYPE).reshape(())
    return np.array(_rhs_py(t, state[0], state[1], state[2], state[3], u, rec.reshape(()), sig, *rand3))
