"""The sinusoids advanced by rotation (exo_gym.signals.phasor_*: the loads, the reference) against ``sin``."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from exo_gym.signals import (
    N_SINES,
    PHASOR_RESEED_PERIODS,
    SIGNAL_WIDTH,
    phasor_advance,
    phasor_derivatives,
    phasor_restep,
    phasor_seed,
    phasor_value,
    signal_derivatives,
)


def _worst_error(row, dt, nsub, periods, reseed):
    """Max |rotated - sin| over every stage time of ``periods`` periods, as integrate_period schedules them."""
    return _worst_regridded_error(row, dt, np.full(periods, nsub), reseed)


def _row(rng: np.random.Generator) -> np.ndarray:
    row = np.zeros(SIGNAL_WIDTH)
    row[0] = rng.uniform(-1, 1)
    for q in range(N_SINES):
        row[1 + 3 * q : 4 + 3 * q] = rng.uniform(0.1, 3.0), rng.uniform(0.5, 30.0), rng.uniform(0, 2 * math.pi)
    return row


@pytest.mark.parametrize("seed", range(5))
def test_rotation_stays_within_1e_13_of_sin_over_a_10_s_episode(seed):
    row = _row(np.random.default_rng(seed))
    amplitude = float(np.sum(np.abs(row[1:-1:3])))
    worst = _worst_error(row, 5e-4, 2, 20_000, PHASOR_RESEED_PERIODS)
    assert worst <= 1e-13 * amplitude, worst


def _long_run_bound(row: np.ndarray, t_end: float) -> float:
    """1e-13 of the amplitude, plus the rounding of the time argument itself.

    ``sin(w t + p)`` in float64 is exact only to the rounding of its argument, about
    ``|w t| * 2^-52``; reseeding at t0 and stepping to t0 + m * step rounds it differently,
    so over long runs the two agree to a few units of that (the first kernel had the same
    rounding; it is the time's precision, not the rotation's drift).
    """
    amplitude = float(np.sum(np.abs(row[1:-1:3])))
    w_max = float(np.max(row[2:-1:3]))
    return amplitude * (1e-13 + 4 * np.finfo(float).eps * w_max * t_end)


def test_rotation_does_not_drift_over_long_runs():
    """1000 s (2 M periods): the reseeding keeps the error at the time argument's own rounding."""
    row = _row(np.random.default_rng(9))
    assert _worst_error(row, 5e-4, 2, 2_000_000, PHASOR_RESEED_PERIODS) <= _long_run_bound(row, 1000.0)


def test_without_reseeding_the_rotation_drifts_which_is_why_it_reseeds():
    """The check above can fail: with no reseed in 2 M periods the error grows ten times past the bound."""
    row = _row(np.random.default_rng(9))
    assert _worst_error(row, 5e-4, 2, 2_000_000, 10**9) > 5 * _long_run_bound(row, 1000.0)


def test_zero_amplitude_terms_are_skipped_like_sin():
    row = np.zeros(SIGNAL_WIDTH)
    row[0], row[-1] = 2.0, 0.5
    ph = np.full((N_SINES, 4), np.nan)  # never read for a zero-amplitude term
    phasor_seed(row, 1.0, 1e-4, ph)
    phasor_advance(row, ph)
    assert phasor_value(row, ph, 0.25) == 2.0 + 0.5 * 0.25


@nb.njit(cache=True)
def _worst_regridded_error(row, dt, substeps, reseed):  # pragma: no cover - compiled
    """Max |rotated - sin| over every stage time, period k taking ``substeps[k]`` RK4 substeps.

    A period whose count differs from the previous one's re-grids the rotation (phasor_restep),
    as ``plant.integrate_period_chain`` does; the period's last stage time is the next period's
    first, so the record carries over.
    """
    ph = np.zeros((N_SINES, 4))
    worst = 0.0
    step = -1.0
    for k in range(substeps.shape[0]):
        t0 = k * dt
        nsub = substeps[k]
        if k % reseed == 0:
            step = 0.5 * dt / nsub
            phasor_seed(row, t0, step, ph)
        elif 0.5 * dt / nsub != step:
            step = 0.5 * dt / nsub
            phasor_restep(row, step, ph)
        for m in range(2 * nsub + 1):
            if m > 0:
                phasor_advance(row, ph)
            t = t0 + m * step
            exact = row[0]
            for q in range(N_SINES):
                a = row[1 + 3 * q]
                if a != 0.0:
                    exact += a * math.sin(row[2 + 3 * q] * t + row[3 + 3 * q])
            worst = max(worst, abs(phasor_value(row, ph, 0.0) - exact))
    return worst


@pytest.mark.parametrize("seed", range(3))
def test_a_grid_that_changes_from_period_to_period_stays_within_1e_13_of_sin(seed):
    """The chain's substep count varies with the orifice law's stiffness (2-12 here, 10 s)."""
    rng = np.random.default_rng(seed)
    row = _row(rng)
    amplitude = float(np.sum(np.abs(row[1:-1:3])))
    substeps = np.repeat(rng.integers(2, 13, 2_000), 10)  # runs of 10 periods at one count
    assert _worst_regridded_error(row, 5e-4, substeps, PHASOR_RESEED_PERIODS) <= 1e-13 * amplitude


@nb.njit(cache=True)
def _worst_reference_error(row, dt, periods, reseed):  # pragma: no cover - compiled
    """Max |rotated - sin| of (s, ds/dt, d2s/dt2) over ``periods`` periods, one rotation a period (task.reference_now)."""
    ph = np.zeros((N_SINES, 4))
    worst = np.zeros(3)
    for k in range(periods):
        t = k * dt
        if k % reseed == 0:
            phasor_seed(row, t, dt, ph)
        else:
            phasor_advance(row, ph)
        got = phasor_derivatives(row, ph)
        want = signal_derivatives(row, t)
        for j in range(3):
            worst[j] = max(worst[j], abs(got[j] - want[j]))
    return worst


@pytest.mark.parametrize("seed", range(5))
def test_the_reference_and_its_derivatives_stay_within_1e_13_of_sin_over_a_10_s_episode(seed):
    row = _row(np.random.default_rng(seed))
    a, w = np.abs(row[1:-1:3]), row[2:-1:3]
    worst = _worst_reference_error(row, 5e-4, 20_000, PHASOR_RESEED_PERIODS)
    scale = np.array([a.sum(), (a * w).sum(), (a * w * w).sum()])
    assert np.all(worst <= 1e-13 * scale), (worst, scale)
    # at a reseeded period the two are the same sums in the same order: bit for bit
    assert np.array_equal(_worst_reference_error(row, 5e-4, 200, 1), np.zeros(3))
