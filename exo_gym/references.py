"""Reference trajectories of the knee angle.

References are :class:`~exo_gym.signals.Signal` objects in radians. The paper's
(Section 4) is ``theta_d(t) = 43.2 cos(pi t)/pi + 64.8 sin(2 pi t)/pi + 90`` degrees;
random smooth gaits are drawn by :mod:`exo_gym.scenarios`.
"""

from __future__ import annotations

import math

from exo_gym.signals import Signal, Sine

__all__ = ["paper_reference"]

_DEG = math.pi / 180.0


def paper_reference() -> Signal:
    """theta_d(t) of Section 4, in rad: about 59.1 deg to 120.9 deg, period 2 s."""
    return Signal(
        offset=90.0 * _DEG,
        sines=(
            Sine(43.2 / math.pi * _DEG, math.pi, math.pi / 2),  # 43.2 cos(pi t) / pi
            Sine(64.8 / math.pi * _DEG, 2 * math.pi, 0.0),  # 64.8 sin(2 pi t) / pi
        ),
    )
