"""Bit-identity with the golden trajectories, and tolerance against the first kernel's.

``tests/golden/record.py`` records every observation, reward, termination and info entry
of the ``paper`` and ``random`` scenarios: three seeds, the single env, the native vector
env (with autoresets), the SB3 VecEnv and the residual SB3 VecEnv, under random actions
and under each scripted controller. This test replays the same runs and compares SHA-256
digests; on a mismatch it names the first differing decimated sample so that the cause
can be found. The records of the kernels that computed every sinusoid with ``sin``
(``*_db9af2b``, the first engine's, for ``paper`` and ``random``; ``*_675dcc6`` for the
tiers; now the load signals' and the reference's sinusoids are advanced by rotation) are
checked within :data:`SIN_KERNEL_TOLERANCE`, with every boolean array (termination,
truncation, done) bit for bit: each episode ends at the same step; with
``exact_sines=True`` the kernel reproduces them bit for bit.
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


#: The largest differences allowed against the records of the kernels that computed every
#: sinusoid with ``sin``, by array (absolute, in the array's units); every array not named
#: here must be bit for bit the record's. Measured when the reference's rotation was added:
#: paper and random against db9af2b, y_p and error 1.2e-10 m, theta 2.0e-9 rad, obs 2.4e-7,
#: reward 1.0e-7, float32 actions 9.2e-7, the high-gain blf-ftc's u and u_cmd 8.2e-4 (valve
#: units, of u_max = 800), the reference's entries at most 1.0e-14; the tiers against 675dcc6,
#: y_p 2.9e-16 m, reward 4.6e-13, the reference's entries at most 4.0e-15.
SIN_KERNEL_TOLERANCE = {
    "info.y_p": 1e-9,
    "info.error": 1e-9,
    "info.y_p_measured": 1e-9,
    "info.theta": 1e-8,
    "info.y_p_ref": 1e-12,
    "info.theta_ref": 1e-12,
    "info.y_p_ref_dot": 1e-11,
    "info.y_p_ref_ddot": 1e-10,
    "obs": 1e-6,
    "reward": 1e-6,
    "action": 1e-5,
    "info.u": 1e-2,
    "info.u_cmd": 1e-2,
    "info.valve_opening": 1e-2,
    "terminal_obs": 1e-6,
}


def _within_tolerance(runs, digests_file: str, samples_file: str, report: dict | None = None) -> None:
    """Compare replayed runs with a record within :data:`SIN_KERNEL_TOLERANCE` (decimated samples).

    ``report``, if given, collects the largest difference met per array.
    """
    expected = json.loads((GOLDEN / digests_file).read_text())
    samples = np.load(GOLDEN / samples_file)
    rec = _recorder()
    failures = []
    for name, arrays in runs:
        digests, decimated = rec.summarise(arrays)
        for key, want in expected[name].items():
            if digests.get(key) == want:
                continue
            tol = SIN_KERNEL_TOLERANCE.get(key)
            if tol is None or key not in decimated:
                failures.append(f"{name}: {key}: differs and has no tolerance")
                continue
            old, new = samples[f"{name}|{key}"], decimated[key]
            if old.shape != new.shape:
                failures.append(f"{name}: {key}: shape {new.shape} != first record {old.shape}")
                continue
            worst = float(np.max(np.abs(old - new))) if old.size else 0.0
            if report is not None:
                report[key] = max(report.get(key, 0.0), worst)
            if not worst <= tol:
                failures.append(f"{name}: {key}: max |difference| {worst:.3g} > {tol:g}")
    if failures:
        pytest.fail(f"beyond tolerance of {digests_file}:\n" + "\n".join(failures[:40]))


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


def test_exact_sines_reproduce_a_first_kernel_run_bit_for_bit(monkeypatch):
    """``exact_sines=True``: one run of the first version's record (paper, blf-ftc, 10,000 steps) bit for bit."""
    rec = _recorder()
    monkeypatch.setattr(rec, "ENV_KWARGS", {"exact_sines": True})
    name = "single/paper/seed0/blf-ftc"
    runs = [(name, rec._single_run("paper", 0, "blf-ftc"))]
    expected = json.loads((GOLDEN / "digests_db9af2b.json").read_text())
    digests, _ = rec.summarise(runs[0][1])
    assert digests == expected[name]
    # and the default kernel does not: the check can fail
    monkeypatch.setattr(rec, "ENV_KWARGS", {})
    assert rec.summarise(rec._single_run("paper", 0, "blf-ftc"))[0] != expected[name]


def test_the_deprecated_name_exact_load_sines_still_selects_exact_sines():
    import gymnasium as gym

    with pytest.warns(DeprecationWarning, match="exact_sines"):
        env = gym.make("exo_gym/ExoKneeEHA-v0", exact_load_sines=True)
    assert env.unwrapped.config.exact_sines is True
    with pytest.raises(TypeError, match="exact_sines only"):
        gym.make("exo_gym/ExoKneeEHA-v0", exact_load_sines=True, exact_sines=True)


@pytest.mark.slow
def test_exact_sines_reproduce_the_first_kernel_bit_for_bit(monkeypatch):
    """``exact_sines=True``: the first version's record (db9af2b), every array bit for bit."""
    rec = _recorder()
    monkeypatch.setattr(rec, "ENV_KWARGS", {"exact_sines": True})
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


def test_v0_tier_trajectories_are_bit_identical_to_the_golden_record_and_near_the_sin_kernel():
    """The v0 tiers (realistic, harsh and their paper- variants)."""
    runs = list(_Tiers("v0").runs())
    _compare(runs, _recorder(), "tier_digests.json", "tier_samples.npz")
    _within_tolerance(runs, *_tier_recorder().EXACT_RECORDS["v0"])


def test_v1_tier_trajectories_are_bit_identical_to_the_golden_record_and_near_the_sin_kernel():
    """The v1 tiers (realistic-v1, harsh-v1, harsh-v2)."""
    runs = list(_Tiers("v1").runs())
    _compare(runs, _recorder(), "v1_tier_digests.json", "v1_tier_samples.npz")
    _within_tolerance(runs, *_tier_recorder().EXACT_RECORDS["v1"])


def test_exact_sines_reproduce_a_sin_kernel_tier_run_bit_for_bit(monkeypatch):
    """``exact_sines=True``: one v1-tier run of the 675dcc6 record (harsh-v1, blf-chain, seed 1) bit for bit."""
    tiers = _tier_recorder()
    name = "single/harsh-v1/seed1/blf-chain"
    expected = json.loads((GOLDEN / tiers.EXACT_RECORDS["v1"][0]).read_text())[name]
    monkeypatch.setattr(tiers, "ENV_KWARGS", {"exact_sines": True})
    assert _recorder().summarise(tiers._single_run("harsh-v1", 1, "blf-chain"))[0] == expected
    monkeypatch.setattr(tiers, "ENV_KWARGS", {})
    assert _recorder().summarise(tiers._single_run("harsh-v1", 1, "blf-chain"))[0] != expected


@pytest.mark.slow
@pytest.mark.parametrize("which", ["v0", "v1"])
def test_exact_sines_reproduce_the_sin_kernel_tier_records_bit_for_bit(monkeypatch, which):
    """``exact_sines=True``: the 675dcc6 tier records, every array bit for bit."""
    tiers = _tier_recorder()
    monkeypatch.setattr(tiers, "ENV_KWARGS", {"exact_sines": True})
    runs = tiers.runs(tiers.RECORDS[which][0])
    _compare(runs, _recorder(), *tiers.EXACT_RECORDS[which])
