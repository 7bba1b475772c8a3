"""Callbacks for RL Baselines3 Zoo's ``callback`` key: residual initialisation and the seed protocol.

``ResidualInit`` makes the initial policy the base controller (zero residual) and, for
off-policy algorithms, warms the critic up on base-controller transitions.
``ProtocolSeeds`` evaluates (the zoo's ``EvalCallback`` and, under ``-optimize``, its
``TrialEvalCallback``) on the held-out seeds 5000-5009 and refuses training seeds below
100000, so training and tuning never touch the benchmark seeds 1000-1099.
"""

from __future__ import annotations

import copy
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

__all__ = ["EVAL_SEEDS", "MIN_TRAINING_SEED", "ProtocolSeeds", "ResidualInit", "critic_warmup", "zero_init_actor"]

EVAL_SEEDS: tuple[int, ...] = tuple(range(5000, 5010))
MIN_TRAINING_SEED = 100_000


def zero_init_actor(model: Any, initial_log_std: float | None = None) -> None:
    """Zero the actor's output layer, so the initial (deterministic) residual is 0.

    SAC, TQC, CrossQ: the mean layer ``actor.mu`` is zeroed and the log-std layer set to
    the constant ``initial_log_std``; TD3/DDPG: the last linear layer of actor and target
    actor; PPO, A2C, RecurrentPPO: ``policy.action_net`` (log-std from ``log_std_init``).
    """
    actor = getattr(model, "actor", None)
    with th.no_grad():
        if actor is not None and isinstance(getattr(actor, "mu", None), th.nn.Linear):
            layers = [actor.mu]
            if initial_log_std is not None and isinstance(getattr(actor, "log_std", None), th.nn.Linear):
                actor.log_std.weight.zero_()
                actor.log_std.bias.fill_(float(initial_log_std))
        elif actor is not None and isinstance(getattr(actor, "mu", None), th.nn.Sequential):
            layers = [[m for m in a.mu if isinstance(m, th.nn.Linear)][-1] for a in (actor, model.actor_target)]
        elif isinstance(getattr(model.policy, "action_net", None), th.nn.Linear):
            layers = [model.policy.action_net]
        else:
            raise TypeError(f"zero_init_actor does not know {type(model).__name__}")
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()


def critic_warmup(model: Any, steps: int, updates: int) -> float:
    """Fill the replay buffer with base-controller transitions, then fit the critic alone.

    Steps the training env with a zero residual for ``steps`` env steps (from
    ``model._last_obs``), adds them to the replay buffer, and runs ``updates`` gradient
    steps with the actor, its optimiser and the entropy coefficient restored afterwards,
    so only the critics (and their targets) learn. Returns the mean reward seen.
    """
    env = model.get_env()
    obs = model._last_obs
    zero = np.zeros((env.num_envs, *model.action_space.shape), dtype=np.float32)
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
    names = [n for n in ("actor", "actor_target", "log_ent_coef", "ent_coef_optimizer") if hasattr(model, n)]
    saved = {n: copy.deepcopy(getattr(model, n)) for n in names if getattr(model, n) is not None}
    actor_opt = copy.deepcopy(model.actor.optimizer.state_dict())
    if updates > 0:
        model.train(gradient_steps=int(updates), batch_size=model.batch_size)
    with th.no_grad():
        for n, old in saved.items():
            if isinstance(old, th.Tensor):
                getattr(model, n).copy_(old)
            else:
                getattr(model, n).load_state_dict(old.state_dict())
    model.actor.optimizer.load_state_dict(actor_opt)
    model.learning_starts = 0
    return float(np.mean(rewards)) if rewards else float("nan")


