"""Native Gymnasium vector env: N knee joints stepped by one compiled call.

``gym.make_vec("exo_gym/ExoKneeEHA-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns :class:`ExoKneeEHAVectorEnv`. It runs the same kernel as the single env over a
batch axis (threads for N >= 256), with Gymnasium 1.x ``NEXT_STEP`` autoreset: the step
after an env terminates or truncates resets it (its action is ignored, reward 0,
``terminated = truncated = False``) and returns its first observation.

Seeding: ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (a list seeds each one);
sub-env ``i`` seeded ``s`` then reproduces a single env seeded ``s`` bit for bit,
including its later episodes. Infos use Gymnasium's vector layout: ``info[key]`` is an
array over envs and ``info["_" + key]`` a boolean mask (all True: every env reports
every key at every step).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from exo_gym.batch import Batch, ConfigView
from exo_gym.env import apply_reset_options, make_config, validate_actions
from exo_gym.plant import INFO_FIELDS

__all__ = ["ExoKneeEHAVectorEnv"]

_INFO_BOOL = ("constraint_violated", "hit_stop")
_INFO_KEYS = tuple(f for f in INFO_FIELDS if f != "nonfinite")


def seeds_for(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-env seeds of a vector reset, as Gymnasium's vector envs assign them."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed must be an int, None or a list of {n} seeds, got a list of {len(seeds)}")
    return seeds


class ExoKneeEHAVectorEnv(ConfigView, VectorEnv):
    """``num_envs`` copies of :class:`exo_gym.env.ExoKneeEHAEnv` in one batch.

    Args:
        num_envs: number of sub-envs.
        max_episode_steps: truncation horizon in control periods (the registry passes
            its own, 20000 = 10 s).
        scenario: ``"random"`` or ``"paper"``.
        **kwargs: every other argument of :class:`exo_gym.env.ExoKneeEHAEnv`.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, num_envs: int, max_episode_steps: int | None = 20000, scenario: str = "random", **kwargs: Any
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}")
        kwargs.pop("render_mode", None)
        self.config = make_config(scenario, **kwargs)
        self.num_envs = int(num_envs)
        self.max_episode_steps = max_episode_steps
        self._batch = Batch(self.num_envs, self.config)
        bound = self._batch.bound.astype(np.float32)
        self.single_observation_space = spaces.Box(bound[0], bound[1], dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pending = np.zeros(self.num_envs, dtype=bool)
        self._truncated = np.zeros(self.num_envs, dtype=bool)
        self._mask_all = np.ones(self.num_envs, dtype=bool)
        self._ever_reset = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``)."""
        b = self._batch
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", self._mask_all), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a boolean array of shape ({self.num_envs},)")
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed if isinstance(seed, int) else None)
        for i, s in enumerate(seeds_for(seed, self.num_envs)):
            if not mask[i]:
                continue
            fresh = s is not None or not self._ever_reset
            b.begin_episode(i, (seeding.np_random(s)[0] if s is not None else self.np_random) if fresh else None)
        self._ever_reset = True
        b.reset(mask)
        if options:
            for i in np.flatnonzero(mask):
                apply_reset_options(b, int(i), options)
        self._pending[mask] = False
        return b.obs.copy(), self._infos()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env; sub-envs that ended at the previous step are reset instead."""
        a = validate_actions(actions, self.num_envs)
        b = self._batch
        b.autoreset_step(self._pending, a)
        if b.info[:, -1].any():
            b.check_finite()
        terminated = b.terminated.copy()
        if self.max_episode_steps is not None:
            np.greater_equal(b.k, self.max_episode_steps, out=self._truncated)
        truncated = self._truncated.copy()
        np.logical_or(terminated, truncated, out=self._pending)
        return b.obs.copy(), b.reward.copy(), terminated, truncated, self._infos()

    def _infos(self) -> dict[str, Any]:
        info = self._batch.info
        out: dict[str, Any] = {}
        mask = self._mask_all
        for j, key in enumerate(_INFO_KEYS):
            col = info[:, j]
            out[key] = col.astype(bool) if key in _INFO_BOOL else col.copy()
            out["_" + key] = mask
        out["k_c"] = np.full(self.num_envs, self.config.k_c_m)
        out["_k_c"] = mask
        return out
