"""What one reset draws: the ``paper`` scenario and the ``random`` scenario.

``paper``
    Section 4 exactly: Table 1's plant (with the corrections of ``docs/deviations.md``),
    the paper's theta_d(t), fe, fh and leakages (their ``rand(1)`` terms drawn from the
    episode's random stream), h = 0.4 on [2, 3] s and delta = 5 on [4, 5] s.

``random`` (default)
    Every reset draws, from the ranges of :class:`RandomScenarioConfig`:

    * plant parameters: mass, friction and bulk modulus scaled by uniform factors, and a
      pressure-driven internal leakage coefficient; the *nominal* parameters the
      controllers are given stay Table 1's, so model-based controllers face a mismatch;
    * disturbances fe, fh and each leakage: the paper's signal scaled by a uniform factor,
      each sinusoid with a uniform random phase;
    * reference: a centre angle and three sinusoids with uniform frequencies, phases and
      weights, the amplitude fitted inside the angle limits and then scaled down, if
      needed, to respect the rate and acceleration limits (the actuator's bandwidth);
    * faults: 0..max effectiveness windows (h uniform in its range) and 0..max bias
      windows (|delta| uniform, random sign), each with uniform onset and duration; they
      may overlap and may be absent.

``realistic`` and ``harsh`` (tiers, ``docs/realism.md``)
    The ``random`` draw, bit for bit, and then a tier's draw of the actuation and
    sensing chains, the wearer's limb and extra faults: :mod:`exo_gym.tiers`
    (:class:`~exo_gym.tiers.TierConfig`, :data:`~exo_gym.tiers.TIERS`, re-exported here).

``paper-realistic`` and ``paper-harsh``
    The paper's episode (its faults and signals) with a tier's chain and limb.

``realistic-v1``, ``harsh-v1`` (and ``paper-realistic-v1``, ``paper-harsh-v1``)
    The v0 tiers' draw, bit for bit, plus the v1 effects (:data:`exo_gym.tiers.V1_TIERS`,
    ``docs/realism.md``): orifice flow between a supply and a tank pressure, seal
    friction, air in the oil and hose compliance, the wearer's active torque, pressure
    transducer lag, NAMUR dropout readings, and (harsh) a knee encoder mapped through
    the linkage at the current angle.

``harsh-v2`` (and ``paper-harsh-v2``)
    ``harsh-v1`` with the stuck-valve window shortened to 10-50 ms; every other draw is
    ``harsh-v1``'s, bit for bit.

Draws come from a counter-based stream (splitmix64) keyed by the episode key, which the
env derives from its ``np_random`` (see :mod:`exo_gym.engine`); the draw is compiled so
that the vector env can autoreset thousands of sub-envs per step without Python.

The initial state is on the reference: ``y(0) = y_ref(0)``, ``dy(0) = dy_ref(0)``, P2 at
``initial_pressure_rod_pa`` and P1 such that the pressure force balances the reference
acceleration, friction and the disturbances at t = 0 (deviation S1: the paper's
``x1(0) = 8 cm`` is not on its own reference, and the BLF is undefined for
``|e1(0)| >= k_c``). ``reset(options={"initial_state": ...})`` pins another one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from exo_gym._validate import as_int, as_number, check_range
from exo_gym.faults import FAULT_KINDS, N_WINDOWS
from exo_gym.plant import GRAVITY_M_S2, has_limb, limb_load
from exo_gym.records import record_dtype, to_record
from exo_gym.rng import uniform, uniform_in
from exo_gym.signals import N_SINES, SIGNAL_WIDTH, signal_value
from exo_gym.task import reference_at
from exo_gym.tiers import TIERS, TierConfig

__all__ = ["SCENARIOS", "TIERS", "RandomScenarioConfig", "TierConfig"]

#: Scenario names: what one reset draws.
SCENARIOS: tuple[str, ...] = (
    "paper", "random", "realistic", "harsh", "paper-realistic", "paper-harsh",
    "realistic-v1", "harsh-v1", "paper-realistic-v1", "paper-harsh-v1", "harsh-v2", "paper-harsh-v2",
)  # fmt: skip

_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class RandomScenarioConfig:
    """Ranges of the ``random`` scenario. Every range is ``(low, high)``, drawn uniformly."""

    mass_scale: tuple[float, float] = (0.8, 1.2)
    """Factor on the nominal mass (15 kg)."""
    friction_scale: tuple[float, float] = (0.7, 1.3)
    """Factor on the nominal viscous friction (950 N s/m)."""
    bulk_modulus_scale: tuple[float, float] = (0.7, 1.1)
    """Factor on the nominal bulk modulus (entrained air lowers it)."""
    internal_leak_coeff_m3_per_s_pa: tuple[float, float] = (0.0, 2e-13)
    """Pressure-driven internal leakage Cli (2e-13 = 0.2 cm^3/s per MPa)."""
    disturbance_scale: tuple[float, float] = (0.0, 2.0)
    """Factor on the paper's fe and fh (each drawn separately)."""
    leakage_scale: tuple[float, float] = (0.0, 2.0)
    """Factor on each of the paper's three leakages (each drawn separately)."""
    reference_center_deg: tuple[float, float] = (80.0, 100.0)
    """Mean knee angle of the reference."""
    reference_limits_deg: tuple[float, float] = (60.0, 120.0)
    """The reference stays inside these angles (the paper's spans 59.1 to 120.9 deg)."""
    reference_frequency_hz: tuple[float, float] = (0.2, 1.0)
    """Frequency of each of the three sinusoids (the paper's are 0.5 and 1 Hz)."""
    reference_max_rate_deg_s: float = 180.0
    """Bound on the reference's angular rate (the paper's peaks at 173 deg/s)."""
    reference_max_accel_deg_s2: float = 1000.0
    """Bound on the reference's angular acceleration (the paper's peaks at 912 deg/s^2)."""
    max_effectiveness_windows: int = 2
    """Number of effectiveness-loss windows is uniform on 0..this (at most 4)."""
    effectiveness: tuple[float, float] = (0.3, 0.9)
    """h of each effectiveness window, within (0, 1]."""
    max_bias_windows: int = 2
    """Number of bias windows is uniform on 0..this (at most 4)."""
    bias_magnitude: tuple[float, float] = (1.0, 10.0)
    """|delta| of each bias window [valve units]; the sign is random."""
    fault_onset_s: tuple[float, float] = (0.5, 9.0)
    """Onset time of each fault window."""
    fault_duration_s: tuple[float, float] = (0.2, 2.0)
    """Duration of each fault window."""

    def __post_init__(self) -> None:
        for name in ("mass_scale", "bulk_modulus_scale"):
            check_range(self, name, 1e-3)
        for name in ("friction_scale", "disturbance_scale", "leakage_scale", "bias_magnitude"):
            check_range(self, name, 0.0)
        check_range(self, "internal_leak_coeff_m3_per_s_pa", 0.0, 1e-10)
        check_range(self, "reference_limits_deg", 55.0, 130.0)
        lo, hi = self.reference_limits_deg
        check_range(self, "reference_center_deg", lo, hi)
        check_range(self, "reference_frequency_hz", 1e-3, 5.0)
        check_range(self, "effectiveness", 1e-6, 1.0)
        check_range(self, "fault_onset_s", 0.0)
        check_range(self, "fault_duration_s", 0.0)
        for name in ("reference_max_rate_deg_s", "reference_max_accel_deg_s2"):
            v = as_number(f"RandomScenarioConfig.{name}", getattr(self, name), positive=True)
            object.__setattr__(self, name, v)
        for name in ("max_effectiveness_windows", "max_bias_windows"):
            v = as_int(f"RandomScenarioConfig.{name}", getattr(self, name), 0, N_WINDOWS)
            object.__setattr__(self, name, v)

    def to_record(self) -> np.ndarray:
        """Pack into the compiled draw's named record."""
        return to_record(self)


