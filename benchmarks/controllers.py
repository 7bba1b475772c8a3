"""Microseconds per ``predict`` call of each scripted controller: one env, and per env in a batch.

Run: ``python benchmarks/controllers.py [--batch 1024] [--calls 2000]``.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args()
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
