"""Throughput of exo-gym, measured against peers in the same process.

Prints env-steps per second of

* the single env through ``gym.make`` vs gymnasium's ``Pendulum-v1`` (target:
  ratio >= 0.5), both with pre-drawn uniform random actions and reset on episode end;
* the native vector env at N = 1, 64, 1024, 8192 (target at 1024: >= 2e6), and at 1024 its
  multiple of Pendulum-v1 from alternating blocks (target >= 100; the realistic tier's >= 50);
* gymnasium's ``SyncVectorEnv`` over the single env at N = 64 and 1024 (target: the
  native env >= 20x faster at N = 1024);
* the bare compiled kernel over a batch of 1024 (the ceiling);
* the closed loop: native vector env driven by the batched BLF-FTC controller
  (target >= 1e6), and its rate over the open loop's from alternating blocks (target >= 0.8);
* the same for the realistic tier (sensing and actuation chain, limb);
* two processes stepping the native vector env at N = 1024 at the same time (the
  normal case of parallel training runs or tuning workers), their sum against one
  process alone (target >= 0.8).

Usage: ``python benchmarks/throughput.py [--quick] [--json FILE]``;
``python benchmarks/throughput.py --worker SECONDS`` is the two-process measurement's
child (prints one number).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import exo_gym
from exo_gym.config import EnvConfig
from exo_gym.engine import Engine


def _timed(fn, min_seconds: float) -> tuple[int, float]:
    """Call fn(n) with growing n until one call lasts at least min_seconds; return (n, seconds)."""
    n = 1
    while True:
        t0 = time.perf_counter()
        fn(n)
        dt = time.perf_counter() - t0
        if dt >= min_seconds:
            return n, dt
        n = max(2 * n, int(n * 1.2 * min_seconds / max(dt, 1e-6)))


def _single_loop(env_id: str, **kwargs):
    """``(env, run)``: ``run(n)`` steps a new ``gym.make(env_id)`` n times with pre-drawn uniform random actions, resetting on episode end."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, (1 << 16, *env.action_space.shape)).astype(np.float32)

    def run(n: int) -> None:
        for i in range(n):
            _, _, term, trunc, _ = env.step(actions[i & 0xFFFF])
            if term or trunc:
                env.reset()

    return env, run


def single_env_rate(env_id: str, seconds: float, **kwargs) -> float:
    env, run = _single_loop(env_id, **kwargs)
    run(100)
    n, dt = _timed(run, seconds)
    env.close()
    return n / dt


def _open_loop(venv):
    """``run(n)``: n steps of ``venv`` (reset here) with pre-drawn uniform random actions."""
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (64, venv.num_envs, 1)).astype(np.float32)

    def run(n: int) -> None:
        for i in range(n):
            venv.step(actions[i & 63])

    return run


def vector_rate(venv, seconds: float) -> float:
    n_envs = venv.num_envs
    run = _open_loop(venv)
    run(3)
    n, dt = _timed(run, seconds)
    venv.close()
    return n * n_envs / dt


def kernel_rate(n_envs: int, seconds: float) -> float:
    e = Engine(n_envs, EnvConfig())
    e.reset(list(range(n_envs)), np.random.default_rng(0))
    a = np.zeros(n_envs)

    def run(n: int) -> None:
        for _ in range(n):
            e.step(a)

    run(3)
    n, dt = _timed(run, seconds)
    return n * n_envs / dt


def _closed_loop(n_envs: int, controller: str, env_id: str):
    """``run(n)``: n steps of a new vector env driven by the batched ``controller``; None without baselines."""
    try:
        from baselines import make_controller
    except ImportError:
        return None
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point")
    ctrl = make_controller(controller, venv)
    obs, _ = venv.reset(seed=0)
    state = {"obs": obs, "start": np.ones(n_envs, dtype=bool), "pending": np.zeros(n_envs, dtype=bool)}

    def run(n: int) -> None:
        o, start, pending = state["obs"], state["start"], state["pending"]
        for _ in range(n):
            a, _ = ctrl.predict(o, episode_start=start)
            o, _, term, trunc, _ = venv.step(a)
            # NEXT_STEP autoreset: an env that ended returns its first observation one step later
            start, pending = pending, term | trunc
        state.update(obs=o, start=start, pending=pending)

    return run


def closed_loop_rate(
    n_envs: int, seconds: float, controller: str = "blf-ftc", env_id: str = exo_gym.ENV_ID
) -> float | None:
    run = _closed_loop(n_envs, controller, env_id)
    if run is None:
        return None
    run(3)
    n, dt = _timed(run, seconds)
    return n * n_envs / dt


