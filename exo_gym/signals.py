"""Sums of sinusoids: the one form of every time signal in the model.

A signal is ``s(t) = offset + sum_k a_k sin(w_k t + p_k) + rand_amp * r``, with up to
:data:`N_SINES` sinusoids and ``r`` uniform on [0, 1) redrawn once per control period
(the paper's ``rand(1)`` terms). The reference angle, the two disturbance forces and the
three leakage flows are each one signal. In the kernel a signal is a row of
:data:`SIGNAL_WIDTH` float64: ``[offset, a_0, w_0, p_0, ..., a_2, w_2, p_2, rand_amp]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

__all__ = ["N_SINES", "PHASOR_RESEED_PERIODS", "SIGNAL_WIDTH", "Signal", "Sine"]

N_SINES = 3
SIGNAL_WIDTH = 2 + 3 * N_SINES
#: A signal's sinusoids advanced by rotation are computed afresh with ``sin`` and ``cos``
#: every this many control periods (bounds the rounding drift of the rotations; see
#: :func:`phasor_seed`).
PHASOR_RESEED_PERIODS = 64


@nb.njit(cache=True, inline="always")
def signal_value(row, t, r):  # pragma: no cover - compiled
    """s(t) for a packed row, with held uniform r for the random term."""
    s = row[0] + row[SIGNAL_WIDTH - 1] * r
    for k in range(N_SINES):
        a = row[1 + 3 * k]
        if a != 0.0:
            s += a * math.sin(row[2 + 3 * k] * t + row[3 + 3 * k])
    return s


@nb.njit(cache=True, inline="always")
def signal_derivatives(row, t):  # pragma: no cover - compiled
    """(s, ds/dt, d2s/dt2) of the deterministic part of a packed row."""
    s = row[0]
    ds = 0.0
    dds = 0.0
    for k in range(N_SINES):
        a = row[1 + 3 * k]
        if a != 0.0:
            w = row[2 + 3 * k]
            arg = w * t + row[3 + 3 * k]
            sn = math.sin(arg)
            s += a * sn
            ds += a * w * math.cos(arg)
            dds -= a * w * w * sn
    return s, ds, dds


@nb.njit(cache=True, inline="always")
def phasor_seed(row, t, step, ph):  # pragma: no cover - compiled
    """Start the rotation of a row's sinusoids at time t, on a grid of spacing ``step`` [s].

    ``ph[k] = (sin(w_k t + p_k), cos(w_k t + p_k), sin(w_k step), cos(w_k step))``. Each
    :func:`phasor_advance` then moves the first pair one ``step`` on by a complex multiply
    (4 multiplies, 2 adds). Error: each rotation adds at most a few units in the last place
    to the pair, in phase and in magnitude, so after m rotations the values differ from
    ``sin`` by about ``m * 2e-16`` times the amplitude; reseeded every
    :data:`PHASOR_RESEED_PERIODS` periods (m <= 4 * 64 at 2 RK4 substeps), at most about
    1e-13 of the amplitude (tested against ``sin`` over 10 s episodes).
    """
    for k in range(N_SINES):
        if row[1 + 3 * k] != 0.0:
            w = row[2 + 3 * k]
            arg = w * t + row[3 + 3 * k]
            ph[k, 0] = math.sin(arg)
            ph[k, 1] = math.cos(arg)
            ph[k, 2] = math.sin(w * step)
            ph[k, 3] = math.cos(w * step)


@nb.njit(cache=True, inline="always")
def phasor_restep(row, step, ph):  # pragma: no cover - compiled
    """Keep a row's rotated sinusoids at their time; change the grid spacing to ``step`` [s]."""
    for k in range(N_SINES):
        if row[1 + 3 * k] != 0.0:
            w = row[2 + 3 * k]
            ph[k, 2] = math.sin(w * step)
            ph[k, 3] = math.cos(w * step)


@nb.njit(cache=True, inline="always")
def _rotate(ph, k):  # pragma: no cover - compiled
    """Move term k's (sin, cos) one grid step on: a complex multiply by its step rotation."""
    sn, cs, ds, dc = ph[k, 0], ph[k, 1], ph[k, 2], ph[k, 3]
    ph[k, 0] = sn * dc + cs * ds
    ph[k, 1] = cs * dc - sn * ds


@nb.njit(cache=True, inline="always")
def phasor_advance(row, ph):  # pragma: no cover - compiled
    """Move a row's sinusoids one grid step on (see :func:`phasor_seed`)."""
    for k in range(N_SINES):
        if row[1 + 3 * k] != 0.0:
            _rotate(ph, k)


