"""Where the ideal kernel's time goes: its operations counted, its parts measured.

The kernel of the ``random`` scenario (the default ``ExoKneeEHA-v0``) evaluates, per control
period and env, every load signal's sinusoids at each distinct RK4 stage time
(2 n_substeps + 1), advanced from one to the next by rotation (a complex multiply, and
``sin``/``cos`` afresh every ``PHASOR_RESEED_PERIODS`` periods), and the reference's
sinusoids with their derivatives at the period's end, advanced from period to period the
same way, plus a few more transcendentals (the rod geometry's cosine and sine, an
arccosine, the reward's logarithm). This script

1. counts those operations per env-step from the drawn signal bank (zero-amplitude terms
   are skipped by the kernel and not counted);
2. times one ``math.sin``, ``math.cos``, ``math.log``, ``math.acos`` and ``math.sqrt`` in a
   compiled loop over independent arguments (throughput, the best case for the kernel);
3. times the bare engine (N envs, serial, one thread, with autoresets), alternating round by
   round, on the ``random`` scenario and on the
   same scenario with every load signal's amplitude drawn as zero (the ablation: the same
   arithmetic without the loads' sinusoids), so the loads' share is *measured*, not only
   estimated, and with ``exact_sines=True`` (every sinusoid by ``sin`` and ``cos``, the first
   kernel's arithmetic), so the rotation's gain is measured too;
4. prints ns per env-step against those counts and the size of the per-env records;
5. on a tier (``--tier``, default ``realistic``: the realistic chain, what the throughput
   script's realistic rows step), times the whole engine step, the step with
   ``exact_sines=True``, and two of its parts called alone in a compiled loop over the same
   batch: the chain's integrator (``plant.integrate_period_chain``, with the substeps it
   takes) and the sensor model (``sensing.measure``); the rest of the step (commands,
   delay buffer, faults, reference, reward, info) is the difference.

6. times the ideal step's parts, each alone in a compiled loop over the same batch (the fault
   schedule, the three uniform draws, the ideal integrator, the task's assessment with the
   reference, the observation, the reward and termination, the copy into the info
   columns) against the whole serial stepping loop, with and without info columns: the
   difference is what no part accounts for alone (loads and stores of the records between
   parts, the loop, the autoreset branch);

7. with ``--asm``, compiles the ideal stepping loop afresh (no cache: about a minute) and
   counts its double-precision arithmetic instructions, scalar (``*sd``) against packed
   (``*pd``, several envs per instruction): whether the compiler vectorised any of it.

8. with ``--scaling SIZES``, measures what a second thread gives: first arithmetic alone (two
   multiply-add chains per row, no memory traffic), then the ideal stepping loop, serial
   against threaded on the same batch, at each batch size, next to the batch's records and
   this CPU's caches: the step is bound by memory once the records outgrow the shared cache.

9. with ``--instructions``, counts the instructions of an env-step with ``perf stat`` (user space,
   the difference of two run lengths of the engine in child processes, one thread, so the
   start-up and the compilation cancel; the engine's Python at each step stays, spread over
   the batch, so take N = 1024 or more), on ``random`` and on the tier, once
   as shipped and once on a copy of the sources in which libm's transcendentals of the step
   are replaced by a few multiplies and adds (:data:`NO_TRANSCENDENTALS`; a measurement only):
   the difference is their share of the instructions. Needs Linux ``perf``; compiles four
   kernels afresh (a few minutes).

Usage: ``python benchmarks/kernel_limit.py [--n 1024] [--seconds 2] [--tier realistic|none] [--asm | --scaling 256,1024,4096,16384 | --instructions]``
(pin to one core: ``taskset -c 0``). Pendulum-v1's rate in the same process is printed as
the yardstick.
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import time
from pathlib import Path

os.environ.setdefault("EXO_GYM_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

import exo_gym  # noqa: E402, F401
from exo_gym.config import EnvConfig, make_config  # noqa: E402
from exo_gym.disturbances import DISTURBANCE_NAMES  # noqa: E402
from exo_gym.engine import Engine  # noqa: E402
from exo_gym.faults import fault_values  # noqa: E402
from exo_gym.kernels import InfoColumns, _ideal_step_rows, _ideal_step_threaded, _write_columns  # noqa: E402
from exo_gym.plant import integrate_period, integrate_period_chain, land_gain, orifice_substeps  # noqa: E402
from exo_gym.rng import STEP_STREAM, uniform  # noqa: E402
from exo_gym.scenarios import RandomScenarioConfig  # noqa: E402
from exo_gym.sensing import measure  # noqa: E402
from exo_gym.signals import N_SINES, PHASOR_RESEED_PERIODS  # noqa: E402
from exo_gym.task import assess, is_terminal, reward_of, write_observation  # noqa: E402

LOADS = "loads' sin, cos afresh (4 a term per reseed)"
REFERENCE = "reference's sin, cos afresh (4 a term per reseed)"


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
    ref = active("reference") * 4.0 / PHASOR_RESEED_PERIODS
    geometry = ops["cos"] + ops["sin"] + ops["acos"] + ops["sqrt"] + ops["log"]
    parts = [
        (LOADS, loads, loads * sincos),
        (REFERENCE, ref, ref * sincos),
        ("geometry cos, sin, acos; sqrt; reward log", 5.0, geometry),
    ]
    return parts, terms * (stages - 1) + active("reference")


def engines_ns(configs: list[EnvConfig], n: int, seconds: float, rounds: int = 5) -> tuple[list[float], list[Engine]]:
    """ns per env-step of a bare engine per config, measured in alternation (the best of ``rounds`` rounds each).

    Each engine steps N envs with uniform random actions in [-0.3, 0.3] and Gymnasium's
    autoreset (``Engine.step_next_step``: an episode that ended starts the next, as in the
    vector env), so the batch stays in running episodes. Alternating the configurations
    round by round shares this VM's drift between them.
    """
    engines = []
    for config in configs:
        e = Engine(n, config, max_episode_steps=20000)
        e.reset(list(range(n)), np.random.default_rng(0))
        engines.append(e)
    acts = np.random.default_rng(0).uniform(-0.3, 0.3, (64, n))
    for e in engines:
        for i in range(10):
            e.step_next_step(acts[i])
    best = [math.inf] * len(engines)
    for _ in range(rounds):
        for j, e in enumerate(engines):
            t, k = time.perf_counter(), 0
            while time.perf_counter() - t < seconds / rounds:
                e.step_next_step(acts[k & 63])
                k += 1
            best[j] = min(best[j], (time.perf_counter() - t) / (k * n) * 1e9)
    return best, engines


@nb.njit
def _chain_parts(b, c, reps):  # pragma: no cover - compiled
    """(ns of integrate_period_chain, ns of measure, mean substeps) per env-step, from the batch's states.

    Each call starts from the env's saved state, with the valve's current opening as its command
    and the load rotation continuing from the record (no reseed), as in a running episode.
    """
    n = b.k.shape[0]
    dt = c.dt_s
    saved = np.empty((n, 6))
    for i in range(n):
        st = b.state[i]
        saved[i, 0], saved[i, 1], saved[i, 2] = st.y_m, st.v_m_s, st.p1_pa
        saved[i, 3], saved[i, 4], saved[i, 5] = st.p2_pa, st.valve, st.valve_rate
    subs = 0.0
    t_int = 0.0
    t_meas = 0.0
    for _ in range(reps):
        with nb.objmode(t0="f8"):
            t0 = time.perf_counter()
        for i in range(n):
            st = b.state[i]
            st.y_m, st.v_m_s, st.p1_pa, st.p2_pa = saved[i, 0], saved[i, 1], saved[i, 2], saved[i, 3]
            st.valve, st.valve_rate = saved[i, 4], saved[i, 5]
            k = int(b.k[i]) | 1  # never a reseed period
            st.phasor_k = k
            st.phasor_step = 0.25 * dt  # the default 2 substeps' grid
            integrate_period_chain(
                st, k, k * dt, dt, int(c.n_substeps), saved[i, 4], False, 0.0, b.plant[i], b.act[i],
                b.limb[i], b.sig[i], c, 0.3, 0.6, 0.9, False,
            )  # fmt: skip
        with nb.objmode(t1="f8"):
            t1 = time.perf_counter()
        for i in range(n):
            k = int(b.k[i]) | 1
            r = measure(b.state[i], b.sen[i], b.faults[i], k * dt, k, b.keys[i], dt, False, c)
            b.meas[i, 0], b.meas[i, 1], b.meas[i, 2], b.meas[i, 3] = r[0], r[1], r[2], r[3]
        with nb.objmode(t2="f8"):
            t2 = time.perf_counter()
        t_int += t1 - t0
        t_meas += t2 - t1
    for i in range(n):
        pl = b.plant[i]
        if pl.supply_pressure_pa > 0.0:
            x = abs(saved[i, 4])
            subs += orifice_substeps(int(c.n_substeps), dt, land_gain(pl), x, saved[i, 0], saved[i, 2], saved[i, 3], pl)
        else:
            subs += c.n_substeps
    for i in range(n):  # put the states back
        st = b.state[i]
        st.y_m, st.v_m_s, st.p1_pa, st.p2_pa = saved[i, 0], saved[i, 1], saved[i, 2], saved[i, 3]
        st.valve, st.valve_rate = saved[i, 4], saved[i, 5]
    return t_int / (reps * n) * 1e9, t_meas / (reps * n) * 1e9, subs / n


def chain_breakdown(tier: str, n: int, seconds: float, pend: float) -> None:
    """Print the tier's step, its exact_sines twin and the chain's parts, per env-step on one thread."""
    (whole, exact), (e, _) = engines_ns([make_config(tier), make_config(tier, exact_sines=True)], n, 2 * seconds)
    c = e.cfg[0]
    _chain_parts(e.b, c, 1)  # compile
    reps = max(1, int(seconds / max(whole * n * 1e-9, 1e-6)))
    best = (math.inf, math.inf, 0.0)
    for _ in range(3):
        got = _chain_parts(e.b, c, reps)
        best = (min(best[0], got[0]), min(best[1], got[1]), got[2])
    integ, meas, subs = best
    print(f"tier {tier}: one thread, N = {n}")
    print(f"measured: the whole step {whole:.0f} ns per env-step ({1e9 / whole / pend:.1f}x Pendulum-v1)")
    print(
        f"measured: with exact_sines=True {exact:.0f} ns (the rotations and the linkage algebra save {exact - whole:.0f} ns)"
    )
    print(
        f"  the chain's integrator alone {integ:.0f} ns ({subs:.1f} RK4 substeps a period, {integ / subs:.0f} ns each)"
    )
    print(f"  the sensor model alone {meas:.0f} ns")
    print(f"  the rest (commands, delay, faults, reference, reward, info, loop) {whole - integ - meas:.0f} ns")


def vector_ops() -> None:
    """Print the scalar and packed double arithmetic of the ideal stepping loop's machine code."""
    import re
    import subprocess
    import sys
    from collections import Counter

    if os.environ.get("EXO_GYM_ASM_CHILD") != "1":  # cached code cannot be inspected: a child on an empty cache
        import tempfile

        with tempfile.TemporaryDirectory(prefix="exo_gym_asm_") as tmp:
            env = {**os.environ, "EXO_GYM_ASM_CHILD": "1", "NUMBA_CACHE_DIR": tmp}
            subprocess.run([sys.executable, __file__, "--asm"], env=env, check=True)
        return
    from exo_gym import kernels

    n = kernels.LANES_FROM  # the smallest batch that steps in the loop over lanes
    e = Engine(n, EnvConfig())
    e.reset(list(range(n)), np.random.default_rng(0))
    e.step(np.zeros(n))
    fn = kernels._ideal_step_rows
    ops = Counter(re.findall(r"^\s+(v?[a-z0-9]+)\s", fn.inspect_asm(fn.signatures[0]), re.M))
    arith = {k: v for k, v in ops.items() if re.fullmatch(r"v?(add|sub|mul|div|sqrt|fmadd\w*|max|min)(s|p)d", k)}
    scalar = sum(v for k, v in arith.items() if k.endswith("sd"))
    packed = sum(v for k, v in arith.items() if k.endswith("pd"))
    print(
        f"ideal stepping loop's machine code: {sum(ops.values())} instructions; double arithmetic {scalar} scalar,"
        f" {packed} packed (vectorised across envs); {ops.get('callq', 0) + ops.get('call', 0)} calls"
    )


