"""Residual-action wrapper: an agent corrects a base controller's command.

As in residual policy learning (Silver et al. 2018; Johannink et al. 2019), the applied
action is ``clip(a_base + scale * a_res, -1, 1)``, where ``a_base`` is a scripted
controller's action (e.g. ``baselines.make_controller("blf-ftc", env)``) and
``a_res in [-1, 1]`` the agent's (a finite residual outside is clipped to it, as the env
clips its actions). The agent observes the env's observation with the base
action appended (already in [-1, 1]).

The agent's decision period may be a whole multiple ``decision_period`` of the control
period: the base controller still runs at every control tick, the residual is held over
the ``decision_period`` ticks, and the agent's reward is the mean of the tick rewards
(so it stays in the env's range [-0.01, 1]). An agent step ends early if the episode
does. ``info`` carries ``base_action``, ``residual_action`` and ``applied_action`` of the
last tick, ``ticks`` (how many control periods the agent step lasted) and ``mean_cost``
(the mean of the ticks' ``cost``: the fraction of them that violated the bound).

A residual of zero reproduces the base controller exactly, bit for bit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from exo_gym.residual import (
    BaseController,
    ResidualHold,
    check_residual_args,
    combine,
    extended_observation_space,
)

__all__ = ["BaseController", "ResidualAction", "check_residual_args", "combine", "extended_observation_space"]


class ResidualAction(gym.Wrapper):
    """Residual control on top of a base controller (see the module docstring).

    A thin Gymnasium shell over :class:`exo_gym.residual.ResidualHold` with one env. It holds
    a controller object, which a spec cannot rebuild: for ``env.spec.make()`` or
    Gymnasium's ``check_env`` use :class:`baselines.residual.ResidualOnController`, which
    takes the base controller by name.

    Args:
        env: an ``exo_gym/ExoKneeEHA-v0`` env (from ``gym.make``).
        base: the base controller, or ``None`` for no base (``a_base = 0``: the agent
            acts alone, with ``scale`` usually 1).
        scale: residual authority, in units of the normalised action.
        decision_period: control ticks per agent step.
    """

    def __init__(self, env: gym.Env, base: BaseController | None, scale: float = 0.2, decision_period: int = 1):
        super().__init__(env)
        self._hold = ResidualHold(base, scale, decision_period, 1)
        self.scale, self.decision_period = self._hold.scale, self._hold.decision_period
        self.base = base
        self.observation_space = extended_observation_space(env.observation_space)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env and the base controller."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._hold.mark_start()
        self._hold.observe(obs)
        return self._hold.extend(obs)[0], info

    def step(self, action: np.ndarray):
        """Hold the residual for ``decision_period`` control ticks."""
        a_res = np.asarray(action, dtype=np.float32)
        if a_res.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {a_res.shape}")
        if not np.isfinite(a_res).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {a_res.tolist()!r}")
        hold = self._hold
        hold.hold(a_res)
        total = 0.0
        cost = 0.0
        ticks = 0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.decision_period):
            applied = hold.applied().copy()
            base_used = float(hold.base_action[0])
            obs, reward, terminated, truncated, info = self.env.step(applied)
            total += float(reward)
            cost += float(info["cost"])
            ticks += 1
            hold.observe(obs)
            if terminated or truncated:
                break
        info = dict(info)
        info.update(
            base_action=base_used,
            residual_action=float(hold.residual[0]),
            applied_action=float(applied[0]),
            ticks=ticks,
            mean_cost=cost / ticks,
        )
        return hold.extend(obs)[0], total / ticks, terminated, truncated, info