@nb.njit(cache=True, inline="always")
def phasor_derivatives(row, ph):  # pragma: no cover - compiled
    """(s, ds/dt, d2s/dt2) of the deterministic part of a row from its rotated sinusoids.

    The same sums as :func:`signal_derivatives`, in the same order: at a period where the
    rotation is seeded the two agree bit for bit.
    """
    s = row[0]
    ds = 0.0
    dds = 0.0
    for k in range(N_SINES):
        a = row[1 + 3 * k]
        if a != 0.0:
            w = row[2 + 3 * k]
            sn = ph[k, 0]
            s += a * sn
            ds += a * w * ph[k, 1]
            dds -= a * w * w * sn
    return s, ds, dds


@nb.njit(cache=True, inline="always")
def rotated_term(s, a, sn, cs, ds, dc, advance):  # pragma: no cover - compiled
    """One term of :func:`phasor_value` on numbers: ``(s + a sin, sin, cos)``.

    ``a`` is the term's amplitude, ``(sn, cs)`` its sine and cosine now, ``(ds, dc)`` its
    step rotation. With ``advance`` the pair is first moved one grid step on (a complex
    multiply, as :func:`phasor_advance`). A term of amplitude 0 is left as it is and adds
    nothing. Written as choices, not branches, so that it vectorises across envs (the vector
    env's ideal stepping loop), with the same results as one env's.
    """
    on = a != 0.0
    sn2 = sn * dc + cs * ds if advance else sn
    cs2 = cs * dc - sn * ds if advance else cs
    sn2 = sn2 if on else sn
    cs2 = cs2 if on else cs
    return (s + a * sn2 if on else s), sn2, cs2


@nb.njit(cache=True, inline="always")
def phasor_value(row, ph, r, advance=False):  # pragma: no cover - compiled
    """s(t) of a packed row from its rotated sinusoids, with held uniform r for the random term.

    With ``advance``, each sinusoid is first moved one grid step on (:func:`phasor_advance`,
    the same arithmetic) and the value is that of the next grid time: one pass over the terms
    (:func:`rotated_term`).
    """
    s = row[0] + row[SIGNAL_WIDTH - 1] * r
    for k in range(N_SINES):
        a = row[1 + 3 * k]
        if a != 0.0:  # one env at a time, a term of amplitude 0 is skipped (rotated_term leaves it as it is)
            s, ph[k, 0], ph[k, 1] = rotated_term(s, a, ph[k, 0], ph[k, 1], ph[k, 2], ph[k, 3], advance)
    return s


@dataclass(frozen=True, slots=True)
class Sine:
    """One term ``amplitude * sin(omega * t + phase)``; units of the parent signal."""

    amplitude: float
    omega_rad_s: float
    phase_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Signal:
    """``offset + sum(sines) + rand_amplitude * U[0, 1)`` in the units of its use."""

    offset: float = 0.0
    sines: tuple[Sine, ...] = field(default_factory=tuple)
    rand_amplitude: float = 0.0

    def __post_init__(self) -> None:
        if len(self.sines) > N_SINES:
            raise ValueError(f"Signal.sines holds at most {N_SINES} terms, got {len(self.sines)}")
        vals = [self.offset, self.rand_amplitude] + [
            v for s in self.sines for v in (s.amplitude, s.omega_rad_s, s.phase_rad)
        ]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("Signal: offset, rand_amplitude and every Sine field must be finite")

    def to_row(self) -> np.ndarray:
        """Pack into the kernel's row layout."""
        row = np.zeros(SIGNAL_WIDTH)
        row[0] = self.offset
        for k, s in enumerate(self.sines):
            row[1 + 3 * k : 4 + 3 * k] = (s.amplitude, s.omega_rad_s, s.phase_rad)
        row[-1] = self.rand_amplitude
        return row

    @classmethod
    def from_row(cls, row: np.ndarray) -> Signal:
        """Inverse of :meth:`to_row` (zero-amplitude terms dropped)."""
        sines = tuple(
            Sine(float(row[1 + 3 * k]), float(row[2 + 3 * k]), float(row[3 + 3 * k]))
            for k in range(N_SINES)
            if row[1 + 3 * k] != 0.0
        )
        return cls(float(row[0]), sines, float(row[-1]))

    def __call__(self, t_s: np.ndarray | float, r: np.ndarray | float = 0.0) -> np.ndarray:
        """Evaluate at times ``t_s`` with random draws ``r`` (default 0: deterministic part)."""
        t = np.asarray(t_s, dtype=np.float64)
        out = self.offset + self.rand_amplitude * np.asarray(r, dtype=np.float64) + 0.0 * t
        for s in self.sines:
            out = out + s.amplitude * np.sin(s.omega_rad_s * t + s.phase_rad)
        return out