@nb.njit(cache=True, error_model="numpy")
def _scale_signal(row, s, key, c):  # pragma: no cover - compiled
    """Scale a signal's magnitudes by s and randomise its phases; returns next counter."""
    row[0] *= s
    row[SIGNAL_WIDTH - 1] *= s
    for q in range(N_SINES):
        row[1 + 3 * q] *= s
        row[3 + 3 * q] += _TWO_PI * uniform(key, c)
        c += 1
    return c


@nb.njit(cache=True, error_model="numpy")
def _fault_windows(w, nmax, rc, key, c, effectiveness):  # pragma: no cover - compiled
    """Draw 0..nmax windows of one actuator-fault kind into ``w``; returns the next counter.

    ``effectiveness`` is 1.0 (loss-of-effectiveness windows) or 0.0 (bias windows): a float, so
    that numba compiles this function once, not once per literal ``True``/``False``.
    """
    w[:, 0] = np.inf
    w[:, 1] = np.inf
    w[:, 2] = 0.0
    n = int(uniform(key, c) * (nmax + 1.0))
    c += 1
    for j in range(n):
        on = uniform_in(rc.fault_onset_s, key, c)
        w[j, 0] = on
        w[j, 1] = on + uniform_in(rc.fault_duration_s, key, c + 1)
        if effectiveness != 0.0:
            w[j, 2] = uniform_in(rc.effectiveness, key, c + 2)
        else:
            sign = 1.0 if uniform(key, c + 3) < 0.5 else -1.0
            w[j, 2] = sign * uniform_in(rc.bias_magnitude, key, c + 2)
        c += 4
    return c


