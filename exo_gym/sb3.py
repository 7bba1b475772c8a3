"""Stable-Baselines3 ``VecEnv`` over the native batch, so SB3 trains on it directly.

SB3's vector API differs from Gymnasium's: an env that ends is reset *in the same
step*; the returned observation is the new episode's first one, the last observation
of the finished episode is in ``infos[i]["terminal_observation"]``, and
``infos[i]["TimeLimit.truncated"]`` tells a time-limit end from a termination. Sub-env
``i`` seeded ``s`` reproduces a single env seeded ``s``, as in
:class:`exo_gym.vector.ExoKneeEHAVectorEnv`.

Usage::

    from exo_gym.sb3 import ExoKneeSB3VecEnv
    venv = ExoKneeSB3VecEnv(num_envs=8, scenario="random")
    model = stable_baselines3.SAC("MlpPolicy", venv)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from exo_gym.engine import INFO_KEYS, Engine, validate_actions
from exo_gym.env import ConfigView, check_render_mode, make_config
from exo_gym.task import INFO_BOOL, INFO_INT
from exo_gym.vector import check_batch_args

__all__ = ["ExoKneeResidualSB3VecEnv", "ExoKneeSB3VecEnv"]


class ExoKneeSB3VecEnv(ConfigView, VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` knee joints (same-step autoreset).

    Args:
        num_envs: number of sub-envs.
        max_episode_steps: truncation horizon in control periods (default 20000 = 10 s).
        info_keys: per-step info entries copied into each env's info dict (SI); empty
            by default, since building 20 floats per env per step costs more than the
            physics. The terminal entries are always present.
        **kwargs: arguments of :class:`exo_gym.env.ExoKneeEHAEnv` (``scenario`` etc.).
    """

    def __init__(
        self, num_envs: int, max_episode_steps: int = 20000, info_keys: Sequence[str] = (), **kwargs: Any
    ) -> None:
        n, horizon = check_batch_args(num_envs, max_episode_steps)
        if horizon is None:
            raise ValueError("max_episode_steps must be a positive integer (SB3 needs a horizon), got None")
        check_render_mode(kwargs.pop("render_mode", None), [])
        self.config = make_config(kwargs.pop("scenario", "random"), **kwargs)
        unknown = set(info_keys) - set(INFO_KEYS)
        if unknown:
            raise ValueError(f"info_keys: unknown {sorted(unknown)}; valid are {list(INFO_KEYS)}")
        self._info_keys = tuple(info_keys)
        self.render_mode = None
        self.max_episode_steps = horizon
        self._engine = Engine(n, self.config, horizon)
        obs_space, act_space = self._spaces()
        super().__init__(n, obs_space, act_space)
        self._rng = np.random.default_rng()
        self._actions = np.zeros(n)
        self._ever_reset = False
        #: the seeds of the last :meth:`reset` per sub-env (None: not reseeded).
        self.last_reset_seeds: list[int | None] = [None] * n
        self._info_types = tuple(bool if k in INFO_BOOL else int if k in INFO_INT else float for k in self._info_keys)

    def reset(self) -> np.ndarray:
        """Reset every sub-env; seeds (:meth:`seed`) and options (:meth:`set_options`) apply once."""
        e = self._engine
        pins = [e.prepare(opts) if opts else None for opts in self._options]
        e.reset(self._seeds, self._rng)
        for i, p in enumerate(pins):
            if p:
                mask = np.zeros(self.num_envs, dtype=bool)
                mask[i] = True
                e._apply_options(p, mask)
        self.last_reset_seeds = list(self._seeds)
        self._reset_seeds()
        self._reset_options()
        self._ever_reset = True
        return e.b.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store actions (validated now, so a bad action fails at its source)."""
        if not self._ever_reset:
            raise ResetNeeded("Cannot call step() before calling reset()")
        self._actions = validate_actions(actions, self.num_envs)

    def step_wait(self):
        """Step all sub-envs, resetting finished ones in the same call."""
        e = self._engine
        r = e.step_same_step(self._actions, keep_info=bool(self._info_keys))
        infos = self._infos(r.dones, r.time_limit, r.terminal_obs, r.info)
        return e.b.obs.copy(), e.b.reward.astype(np.float32), r.dones, infos

    def _infos(self, dones, time_limit, terminal, rows) -> list[dict[str, Any]]:
        """SB3's list of info dicts: the requested entries, and the terminal ones where an episode ended."""
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if rows is not None:
            for i in range(self.num_envs):
                row = rows[i]
                infos[i] = {k: t(row[k]) for k, t in zip(self._info_keys, self._info_types, strict=True)}
        for j, i in enumerate(np.flatnonzero(dones)):
            infos[i]["terminal_observation"] = terminal[j]
            infos[i]["TimeLimit.truncated"] = bool(time_limit[i])
        return infos

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attributes are shared by all sub-envs (``config``, ``dt``, ``k_c``, ...)."""
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the sub-envs share one configuration."""
        raise AttributeError(f"cannot set {attr_name!r}: sub-envs of ExoKneeSB3VecEnv share one configuration")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a method of this VecEnv once, on behalf of every sub-env; its result is listed once per index.

        The sub-envs are rows of one batch, not objects, so a method can only be called on
        all of them: ``indices`` naming a strict subset is refused (``ValueError``).
        """
        idx = list(self._get_indices(indices))
        if sorted(int(i) for i in idx) != list(range(self.num_envs)):
            raise ValueError(
                f"env_method({method_name!r}) applies to all {self.num_envs} sub-envs at once; got indices={indices!r}"
            )
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(idx)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Sub-envs carry no Gymnasium wrappers."""
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


