"""Where the ideal kernel's time goes: its operations counted, its parts measured.

The kernel of the ``random`` scenario (the default ``ExoKneeEHA-v0``) evaluates, per control
period and env, every load signal's sinusoids at each distinct RK4 stage time
(2 n_substeps + 1), advanced from one to the next by rotation (a complex multiply, and
``sin``/``cos`` afresh every ``PHASOR_RESEED_PERIODS`` periods), and the reference's
sinusoids with their derivatives (a sine and a cosine each), plus a few more
transcendentals (the rod geometry's cosine and sine, an arccosine, the reward's
logarithm). This script

1. counts those operations per env-step from the drawn signal bank (zero-amplitude terms
   are skipped by the kernel and not counted);
2. times one ``math.sin``, ``math.cos``, ``math.log``, ``math.acos`` and ``math.sqrt`` in a
   compiled loop over independent arguments (throughput, the best case for the kernel);
3. times the bare engine (N envs, serial, one thread) on the ``random`` scenario and on the
   same scenario with every load signal's amplitude drawn as zero (the ablation: the same
   arithmetic without the loads' sinusoids), so the loads' share is *measured*, not only
   estimated;
4. prints ns per env-step against those counts and the size of the per-env records.

Usage: ``python benchmarks/kernel_limit.py [--n 1024] [--seconds 2]`` (pin to one core:
``taskset -c 0``). Pendulum-v1's rate in the same process is printed as the yardstick.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("EXO_GYM_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

import exo_gym  # noqa: E402, F401
from exo_gym.config import EnvConfig  # noqa: E402
from exo_gym.disturbances import DISTURBANCE_NAMES  # noqa: E402
from exo_gym.engine import Engine  # noqa: E402
from exo_gym.scenarios import RandomScenarioConfig  # noqa: E402
from exo_gym.signals import N_SINES, PHASOR_RESEED_PERIODS  # noqa: E402

LOADS = "loads' sin, cos afresh (4 a term per reseed)"


@nb.njit
def _unary(x, out, which):  # pragma: no cover - compiled
    if which == 0:
        for i in range(x.size):
            out[i] = math.sin(x[i])
    elif which == 1:
        for i in range(x.size):
            out[i] = math.cos(x[i])
    elif which == 2:
        for i in range(x.size):
            out[i] = math.log(x[i])
    elif which == 3:
        for i in range(x.size):
            out[i] = math.acos(x[i] * (1.0 / 64.0))
    else:
        for i in range(x.size):
            out[i] = math.sqrt(x[i])


def op_ns(seconds: float) -> dict[str, float]:
    """ns per call of each transcendental, best of 5 passes over 2^16 arguments in [0.5, 60)."""
    x = np.random.default_rng(0).uniform(0.5, 60.0, 1 << 16)
    out = np.empty_like(x)
    res = {}
    for j, name in enumerate(("sin", "cos", "log", "acos", "sqrt")):
        _unary(x, out, j)
        best = math.inf
        t_end = time.perf_counter() + seconds / 5
        while time.perf_counter() < t_end:
            t = time.perf_counter()
            _unary(x, out, j)
            best = min(best, (time.perf_counter() - t) / x.size * 1e9)
        res[name] = best
    return res


def transcendentals_per_step(e: Engine, ops: dict[str, float]) -> tuple[list[tuple[str, float, float]], float]:
    """([(part, mean count per env-step, estimated ns)], mean load rotations per env-step) over the batch's episodes."""
    sig = e.b.sig
    stages = 2 * int(e.config.n_substeps) + 1

    def active(name: str) -> float:
        rows = sig[name]
        return float(np.mean(sum((rows[:, 1 + 3 * q] != 0.0).astype(float) for q in range(N_SINES))))

    terms = sum(active(n) for n in DISTURBANCE_NAMES)
    sincos = (ops["sin"] + ops["cos"]) / 2
    loads = terms * 4.0 / PHASOR_RESEED_PERIODS  # sin, cos of the phase and of the step, per reseed
    ref = 2.0 * active("reference")
    geometry = ops["cos"] + ops["sin"] + ops["acos"] + ops["sqrt"] + ops["log"]
    parts = [
        (LOADS, loads, loads * sincos),
        ("reference sin + cos", ref, ref * sincos),
        ("geometry cos, sin, acos; sqrt; reward log", 5.0, geometry),
    ]
    return parts, terms * (stages - 1)