@nb.njit(cache=True, error_model="numpy")
def draw_random(plant, sig, faults, rc, key):  # pragma: no cover - compiled
    """Overwrite template records with one draw of the ``random`` scenario."""
    c = np.int64(0)  # an int64, not a literal 0: every call compiles one uniform_in
    plant.mass_kg *= uniform_in(rc.mass_scale, key, c)
    plant.friction_n_s_per_m *= uniform_in(rc.friction_scale, key, c + 1)
    plant.bulk_modulus_pa *= uniform_in(rc.bulk_modulus_scale, key, c + 2)
    plant.internal_leak_coeff_m3_per_s_pa = uniform_in(rc.internal_leak_coeff_m3_per_s_pa, key, c + 3)
    c += 4
    c = _scale_signal(sig.fe_n, uniform_in(rc.disturbance_scale, key, c), key, c + 1)
    c = _scale_signal(sig.fh_n, uniform_in(rc.disturbance_scale, key, c), key, c + 1)
    c = _scale_signal(sig.q_li_m3_s, uniform_in(rc.leakage_scale, key, c), key, c + 1)
    c = _scale_signal(sig.q_le1_m3_s, uniform_in(rc.leakage_scale, key, c), key, c + 1)
    c = _scale_signal(sig.q_le2_m3_s, uniform_in(rc.leakage_scale, key, c), key, c + 1)

    # reference: centre, three sinusoids, amplitude inside the limits and the bandwidth
    ref = sig.reference
    ref[:] = 0.0
    center = uniform_in(rc.reference_center_deg, key, c) * _DEG
    c += 1
    limits = rc.reference_limits_deg
    room = min(center - limits[0] * _DEG, limits[1] * _DEG - center)
    amp = room * (0.3 + 0.7 * uniform(key, c))
    c += 1
    wsum = 0.0
    for q in range(N_SINES):
        w = 0.1 + 0.9 * uniform(key, c)
        ref[1 + 3 * q] = w
        ref[2 + 3 * q] = _TWO_PI * uniform_in(rc.reference_frequency_hz, key, c + 1)
        ref[3 + 3 * q] = _TWO_PI * uniform(key, c + 2)
        wsum += w
        c += 3
    rate = 0.0
    accel = 0.0
    for q in range(N_SINES):
        ref[1 + 3 * q] *= amp / wsum
        rate += ref[1 + 3 * q] * ref[2 + 3 * q]
        accel += ref[1 + 3 * q] * ref[2 + 3 * q] ** 2
    shrink = min(1.0, rc.reference_max_rate_deg_s * _DEG / rate, rc.reference_max_accel_deg_s2 * _DEG / accel)
    for q in range(N_SINES):
        ref[1 + 3 * q] *= shrink
    ref[0] = center

    # faults: windows of each kind, count uniform on 0..max
    c = _fault_windows(faults.effectiveness, rc.max_effectiveness_windows, rc, key, c, 1.0)
    _fault_windows(faults.bias, rc.max_bias_windows, rc, key, c, 0.0)


@nb.njit(cache=True, error_model="numpy")
def initial_state_on_reference(st, plant, limb, sig, cfg):  # pragma: no cover - compiled
    """Rod on the reference, moving with it, pressures balancing its acceleration and the loads (limb too)."""
    _, y, dy, ddy = reference_at(sig, 0.0, cfg)
    force = (
        plant.mass_kg * ddy
        + plant.friction_n_s_per_m * dy
        + signal_value(sig.fe_n, 0.0, 0.0)
        + signal_value(sig.fh_n, 0.0, 0.0)
    )
    if has_limb(limb):
        f_limb, m_refl = limb_load(y, dy, limb, cfg)
        force = force + f_limb + m_refl * ddy
    p2 = plant.initial_pressure_rod_pa
    p1 = (force + p2 * plant.area_rod_m2) / plant.area_bore_m2
    if p1 < plant.charge_pressure_pa:  # a large pulling force: hold P1 at the charge level instead
        p1 = plant.charge_pressure_pa
        p2 = (p1 * plant.area_bore_m2 - force) / plant.area_rod_m2
    st.y_m = y
    st.v_m_s = dy
    st.p1_pa = p1
    st.p2_pa = p2


RANDOM_CONFIG_DTYPE = record_dtype(RandomScenarioConfig)


assert GRAVITY_M_S2 > 0 and len(FAULT_KINDS) > 4 and SIGNAL_WIDTH > 0