class ExoKneeResidualSB3VecEnv(ExoKneeSB3VecEnv):
    """:class:`ExoKneeSB3VecEnv` with :class:`exo_gym.wrappers.ResidualAction` semantics.

    The batched base controller runs at every control tick for all sub-envs in one
    call; the agent's residual is held for ``decision_period`` ticks; the reward is the
    mean over the ticks until the sub-env's episode ended, and so is ``info["mean_cost"]``
    (the fraction of those ticks that violated the bound). A sub-env that ends within an
    agent step keeps being integrated (unobserved) until the step is over, then is
    reset; its ``terminal_observation`` is the one at its last tick, with the base action on
    that observation appended, as :class:`exo_gym.wrappers.ResidualAction` gives it.

    Args:
        num_envs: number of sub-envs.
        base_factory: ``f(env) -> controller`` building the batched base controller from
            this VecEnv (e.g. ``lambda e: baselines.make_controller("blf-ftc", e)``), or
            ``None`` for no base.
        scale: residual authority.
        decision_period: control ticks per agent step.
        **kwargs: as for :class:`ExoKneeSB3VecEnv`.
    """

    def __init__(self, num_envs: int, base_factory=None, scale: float = 0.2, decision_period: int = 1, **kwargs: Any):
        from exo_gym.residual import ResidualHold, extended_observation_space

        super().__init__(num_envs, **kwargs)
        self.observation_space = extended_observation_space(self.observation_space)
        self.base = None if base_factory is None else base_factory(self)
        self._hold = ResidualHold(self.base, scale, decision_period, num_envs)
        self.scale, self.decision_period = self._hold.scale, self._hold.decision_period

    def reset(self) -> np.ndarray:
        """Reset all sub-envs and the base controller."""
        obs = super().reset()
        self._hold.mark_start()
        self._hold.observe(obs)
        return self._hold.extend(obs)

    def step_wait(self):
        """Run ``decision_period`` control ticks with the held residuals."""
        e = self._engine
        b = e.b
        hold = self._hold
        n = self.num_envs
        hold.hold(self._actions)
        total = np.zeros(n)
        cost = np.zeros(n)
        ticks = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        terminal_obs = np.zeros((n, b.obs.shape[1] + 1), dtype=np.float32)
        unread = np.zeros(n, dtype=bool)  # ended, the base action of their last observation not yet read
        any_done = False  # the common case, no sub-env ended within this step, takes the short path
        for tick in range(self.decision_period):
            e.step(hold.applied())  # float32, widened exactly into the engine's float64 actions
            if any_done:
                live = ~done
                total[live] += b.reward[live]
                cost[live] += b.info["cost"][live]
                ticks[live] += 1
                ended = live & e.ended()
            else:
                total += b.reward
                cost += b.info["cost"]
                ticks += 1
                ended = e.ended()
            if ended.any():
                terminal_obs[ended, :-1] = b.obs[ended]
                terminated |= ended & b.terminated
                done |= ended
                unread |= ended
                any_done = True
            if tick == self.decision_period - 1 or (any_done and done.all()):
                break
            hold.observe(b.obs)  # one call per tick: the base's integrators advance once
            if any_done:
                terminal_obs[unread, -1] = hold.base_action[unread]
                unread[:] = False
        if unread.any():  # as the wrapper: the last observation carries the base action on it
            terminal_obs[unread, -1] = hold.observe_last(b.obs, unread)[unread]
        if done.any():
            e.restart(done)
            hold.mark_start(done)
        obs = b.obs.copy()
        hold.observe(obs)
        rewards = (total / ticks).astype(np.float32)
        idx = np.flatnonzero(done)
        infos = self._infos(done, done & ~terminated, terminal_obs[idx], None)
        for info, c in zip(infos, (cost / ticks).tolist(), strict=True):
            info["mean_cost"] = c
        return hold.extend(obs), rewards, done, infos
