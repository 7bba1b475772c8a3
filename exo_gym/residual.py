"""Residual control, written once: a base policy's action plus a held, scaled residual.

As in residual policy learning (Silver et al. 2018; Johannink et al. 2019) the applied
action is ``clip(a_base + scale * a_res, -1, 1)``. The base policy (a scripted controller
from ``baselines``, or ``None`` for no base) runs at every control tick; the agent's
residual is held for ``decision_period`` ticks; the agent observes the env's observation
with the base action appended.

:class:`ResidualHold` is the one implementation over a batch of ``n`` envs. It serves
the Gymnasium wrapper :class:`exo_gym.wrappers.ResidualAction` (``n = 1``), the SB3
VecEnv :class:`exo_gym.sb3.ExoKneeResidualSB3VecEnv` and the residual policy used at
evaluation (:class:`ResidualPolicy`), so training and evaluation take the same path for
any number of envs.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from exo_gym.task import N_OBS

__all__ = [
    "BaseController",
    "ResidualHold",
    "ResidualPolicy",
    "check_residual_args",
    "combine",
    "extended_observation_space",
]


class BaseController(Protocol):
    """What residual control needs of a base controller (the ``baselines`` controllers)."""

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        """Return ``(action, state)`` for a batch of observations."""


def combine(base: np.ndarray, residual: np.ndarray, scale: float, out: np.ndarray | None = None) -> np.ndarray:
    """``clip(base + scale * residual, -1, 1)``: the one rule of residual control."""
    return _clip_unit(np.add(base, scale * residual, out=out))


def _clip_unit(x: np.ndarray) -> np.ndarray:
    """``np.clip(x, -1, 1, out=x)`` bit for bit (NaN included), at a fraction of np.clip's call cost."""
    return np.minimum(np.maximum(x, -1.0, out=x), 1.0, out=x)


def check_residual_args(scale: float, decision_period: int) -> tuple[float, int]:
    """Validate ``scale`` (> 0, finite) and ``decision_period`` (integer >= 1)."""
    if isinstance(scale, (bool, np.bool_)) or not isinstance(scale, (int, float, np.integer, np.floating)):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    if isinstance(decision_period, (bool, np.bool_)) or not isinstance(decision_period, (int, np.integer)):
        raise ValueError(f"decision_period must be an integer >= 1, got {decision_period!r}")
    if decision_period < 1:
        raise ValueError(f"decision_period must be an integer >= 1, got {decision_period!r}")
    return float(scale), int(decision_period)


