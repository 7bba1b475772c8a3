"""PPO training speed: the zoo's DummyVecEnv against exo-gym's native batched VecEnv, in one process.

Both sides train the shipped residual-PPO recipe of a tier (``train/hyperparams/ppo.yml``:
4 envs, residual on blf-chain, decision period 10) for the same number of agent steps from
the same seed, alternately, and the script prints agent steps/s of each and their ratio
(target: native >= 3x). The two runs also end with identical network weights (the same
transitions in the same order), which the script checks and prints.

    python benchmarks/training.py                       # realistic-v1, 3 rounds of 16384 steps
    python benchmarks/training.py --env exo_gym/ExoKneeEHA-Harsh-v1 --steps 32768 --rounds 5

One thread (``torch.set_num_threads(1)``), as the training runs use (``--num-threads 1``).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import exo_gym  # noqa: F401 - registers the IDs
from baselines.residual import ResidualOnController
from train.native import make_native, native_residual_args

RECIPES = "train/hyperparams/ppo.yml"


def recipe(env_id: str) -> dict:
    """The shipped PPO entry of ``env_id`` (YAML merge keys resolved)."""
    from pathlib import Path

    data = yaml.safe_load((Path(__file__).resolve().parents[1] / RECIPES).read_text())
    return dict(data.get(env_id, data["default"]))


def build(kind: str, env_id: str, hp: dict, seed: int):
    residual, why = native_residual_args(env_id, hp["env_wrapper"])
    if residual is None:
        raise SystemExit(f"{env_id}: {why}")
    env_kwargs = dict(hp.get("env_kwargs") or {})
    if kind == "native":
        return make_native(env_id, hp["n_envs"], seed, env_kwargs, residual)
    return make_vec_env(
        env_id, n_envs=hp["n_envs"], seed=seed, env_kwargs=env_kwargs,
        wrapper_class=lambda e: ResidualOnController(e, **residual),
    )  # fmt: skip


def train(kind: str, env_id: str, hp: dict, steps: int, seed: int) -> tuple[float, dict]:
    """Agent steps/s of one PPO run of ``steps`` agent steps, and the final weights."""
    kw = {k: v for k, v in hp.items() if k not in ("n_timesteps", "n_envs", "env_kwargs", "env_wrapper", "callback")}
    kw["policy_kwargs"] = eval(kw.get("policy_kwargs", "dict()"))  # noqa: S307 - the project's own YAML
    venv = build(kind, env_id, hp, seed)
    model = PPO(env=venv, seed=seed, device="cpu", **kw)
    from train.callbacks import zero_init_actor

    zero_init_actor(model)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    dt = time.perf_counter() - t0
    return model.num_timesteps / dt, {k: v.clone() for k, v in model.policy.state_dict().items()}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="exo_gym/ExoKneeEHA-Realistic-v1")
    p.add_argument("--steps", type=int, default=16384, help="agent steps per run (default 16384)")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds; medians are printed")
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--n-envs", type=int, default=None, help="override the recipe's envs, keeping its rollout size")
    a = p.parse_args(argv)
    if a.steps < 1 or a.rounds < 1:
        p.error("--steps and --rounds must be positive")
    torch.set_num_threads(1)
    hp = recipe(a.env)
    if a.n_envs is not None:
        rollout = hp["n_steps"] * hp["n_envs"]
        if a.n_envs < 1 or rollout % a.n_envs:
            p.error(f"--n-envs must divide the rollout size {rollout}")
        hp.update(n_envs=a.n_envs, n_steps=rollout // a.n_envs)
    print(f"{a.env}: PPO, {hp['n_envs']} envs, {hp['env_wrapper']}, {a.steps} agent steps per run")
    train("native", a.env, hp, hp["n_steps"] * hp["n_envs"], a.seed)  # compile and warm both paths up
    train("dummy", a.env, hp, hp["n_steps"] * hp["n_envs"], a.seed)
    rates: dict[str, list[float]] = {"dummy": [], "native": []}
    same = True
    for r in range(a.rounds):
        (rd, wd), (rn, wn) = (train(k, a.env, hp, a.steps, a.seed) for k in ("dummy", "native"))
        rates["dummy"].append(rd)
        rates["native"].append(rn)
        same &= all(torch.equal(wd[k], wn[k]) for k in wd)
        print(f"round {r + 1}: DummyVecEnv {rd:,.0f}  native {rn:,.0f} agent steps/s  ratio {rn / rd:.2f}", flush=True)
    md, mn = statistics.median(rates["dummy"]), statistics.median(rates["native"])
    ratios = np.array(rates["native"]) / np.array(rates["dummy"])
    print(
        f"median: DummyVecEnv {md:,.0f}, native {mn:,.0f} agent steps/s; ratio native/Dummy {np.median(ratios):.2f} "
        f"(range {ratios.min():.2f}-{ratios.max():.2f}; target >= 3); identical weights: {same}"
    )


if __name__ == "__main__":
    main()