class ResidualInit(BaseCallback):
    """Zero-initialised actor and (off-policy) critic warm-up at the start of a fresh training.

    Args:
        initial_log_std: constant log-std of SAC-like actors (``None``: keep it).
        warmup_steps: base-controller env steps added to the replay buffer (0: none).
        warmup_updates: critic-only gradient steps on them.

    A model that was trained before (``-i`` in the zoo: ``_n_updates > 0``) is left alone.
    With a verbose model (the zoo's default) the warm-up prints a line when it starts and
    one when it ends.
    """

    def __init__(self, initial_log_std: float | None = None, warmup_steps: int = 0, warmup_updates: int = 0) -> None:
        super().__init__()
        if int(warmup_steps) < 0 or int(warmup_updates) < 0:
            raise ValueError(f"warmup_steps and warmup_updates must be >= 0, got {warmup_steps}, {warmup_updates}")
        self.initial_log_std, self.warmup_steps, self.warmup_updates = initial_log_std, warmup_steps, warmup_updates
        self.warmup_mean_reward: float | None = None

    def _on_training_start(self) -> None:
        if self.model._n_updates > 0:
            return
        zero_init_actor(self.model, self.initial_log_std)
        if self.warmup_steps and hasattr(self.model, "replay_buffer"):
            verbose = self.model.verbose > 0
            if verbose:
                print(
                    f"ResidualInit: critic warm-up, {self.warmup_steps} base-controller steps then "
                    f"{self.warmup_updates} critic updates (no other output until it is done)...",
                    flush=True,
                )
            t0 = time.perf_counter()
            self.warmup_mean_reward = critic_warmup(self.model, self.warmup_steps, self.warmup_updates)
            self.logger.record("train/warmup_mean_reward", self.warmup_mean_reward)
            if verbose:
                print(
                    f"ResidualInit: warm-up done in {time.perf_counter() - t0:.1f} s "
                    f"(mean reward {self.warmup_mean_reward:.4f})",
                    flush=True,
                )

    def _on_step(self) -> bool:
        return True


class FixedSeeds(gym.Wrapper):
    """Resets take the seeds of a list in turn; :meth:`restart` goes back to the first."""

    def __init__(self, env: gym.Env, seeds: tuple[int, ...]) -> None:
        super().__init__(env)
        self.seeds, self.next = tuple(seeds), 0

    def restart(self) -> None:
        """The next reset uses the first seed again."""
        self.next = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset with the next seed of the list (``seed`` is ignored)."""
        s = self.seeds[self.next % len(self.seeds)]
        self.next += 1
        return self.env.reset(seed=s, options=options)


class ProtocolSeeds(BaseCallback):
    """Evaluate on ``eval_seeds`` (every evaluation the same episodes); refuse training seeds < 100000.

    At the start of training every sibling ``EvalCallback`` (the zoo's, and the
    ``TrialEvalCallback`` that scores an Optuna trial) gets one episode per seed: its
    evaluation env's sub-envs reset with these seeds, restarting at every evaluation.

    Args:
        eval_seeds: the evaluation seeds (default 5000-5009).
    """

    def __init__(self, eval_seeds: list[int] | tuple[int, ...] = EVAL_SEEDS) -> None:
        super().__init__()
        self.eval_seeds = tuple(int(s) for s in eval_seeds)
        if not self.eval_seeds or any(1000 <= s < 1100 or s >= MIN_TRAINING_SEED for s in self.eval_seeds):
            raise ValueError(f"eval_seeds must be non-empty, outside 1000-1099 and < {MIN_TRAINING_SEED}")

    def _on_training_start(self) -> None:
        venv = self.training_env.unwrapped
        if hasattr(venv, "envs"):
            seeds = [env.unwrapped.np_random_seed for env in venv.envs]
        else:  # exo-gym's native VecEnv
            seeds = list(getattr(venv, "last_reset_seeds", []))
        for seed in seeds:
            if seed is not None and 0 <= seed < MIN_TRAINING_SEED:
                raise ValueError(
                    f"training env seeded with {seed}: use --seed >= {MIN_TRAINING_SEED} (docs/training.md)"
                )
        siblings = getattr(self.locals.get("callback"), "callbacks", [])
        for cb in siblings:
            if isinstance(cb, EvalCallback):
                self._pin(cb)

    def _pin(self, cb: EvalCallback) -> None:
        venv = cb.eval_env.unwrapped
        if not hasattr(venv, "envs"):
            raise ValueError(f"ProtocolSeeds needs a DummyVecEnv evaluation env, got {type(venv).__name__}")
        n = len(venv.envs)
        if len(self.eval_seeds) % n:
            raise ValueError(f"{len(self.eval_seeds)} evaluation seeds do not split over {n} evaluation envs")
        venv.envs = [FixedSeeds(e, self.eval_seeds[i::n]) for i, e in enumerate(venv.envs)]
        cb.n_eval_episodes = len(self.eval_seeds)
        reset = cb.eval_env.reset

        def restart_then_reset():
            for e in venv.envs:
                e.restart()
            return reset()

        cb.eval_env.reset = restart_then_reset

    def _on_step(self) -> bool:
        return True