@nb.njit(error_model="numpy")
def _part_faults(b, c, reps):  # pragma: no cover - compiled
    s = 0.0
    for r in range(reps):
        for i in range(b.k.shape[0]):
            h, d = fault_values(b.faults[i], (b.k[i] + r) * c.dt_s, c.delta_max)
            s += h + d
    return s


@nb.njit(error_model="numpy")
def _part_uniforms(b, c, reps):  # pragma: no cover - compiled
    s = 0.0
    for r in range(reps):
        for i in range(b.k.shape[0]):
            base = STEP_STREAM + 3 * (b.k[i] + r)
            s += uniform(b.keys[i], base) + uniform(b.keys[i], base + 1) + uniform(b.keys[i], base + 2)
    return s


@nb.njit(error_model="numpy")
def _part_integrator(b, c, reps):  # pragma: no cover - compiled
    nsub = int(c.n_substeps)
    for _ in range(reps):
        for i in range(b.k.shape[0]):
            k = b.k[i]
            integrate_period(b.state[i], k, k * c.dt_s, c.dt_s, nsub, 0.0, b.plant[i], b.sig[i], 0.5, 0.5, 0.5, False)
            b.k[i] += 1
    return 0.0


@nb.njit(error_model="numpy")
def _part_assess(b, c, reps):  # pragma: no cover - compiled
    s = 0.0
    for _ in range(reps):
        for i in range(b.k.shape[0]):
            k = b.k[i]
            s += assess(b.state[i], k, k * c.dt_s, b.sig[i], c, b.info[i])[3]
            b.k[i] += 1
    return s


