"""The first use's wait: compile time of the kernels on an empty cache.

Copies ``exo_gym`` and ``baselines`` (sources only) of a checkout into a fresh temporary
directory, so that numba's cache there is empty, and times in a child process each:

* ``import exo_gym``;
* the first ``gym.make(ExoKneeEHA-v0)``, reset and step of the single env;
* then, in the same process, the first reset and step of the native vector env on a tier
  (``--tier``, default ``ExoKneeEHA-Realistic-v1``; ``--num-envs``, default 8): what it
  compiles beyond the single env, and its next two steps (a batch of 256 envs or more
  compiles the threaded loop there: the first two calls of each loop run serially, the
  third threaded);
* a second child process on the same (now warm) cache: the same steps loaded from the cache;
* in another fresh directory, the vector env on the tier alone (a user whose first call is
  ``gym.make_vec``).

Usage: ``python benchmarks/cold_start.py [--against PATH] [--tier ENV_ID] [--num-envs N]``; with
``--against`` the other checkout is measured the same way right after this one (the
machine's speed drifts; neighbours in time share it). Targets: single env
<= 15 s, vector env <= 20 s. Pin to one core for a stable
figure (``taskset -c 0``); compilation is single-threaded either way.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import gymnasium as gym, numpy as np
import exo_gym
t1 = time.perf_counter()
if sys.argv[2] == "both":
    env = gym.make("exo_gym/ExoKneeEHA-v0"); env.reset(seed=0); env.step(np.zeros(1, np.float32))
t2 = time.perf_counter()
n = int(sys.argv[3])
venv = gym.make_vec(sys.argv[1], num_envs=n, vectorization_mode="vector_entry_point")
venv.reset(seed=0); venv.step(np.zeros((n, 1), np.float32))
t3 = time.perf_counter()
venv.step(np.zeros((n, 1), np.float32)); venv.step(np.zeros((n, 1), np.float32))
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "single_env_first_step_s": t2 - t1, "vector_tier_first_step_s": t3 - t2,
                  "vector_tier_next_two_steps_s": t4 - t3}))
"""


def _run(tmp: str, tier: str, what: str, num_envs: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": tmp, "PYTHONDONTWRITEBYTECODE": "1"}
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, tier, what, str(num_envs)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp,
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def _fresh(checkout: Path, tmp: str) -> None:
    for pkg in ("exo_gym", "baselines"):
        shutil.copytree(checkout / pkg, Path(tmp) / pkg, ignore=shutil.ignore_patterns("__pycache__"))


def _measure(checkout: Path, tier: str, num_envs: int) -> dict[str, float]:
    out = {}
    with tempfile.TemporaryDirectory(prefix="exo_gym_cold_") as tmp:
        _fresh(checkout, tmp)
        for label in ("cold", "warm"):
            out.update({f"{label}_{k}": v for k, v in _run(tmp, tier, "both", num_envs).items()})
    with tempfile.TemporaryDirectory(prefix="exo_gym_cold_") as tmp:
        _fresh(checkout, tmp)
        alone = _run(tmp, tier, "vector", num_envs)
        out["cold_vector_tier_alone_first_step_s"] = alone["vector_tier_first_step_s"]
        out["cold_vector_tier_alone_next_two_steps_s"] = alone["vector_tier_next_two_steps_s"]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", type=Path, help="another checkout, measured the same way after this one")
    p.add_argument("--tier", default="exo_gym/ExoKneeEHA-Realistic-v1", help="env ID of the vector env's tier")
    p.add_argument(
        "--num-envs", type=int, default=8,
        help="the vector env's batch (default 8); from 256 on, its third step compiles the threaded loop (steps 2-3 are timed)",
    )  # fmt: skip
    p.add_argument("--json", type=Path, help="write the figures here")
    a = p.parse_args()
    if a.against is not None and not (a.against / "exo_gym" / "__init__.py").is_file():
        p.error(f"--against must be a checkout of exo-gym (no exo_gym/__init__.py in {a.against})")
    if a.num_envs < 1:
        p.error(f"--num-envs must be >= 1, got {a.num_envs}")
    results = {"this": _measure(ROOT, a.tier, a.num_envs)}
    if a.against is not None:
        results["against"] = _measure(a.against.resolve(), a.tier, a.num_envs)
    print(f"{'':40s}" + "".join(f"{k:>12s}" for k in results))
    for key in results["this"]:
        print(f"{key:40s}" + "".join(f"{r[key]:11.1f}s" for r in results.values()))
    print("targets: cold single env first step <= 15 s, cold vector env (tier) <= 20 s")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
