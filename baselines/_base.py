"""What every scripted controller shares: :class:`BatchController` (SB3's ``predict`` over a batch) and argument checks."""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from baselines._model import ZERO_SIGNALS, observation_affine

__all__ = ["N_OBS", "BatchController", "exo_env"]

N_OBS = 8


def _finite(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and v < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v


@nb.njit(cache=True, fastmath={"reassoc"})
def _sum_of(x):  # pragma: no cover - compiled
    """The sum of a 2-D array's entries in float64, in any order (vectorised): finite iff every entry is.

    Only reassociation is allowed, so a NaN or an infinity still makes the sum non-finite;
    only an overflow of finite float64 entries (never of float32 ones) does too.
    """
    flat = x.ravel()  # a view of a C-contiguous array, else a copy
    s = 0.0
    for k in range(flat.shape[0]):  # indexed: LLVM vectorises this loop, not the array iterator
        s += flat[k]
    return s


def exo_env(env: Any) -> Any:
    """``env.unwrapped`` if ``env`` is an exo_gym ExoKneeEHA env (single or vector), else ``ValueError``."""
    base = getattr(env, "unwrapped", env)
    if not hasattr(base, "config") or not hasattr(base, "nominal_params"):
        raise ValueError(f"env must be an exo_gym ExoKneeEHA env (got {type(env).__name__})")
    return base


class BatchController:
    """Common machinery: observation checks, per-env state, ``episode_start`` resets.

    Subclasses set ``_state_dtype`` (a named record per env) and implement :meth:`_run` (the compiled call) and
    :meth:`_reset_rows` (the initial internal state).

    Args:
        env: the env the controller is built from (``gym.make(...)`` or its ``unwrapped``);
            only its configuration and nominal parameters are read.
    """

    name: str = "controller"
    _state_dtype: np.dtype = np.dtype([("init", float)])

    def __init__(self, env: Any) -> None:
        base = exo_env(env)
        self.config = base.config
        self.dt = float(base.dt)
        self.k_c = float(base.k_c)
        self.u_max = float(self.config.u_max)
        self.nominal = base.nominal_params
        self._plant = self.nominal.to_record().reshape(1)
        self._sig0 = ZERO_SIGNALS.copy()
        self._scale, self._shift = observation_affine(self.config)
        self._state = np.zeros(0, dtype=self._state_dtype)
        self._reset = np.zeros(0, dtype=np.bool_)
        self._act = np.zeros(0)

    # -- SB3 policy interface ------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Compute actions for one observation (8,) or a batch (N, 8).

        Args:
            observation: normalised observations, shape ``(8,)`` or ``(N, 8)``.
            state: ignored (SB3 recurrent state); returned unchanged.
            episode_start: optional bool array of shape ``(N,)``; the internal state of
                the envs where it is true is reset before they are processed.
            deterministic: ignored (the controllers are deterministic).

        Returns:
            ``(action, state)`` with actions of shape ``(1,)`` or ``(N, 1)``, float32 in [-1, 1].

        Raises:
            ValueError: on a wrong observation or ``episode_start`` shape, or non-finite input.
        """
        # validate everything before touching the internal state: a rejected call changes nothing
        obs = np.asarray(observation)
        single = obs.ndim == 1
        if obs.dtype.kind not in "fiu" or obs.dtype == np.bool_:
            raise ValueError(f"observation must be a real numeric array, got dtype {obs.dtype}")
        if obs.shape == (N_OBS,):
            obs = obs.reshape(1, N_OBS)
        elif obs.ndim != 2 or obs.shape[1] != N_OBS:
            raise ValueError(f"observation must have shape ({N_OBS},) or (N, {N_OBS}), got {obs.shape}")
        if obs.dtype != np.float64 and obs.dtype != np.float32:
            # the envs' float32 observations go to the compiled loop as they are (it widens
            # each entry exactly, so the result is the same bits); a copy to float64 here cost
            # the closed loop 25-40 us per step at N = 1024 (the controller 98-122 -> 73-83 us)
            obs = obs.astype(np.float64)
        n = obs.shape[0]
        # fast path: a finite sum means every entry is finite (an overflow to inf only sends
        # us to the exact row test); isfinite(...).all(axis=1) alone costs ~17 ns per env, numpy's
        # sum 3-6 us at N = 1024 (float32), the compiled one 1.3 us
        if not math.isfinite(_sum_of(obs)):
            finite = np.isfinite(obs).all(axis=1)
            if not finite.all():
                bad = np.flatnonzero(~finite)
                raise ValueError(
                    f"observation must be finite; rows {bad[:10].tolist()} hold NaN or inf (internal state left unchanged)"
                )
        es = None
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=np.bool_).reshape(-1)
            if es.shape != (n,):
                raise ValueError(f"episode_start must have shape ({n},) for {n} observation(s), got {es.shape}")
        act = self.predict_trusted(obs, es).astype(np.float32)
        return (act if single else act.reshape(n, 1)), state

    def predict_trusted(self, observation: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """:meth:`predict` without its input checks, for the engine's own observations.

        ``observation`` (N, 8) float32 or float64, finite (the engine makes every observation
        finite); ``episode_start`` (N,) bool or None. Returns the actions (N,) float64 (a
        buffer: copy to keep); the same numbers as :meth:`predict`, which casts them to float32.
        """
        n = observation.shape[0]
        if self._state.shape[0] != n:
            self._allocate(n)
        reset = self._reset
        if episode_start is not None:
            reset |= episode_start
        self._run(observation, reset)
        reset[:] = False
        return self._act

    def predict_rows(self, observation: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """:meth:`predict` on a batch (N, 8) that advances only the envs in ``rows`` ((N,) bool).

        The internal state of every other env is left as it was, so their actions in the
        result mean nothing. Used to read the base action of an episode's last observation
        (:class:`exo_gym.residual.ResidualHold`) without a second tick for the others.
        """
        rows = np.asarray(rows, dtype=np.bool_).reshape(-1)
        keep = ~rows
        if self._state.shape[0] != rows.shape[0] or not keep.any():
            return self.predict(observation)[0]
        state, reset = self._state[keep].copy(), self._reset[keep].copy()
        act = self.predict(observation)[0]
        self._state[keep] = state
        self._reset[keep] = reset
        return act

    def reset(self, n_envs: int | None = None) -> None:
        """Reset the internal state of all envs (optionally for a new batch size)."""
        if n_envs is not None:
            if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
                raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
            self._allocate(int(n_envs))
        self._reset[:] = True

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]

    # -- internals -------------------------------------------------------------------------------
    def _allocate(self, n: int) -> None:
        self._state = np.zeros(n, dtype=self._state_dtype)
        self._reset = np.ones(n, dtype=np.bool_)
        self._act = np.zeros(n)

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def internal_state(self) -> np.ndarray:
        """A copy of the per-env internal state: a named record per env, shape (N,)."""
        return self._state.copy()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