@nb.njit(error_model="numpy")
def _part_observation(b, c, reps):  # pragma: no cover - compiled
    for r in range(reps):
        for i in range(b.k.shape[0]):
            write_observation(b.obs[i], b.meas[i], 1e-4 * r, 0.0, 0.0, c)
    return 0.0


@nb.njit(error_model="numpy")
def _part_reward(b, c, reps):  # pragma: no cover - compiled
    for r in range(reps):
        for i in range(b.k.shape[0]):
            z = 1e-3 * ((i + r) % 1000)
            b.reward[i] = reward_of(z, 0.3, c)
            b.terminated[i] = is_terminal(z, False, c)
    return 0.0


@nb.njit(error_model="numpy")
def _part_columns(b, cols, reps):  # pragma: no cover - compiled
    for _ in range(reps):
        _write_columns(0, b.k.shape[0], b.info_flat, cols)
    return 0.0


def ideal_parts(n: int, seconds: float) -> None:
    """The ideal step's parts alone against the whole serial stepping loop (item 6 of the module docstring)."""
    e = Engine(n, EnvConfig())
    e.reset(list(range(n)), np.random.default_rng(0))
    b, c, cols = e.b, e.cfg[0], InfoColumns.empty(n)
    none, action, pending = InfoColumns.empty(0), np.zeros(n), np.zeros(n, dtype=bool)

    def loop(columns):
        return lambda reps: [
            _ideal_step_rows(0, n, pending, b, e.templates, e.cfg, action, columns) for _ in range(reps)
        ]

    parts = {
        "fault schedule (h, delta)": lambda reps: _part_faults(b, c, reps),
        "three uniform draws": lambda reps: _part_uniforms(b, c, reps),
        "ideal integrator (2 RK4 substeps, the loads)": lambda reps: _part_integrator(b, c, reps),
        "assessment (reference, rod angle, info)": lambda reps: _part_assess(b, c, reps),
        "observation": lambda reps: _part_observation(b, c, reps),
        "reward and termination": lambda reps: _part_reward(b, c, reps),
        "copy into the info columns": lambda reps: _part_columns(b, cols, reps),
        "whole stepping loop, no info columns": loop(none),
        "whole stepping loop, with info columns": loop(cols),
    }
    for fn in parts.values():
        fn(2)  # compile
    reps = max(1, int(seconds * 1e9 / (500.0 * n) / 5))
    times = {name: [] for name in parts}
    for _ in range(5):  # alternating rounds, medians
        for name, fn in parts.items():
            t = time.perf_counter()
            fn(reps)
            times[name].append((time.perf_counter() - t) / (reps * n) * 1e9)
    ns = {name: float(np.median(v)) for name, v in times.items()}
    print(f"the ideal step by part (one thread, N = {n}; each part alone in a compiled loop, medians of 5)")
    for name, v in ns.items():
        print(f"  {name:56s}{v:8.0f} ns")
    alone = sum(list(ns.values())[:6])
    whole = ns["whole stepping loop, no info columns"]
    print(
        f"  the parts without the columns sum to {alone:.0f} ns; the loop's remaining {whole - alone:.0f} ns is no part"
    )


