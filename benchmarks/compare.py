"""Paired speed comparison of this tree against another checkout of exo-gym, on a noisy machine.

Usage: ``python benchmarks/compare.py --against PATH [--pairs 40]``, with ``PATH`` a
checkout of another commit (for example ``git worktree add /tmp/first db9af2b``).

On the 2-core reference VM single runs of ``benchmarks/throughput.py`` move by up to
±25 % between runs minutes apart, in both directions, and some processes are 30-50 %
slower than their neighbours throughout (all rows, Pendulum included). One pair of runs
decides nothing. This script runs many short child processes, alternating the two trees
(``PYTHONPATH``), each measuring with the public API only (so it works for any version
with ``gym.make_vec`` and ``baselines.make_controller``):

* Pendulum-v1 through ``gym.make`` (the in-process peer),
* the native vector env at N = 1024 and N = 8192 (zero actions),
* the bare batch engine at N = 1024 (``Engine.step``; ``Batch.step`` in the first version),
* the closed loop at N = 1024: the vector env driven by the batched ``blf-ftc``.

Each figure is the median over blocks of steps within the process. It reports, per row,
the median over pairs of (this tree / the other), raw and as multiples of Pendulum, with
a bootstrap 95 % interval of that median. The pairs' neighbours in time share most of
the machine's drift, so the paired ratio is steadier than a ratio of two medians.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROWS = ("vec1024", "vec8192", "kernel", "closed")
HERE = Path(__file__).resolve().parent.parent


def _blocks(step, n_envs: int, blocks: int, per: int) -> float:
    for _ in range(3):
        step()
    rates = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(per):
            step()
        rates.append(per * n_envs / (time.perf_counter() - t0))
    return statistics.median(rates)


def _bare_engine(n: int):
    """A step function of the batch engine under the front ends, for this version or the first one."""
    import numpy as np

    a = np.zeros(n)
    try:
        from exo_gym.config import EnvConfig
        from exo_gym.engine import Engine
    except ImportError:  # the first version: exo_gym.batch.Batch
        from exo_gym.batch import Batch, EnvConfig

        b = Batch(n, EnvConfig())
        b.base_keys[:] = np.arange(n, dtype=np.uint64)
        b.reset(np.ones(n, dtype=bool))
        return lambda: b.step(a)
    e = Engine(n, EnvConfig())
    e.reset(list(range(n)), np.random.default_rng(0))
    return lambda: e.step(a)


def worker() -> None:
    """Measure the rows in this process (whatever exo_gym is on the path) and print them as JSON."""
    import gymnasium as gym
    import numpy as np

    import exo_gym
    from baselines import make_controller

    out = {}
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    action = env.action_space.sample()
    out["pendulum"] = _blocks(lambda: env.step(action), 1, 30, 2000)
    for n in (1024, 8192):
        venv = gym.make_vec(exo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        zeros = np.zeros((n, 1), dtype=np.float32)
        out[f"vec{n}"] = _blocks(lambda v=venv, z=zeros: v.step(z), n, 30, 32 if n == 1024 else 8)
    n = 1024
    out["kernel"] = _blocks(_bare_engine(n), n, 30, 32)
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
    ctrl = make_controller("blf-ftc", venv)
    loop = {"obs": venv.reset(seed=0)[0], "start": np.ones(n, dtype=bool), "pending": np.zeros(n, dtype=bool)}

    def closed() -> None:
        a, _ = ctrl.predict(loop["obs"], episode_start=loop["start"])
        loop["obs"], _, term, trunc, _ = venv.step(a)
        # NEXT_STEP autoreset: an env that ended returns its first observation one step later
        loop["start"], loop["pending"] = loop["pending"], term | trunc

    out["closed"] = _blocks(closed, n, 40, 32)
    print(json.dumps(out))


def _run(tree: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker"]
    res = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _median_ci(x: list[float], rng: random.Random) -> tuple[float, float, float]:
    boot = sorted(statistics.median(rng.choices(x, k=len(x))) for _ in range(2000))
    return statistics.median(x), boot[50], boot[1949]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="the other checkout (its root, holding exo_gym/)")
    parser.add_argument("--pairs", type=int, default=40, help="alternating pairs of child processes (default 40)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker()
        return
    if args.against is None or not (args.against / "exo_gym").is_dir():
        parser.error(f"--against must be a checkout of exo-gym (a folder holding exo_gym/), got {args.against}")
    if args.pairs < 2:
        parser.error(f"--pairs must be at least 2, got {args.pairs}")
    ours, theirs = [], []
    for k in range(args.pairs):
        theirs.append(_run(args.against.resolve()))
        ours.append(_run(HERE))
        print(
            f"pair {k + 1}/{args.pairs}: closed loop {ours[-1]['closed']:,.0f} vs {theirs[-1]['closed']:,.0f}",
            flush=True,
        )
    rng = random.Random(0)
    print(f"\nthis tree ({HERE}) / {args.against}: median over {args.pairs} pairs [bootstrap 95 % interval]")
    print(f"{'row':10s} {'this, M/s':>10s} {'other, M/s':>11s} {'raw':>22s} {'x Pendulum':>22s}")
    for row in ROWS:
        raw = [a[row] / b[row] for a, b in zip(ours, theirs, strict=True)]
        norm = [(a[row] / a["pendulum"]) / (b[row] / b["pendulum"]) for a, b in zip(ours, theirs, strict=True)]
        (r, rl, rh), (p, pl, ph) = _median_ci(raw, rng), _median_ci(norm, rng)
        mine = statistics.median(a[row] for a in ours) / 1e6
        other = statistics.median(b[row] for b in theirs) / 1e6
        print(f"{row:10s} {mine:10.3f} {other:11.3f} {r:8.3f} [{rl:.3f}-{rh:.3f}] {p:8.3f} [{pl:.3f}-{ph:.3f}]")


if __name__ == "__main__":
    main()
