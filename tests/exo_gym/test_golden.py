"""Bit-identity with the golden trajectories, and tolerance against the first kernel's.

``tests/golden/record.py`` records every observation, reward, termination and info entry
of the ``paper`` and ``random`` scenarios: three seeds, the single env, the native vector
env (with autoresets), the SB3 VecEnv and the residual SB3 VecEnv, under random actions
and under each scripted controller. This test replays the same runs and compares SHA-256
digests; on a mismatch it names the first differing decimated sample so that the cause
can be found. The first version of the engine's record (``*_db9af2b``; the ideal
integrator then called ``sin`` at every stage time, now it rotates the sinusoids) is
checked within :data:`FIRST_KERNEL_TOLERANCE`, with every boolean array (termination,
truncation, done) bit for bit: each episode ends at the same step.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parents[1] / "golden"


def _recorder():
    spec = importlib.util.spec_from_file_location("golden_record", GOLDEN / "record.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: The largest differences allowed against the first kernel's record, by array (absolute, in
#: the array's units); every array not named here must be bit for bit the first record's.
#: Measured at the change: y_p and error 1.1e-10 m, theta 1.9e-9 rad, obs 2.2e-7, reward
#: 1.0e-7, the high-gain blf-ftc's u and u_cmd 3.6e-4 (valve units, of u_max = 800) and its
#: float32 actions 3.9e-7.
FIRST_KERNEL_TOLERANCE = {
    "info.y_p": 1e-9,
    "info.error": 1e-9,
    "info.theta": 1e-8,
    "obs": 1e-6,
    "reward": 1e-6,
    "action": 1e-5,
    "info.u": 1e-2,
    "info.u_cmd": 1e-2,
    "terminal_obs": 1e-6,
}


def _within_tolerance(runs, digests_file: str, samples_file: str) -> None:
    """Compare replayed runs with a record within :data:`FIRST_KERNEL_TOLERANCE` (decimated samples)."""
    expected = json.loads((GOLDEN / digests_file).read_text())
    samples = np.load(GOLDEN / samples_file)
    rec = _recorder()
    failures = []
    for name, arrays in runs:
        digests, decimated = rec.summarise(arrays)
        for key, want in expected[name].items():
            if digests.get(key) == want:
                continue
            tol = FIRST_KERNEL_TOLERANCE.get(key)
            if tol is None or key not in decimated:
                failures.append(f"{name}: {key}: differs and has no tolerance")
                continue
            old, new = samples[f"{name}|{key}"], decimated[key]
            if old.shape != new.shape:
                failures.append(f"{name}: {key}: shape {new.shape} != first record {old.shape}")
                continue
            worst = float(np.max(np.abs(old - new))) if old.size else 0.0
            if not worst <= tol:
                failures.append(f"{name}: {key}: max |difference| {worst:.3g} > {tol:g}")
    if failures:
        pytest.fail("beyond tolerance of the first kernel:\n" + "\n".join(failures[:40]))


def _compare(runs, base, digests_file: str, samples_file: str) -> None:
    """Compare each replayed array's digest with the record; name the first mismatch."""
    expected = json.loads((GOLDEN / digests_file).read_text())
    samples = np.load(GOLDEN / samples_file)
    seen = set()
    failures = []
    for name, arrays in runs:
        seen.add(name)
        digests, decimated = base.summarise(arrays)
        for key, want in expected[name].items():
            if digests.get(key) == want:
                continue
            where = "array missing"
            if key in decimated:
                old, new = samples[f"{name}|{key}"], decimated[key]
                if old.shape != new.shape:
                    where = f"shape {new.shape} != golden {old.shape}"
                else:
                    bad = np.argwhere(~((old == new) | (np.isnan(old) & np.isnan(new))))
                    where = f"first decimated mismatch at {bad[0].tolist()}" if bad.size else "differs between samples"
            failures.append(f"{name}: {key}: {where}")
    assert seen == set(expected), f"runs missing: {sorted(set(expected) - seen)}"
    if failures:
        pytest.fail("trajectories changed:\n" + "\n".join(failures[:40]))


def test_paper_and_random_trajectories_are_bit_identical_to_the_golden_record_and_near_the_first_kernel():
    rec = _recorder()
    runs = list(rec.runs())
    _compare(runs, rec, "digests.json", "samples.npz")
    _within_tolerance(runs, "digests_db9af2b.json", "samples_db9af2b.npz")


def test_exact_load_sines_reproduce_a_first_kernel_run_bit_for_bit(monkeypatch):
    """``exact_load_sines=True``: one run of the first version's record (paper, blf-ftc, 10,000 steps) bit for bit."""
    rec = _recorder()
    monkeypatch.setattr(rec, "ENV_KWARGS", {"exact_load_sines": True})
    name = "single/paper/seed0/blf-ftc"
    runs = [(name, rec._single_run("paper", 0, "blf-ftc"))]
    expected = json.loads((GOLDEN / "digests_db9af2b.json").read_text())
    digests, _ = rec.summarise(runs[0][1])
    assert digests == expected[name]
    # and the default kernel does not: the check can fail
    monkeypatch.setattr(rec, "ENV_KWARGS", {})
    assert rec.summarise(rec._single_run("paper", 0, "blf-ftc"))[0] != expected[name]


@pytest.mark.slow
def test_exact_load_sines_reproduce_the_first_kernel_bit_for_bit(monkeypatch):
    """``exact_load_sines=True``: the first version's record (db9af2b), every array bit for bit."""
    rec = _recorder()
    monkeypatch.setattr(rec, "ENV_KWARGS", {"exact_load_sines": True})
    _compare(rec.runs(), rec, "digests_db9af2b.json", "samples_db9af2b.npz")


def _tier_recorder():
    spec = importlib.util.spec_from_file_location("golden_record_tiers", GOLDEN / "record_tiers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class _Tiers:
    """The tier recorder restricted to one of its records (``RECORDS`` in record_tiers.py)."""

    def __init__(self, which: str) -> None:
        self.rec = _tier_recorder()
        self.scenarios = self.rec.RECORDS[which][0]

    def runs(self):
        return self.rec.runs(self.scenarios)


def test_v0_tier_trajectories_are_bit_identical_to_the_golden_record():
    """The v0 tiers (realistic, harsh and their paper- variants) as recorded before the v1 effects."""
    _compare(_Tiers("v0").runs(), _recorder(), "tier_digests.json", "tier_samples.npz")


def test_v1_tier_trajectories_are_bit_identical_to_the_golden_record():
    """The v1 tiers (realistic-v1, harsh-v1, harsh-v2) as recorded before the kernel's compile-time restructuring."""
    _compare(_Tiers("v1").runs(), _recorder(), "v1_tier_digests.json", "v1_tier_samples.npz")
