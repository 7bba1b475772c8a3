"""Residual-action wrapper: an agent corrects a base controller's command.

As in residual policy learning (Silver et al. 2018; Johannink et al. 2019), the applied
action is ``clip(a_base + scale * a_res, -1, 1)``, where ``a_base`` is a scripted
controller's action (e.g. ``baselines.make_controller("blf-ftc", env)``) and
``a_res in [-1, 1]`` the agent's. The agent observes the env's observation with the base
action appended (already in [-1, 1]).

The agent's decision period may be a whole multiple ``decision_period`` of the control
period: the base controller still runs at every control tick, the residual is held over
the ``decision_period`` ticks, and the agent's reward is the mean of the tick rewards
(so it stays in the env's range [-0.01, 1]). An agent step ends early if the episode
does. ``info`` carries ``base_action``, ``residual_action`` and ``applied_action`` of the
last tick, and ``ticks`` (how many control periods the agent step lasted).

A residual of zero reproduces the base controller exactly, bit for bit.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["BaseController", "ResidualAction", "combine"]


class BaseController(Protocol):
    """What the wrapper needs of a base controller (the ``baselines`` controllers)."""

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        """Return ``(action, state)``."""

    def reset(self, n_envs: int | None = None) -> None:
        """Reset the internal state."""


def combine(base: np.ndarray, residual: np.ndarray, scale: float, out: np.ndarray | None = None) -> np.ndarray:
    """``clip(base + scale * residual, -1, 1)``: the one rule of residual control."""
    out = np.add(base, scale * residual, out=out)
    return np.clip(out, -1.0, 1.0, out=out)


def check_residual_args(scale: float, decision_period: int) -> tuple[float, int]:
    """Validate ``scale`` (> 0, finite) and ``decision_period`` (integer >= 1)."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    if isinstance(decision_period, bool) or not isinstance(decision_period, (int, np.integer)) or decision_period < 1:
        raise ValueError(f"decision_period must be an integer >= 1, got {decision_period!r}")
    return float(scale), int(decision_period)


def extended_observation_space(space: spaces.Box) -> spaces.Box:
    """The env's observation box with one more entry in [-1, 1] for the base action."""
    low = np.append(space.low, np.float32(-1.0)).astype(np.float32)
    high = np.append(space.high, np.float32(1.0)).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class ResidualAction(gym.Wrapper):
    """Residual control on top of a base controller (see the module docstring).

    Args:
        env: an ``exo_gym/ExoKneeEHA-v0`` env (from ``gym.make``).
        base: the base controller, or ``None`` for no base (``a_base = 0``: the agent
            acts alone, with ``scale`` usually 1).
        scale: residual authority, in units of the normalised action.
        decision_period: control ticks per agent step.
    """

    def __init__(self, env: gym.Env, base: BaseController | None, scale: float = 0.2, decision_period: int = 1):
        super().__init__(env)
        self.scale, self.decision_period = check_residual_args(scale, decision_period)
        self.base = base
        self.observation_space = extended_observation_space(env.observation_space)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self._a_base = np.zeros(1, dtype=np.float32)
        self._applied = np.zeros(1, dtype=np.float32)

    def _base_action(self, obs: np.ndarray) -> np.ndarray:
        if self.base is None:
            return np.zeros(1, dtype=np.float32)
        return np.asarray(self.base.predict(obs)[0], dtype=np.float32).reshape(1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env and the base controller."""
        obs, info = self.env.reset(seed=seed, options=options)
        if self.base is not None:
            self.base.reset(1)
        self._a_base = self._base_action(obs)
        return np.append(obs, self._a_base).astype(np.float32), info

    def step(self, action: np.ndarray):
        """Hold the residual for ``decision_period`` control ticks."""
        a_res = np.asarray(action, dtype=np.float32)
        if a_res.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {a_res.shape}")
        if not np.isfinite(a_res).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {a_res.tolist()!r}")
        total = 0.0
        ticks = 0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.decision_period):
            applied = combine(self._a_base, a_res, self.scale, out=self._applied)
            base_used = float(self._a_base[0])
            obs, reward, terminated, truncated, info = self.env.step(applied)
            total += float(reward)
            ticks += 1
            self._a_base = self._base_action(obs)
            if terminated or truncated:
                break
        info = dict(info)
        info.update(
            base_action=base_used, residual_action=float(a_res[0]), applied_action=float(applied[0]), ticks=ticks
        )
        return np.append(obs, self._a_base).astype(np.float32), total / ticks, terminated, truncated, info
