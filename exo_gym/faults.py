"""Actuator fault schedules (paper Eq. 4): effectiveness loss h(t) and bias delta(t).

A schedule is up to :data:`N_WINDOWS` windows of each kind. A window is active on the
closed interval ``t_on <= t <= t_off`` (the paper writes ``2 <= t <= 3``). Where
several effectiveness windows overlap, the smallest h applies (the worst loss governs);
overlapping biases add, and the sum saturates at +-delta_max (the bound of Remark 2).
In the kernel a schedule is a float64 array of shape (2, N_WINDOWS, 3) of
``(t_on, t_off, value)``; unused windows have ``t_on = +inf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

__all__ = ["FaultSchedule", "FaultWindow", "N_WINDOWS", "paper_faults"]

N_WINDOWS = 4


@nb.njit(cache=True, inline="always")
def fault_values(f, t, delta_max):  # pragma: no cover - compiled
    """(h, delta) of a packed schedule at time t [s]."""
    h = 1.0
    d = 0.0
    for j in range(N_WINDOWS):
        if f[0, j, 0] <= t <= f[0, j, 1]:
            h = min(h, f[0, j, 2])
        if f[1, j, 0] <= t <= f[1, j, 1]:
            d += f[1, j, 2]
    return h, min(delta_max, max(-delta_max, d))


@dataclass(frozen=True, slots=True)
class FaultWindow:
    """A fault active on ``t_on_s <= t <= t_off_s`` with the given value."""

    t_on_s: float
    t_off_s: float
    value: float


@dataclass(frozen=True, slots=True)
class FaultSchedule:
    """Effectiveness-loss windows (value h in (0, 1]) and bias windows (value delta)."""

    effectiveness: tuple[FaultWindow, ...] = field(default_factory=tuple)
    bias: tuple[FaultWindow, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for kind in ("effectiveness", "bias"):
            windows = getattr(self, kind)
            if len(windows) > N_WINDOWS:
                raise ValueError(f"FaultSchedule.{kind} holds at most {N_WINDOWS} windows, got {len(windows)}")
            for w in windows:
                if not (math.isfinite(w.t_on_s) and math.isfinite(w.t_off_s) and math.isfinite(w.value)):
                    raise ValueError(f"FaultSchedule.{kind}: window fields must be finite, got {w}")
                if w.t_off_s < w.t_on_s:
                    raise ValueError(f"FaultSchedule.{kind}: t_off_s < t_on_s in {w}")
        for w in self.effectiveness:
            if not (0.0 < w.value <= 1.0):
                raise ValueError(f"FaultSchedule.effectiveness: h must lie in (0, 1], got {w.value}")

    def to_array(self) -> np.ndarray:
        """Pack into the kernel layout, shape (2, N_WINDOWS, 3)."""
        a = np.zeros((2, N_WINDOWS, 3))
        a[:, :, 0] = np.inf
        a[:, :, 1] = np.inf
        for kind, windows in enumerate((self.effectiveness, self.bias)):
            for j, w in enumerate(windows):
                a[kind, j] = (w.t_on_s, w.t_off_s, w.value)
        return a

    @classmethod
    def from_array(cls, a: np.ndarray) -> FaultSchedule:
        """Inverse of :meth:`to_array`."""
        out = []
        for kind in range(2):
            out.append(
                tuple(FaultWindow(float(r[0]), float(r[1]), float(r[2])) for r in a[kind] if math.isfinite(r[0]))
            )
        return cls(*out)

    def values(self, t_s: np.ndarray | float, delta_max: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """(h(t), delta(t)) at the given times, by the kernel's own rule."""
        packed = self.to_array()
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        h = np.empty(t.size)
        d = np.empty(t.size)
        for i, ti in enumerate(t.ravel()):
            h[i], d[i] = fault_values(packed, ti, delta_max)
        return h.reshape(np.shape(t_s)), d.reshape(np.shape(t_s))


def paper_faults() -> FaultSchedule:
    """Section 4: h = 0.4 on 2 <= t <= 3 s, delta = 5 on 4 <= t <= 5 s."""
    return FaultSchedule(effectiveness=(FaultWindow(2.0, 3.0, 0.4),), bias=(FaultWindow(4.0, 5.0, 5.0),))
