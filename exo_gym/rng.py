"""Counter-based random streams (splitmix64): every draw is a pure function of (key, counter).

Each episode has a 64-bit key (see :mod:`exo_gym.engine`); element ``c`` of its stream
is ``uniform(key, c)``. Disjoint counter ranges keep the users of one stream apart, so a
new user never shifts the draws of an old one (the ``random`` scenario's trajectories
stay bit-identical as the realistic chain is added):

=====================  ==========================================================
counters               used by
=====================  ==========================================================
0 ..                   the ``random`` scenario's draw (:mod:`exo_gym.scenarios`)
``TIER_STREAM`` ..     the realistic tiers' draw (chain, limb, extra faults; :mod:`exo_gym.tiers`)
``STEP_STREAM + 3k``   the three ``rand(1)`` leakage terms of control period k
``SENSOR_STREAM + 8k`` the sensor noise of control period k (4 Gaussians)
=====================  ==========================================================
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["SENSOR_STREAM", "STEP_STREAM", "TIER_STREAM", "mix64", "normal", "uniform", "uniform_in"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0

TIER_STREAM = 1 << 16
STEP_STREAM = 1 << 20
SENSOR_STREAM = 1 << 44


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


@nb.njit(cache=True, error_model="numpy")
def uniform_in(lo_hi, key, c):  # pragma: no cover - compiled
    """Uniform on the (low, high) range ``lo_hi`` (any indexable pair): element ``c`` of the stream ``key``.

    Used by the scenario and tier draws; ``low == high`` gives ``low`` exactly.
    """
    return lo_hi[0] + (lo_hi[1] - lo_hi[0]) * uniform(key, c)


@nb.njit(cache=True, error_model="numpy")
def normal(key, counter):  # pragma: no cover - compiled
    """Standard normal from elements ``counter`` and ``counter + 1`` (Box-Muller, cosine branch).

    A called function, not inlined: the sensor model draws four Gaussians at four call sites,
    and each inlined copy cost its compilation about 0.1 s.
    """
    u1 = 1.0 - uniform(key, counter)  # (0, 1]: the log is finite
    u2 = uniform(key, counter + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
