"""The benchmark scripts' own logic (their figures are measured by running them, not here)."""

from __future__ import annotations

import importlib.util
import random
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compare_rejects_a_folder_that_is_not_a_checkout(tmp_path):
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "compare.py"), "--against", str(tmp_path)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 2
    assert "--against must be a checkout of exo-gym" in res.stderr
    assert "Traceback" not in res.stderr


def test_cold_start_rejects_a_folder_that_is_not_a_checkout(tmp_path):
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "cold_start.py"), "--against", str(tmp_path)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 2
    assert "--against must be a checkout of exo-gym" in res.stderr
    assert "Traceback" not in res.stderr


def test_cold_start_rejects_an_empty_batch():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "cold_start.py"), "--num-envs", "0"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 2
    assert "--num-envs must be >= 1, got 0" in res.stderr
    assert "Traceback" not in res.stderr


def test_compare_interval_holds_the_paired_median():
    compare = _load("compare")
    rng = random.Random(1)
    assert compare._median_ci([1.0] * 9, rng) == (1.0, 1.0, 1.0)
    x = [0.9, 0.95, 1.0, 1.02, 1.05, 1.1, 0.97, 1.01]
    med, lo, hi = compare._median_ci(x, rng)
    assert lo <= med <= hi and min(x) <= lo and hi <= max(x)


@pytest.mark.slow
def test_kernel_limit_runs_end_to_end_on_a_small_batch():
    """Its compiled parts call the kernels' own functions: a signature they no longer match fails here."""
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "kernel_limit.py"), "--n", "8", "--seconds", "0.01"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    for line in ("the ideal step by part", "copy into the info columns", "the chain's integrator"):
        assert line in res.stdout, res.stdout


@pytest.mark.slow
def test_kernel_limit_measures_thread_scaling_and_refuses_bad_sizes():
    script = str(ROOT / "benchmarks" / "kernel_limit.py")
    res = subprocess.run(
        [sys.executable, script, "--scaling", "8,300", "--seconds", "0.01"], capture_output=True, text=True, timeout=900
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "arithmetic alone (no memory traffic)" in res.stdout, res.stdout
    assert "N = 8 " in res.stdout and "N = 300 " in res.stdout, res.stdout
    for bad in ("0,8", "8,x", ""):
        res = subprocess.run([sys.executable, script, "--scaling", bad], capture_output=True, text=True, timeout=120)
        assert res.returncode == 2 and "--scaling" in res.stderr, (bad, res.stderr)


@pytest.mark.slow
def test_the_ideal_stepping_loop_is_vectorised():
    """The ideal loop's passes over lanes of envs compile to packed arithmetic (a branch or a call in them would stop it)."""
    import re

    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "kernel_limit.py"), "--asm"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r"double arithmetic (\d+) scalar, (\d+) packed", res.stdout)
    assert m, res.stdout
    assert int(m.group(2)) >= 200, res.stdout  # the RK4 substep and the loads' rotations, 8 envs an instruction


def test_the_instruction_counts_stand_ins_still_match_the_sources():
    """Each text ``kernel_limit.py --instructions`` replaces is in the sources, once, and the copy differs."""
    limit = _load("kernel_limit")
    for name, old, new in limit.NO_TRANSCENDENTALS:
        text = (ROOT / "exo_gym" / name).read_text()
        assert text.count(old) == 1, (name, old.splitlines()[0])
        assert not any(f"math.{f}(" in new for f in ("cos", "sin", "acos", "log", "exp"))
    tree = limit._source_copy(True)
    try:
        changed = [
            p.name for p in (tree / "exo_gym").glob("*.py") if p.read_text() != (ROOT / "exo_gym" / p.name).read_text()
        ]
        assert sorted(changed) == ["geometry.py", "plant.py", "task.py"]
        assert not list((tree / "exo_gym").rglob("__pycache__"))
    finally:
        import shutil

        shutil.rmtree(tree)


@pytest.mark.slow
@pytest.mark.skipif(__import__("shutil").which("perf") is None, reason="needs Linux perf")
def test_kernel_limit_counts_the_instructions_in_libm():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "kernel_limit.py"), "--instructions"],  # N = 1024: a step's Python is spread thin
        capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    rows = {line.split()[0]: line.split() for line in res.stdout.splitlines()[2:]}
    for scenario in ("random", "realistic"):
        shipped, without, in_libm = (int(v.replace(",", "")) for v in rows[scenario][1:4])
        assert shipped > without > 0 and in_libm == shipped - without  # the stand-ins take instructions out