def engine_ns(config: EnvConfig, n: int, seconds: float) -> tuple[float, Engine]:
    e = Engine(n, config)
    e.reset(list(range(n)), np.random.default_rng(0))
    acts = np.random.default_rng(0).uniform(-0.3, 0.3, (64, n))
    for i in range(10):
        e.step(acts[i])
    best = math.inf
    for _ in range(5):
        t, k = time.perf_counter(), 0
        while time.perf_counter() - t < seconds / 5:
            e.step(acts[k & 63])
            k += 1
        best = min(best, (time.perf_counter() - t) / (k * n) * 1e9)
    return best, e


def pendulum_rate(seconds: float) -> float:
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    a = np.random.default_rng(0).uniform(-2, 2, (4096, 1)).astype(np.float32)
    t, k = time.perf_counter(), 0
    while time.perf_counter() - t < seconds:
        _, _, te, tr, _ = env.step(a[k & 4095])
        if te or tr:
            env.reset()
        k += 1
    return k / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1024, help="envs in the batch (default 1024)")
    p.add_argument("--seconds", type=float, default=2.0, help="timing per figure (default 2)")
    a = p.parse_args()
    if a.n < 1:
        p.error(f"--n must be >= 1, got {a.n}")
    if not a.seconds > 0:
        p.error(f"--seconds must be > 0, got {a.seconds}")
    ops = op_ns(a.seconds)
    full_ns, e = engine_ns(EnvConfig(), a.n, a.seconds)
    quiet = EnvConfig(random_config=RandomScenarioConfig(disturbance_scale=(0.0, 0.0), leakage_scale=(0.0, 0.0)))
    quiet_ns, _ = engine_ns(quiet, a.n, a.seconds)
    pend = pendulum_rate(a.seconds)
    parts, rotations = transcendentals_per_step(e, ops)
    print(f"one thread, N = {a.n}; Pendulum-v1 {pend:,.0f} steps/s ({1e9 / pend:,.0f} ns a step)")
    print("ns per call (compiled loop, independent arguments): " + ", ".join(f"{k} {v:.1f}" for k, v in ops.items()))
    print(f"{'per env-step':58s}{'count':>8s}{'ns (estimate)':>15s}")
    for name, c, ns in parts:
        print(f"  {name:56s}{c:8.1f}{ns:15.0f}")
    total_est = sum(ns for _, _, ns in parts)
    other_est = total_est - parts[0][2]
    print(f"  {'all transcendentals':56s}{sum(c for _, c, _ in parts):8.1f}{total_est:15.0f}")
    per_env = sum(e.b[j].dtype.itemsize * (e.b[j].size // e.n) for j in range(len(e.b)) if e.b[j].size >= e.n)
    print(f"  {'loads: rotations (4 multiplies, 2 adds each)':56s}{rotations:8.1f}{'':>15s}")
    print(f"measured: random scenario {full_ns:.0f} ns per env-step ({1e9 / full_ns / pend:.1f}x Pendulum-v1)")
    print(
        f"measured: the same with every load amplitude zero {quiet_ns:.0f} ns: the loads' sinusoids"
        f" cost {full_ns - quiet_ns:.0f} ns, {(full_ns - quiet_ns) / full_ns:.0%} of the step"
    )
    rest = quiet_ns - other_est
    print(
        f"the remaining transcendentals are about {other_est:.0f} ns;"
        f" the rest, {rest:.0f} ns, is the scalar arithmetic (RK4, valve law, task), the records'"
        " loads and stores and the loop"
    )
    print(
        f"memory: {per_env} bytes of per-env records ({per_env * e.n / 2**20:.1f} MiB at N = {e.n});"
        " a step reads or writes part of them"
    )


if __name__ == "__main__":
    main()