def _alternate(a, b, a_steps: int, b_steps: int, pairs: int) -> list[tuple[float, float]]:
    """Seconds of ``a(a_steps)`` and of the ``b(b_steps)`` right after it, for each of ``pairs`` pairs."""
    times = []
    for _ in range(pairs):
        t0 = time.perf_counter()
        a(a_steps)
        t1 = time.perf_counter()
        b(b_steps)
        times.append((t1 - t0, time.perf_counter() - t1))
    return times


def closed_open_ratio(pairs: int, steps: int = 25) -> float | None:
    """The closed loop's rate over the open loop's (random actions), N = 1024: median over alternating blocks.

    Two vector envs in this process, one stepped with random actions (as :func:`vector_rate`),
    one driven by the batched ``blf-ftc`` (as :func:`closed_loop_rate`), a block of ``steps``
    steps each in turn; the ratio of each pair of neighbouring blocks, then the median. On a
    machine whose speed drifts, the two rows measured one after the other (2 s each) do not
    resolve this ratio; neighbouring blocks share the drift.
    """
    closed_block = _closed_loop(1024, "blf-ftc", exo_gym.ENV_ID)
    if closed_block is None:
        return None
    open_block = _open_loop(gym.make_vec(exo_gym.ENV_ID, num_envs=1024, vectorization_mode="vector_entry_point"))
    open_block(5)
    closed_block(5)
    return float(
        np.median([t_open / t_closed for t_open, t_closed in _alternate(open_block, closed_block, steps, steps, pairs)])
    )


def pendulum_multiple(env_id: str, pairs: int, steps: int = 100, pendulum_steps: int = 2500) -> float:
    """The vector env's rate at N = 1024 (random actions) over Pendulum-v1's: median over alternating blocks.

    A block of ``steps`` steps of the vector env, then ``pendulum_steps`` steps of
    ``gym.make("Pendulum-v1")`` (random actions, reset on episode end), in turn; the ratio of
    each pair's rates, then the median. Pendulum-v1 is Python-bound and the vector env runs
    compiled on 2 threads, so a machine's drift moves the two differently; neighbouring
    blocks share it, where two rows measured seconds apart do not. Blocks of tens of
    milliseconds each, so that the caches' refill after the other block is a small part.
    """
    venv = gym.make_vec(env_id, num_envs=1024, vectorization_mode="vector_entry_point")
    vector_block = _open_loop(venv)
    env, pendulum_block = _single_loop("Pendulum-v1")
    vector_block(5)
    pendulum_block(pendulum_steps)
    times = _alternate(vector_block, pendulum_block, steps, pendulum_steps, pairs)
    ratios = [(steps * 1024 / t_vec) / (pendulum_steps / t_pend) for t_vec, t_pend in times]
    venv.close()
    env.close()
    return float(np.median(ratios))


def _vector_1024(seconds: float) -> float:
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=1024, vectorization_mode="vector_entry_point")
    return vector_rate(venv, seconds)


def concurrent_rate(seconds: float) -> tuple[float, float]:
    """(one process alone, two processes at once summed) for the vector env at N = 1024, in child processes."""
    cmd = [sys.executable, __file__, "--worker", str(seconds)]
    alone = float(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.split()[-1])
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    both = sum(float(p.communicate()[0].split()[-1]) for p in procs)
    return alone, both


