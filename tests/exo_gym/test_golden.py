"""Bit-identity with the golden trajectories recorded before the engine refactor.

``tests/golden/record.py`` recorded, with the first version of the engine, every
observation, reward, termination and info entry of the ``paper`` and ``random``
scenarios: three seeds, the single env, the native vector env (with autoresets), the
SB3 VecEnv and the residual SB3 VecEnv, under random actions and under each scripted
controller. This test replays the same runs and compares SHA-256 digests; on a mismatch
it names the first differing decimated sample so that the cause can be found.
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


def _compare(rec, base, digests_file: str, samples_file: str) -> None:
    """Replay ``rec.runs()`` and compare each array's digest with the record; name the first mismatch."""
    expected = json.loads((GOLDEN / digests_file).read_text())
    samples = np.load(GOLDEN / samples_file)
    seen = set()
    failures = []
    for name, arrays in rec.runs():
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


def test_paper_and_random_trajectories_are_bit_identical_to_the_golden_record():
    rec = _recorder()
    _compare(rec, rec, "digests.json", "samples.npz")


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
    _compare(_Tiers("v0"), _recorder(), "tier_digests.json", "tier_samples.npz")


def test_v1_tier_trajectories_are_bit_identical_to_the_golden_record():
    """The v1 tiers (realistic-v1, harsh-v1, harsh-v2) as recorded before the kernel's compile-time restructuring."""
    _compare(_Tiers("v1"), _recorder(), "v1_tier_digests.json", "v1_tier_samples.npz")