@nb.njit(nogil=True)
def _chains_rows(lo, hi, x, out, reps):  # pragma: no cover - compiled
    """Two dependent multiply-add chains per row: arithmetic with no memory traffic."""
    for i in range(lo, hi):
        a, b = x[i], 1.0
        for _ in range(reps):
            a = a * 0.999999 + 1e-7
            b = b * 1.000001 - 1e-7 * a
        out[i] = a + b


@nb.njit(parallel=True)
def _chains_threaded(n, chunks, x, out, reps):  # pragma: no cover - compiled
    for j in nb.prange(chunks):
        _chains_rows(j * n // chunks, (j + 1) * n // chunks, x, out, reps)


def record_bytes(e: Engine) -> int:
    """Bytes of per-env records an engine holds (every batch array with at least one entry per env)."""
    return sum(a.dtype.itemsize * (a.size // e.n) for a in e.b if a.size >= e.n)


def _cache_sizes() -> str:
    """This CPU's L2 and L3 sizes as Linux reports them (sysfs), or an empty string."""
    sizes = []
    for d in sorted(glob.glob("/sys/devices/system/cpu/cpu0/cache/index*")):
        try:
            level, size, shared = (Path(d, f).read_text().strip() for f in ("level", "size", "shared_cpu_list"))
        except OSError:
            continue
        if level in ("2", "3"):
            sizes.append(f"L{level} {size} (cpus {shared})")
    return ", ".join(sizes)


def thread_scaling(sizes: list[int], seconds: float) -> None:
    """Serial against threaded (numba's threads, 8 chunks) in one process, alternating block by block.

    First arithmetic alone (two multiply-add chains per row, no memory traffic): how much a
    second thread can give on this machine. Then the ideal stepping loop on one batch of each
    size, with random actions and the NEXT_STEP autoreset, the serial and the threaded loop
    on the same engine, so both step the same records. The batch's per-env records against
    the caches say when the step becomes bound by memory.
    """
    threads = nb.get_num_threads()
    x = np.random.default_rng(0).random(1024)
    out = np.empty_like(x)
    _chains_rows(0, 1024, x, out, 10)
    _chains_threaded(1024, 8, x, out, 10)
    print(f"thread scaling: numba's {threads} threads ({nb.threading_layer()} layer); {_cache_sizes()}")
    reps = max(10, int(2000 * seconds))
    ser, thr = [], []
    for _ in range(9):
        t = time.perf_counter()
        _chains_rows(0, 1024, x, out, reps)
        ser.append(time.perf_counter() - t)
        t = time.perf_counter()
        _chains_threaded(1024, 8, x, out, reps)
        thr.append(time.perf_counter() - t)
    print(f"  arithmetic alone (no memory traffic): {np.median(ser) / np.median(thr):.2f}x from {threads} threads")
    print(
        f"  {'ideal stepping loop':24s}{'records':>12s}{'serial ns/env':>15s}{'threaded ns/env':>17s}{'speed-up':>10s}"
    )
    for n in sizes:
        e = Engine(n, EnvConfig())
        e.reset(list(range(n)), np.random.default_rng(0))
        b, tpl, cfg = e.b, e.templates, e.cfg
        pend = np.zeros(n, dtype=bool)
        cols = InfoColumns.empty(0)
        acts = np.random.default_rng(0).uniform(-0.3, 0.3, (64, n))
        per_env = record_bytes(e)
        steps = max(4, int(40960 * seconds / n))
        times = ([], [])
        for r in range(10):
            for v in (0, 1):
                t = time.perf_counter()
                for k in range(steps):
                    a = acts[(r * steps + k) & 63]
                    if v:
                        _ideal_step_threaded(n, 8, pend, b, tpl, cfg, a, cols)
                    else:
                        _ideal_step_rows(0, n, pend, b, tpl, cfg, a, cols)
                    np.copyto(pend, b.terminated)
                if r:  # the first round compiles and warms up
                    times[v].append((time.perf_counter() - t) / (steps * n) * 1e9)
        s_ns, t_ns = np.median(times[0]), np.median(times[1])
        mib = per_env * n / 2**20
        print(f"  {'N = ' + str(n):24s}{mib:9.1f} MiB{s_ns:15.0f}{t_ns:17.0f}{s_ns / t_ns:9.2f}x")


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


#: Text replacements (file, shipped text, stand-in) that take libm's transcendentals out of an
#: env-step, for ``--instructions``: the rod angle's arccosine, the reference linkage's cosine and
#: sine (a Taylor polynomial, so the reference stays near its shape), the reward's logarithm, and
#: on the chain the linkage's arccosine, the passive knee moment's three exponentials and the
#: spool lag's exponential. The episodes end about as often (the script prints the autoresets).
NO_TRANSCENDENTALS: tuple[tuple[str, str, str], ...] = (
    ("geometry.py", "return math.acos(min(1.0, max(-1.0, c))) + offset", "return min(1.0, max(-1.0, c)) + offset"),
    (
        "geometry.py",
        "    r = math.sqrt(l5 * l5 + l6 * l6 - b * math.cos(phi))\n"
        "    dr = b * math.sin(phi) * dtheta / (2.0 * r)\n"
        "    ddr = b * (math.cos(phi) * dtheta * dtheta + math.sin(phi) * ddtheta) / (2.0 * r) - dr * dr / r",
        "    p2 = phi * phi\n"
        "    cp = 1.0 - p2 * 0.5 * (1.0 - p2 * (1.0 / 12.0) * (1.0 - p2 * (1.0 / 30.0) * (1.0 - p2 * (1.0 / 56.0))))\n"
        "    sp = phi * (1.0 - p2 * (1.0 / 6.0) * (1.0 - p2 * 0.05 * (1.0 - p2 * (1.0 / 42.0) * (1.0 - p2 * (1.0 / 72.0)))))\n"
        "    r = math.sqrt(l5 * l5 + l6 * l6 - b * cp)\n"
        "    dr = b * sp * dtheta / (2.0 * r)\n"
        "    ddr = b * (cp * dtheta * dtheta + sp * ddtheta) / (2.0 * r) - dr * dr / r",
    ),
    ("task.py", "(-math.log(1.0 - z2))", "(z2 + 0.5 * z2 * z2)"),
    (
        "plant.py",
        "        th = math.acos(c) + cfg.theta_offset_rad\n",
        "        th = (1.5707963 - c) + cfg.theta_offset_rad\n",
    ),
    (
        "plant.py",
        "math.exp(1.800 - 0.0352 * theta_deg + 0.0217 * hip_deg)",
        "(1.800 - 0.0352 * theta_deg + 0.0217 * hip_deg)",
    ),
    (
        "plant.py",
        "math.exp(-3.971 + 0.0495 * theta_deg - 0.0128 * hip_deg)",
        "(-3.971 + 0.0495 * theta_deg - 0.0128 * hip_deg)",
    ),
    ("plant.py", "math.exp(2.220 - 0.150 * theta_deg)", "(2.220 - 0.150 * theta_deg)"),
    ("plant.py", "return target - d * math.exp(-s / tau)", "return target - d * (1.0 - s / tau)"),
)

_COUNT_CHILD = """
import sys
import numpy as np
from exo_gym.engine import Engine
from exo_gym.env import make_config
n, steps, scenario = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
e = Engine(n, make_config(scenario), 20000)
e.reset(list(range(n)), np.random.default_rng(0))
actions = np.random.default_rng(0).uniform(-1.0, 1.0, (64, n))
for i in range(steps):
    e.step_next_step(actions[i & 63])
print(int(e.b.episodes.sum()), sys.modules["exo_gym"].__file__)
"""


def _source_copy(replace: bool) -> Path:
    """A copy of ``exo_gym`` in a new temporary directory, with :data:`NO_TRANSCENDENTALS` applied if ``replace``."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="exo-gym-instr-"))
    shutil.copytree(Path(exo_gym.__file__).parent, tmp / "exo_gym", ignore=shutil.ignore_patterns("__pycache__"))
    if replace:
        for name, old, new in NO_TRANSCENDENTALS:
            path = tmp / "exo_gym" / name
            text = path.read_text()
            if old not in text:
                raise RuntimeError(f"--instructions: exo_gym/{name} no longer holds {old.splitlines()[0].strip()!r}")
            path.write_text(text.replace(old, new, 1))
    return tmp


def _count(tree: Path, n: int, steps: int, scenario: str) -> tuple[int, int]:
    """(user-space instructions, episodes started) of a child process stepping ``steps`` times."""
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_NUM_THREADS": "1", "EXO_GYM_NUM_THREADS": "1"}
    cmd = [
        "perf",
        "stat",
        "-x,",
        "-e",
        "instructions:u",
        sys.executable,
        "-c",
        _COUNT_CHILD,
        str(n),
        str(steps),
        scenario,
    ]
    run = subprocess.run(
        cmd, capture_output=True, text=True, env=env, check=True, cwd=tree
    )  # cwd: not this checkout's exo_gym
    counts = [line.split(",")[0] for line in run.stderr.splitlines() if "instructions" in line]
    if not counts or not counts[0].isdigit():
        raise RuntimeError(f"--instructions: perf stat printed no instruction count:\n{run.stderr[-2000:]}")
    episodes, where = run.stdout.split()[-2:]
    if not where.startswith(str(tree)):
        raise RuntimeError(f"--instructions: the child imported exo_gym from {where}, not from the copy {tree}")
    return int(counts[0]), int(episodes)


def instruction_counts(n: int, tier: str) -> None:
    """Instructions an env-step, as shipped and without libm's transcendentals, on ``random`` and ``tier``."""
    import shutil

    if shutil.which("perf") is None:
        raise SystemExit("--instructions needs Linux perf (perf stat) on the PATH")
    scenarios = ["random"] + ([] if tier == "none" else [tier])
    print(f"instructions an env-step (perf stat, user space, one thread, N = {n}; random actions, autoresets)")
    print(f"{'scenario':16s}{'as shipped':>12s}{'no libm':>10s}{'in libm':>10s}{'share':>8s}  autoresets an env-step")
    trees = {flag: _source_copy(flag) for flag in (False, True)}
    try:
        for scenario in scenarios:
            per_step, resets = {}, {}
            short, long = (200, 1200) if scenario == "random" else (50, 300)
            for flag, tree in trees.items():
                _count(tree, n, 3, scenario)  # compile into the copy's cache first
                i1, r1 = _count(tree, n, short, scenario)
                i2, r2 = _count(tree, n, long, scenario)
                per_step[flag] = (i2 - i1) / ((long - short) * n)
                resets[flag] = (r2 - r1) / ((long - short) * n)
            share = per_step[False] - per_step[True]
            print(
                f"{scenario:16s}{per_step[False]:12,.0f}{per_step[True]:10,.0f}{share:10,.0f}{share / per_step[False]:8.0%}"
                f"  {resets[False]:.4f} / {resets[True]:.4f}"
            )
    finally:
        for tree in trees.values():
            shutil.rmtree(tree, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1024, help="envs in the batch (default 1024)")
    p.add_argument("--seconds", type=float, default=2.0, help="timing per figure (default 2)")
    p.add_argument("--tier", default="realistic", help="tier of the chain's breakdown, or 'none' (default realistic)")
    p.add_argument("--asm", action="store_true", help="only count the ideal loop's scalar and packed arithmetic")
    p.add_argument(
        "--scaling",
        metavar="SIZES",
        help="only measure serial against threaded stepping at these batch sizes (comma-separated, e.g. 256,1024,4096,16384)",
    )
    p.add_argument(
        "--instructions",
        action="store_true",
        help="only count an env-step's instructions with perf, as shipped and without libm's transcendentals",
    )
    a = p.parse_args()
    if a.instructions:
        if a.n < 1:
            p.error(f"--n must be >= 1, got {a.n}")
        instruction_counts(a.n, a.tier)
        return
    if a.asm:
        vector_ops()
        return
    if a.scaling is not None:
        try:
            sizes = [int(v) for v in a.scaling.split(",")]
        except ValueError:
            p.error(f"--scaling must be comma-separated batch sizes, got {a.scaling!r}")
        if not sizes or min(sizes) < 1:
            p.error(f"--scaling sizes must be >= 1, got {a.scaling!r}")
        if not a.seconds > 0:
            p.error(f"--seconds must be > 0, got {a.seconds}")
        thread_scaling(sizes, a.seconds)
        return
    if a.n < 1:
        p.error(f"--n must be >= 1, got {a.n}")
    if not a.seconds > 0:
        p.error(f"--seconds must be > 0, got {a.seconds}")
    ops = op_ns(a.seconds)
    quiet = EnvConfig(random_config=RandomScenarioConfig(disturbance_scale=(0.0, 0.0), leakage_scale=(0.0, 0.0)))
    (full_ns, quiet_ns, exact_ns), (e, _, _) = engines_ns(
        [EnvConfig(), quiet, EnvConfig(exact_sines=True)], a.n, 3 * a.seconds
    )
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
    per_env = record_bytes(e)
    print(f"  {'rotations, loads and reference (4 multiplies, 2 adds each)':56s}{rotations:8.1f}{'':>15s}")
    print(f"measured: random scenario {full_ns:.0f} ns per env-step ({1e9 / full_ns / pend:.1f}x Pendulum-v1)")
    print(
        f"measured: the same with every load amplitude zero {quiet_ns:.0f} ns: the loads' sinusoids"
        f" cost {full_ns - quiet_ns:.0f} ns, {(full_ns - quiet_ns) / full_ns:.0%} of the step"
    )
    print(
        f"measured: every sinusoid by sin and cos (exact_sines=True) {exact_ns:.0f} ns: the rotations"
        f" save {exact_ns - full_ns:.0f} ns ({exact_ns / full_ns:.2f}x)"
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
    ideal_parts(a.n, a.seconds)
    if a.tier != "none":
        chain_breakdown(a.tier, a.n, a.seconds, pend)


if __name__ == "__main__":
    main()
