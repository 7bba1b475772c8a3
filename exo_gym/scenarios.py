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

Draws come from a counter-based stream (splitmix64) keyed by the episode key, which the
env derives from its ``np_random`` (see :mod:`exo_gym.batch`); the draw is compiled so
that the vector env can autoreset thousands of sub-envs per step without Python.

The initial state is on the reference: ``y(0) = y_ref(0)``, ``dy(0) = dy_ref(0)``, P2 at
``initial_pressure_rod_pa`` and P1 such that the pressure force balances the reference
acceleration, friction and the disturbances at t = 0 (deviation S1: the paper's
``x1(0) = 8 cm`` is not on its own reference, and the BLF is undefined for
``|e1(0)| >= k_c``). ``reset(options={"initial_state": ...})`` pins another one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba as nb
import numpy as np

from exo_gym.plant import (
    P_BETA,
    P_CLI,
    P_FRICTION,
    P_MASS,
    P_P2INIT,
    P_PCHARGE,
    P_S1,
    P_S2,
    S_FE,
    S_FH,
    S_LE1,
    S_LE2,
    S_QLI,
    S_REF,
    reference_at,
    uniform,
)
from exo_gym.signals import N_SINES, SIGNAL_WIDTH, signal_value

__all__ = ["SCENARIOS", "RandomScenarioConfig"]

SCENARIOS: tuple[str, ...] = ("paper", "random")

_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0


