"""Native Gymnasium vector env: N knee joints stepped by one compiled call.

``gym.make_vec("exo_gym/ExoKneeEHA-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns :class:`ExoKneeEHAVectorEnv`. It runs the same engine as the single env over a
batch axis, with Gymnasium 1.x ``NEXT_STEP`` autoreset: the step after an env
terminates or truncates resets it (its action is ignored, reward 0,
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
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from exo_gym._validate import as_int, as_seed
from exo_gym.engine import Engine
from exo_gym.env import ConfigView, check_render_mode, make_config

__all__ = ["ExoKneeEHAVectorEnv", "check_batch_args", "seeds_for"]


def seeds_for(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-env seeds of a vector reset, as Gymnasium's vector envs assign them."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        first = as_seed(seed)
        return [first + i for i in range(n)]
    if not isinstance(seed, (list, tuple)):
        raise ValueError(f"seed must be an int, None or a list of {n} seeds, got seed={seed!r}")
    if len(seed) != n:
        raise ValueError(f"seed must be an int, None or a list of {n} seeds, got a list of {len(seed)}")
    return [as_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]


def check_batch_args(num_envs: Any, max_episode_steps: Any) -> tuple[int, int | None]:
    """Validate ``num_envs`` (>= 1) and ``max_episode_steps`` (>= 1 or None)."""
    n = as_int("num_envs", num_envs, 1, 10**7)
    if max_episode_steps is not None:
        max_episode_steps = as_int("max_episode_steps", max_episode_steps, 1, 2**62)
    return n, max_episode_steps


class ExoKneeEHAVectorEnv(ConfigView, VectorEnv):
    """``num_envs`` copies of :class:`exo_gym.env.ExoKneeEHAEnv` in one batch.

    Args:
        num_envs: number of sub-envs.
        max_episode_steps: truncation horizon in control periods (the registry passes
            its own, 20000 = 10 s).
        scenario: one of :data:`exo_gym.scenarios.SCENARIOS`.
        render_mode: only ``None`` (the vector env does not render).
        **kwargs: every other argument of :class:`exo_gym.env.ExoKneeEHAEnv`.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None = 20000,
        scenario: str = "random",
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.num_envs, self.max_episode_steps = check_batch_args(num_envs, max_episode_steps)
        self.render_mode = render_mode
        self.config = make_config(scenario, **kwargs)
        self._engine = Engine(self.num_envs, self.config, self.max_episode_steps)
        self.single_observation_space, self.single_action_space = self._spaces()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._ever_reset = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``)."""
        e = self._engine
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got options={options!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask)
        if mask.dtype != bool or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a boolean array of shape ({self.num_envs},)")
        seeds = seeds_for(seed, self.num_envs)
        pins = e.prepare(options)
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(
                seeds[0] if isinstance(seed, (int, np.integer)) else None
            )
        e.reset(seeds, self.np_random, pins, mask)
        self._ever_reset = True
        return e.b.obs.copy(), e.info_arrays()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env; sub-envs that ended at the previous step are reset instead."""
        if not self._ever_reset:
            raise ResetNeeded("Cannot call step() before calling reset()")
        e = self._engine
        e.step_next_step(actions)  # checks the actions before anything changes
        return e.b.obs.copy(), e.b.reward.copy(), e.b.terminated.copy(), e.truncated.copy(), e.info_arrays()
