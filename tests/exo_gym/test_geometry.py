"""Knee linkage: angle <-> rod displacement (paper Eqs. 10-11)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_gym.geometry import (
    angle_from_rod,
    rod_from_angle,
    rod_from_angle_derivatives,
    valid_angle_range_rad,
    valid_rod_range_m,
)
from exo_gym.params import GeometryParams, PlantParams
from exo_gym.references import paper_reference

GEOMS = [GeometryParams(), GeometryParams(l1_m=0.05, l2_m=0.3, l3_m=0.06, l4_m=0.04, l7_m=0.1)]


def interior_angles(geom: GeometryParams, n: int = 2001, margin: float = 0.02) -> np.ndarray:
    lo, hi = valid_angle_range_rad(geom)
    return np.linspace(lo + margin, hi - margin, n)


@pytest.mark.parametrize("geom", GEOMS)
def test_rod_and_angle_are_inverse(geom):
    theta = interior_angles(geom)
    assert np.allclose(angle_from_rod(rod_from_angle(theta, geom), geom), theta, rtol=0, atol=1e-9)
    lo, hi = valid_rod_range_m(geom)
    y = np.linspace(lo + 1e-4, hi - 1e-4, 2001)
    assert np.allclose(rod_from_angle(angle_from_rod(y, geom), geom), y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("geom", GEOMS)
def test_maps_are_strictly_increasing(geom):
    lo, hi = valid_angle_range_rad(geom)
    theta = np.linspace(lo, hi, 5001)
    y = rod_from_angle(theta, geom)
    assert (np.diff(y) > 0).all()
    ylo, yhi = valid_rod_range_m(geom)
    assert y[0] == pytest.approx(ylo, abs=1e-12) and y[-1] == pytest.approx(yhi, abs=1e-12)
    ys = np.linspace(ylo, yhi, 5001)
    assert (np.diff(angle_from_rod(ys, geom)) > 0).all()


@pytest.mark.parametrize("geom", GEOMS)
def test_rod_length_matches_an_explicit_triangle(geom):
    """Independent construction: pivots at the ends of l5 and l6, the cylinder between them.

    Cylinder length y + l7 is the distance between the points at l5 along the x axis and
    at l6 along the angle theta2 = theta - theta1 - theta3 (law of cosines by coordinates).
    """
    theta = interior_angles(geom, 101)
    theta2 = theta - geom.theta1_rad - geom.theta3_rad
    a = np.stack([np.full_like(theta2, geom.l5_m), np.zeros_like(theta2)])
    b = np.stack([geom.l6_m * np.cos(theta2), geom.l6_m * np.sin(theta2)])
    length = np.hypot(*(a - b))
    assert np.allclose(rod_from_angle(theta, geom) + geom.l7_m, length, rtol=0, atol=1e-13)
    # the unprinted constants are the ones the docstrings promise
    assert geom.l5_m == pytest.approx(math.hypot(geom.l1_m, geom.l2_m))
    assert geom.l6_m == pytest.approx(math.hypot(geom.l3_m, geom.l4_m))


def test_paper_reference_maps_into_the_stroke():
    ref = paper_reference()
    t = np.linspace(0.0, 2.0, 40001)  # one period
    theta = ref(t)
    assert math.degrees(theta.min()) == pytest.approx(59.14, abs=0.01)
    assert math.degrees(theta.max()) == pytest.approx(120.86, abs=0.01)
    lo, hi = valid_angle_range_rad()
    assert lo < theta.min() and theta.max() < hi  # on the monotone branch, not folded
    y = rod_from_angle(theta)
    p = PlantParams()
    assert p.stroke_min_m < y.min() and y.max() < p.stroke_max_m
    # margins of at least 5 mm to the end stops
    assert y.min() - p.stroke_min_m > 5e-4 and p.stroke_max_m - y.max() > 5e-3


def test_stroke_corresponds_to_the_knee_range_of_motion():
    """params.py: the end stops are y at 55 deg and at 130 deg (rounded to 0.1 mm, so within 0.1 deg)."""
    p = PlantParams()
    deg = np.degrees(angle_from_rod(np.array([p.stroke_min_m, p.stroke_max_m])))
    assert deg == pytest.approx([55.0, 130.0], abs=0.1)


@pytest.mark.parametrize("geom", GEOMS)
def test_chain_rule_derivatives_match_finite_differences(geom):
    lo, hi = valid_angle_range_rad(geom)
    mid, amp, w = 0.5 * (lo + hi), 0.3 * (hi - lo), 2 * math.pi * 0.7
    h = 1e-5
    t = np.linspace(0.0, 3.0, 301)

    def theta_of(tt):
        return mid + amp * np.sin(w * tt) + 0.1 * amp * np.cos(3 * w * tt)

    dtheta = amp * w * np.cos(w * t) - 0.3 * amp * w * np.sin(3 * w * t)
    ddtheta = -amp * w**2 * np.sin(w * t) - 0.9 * amp * w**2 * np.cos(3 * w * t)
    y, dy, ddy = rod_from_angle_derivatives(theta_of(t), dtheta, ddtheta, geom)
    y_m, y_0, y_p = (rod_from_angle(theta_of(t + s), geom) for s in (-h, 0.0, h))
    assert np.array_equal(y, y_0)
    dy_fd = (y_p - y_m) / (2 * h)
    ddy_fd = (y_p - 2 * y_0 + y_m) / h**2
    assert np.allclose(dy, dy_fd, rtol=1e-7, atol=1e-9)
    assert np.allclose(ddy, ddy_fd, rtol=1e-4, atol=1e-5)
    assert np.abs(ddy).max() > 0.1  # not trivially small


def test_shapes_are_preserved():
    assert np.shape(rod_from_angle(1.5)) == ()
    assert rod_from_angle(np.full((3, 4), 1.5)).shape == (3, 4)
    assert angle_from_rod(np.full((2, 5), 0.09)).shape == (2, 5)
    y, dy, ddy = rod_from_angle_derivatives(np.full(4, 1.5), 0.1, np.zeros((3, 1)))
    assert y.shape == dy.shape == ddy.shape == (3, 4)


@pytest.mark.parametrize("offset", [-1e-3, 0.5])
def test_angle_out_of_range_raises(offset):
    lo, hi = valid_angle_range_rad()
    bad = lo + offset if offset < 0 else hi + offset
    with pytest.raises(ValueError, match="theta_rad"):
        rod_from_angle(np.array([1.5, bad]))
    with pytest.raises(ValueError, match="theta_rad"):
        rod_from_angle_derivatives(bad, 0.0, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_angle_and_rod_raise(bad):
    with pytest.raises(ValueError, match="theta_rad"):
        rod_from_angle(bad)
    with pytest.raises(ValueError, match="y_m"):
        angle_from_rod(bad)


@pytest.mark.parametrize("offset", [-1e-6, 1e-6])
def test_rod_out_of_range_raises(offset):
    lo, hi = valid_rod_range_m()
    bad = lo + offset if offset < 0 else hi + offset
    with pytest.raises(ValueError, match="y_m"):
        angle_from_rod(np.array([0.09, bad]))