def _check_range(obj: object, name: str, lo_bound: float = -math.inf, hi_bound: float = math.inf) -> None:
    value = getattr(obj, name)
    if not (isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
        raise ValueError(f"RandomScenarioConfig.{name} must be a (low, high) pair of numbers, got {value!r}")
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"RandomScenarioConfig.{name} must be finite, got {value!r}")
    if lo > hi:
        raise ValueError(f"RandomScenarioConfig.{name} is inverted: low {lo} > high {hi}")
    if lo < lo_bound or hi > hi_bound:
        raise ValueError(f"RandomScenarioConfig.{name} must lie within [{lo_bound}, {hi_bound}], got {value!r}")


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
            _check_range(self, name, 1e-3)
        for name in ("friction_scale", "disturbance_scale", "leakage_scale", "bias_magnitude"):
            _check_range(self, name, 0.0)
        _check_range(self, "internal_leak_coeff_m3_per_s_pa", 0.0, 1e-10)
        _check_range(self, "reference_limits_deg", 55.0, 130.0)
        lo, hi = self.reference_limits_deg
        _check_range(self, "reference_center_deg", lo, hi)
        _check_range(self, "reference_frequency_hz", 1e-3, 5.0)
        _check_range(self, "effectiveness", 1e-6, 1.0)
        _check_range(self, "fault_onset_s", 0.0)
        _check_range(self, "fault_duration_s", 0.0)
        for name in ("reference_max_rate_deg_s", "reference_max_accel_deg_s2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"RandomScenarioConfig.{name} must be positive and finite, got {v!r}")
        for name in ("max_effectiveness_windows", "max_bias_windows"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 0 <= v <= 4):
                raise ValueError(f"RandomScenarioConfig.{name} must be an integer in 0..4, got {v!r}")

    def to_array(self) -> np.ndarray:
        """Flatten in field order (pairs as two entries) for the compiled draw."""
        out: list[float] = []
        for f in fields(self):
            v = getattr(self, f.name)
            out.extend(v if isinstance(v, tuple) else (v,))
        return np.asarray(out, dtype=np.float64)


# indices into RandomScenarioConfig.to_array()
(
    R_MASS,
    _,
    R_FRIC,
    _,
    R_BETA,
    _,
    R_CLI,
    _,
    R_DIST,
    _,
    R_LEAK,
    _,
    R_CENTER,
    _,
    R_LIMITS,
    _,
    R_FREQ,
    _,
    R_RATE,
    R_ACCEL,
    R_NH,
    R_H,
    _,
    R_ND,
    R_D,
    _,
    R_ONSET,
    _,
    R_DUR,
    _,
) = range(30)


@nb.njit(cache=True, inline="always")
def _u(lo_hi, j, key, c):  # pragma: no cover - compiled
    return lo_hi[j] + (lo_hi[j + 1] - lo_hi[j]) * uniform(key, c)


@nb.njit(cache=True, inline="always")
def _scale_signal(row, s, key, c):  # pragma: no cover - compiled
    """Scale a signal's magnitudes by s and randomise its phases; returns next counter."""
    row[0] *= s
    row[SIGNAL_WIDTH - 1] *= s
    for q in range(N_SINES):
        row[1 + 3 * q] *= s
        row[3 + 3 * q] += _TWO_PI * uniform(key, c)
        c += 1
    return c


@nb.njit(cache=True)
def draw_random(plant, sig, faults, rc, key):  # pragma: no cover - compiled
    """Overwrite template rows with one draw of the ``random`` scenario."""
    c = 0
    plant[P_MASS] *= _u(rc, R_MASS, key, c)
    plant[P_FRICTION] *= _u(rc, R_FRIC, key, c + 1)
    plant[P_BETA] *= _u(rc, R_BETA, key, c + 2)
    plant[P_CLI] = _u(rc, R_CLI, key, c + 3)
    c += 4
    for s_idx in (S_FE, S_FH):
        c = _scale_signal(sig[s_idx], _u(rc, R_DIST, key, c), key, c + 1)
    for s_idx in (S_QLI, S_LE1, S_LE2):
        c = _scale_signal(sig[s_idx], _u(rc, R_LEAK, key, c), key, c + 1)

    # reference: centre, three sinusoids, amplitude inside the limits and the bandwidth
    ref = sig[S_REF]
    ref[:] = 0.0
    center = _u(rc, R_CENTER, key, c) * _DEG
    c += 1
    room = min(center - rc[R_LIMITS] * _DEG, rc[R_LIMITS + 1] * _DEG - center)
    amp = room * (0.3 + 0.7 * uniform(key, c))
    c += 1
    wsum = 0.0
    for q in range(N_SINES):
        w = 0.1 + 0.9 * uniform(key, c)
        ref[1 + 3 * q] = w
        ref[2 + 3 * q] = _TWO_PI * _u(rc, R_FREQ, key, c + 1)
        ref[3 + 3 * q] = _TWO_PI * uniform(key, c + 2)
        wsum += w
        c += 3
    rate = 0.0
    accel = 0.0
    for q in range(N_SINES):
        ref[1 + 3 * q] *= amp / wsum
        rate += ref[1 + 3 * q] * ref[2 + 3 * q]
        accel += ref[1 + 3 * q] * ref[2 + 3 * q] ** 2
    shrink = min(1.0, rc[R_RATE] * _DEG / rate, rc[R_ACCEL] * _DEG / accel)
    for q in range(N_SINES):
        ref[1 + 3 * q] *= shrink
    ref[0] = center

    # faults: windows of each kind, count uniform on 0..max
    faults[:, :, 0] = np.inf
    faults[:, :, 1] = np.inf
    faults[:, :, 2] = 0.0
    for kind in range(2):
        nmax = rc[R_NH] if kind == 0 else rc[R_ND]
        n = int(uniform(key, c) * (nmax + 1.0))
        c += 1
        for j in range(n):
            on = _u(rc, R_ONSET, key, c)
            faults[kind, j, 0] = on
            faults[kind, j, 1] = on + _u(rc, R_DUR, key, c + 1)
            if kind == 0:
                faults[kind, j, 2] = _u(rc, R_H, key, c + 2)
            else:
                sign = 1.0 if uniform(key, c + 3) < 0.5 else -1.0
                faults[kind, j, 2] = sign * _u(rc, R_D, key, c + 2)
            c += 4


@nb.njit(cache=True, inline="always")
def initial_state_on_reference(x, plant, sig, cfg):  # pragma: no cover - compiled
    """Rod on the reference, moving with it, pressures balancing its acceleration."""
    _, y, dy, ddy = reference_at(sig, 0.0, cfg)
    force = (
        plant[P_MASS] * ddy
        + plant[P_FRICTION] * dy
        + signal_value(sig[S_FE], 0.0, 0.0)
        + signal_value(sig[S_FH], 0.0, 0.0)
    )
    p2 = plant[P_P2INIT]
    p1 = (force + p2 * plant[P_S2]) / plant[P_S1]
    if p1 < plant[P_PCHARGE]:  # a large pulling force: hold P1 at the charge level instead
        p1 = plant[P_PCHARGE]
        p2 = (p1 * plant[P_S1] - force) / plant[P_S2]
    x[0] = y
    x[1] = dy
    x[2] = p1
    x[3] = p2
