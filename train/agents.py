"""Building blocks of residual RL: envs, initialisation, critic warm-up, and trained agents as policies.

Seeds (documented in ``docs/training.md``): training envs use seeds ``100000 + 1000 *
seed + i``; the evaluation callback uses the held-out seeds 5000-5009; the benchmark
(``exo-gym benchmark``) uses 1000-1099, which neither training nor tuning ever touch.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import exo_gym
from exo_gym.wrappers import ResidualAction, check_residual_args, combine

__all__ = [
    "BASES",
    "PRETRAINED",
    "PRETRAINED_DIR",
    "FixedSeeds",
    "ResidualPolicy",
    "critic_warmup",
    "load_pretrained",
    "make_base",
    "training_seed",
    "zero_init_actor",
]

#: Base controllers a residual agent can sit on (``none``: the agent acts alone).
BASES: tuple[str, ...] = ("blf-ftc-paper", "blf-ftc", "none")
EVAL_SEEDS: tuple[int, ...] = tuple(range(5000, 5010))
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
#: Pretrained agents shipped in ``train/pretrained/<name>/``.
PRETRAINED: tuple[str, ...] = ("residual-sac-paper", "residual-ppo-paper", "residual-sac-ftc", "sac-scratch")


def training_seed(seed: int, i: int = 0) -> int:
    """Scenario seed of training sub-env ``i`` of a run with ``--seed seed``."""
    return 100_000 + 1000 * int(seed) + int(i)


def make_base(name: str, env: Any):
    """The base controller ``name`` built from ``env`` (``None`` for ``"none"``)."""
    if name not in BASES:
        raise ValueError(f"base must be one of {list(BASES)}, got {name!r}")
    if name == "none":
        return None
    from baselines import make_controller

    return make_controller(name, env)


class FixedSeeds(gym.Wrapper):
    """Resets cycle through a fixed list of seeds (held-out evaluation scenarios)."""

    def __init__(self, env: gym.Env, seeds: tuple[int, ...]) -> None:
        super().__init__(env)
        if not seeds:
            raise ValueError("seeds must not be empty")
        self.seeds = tuple(int(s) for s in seeds)
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset with the next seed of the list (the ``seed`` argument is ignored)."""
        s = self.seeds[self._next % len(self.seeds)]
        self._next += 1
        return self.env.reset(seed=s, options=options)


def make_residual_env(base: str, scale: float, decision_period: int, env_kwargs: dict[str, Any]) -> gym.Env:
    """One ``ResidualAction``-wrapped env with its own base controller."""
    kwargs = dict(env_kwargs)
    max_steps = kwargs.pop("max_episode_steps", 20000)
    env = gym.make(exo_gym.ENV_ID, max_episode_steps=max_steps, **kwargs)
    return ResidualAction(env, make_base(base, env), scale=scale, decision_period=decision_period)


def zero_init_actor(model: Any, initial_log_std: float | None = None) -> None:
    """Make the initial policy output a zero residual (the base controller alone).

    SAC: the mean layer is zeroed and the log-std layer set to the constant
    ``initial_log_std``; TD3: the last linear layer of actor and target actor; PPO: the
    action head (its log-std comes from ``policy_kwargs.log_std_init``).
    """
    import torch as th
    from stable_baselines3 import PPO, SAC, TD3

    with th.no_grad():
        if isinstance(model, SAC):
            model.actor.mu.weight.zero_()
            model.actor.mu.bias.zero_()
            if initial_log_std is not None:
                model.actor.log_std.weight.zero_()
                model.actor.log_std.bias.fill_(float(initial_log_std))
        elif isinstance(model, TD3):
            for actor in (model.actor, model.actor_target):
                last = [m for m in actor.mu if isinstance(m, th.nn.Linear)][-1]
                last.weight.zero_()
                last.bias.zero_()
        elif isinstance(model, PPO):
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
        else:  # pragma: no cover - guarded by the CLI
            raise TypeError(f"zero_init_actor does not know {type(model).__name__}")


def critic_warmup(model: Any, steps: int, updates: int) -> dict[str, float]:
    """Fill the replay buffer with base-controller transitions, then fit the critic alone.

    Runs the training env with a zero residual for ``steps`` env steps, adds them to the
    replay buffer, and performs ``updates`` gradient steps of the off-policy algorithm
    with the actor (and SAC's entropy coefficient) restored afterwards, so only the
    critics and their targets learn. Returns the mean reward seen.
    """
    import copy

    env = model.get_env()
    obs = env.reset()
    zero = np.zeros((env.num_envs, 1), dtype=np.float32)
    rewards = []
    for _ in range(int(np.ceil(steps / env.num_envs))):
        new_obs, reward, done, infos = env.step(zero)
        next_obs = new_obs.copy()
        for i, d in enumerate(done):
            if d and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        model.replay_buffer.add(obs, next_obs, zero, reward, done, infos)
        rewards.append(float(np.mean(reward)))
        obs = new_obs
    model._last_obs = obs
    saved = {
        name: copy.deepcopy(getattr(model, name).state_dict())
        for name in ("actor", "actor_target")
        if hasattr(model, name)
    }
    saved_opt = copy.deepcopy(model.actor.optimizer.state_dict())
    ent = None
    if getattr(model, "log_ent_coef", None) is not None:
        ent = (model.log_ent_coef.detach().clone(), copy.deepcopy(model.ent_coef_optimizer.state_dict()))
    if updates > 0:
        model.train(gradient_steps=int(updates), batch_size=model.batch_size)
    for name, state in saved.items():
        getattr(model, name).load_state_dict(state)
    model.actor.optimizer.load_state_dict(saved_opt)
    if ent is not None:
        import torch as th

        with th.no_grad():
            model.log_ent_coef.copy_(ent[0])
        model.ent_coef_optimizer.load_state_dict(ent[1])
    return {"warmup_mean_reward": float(np.mean(rewards)) if rewards else float("nan")}