def extended_observation_space(space: spaces.Box) -> spaces.Box:
    """The env's observation box with one more entry in [-1, 1] for the base action."""
    low = np.append(space.low, np.float32(-1.0)).astype(np.float32)
    high = np.append(space.high, np.float32(1.0)).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class ResidualHold:
    """Base actions and held residuals of ``n_envs`` envs.

    The cycle, per control tick: :meth:`observe` runs the base policy once on the new
    observations (resetting it where :meth:`mark_start` flagged a new episode), then
    :meth:`applied` combines the base action with the held residual. The base policy is
    called exactly once per tick, so its observers and integrators advance once.

    Args:
        base: the base policy (batched ``predict``), or ``None`` for ``a_base = 0``.
        scale: residual authority, in units of the normalised action.
        decision_period: control ticks per agent decision.
        n_envs: batch size.
    """

    def __init__(self, base: BaseController | None, scale: float, decision_period: int, n_envs: int) -> None:
        self.scale, self.decision_period = check_residual_args(scale, decision_period)
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.base = base
        self.n_envs = int(n_envs)
        # float32 throughout, so every front end applies the same actions bit for bit
        self.base_action = np.zeros(self.n_envs, dtype=np.float32)
        self.residual = np.zeros(self.n_envs, dtype=np.float32)
        self.episode_start = np.ones(self.n_envs, dtype=bool)
        self._applied = np.zeros(self.n_envs, dtype=np.float32)
        self._scaled = np.zeros(self.n_envs, dtype=np.float32)
        # a baselines controller's predict without its input checks, for the engine's own
        # observations (finite by construction, of the right shape); the same actions
        self._trusted = getattr(base, "predict_trusted", None)

    def mark_start(self, mask: np.ndarray | None = None) -> None:
        """Flag new episodes (all envs, or those in ``mask``): the base resets at the next :meth:`observe`."""
        if mask is None:
            self.episode_start[:] = True
        else:
            self.episode_start |= np.asarray(mask, dtype=bool).reshape(self.n_envs)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Run the base policy on ``obs`` (n, d); return the base actions (n,) float32."""
        if self.base is None:
            self.base_action[:] = 0.0
        elif self._trusted is not None and obs.shape == (self.n_envs, N_OBS):
            self.base_action[:] = self._trusted(obs, self.episode_start)
        else:
            a, _ = self.base.predict(obs.reshape(self.n_envs, -1), episode_start=self.episode_start)
            self.base_action[:] = np.asarray(a, dtype=np.float32).reshape(self.n_envs)
        self.episode_start[:] = False
        return self.base_action

    def observe_last(self, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The base actions on the last observations of the episodes in ``rows`` ((n,) bool), (n,) float32.

        What :meth:`observe` would give those envs, without a tick for the others: with a
        base that has ``predict_rows`` (every ``baselines`` controller) only the rows'
        state advances. Another base gives the rows' base action of the last tick.
        """
        out = self.base_action.copy()
        rows = np.asarray(rows, dtype=bool).reshape(self.n_envs)
        peek = getattr(self.base, "predict_rows", None)
        if self.base is None:
            out[rows] = 0.0
        elif peek is not None:
            a = peek(obs.reshape(self.n_envs, -1), rows)
            out[rows] = np.asarray(a, dtype=np.float32).reshape(self.n_envs)[rows]
        return out

    def extend(self, obs: np.ndarray) -> np.ndarray:
        """The agent's observation: ``obs`` (n, d) with the base action appended, float32."""
        return np.concatenate(
            [np.asarray(obs, dtype=np.float32).reshape(self.n_envs, -1), self.base_action[:, None]], axis=1
        )

    def hold(self, residual: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Hold new residuals (all envs, or those in ``mask``), clipped to [-1, 1] as the env clips its actions."""
        r = np.clip(np.asarray(residual, dtype=np.float32).reshape(-1), -1.0, 1.0)  # as the env clips its actions
        if mask is None:
            self.residual[:] = r
        else:
            self.residual[np.asarray(mask, dtype=bool)] = r
        np.multiply(self.residual, self.scale, out=self._scaled)  # float32, as combine computes it

    def applied(self) -> np.ndarray:
        """``clip(a_base + scale * a_res, -1, 1)`` for every env, (n,) float32 (a buffer: copy to keep)."""
        return _clip_unit(np.add(self.base_action, self._scaled, out=self._applied))  # = combine(...)


class ResidualPolicy:
    """A trained residual agent on its base, as one batched policy at the control rate.

    ``predict(obs, episode_start=...)`` is called once per control tick with the env's
    observations (8,) or (N, 8): the base runs on every call, the agent is asked every
    ``decision_period`` ticks of each env's episode and its residual held, exactly as in
    training (:class:`ResidualHold`).

    A recurrent agent (sb3-contrib's ``RecurrentPPO``: ``agent.policy.lstm_actor``) keeps
    one LSTM state per env, carried from decision to decision and started afresh at each
    episode's first decision (``episode_start``), as SB3's ``evaluate_policy`` does.

    Args:
        agent: an object with SB3's ``predict(obs, state=..., episode_start=...,
            deterministic=...)`` over the extended observation.
        base: the base policy, or ``None``.
        scale: residual authority.
        decision_period: control ticks per agent decision.
        name: label for tables.
    """

    def __init__(
        self, agent: Any, base: BaseController | None, scale: float, decision_period: int, name: str = "agent"
    ) -> None:
        self.agent = agent
        self.base = base
        self.scale, self.decision_period = check_residual_args(scale, decision_period)
        self.name = name
        self._hold: ResidualHold | None = None
        self._tick = np.zeros(0, dtype=np.int64)
        lstm = getattr(getattr(agent, "policy", None), "lstm_actor", None)
        #: (layers, hidden size) of a recurrent agent's actor LSTM, else None.
        self._lstm_shape = None if lstm is None else (int(lstm.num_layers), int(lstm.hidden_size))
        self._lstm: tuple[np.ndarray, np.ndarray] | None = None
        self._first = np.zeros(0, dtype=bool)  # the next decision is the episode's first

    def reset(self, n_envs: int | None = None) -> None:
        """Start new episodes in every env (optionally for a new batch size)."""
        if n_envs is not None or self._hold is None:
            self._allocate(1 if n_envs is None else int(n_envs))
        self._hold.mark_start()
        self._tick[:] = 0
        self._first[:] = True

    def _allocate(self, n: int) -> None:
        self._hold = ResidualHold(self.base, self.scale, self.decision_period, n)
        self._tick = np.zeros(n, dtype=np.int64)
        self._first = np.ones(n, dtype=bool)
        if self._lstm_shape is not None:
            layers, hidden = self._lstm_shape
            self._lstm = (np.zeros((layers, n, hidden), np.float32), np.zeros((layers, n, hidden), np.float32))

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        """Applied actions, shape (1,) for one observation or (N, 1) for a batch."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs2 = obs.reshape(1, -1) if single else obs
        n = obs2.shape[0]
        if self._hold is None or self._hold.n_envs != n:
            self._allocate(n)
        hold = self._hold
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(n)
            hold.mark_start(start)
            self._tick[start] = 0
            self._first[start] = True
        hold.observe(obs2)
        ask = self._tick % self.decision_period == 0
        if ask.any():
            x = hold.extend(obs2)[ask]
            if self._lstm is None:
                res, _ = self.agent.predict(x, deterministic=deterministic)
            else:
                h, c = self._lstm
                res, (h[:, ask], c[:, ask]) = self.agent.predict(
                    x, state=(h[:, ask], c[:, ask]), episode_start=self._first[ask], deterministic=deterministic
                )
            self._first[ask] = False
            hold.hold(res, ask)
        self._tick += 1
        act = hold.applied().copy()
        return (act.reshape(1) if single else act.reshape(n, 1)), state

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]
