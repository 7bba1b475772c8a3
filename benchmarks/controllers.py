"""Microseconds per ``predict`` call of each scripted controller: one env, and per env in a batch.

Run: ``python benchmarks/controllers.py [--batch 1024] [--calls 2000]``.

``--evaluation N`` instead times a whole evaluation of every policy on N seeds (protocol
length): batched (:func:`baselines.evaluation.evaluate`) against the serial runner on
``--serial-seeds`` seeds, extrapolated to N.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import exo_gym  # noqa: F401
from baselines import CONTROLLERS, make_controller


def observations(env, n: int, seed: int = 0) -> np.ndarray:
    """Realistic observations: n random-scenario resets."""
    base = env.unwrapped
    return np.stack([base.reset(seed=seed + i)[0] for i in range(n)])


def time_calls(ctrl, obs: np.ndarray, calls: int) -> float:
    ctrl.predict(obs)  # compile / allocate
    t0 = time.perf_counter()
    for _ in range(calls):
        ctrl.predict(obs)
    return (time.perf_counter() - t0) / calls * 1e6


def time_evaluation(n_seeds: int, serial_seeds: int) -> None:
    """Batched vs serial evaluation of every policy name (seconds)."""
    from baselines.agents import load_agent, pretrained_names
    from baselines.evaluation import evaluate
    from baselines.policies import policy_names
    from baselines.runner import run_episode

    seeds = list(range(1000, 1000 + n_seeds))
    evaluate("blf-ftc", "random", [1000], max_steps=10, reference=None)  # compile
    print(
        f"| policy | batched, {n_seeds} seeds [s] | serial, {serial_seeds} seeds [s] | serial x {n_seeds}/{serial_seeds} [s] |"
    )
    print("|---|---|---|---|")
    tb = ts = 0.0
    for name in policy_names():
        t0 = time.perf_counter()
        evaluate(name, "random", seeds, reference=None)
        b = time.perf_counter() - t0
        env = gym.make("exo_gym/ExoKneeEHA-v0", scenario="random")
        pol = load_agent(name, env) if name in pretrained_names() else make_controller(name, env)
        t0 = time.perf_counter()
        for s in seeds[:serial_seeds]:
            run_episode(pol, env, seed=s)
        s_ = (time.perf_counter() - t0) * n_seeds / serial_seeds
        tb, ts = tb + b, ts + s_
        print(f"| {name} | {b:.1f} | {s_ * serial_seeds / n_seeds:.1f} | {s_:.0f} |", flush=True)
    print(f"| total | {tb:.1f} | | {ts:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--evaluation", type=int, default=0, metavar="N", help="time evaluations on N seeds")
    parser.add_argument("--serial-seeds", type=int, default=5)
    args = parser.parse_args()
    if args.evaluation:
        time_evaluation(args.evaluation, args.serial_seeds)
        return
    env = gym.make("exo_gym/ExoKneeEHA-v0", scenario="random")
    one = observations(env, 1)[0]
    many = observations(env, args.batch)
    b = args.batch
    print(f"| controller | us per call, 1 env (obs (8,)) | us per call, batch {b} | us per env, batch {b} |")
    print("|---|---|---|---|")
    for name in CONTROLLERS:
        single = time_calls(make_controller(name, env), one, args.calls)
        batch = time_calls(make_controller(name, env), many, max(20, args.calls // 20))
        print(f"| {name} | {single:.2f} | {batch:.1f} | {batch / args.batch:.3f} |")


if __name__ == "__main__":
    main()