class ResidualPolicy:
    """A trained residual agent as a batched controller (the ``baselines`` interface).

    ``predict(obs)`` takes env observations (8,) or (N, 8): the base controller runs every
    call (every control tick), the agent is queried every ``decision_period`` calls and
    its residual held, exactly as in :class:`exo_gym.wrappers.ResidualAction`.
    """

    def __init__(self, model: Any, base: Any, scale: float, decision_period: int, name: str = "agent") -> None:
        self.model = model
        self.base = base
        self.scale, self.decision_period = check_residual_args(scale, decision_period)
        self.name = name
        self._tick = np.zeros(0, dtype=np.int64)
        self._res = np.zeros(0)
        self._start = np.zeros(0, dtype=bool)

    def reset(self, n_envs: int | None = None) -> None:
        """Reset the held residuals and the base controller."""
        if n_envs is not None:
            self._allocate(int(n_envs))
        self._start[:] = True
        if self.base is not None:
            self.base.reset(n_envs)

    def _allocate(self, n: int) -> None:
        self._tick = np.zeros(n, dtype=np.int64)
        self._res = np.zeros(n)
        self._start = np.ones(n, dtype=bool)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        """Base action plus the held residual, clipped; shape (1,) or (N, 1)."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs2 = obs.reshape(1, -1) if single else obs
        n = obs2.shape[0]
        if self._tick.shape[0] != n:
            self._allocate(n)
            if self.base is not None:
                self.base.reset(n)
        start = self._start.copy()
        if episode_start is not None:
            start |= np.asarray(episode_start, dtype=bool).reshape(n)
        self._tick[start] = 0
        if self.base is None:
            a_base = np.zeros(n)
        else:
            a_base = np.asarray(self.base.predict(obs2, episode_start=start)[0], dtype=np.float64).reshape(n)
        ask = self._tick % self.decision_period == 0
        if ask.any():
            ext = np.concatenate([obs2[ask], a_base[ask, None].astype(np.float32)], axis=1)
            res, _ = self.model.predict(ext, deterministic=deterministic)
            self._res[ask] = np.asarray(res, dtype=np.float64).reshape(-1)
        self._tick += 1
        self._start[:] = False
        act = combine(a_base.astype(np.float32), self._res.astype(np.float32), self.scale)
        return (act.reshape(1) if single else act.reshape(n, 1)), state

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]


ALGOS: dict[str, str] = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}


def load_agent(run_dir: str | Path, env: Any, model_file: str = "model.zip") -> ResidualPolicy:
    """Load a trained run folder (``config.yml`` + model) as a :class:`ResidualPolicy` for ``env``."""
    import stable_baselines3 as sb3

    run = Path(run_dir)
    cfg_path = run / "config.yml"
    if not cfg_path.exists():
        raise FileNotFoundError(f"{cfg_path} not found: not a training run folder")
    cfg = yaml.safe_load(cfg_path.read_text())
    model = getattr(sb3, ALGOS[cfg["algo"]]).load(run / model_file, device="cpu")
    res = cfg["residual"]
    base = make_base(cfg["base"], env)
    return ResidualPolicy(model, base, res["scale"], res["decision_period"], name=run.name)


def load_pretrained(name: str, env: Any) -> ResidualPolicy:
    """A shipped agent of :data:`PRETRAINED` as a policy for ``env``."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained agent {name!r}; available: {list(PRETRAINED)}")
    path = PRETRAINED_DIR / name
    if not (path / "model.zip").exists():
        raise FileNotFoundError(f"pretrained agent {name!r} is not shipped in {path}")
    return load_agent(path, env)


def available_pretrained() -> dict[str, Callable[[Any], Any]]:
    """Factories of the pretrained agents that are present on disk."""
    return {
        n: (lambda env, n=n: load_pretrained(n, env)) for n in PRETRAINED if (PRETRAINED_DIR / n / "model.zip").exists()
    }


def read_record(name: str) -> dict[str, Any]:
    """The training record (budget, wall clock) of a pretrained agent."""
    return json.loads((PRETRAINED_DIR / name / "record.json").read_text())
