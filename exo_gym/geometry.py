"""Joint angle <-> rod displacement (paper Eqs. 10-11) and its inverse.

``theta = theta2(y) + theta1 + theta3`` with
``theta2(y) = arccos((l6^2 + l5^2 - (y + l7)^2) / (2 l6 l5))``; the inverse is
``y = sqrt(l5^2 + l6^2 - 2 l5 l6 cos(theta - theta1 - theta3)) - l7``.

The map is strictly increasing while ``0 < theta2 < pi``; the public functions refuse
angles and displacements outside that interval instead of folding them back. The
scalar formulas are compiled once here and called by the kernel in
:mod:`exo_gym.plant`, which also needs the reference's time derivatives (chain rule in
:func:`rod_kinematics`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from exo_gym.params import GeometryParams

__all__ = [
    "angle_from_rod",
    "rod_from_angle",
    "rod_from_angle_derivatives",
    "valid_angle_range_rad",
    "valid_rod_range_m",
]


@nb.njit(cache=True, inline="always")
def rod_kinematics(theta, dtheta, ddtheta, l5, l6, l7, offset):  # pragma: no cover - compiled
    """(y, dy/dt, d2y/dt2) [m, m/s, m/s^2] of theta and its derivatives [rad, rad/s, rad/s^2]."""
    phi = theta - offset
    b = 2.0 * l5 * l6
    r = math.sqrt(l5 * l5 + l6 * l6 - b * math.cos(phi))
    dr = b * math.sin(phi) * dtheta / (2.0 * r)
    ddr = b * (math.cos(phi) * dtheta * dtheta + math.sin(phi) * ddtheta) / (2.0 * r) - dr * dr / r
    return r - l7, dr, ddr


@nb.njit(cache=True, inline="always")
def angle_of_rod(y, l5, l6, l7, offset):  # pragma: no cover - compiled
    """Theta [rad] of rod displacement y [m] (Eqs. 10-11); argument clipped to [-1, 1]."""
    c = (l6 * l6 + l5 * l5 - (y + l7) * (y + l7)) / (2.0 * l6 * l5)
    return math.acos(min(1.0, max(-1.0, c))) + offset


@nb.njit(cache=True)
def _angle_from_rod_array(y, l5, l6, l7, offset):  # pragma: no cover - compiled
    out = np.empty_like(y)
    for i in range(y.size):
        out.flat[i] = angle_of_rod(y.flat[i], l5, l6, l7, offset)
    return out


@nb.njit(cache=True)
def _rod_kinematics_array(th, dth, ddth, l5, l6, l7, offset):  # pragma: no cover - compiled
    y = np.empty_like(th)
    dy = np.empty_like(th)
    ddy = np.empty_like(th)
    for i in range(th.size):
        a, b, c = rod_kinematics(th.flat[i], dth.flat[i], ddth.flat[i], l5, l6, l7, offset)
        y.flat[i] = a
        dy.flat[i] = b
        ddy.flat[i] = c
    return y, dy, ddy


def _geom_args(geom: GeometryParams) -> tuple[float, float, float, float]:
    return geom.l5_m, geom.l6_m, geom.l7_m, geom.theta_offset_rad


def valid_rod_range_m(geom: GeometryParams | None = None) -> tuple[float, float]:
    """Closed interval of y [m] on which the map is defined and monotone."""
    geom = geom or GeometryParams()
    return abs(geom.l5_m - geom.l6_m) - geom.l7_m, geom.l5_m + geom.l6_m - geom.l7_m


def valid_angle_range_rad(geom: GeometryParams | None = None) -> tuple[float, float]:
    """Closed interval of theta [rad] on which the map is defined and monotone."""
    geom = geom or GeometryParams()
    return geom.theta_offset_rad, geom.theta_offset_rad + math.pi


def angle_from_rod(y_m: np.ndarray | float, geom: GeometryParams | None = None) -> np.ndarray:
    """Joint angle theta [rad] of rod displacement y [m] (paper Eqs. 10-11).

    Raises:
        ValueError: if any ``y_m`` is non-finite or outside :func:`valid_rod_range_m`.
    """
    geom = geom or GeometryParams()
    y = np.array(y_m, dtype=np.float64, ndmin=1)
    lo, hi = valid_rod_range_m(geom)
    if not np.all(np.isfinite(y) & (y >= lo) & (y <= hi)):
        raise ValueError(f"y_m must lie in [{lo:.5f}, {hi:.5f}] m for this linkage")
    out = _angle_from_rod_array(y, *_geom_args(geom))
    return out.reshape(np.shape(y_m))


def rod_from_angle_derivatives(
    theta_rad: np.ndarray | float,
    dtheta_rad_s: np.ndarray | float = 0.0,
    ddtheta_rad_s2: np.ndarray | float = 0.0,
    geom: GeometryParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y [m], dy/dt [m/s], d2y/dt2 [m/s^2]) of an angle trajectory, by the chain rule.

    Raises:
        ValueError: if any ``theta_rad`` is non-finite or outside :func:`valid_angle_range_rad`.
    """
    geom = geom or GeometryParams()
    th, dth, ddth = np.broadcast_arrays(
        np.array(theta_rad, dtype=np.float64, ndmin=1),
        np.array(dtheta_rad_s, dtype=np.float64, ndmin=1),
        np.array(ddtheta_rad_s2, dtype=np.float64, ndmin=1),
    )
    lo, hi = valid_angle_range_rad(geom)
    if not np.all(np.isfinite(th) & (th >= lo) & (th <= hi)):
        raise ValueError(
            f"theta_rad must lie in [{lo:.4f}, {hi:.4f}] rad ({math.degrees(lo):.2f} to {math.degrees(hi):.2f} deg)"
        )
    y, dy, ddy = _rod_kinematics_array(
        np.ascontiguousarray(th), np.ascontiguousarray(dth), np.ascontiguousarray(ddth), *_geom_args(geom)
    )
    shape = np.broadcast_shapes(np.shape(theta_rad), np.shape(dtheta_rad_s), np.shape(ddtheta_rad_s2))
    return y.reshape(shape), dy.reshape(shape), ddy.reshape(shape)


def rod_from_angle(theta_rad: np.ndarray | float, geom: GeometryParams | None = None) -> np.ndarray:
    """Rod displacement y [m] of joint angle theta [rad] (inverse of Eqs. 10-11).

    Raises:
        ValueError: if any ``theta_rad`` is non-finite or outside :func:`valid_angle_range_rad`.
    """
    return rod_from_angle_derivatives(theta_rad, geom=geom)[0]