def v1_rows(sec: float, rounds: int, show) -> None:
    """The v1 tiers' rates against the v0 tiers', measured alternately in this process (target: ratio >= 0.8).

    Single env through ``gym.make`` and the native vector env at N = 1024 with random actions (as
    every row of this script), and the vector env driven by the batched ``blf-chain``; each round
    measures both envs of a pair once; medians over the rounds. Full-scale random actions are the
    v1 orifice law's worst case: wide-open lands near supply or tank pressure need more RK4
    substeps (``exo_gym.plant.orifice_substeps``: 5.1 per period on average against 2 in closed loop).
    """
    pairs = (
        (exo_gym.REALISTIC_ENV_ID, exo_gym.REALISTIC_V1_ENV_ID, "realistic"),
        (exo_gym.HARSH_ENV_ID, exo_gym.HARSH_V1_ENV_ID, "harsh"),
    )
    for v0, v1, name in pairs:
        vecs = {i: gym.make_vec(i, num_envs=1024, vectorization_mode="vector_entry_point") for i in (v0, v1)}
        single = {v0: [], v1: []}
        vector = {v0: [], v1: []}
        loop = {v0: [], v1: []}
        for _ in range(rounds):
            for i in (v0, v1):
                single[i].append(single_env_rate(i, sec))
                vector[i].append(vector_rate(vecs[i], sec))
                loop[i].append(closed_loop_rate(1024, sec, controller="blf-chain", env_id=i))
        kinds = (("single env", single), ("native vector env, N = 1024", vector), ("closed loop + blf-chain", loop))
        for kind, rates in kinds:
            a, b = float(np.median(rates[v0])), float(np.median(rates[v1]))
            show(f"{name}: {kind}, v0", a)
            show(f"{name}-v1: {kind}", b)
            show(f"  ratio {name}-v1 / {name}, {kind} (target >= 0.8)", b / a)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timings (0.3 s per figure instead of 2 s)")
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    parser.add_argument("--worker", type=float, metavar="SECONDS", help=argparse.SUPPRESS)
    parser.add_argument(
        "--v1", type=int, metavar="ROUNDS", default=0,
        help="only the v1 tiers against the v0 tiers, alternating ROUNDS times in this process (medians)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.worker is not None:
        _vector_1024(0.3)  # compile and settle before the timed run
        print(_vector_1024(args.worker))
        return
    sec = 0.3 if args.quick else 2.0
    # the realistic rows step the v0 tier on purpose (the rows' history; --v1 sets v1 against v0)
    warnings.filterwarnings("ignore", message=r".*is out of date", category=DeprecationWarning)
    rows: dict[str, float | None] = {}

    def show(name: str, value: float | None, note: str = "") -> None:
        rows[name] = value
        plain = "ratio" in name or "multiple" in name
        text = "n/a" if value is None else f"{value:14.2f}" if plain else f"{value:14,.0f}"
        print(f"{name:52s} {text:>14s}  {note}", flush=True)

    print(f"exo-gym {exo_gym.__version__}, python {platform.python_version()}, {platform.machine()}")
    print(f"{'measurement':52s} {'env-steps/s':>14s}")
    if args.v1:
        v1_rows(sec, args.v1, show)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=2)
        return
    ours = single_env_rate(exo_gym.ENV_ID, sec)
    pend = single_env_rate("Pendulum-v1", sec)
    show("single env, gym.make, random actions", ours)
    show("Pendulum-v1, gym.make, random actions", pend)
    show("  ratio exo-gym / Pendulum (target >= 0.5)", ours / pend)
    native = {}
    for n in (1, 64, 1024, 8192):
        venv = gym.make_vec(exo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
        native[n] = vector_rate(venv, sec)
        show(f"native vector env, N = {n}", native[n], "(target >= 2,000,000)" if n == 1024 else "")
    show(
        "  multiple of Pendulum-v1, N = 1024, alternating blocks (target >= 100)",
        pendulum_multiple(exo_gym.ENV_ID, 10 if args.quick else 40),
    )
    sync = {}
    for n in (64, 1024):
        venv = gym.make_vec(exo_gym.ENV_ID, num_envs=n, vectorization_mode="sync")
        sync[n] = vector_rate(venv, sec)
        show(f"SyncVectorEnv over the single env, N = {n}", sync[n])
    show("  ratio native / SyncVectorEnv at N = 1024 (target >= 20)", native[1024] / sync[1024])
    show("bare kernel (Batch.step), N = 1024: the ceiling", kernel_rate(1024, sec))
    show(
        "closed loop: native vector env + batched blf-ftc, N = 1024",
        closed_loop_rate(1024, sec),
        "(target >= 1,000,000)",
    )
    show(
        "  ratio closed loop / open loop, alternating blocks (target >= 0.8)",
        closed_open_ratio(10 if args.quick else 40),
    )
    real = single_env_rate(exo_gym.REALISTIC_ENV_ID, sec)
    show("realistic tier (v0): single env, gym.make, random actions", real)
    show("  ratio realistic / Pendulum", real / pend)
    venv = gym.make_vec(exo_gym.REALISTIC_ENV_ID, num_envs=1024, vectorization_mode="vector_entry_point")
    show("realistic tier (v0): native vector env, N = 1024", vector_rate(venv, sec))
    show(
        "  multiple of Pendulum-v1, alternating blocks (target >= 50)",
        pendulum_multiple(exo_gym.REALISTIC_ENV_ID, 10 if args.quick else 40, steps=33),
    )
    show(
        "realistic tier (v0): closed loop + batched blf-ftc, N = 1024",
        closed_loop_rate(1024, sec, env_id=exo_gym.REALISTIC_ENV_ID),
    )
    alone, both = concurrent_rate(max(sec, 1.0) * 2)
    show("native vector env, N = 1024, one process alone", alone)
    show("native vector env, N = 1024, two processes at once (sum)", both)
    show("  ratio two processes / one (target >= 0.8)", both / alone)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
