"""The zoo's training envs as exo-gym's native batched SB3 VecEnv.

RL Baselines3 Zoo builds every VecEnv with ``make_vec_env(..., vec_env_cls=DummyVecEnv |
SubprocVecEnv)``: one Python env object, one residual wrapper and one scripted base
controller per sub-env, stepped one after the other. ``exo_gym.sb3.ExoKneeResidualSB3VecEnv``
steps all sub-envs and their batched base controller in one compiled call per control tick,
with the same transitions (sub-env ``i`` seeded ``S + i`` as ``make_vec_env`` seeds it, the
same residual hold, reward and terminal observation).

Importing :mod:`train.search` (``--gym-packages exo_gym train.search``, which ``python -m
train`` adds) installs :func:`install`: the zoo's ``create_envs`` then builds the *training*
envs natively when

* the env ID is an exo_gym ID, and
* its ``env_wrapper`` is exactly one ``baselines.residual.ResidualOnController``, and
* the zoo's VecEnv class is its default (``--vec-env dummy``) and the environment variable
  ``EXO_GYM_VEC_ENV`` is not ``dummy`` (``python -m train --vec-env dummy`` sets it).

Otherwise it prints why and builds the zoo's VecEnv. The evaluation envs (model selection
and Optuna's objective) stay the zoo's DummyVecEnv + Monitor, so evaluation rewards are
sums over control ticks either way. The training monitor (``VecMonitor``, one file
``<run>/native.monitor.csv``) sums rewards per *agent step* (each the mean over its
ticks), so ``rollout/ep_rew_mean`` is the DummyVecEnv figure divided by the decision
period.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

__all__ = ["ENV_VAR", "install", "make_native", "native_residual_args"]

#: Environment variable that switches the native training envs off (``dummy``).
ENV_VAR = "EXO_GYM_VEC_ENV"

_WRAPPER = "baselines.residual.ResidualOnController"


def native_residual_args(env_id: str, env_wrapper: Any) -> tuple[dict[str, Any] | None, str]:
    """``(ResidualOnController's arguments, "")`` if ``env_id`` can train natively, else ``(None, why)``."""
    if not env_id.startswith("exo_gym/"):
        return None, f"{env_id} is not an exo_gym env ID"
    spec = env_wrapper if isinstance(env_wrapper, list) else [env_wrapper] if env_wrapper else []
    if len(spec) != 1:
        return None, f"the env_wrapper is {len(spec)} wrappers, not exactly one {_WRAPPER}"
    entry = spec[0]
    name, kwargs = (entry, {}) if isinstance(entry, str) else next(iter(entry.items()))
    if name != _WRAPPER:
        return None, f"the env_wrapper is {name}, not {_WRAPPER}"
    return dict(kwargs or {}), ""


def make_native(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any] | None,
    residual: dict[str, Any],
    monitor_dir: str | None = None,
    monitor_kwargs: dict[str, Any] | None = None,
):
    """The native residual VecEnv (in a ``VecMonitor``) that replaces the zoo's training envs.

    Args:
        env_id: an exo_gym env ID, e.g. ``exo_gym/ExoKneeEHA-Harsh-v1``.
        n_envs: number of sub-envs.
        seed: sub-env ``i`` resets first with ``seed + i`` (as ``make_vec_env``), then
            follows its own stream.
        env_kwargs: the zoo's ``env_kwargs`` (``max_episode_steps`` and the env's arguments).
        residual: ``ResidualOnController``'s ``base``, ``scale`` and ``decision_period``.
        monitor_dir: folder of the ``VecMonitor`` file (None: no file).
        monitor_kwargs: ``VecMonitor`` keyword arguments (``info_keywords``).
    """
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.controllers import make_controller
    from baselines.residual import BASES
    from exo_gym.sb3 import ExoKneeResidualSB3VecEnv

    spec = gym.spec(env_id)
    kwargs = {**spec.kwargs, **(env_kwargs or {})}
    kwargs.setdefault("max_episode_steps", spec.max_episode_steps)
    unknown = set(residual) - {"base", "scale", "decision_period"}
    if unknown:
        raise ValueError(f"{_WRAPPER}: unknown arguments {sorted(unknown)}")
    base = residual.get("base", "blf-ftc")
    if base not in BASES:
        raise ValueError(f"{_WRAPPER}: base must be one of {list(BASES)}, got {base!r}")
    venv = ExoKneeResidualSB3VecEnv(
        n_envs,
        base_factory=None if base == "none" else (lambda e: make_controller(base, e)),
        scale=residual.get("scale", 0.1),
        decision_period=residual.get("decision_period", 1),
        **kwargs,
    )
    if seed is not None:
        venv.seed(seed)
        venv.action_space.seed(seed)
    filename = None if monitor_dir is None else os.path.join(monitor_dir, "native")  # native.monitor.csv
    return VecMonitor(venv, filename=filename, **(monitor_kwargs or {}))


def install() -> None:
    """Make the zoo's ``create_envs`` build training envs natively (see the module docstring)."""
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3.common.vec_env import DummyVecEnv

    if getattr(ExperimentManager.create_envs, "_exo_gym", False):
        return
    create_envs = ExperimentManager.create_envs
    preprocess = ExperimentManager._preprocess_hyperparams

    def _preprocess_hyperparams(self: Any, hyperparams: dict[str, Any]):
        self._exo_gym_env_wrapper = hyperparams.get("env_wrapper")
        return preprocess(self, hyperparams)

    def _create_envs(self: Any, n_envs: int, eval_env: bool = False, no_log: bool = False):
        if eval_env:
            return create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)
        env_id = self.env_name.gym_id
        residual, why = native_residual_args(env_id, getattr(self, "_exo_gym_env_wrapper", None))
        if os.environ.get(ENV_VAR, "native") == "dummy":
            why = f"{ENV_VAR}=dummy"
        elif self.vec_env_class is not DummyVecEnv:
            why = f"--vec-env {self.vec_env_class.__name__}"
        if residual is None or why:
            if not getattr(self, "_exo_gym_said", False) and env_id.startswith("exo_gym/"):
                print(f"Training envs: the zoo's {self.vec_env_class.__name__} ({why})")
                self._exo_gym_said = True
            return create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)
        if not getattr(self, "_exo_gym_said", False):
            print(f"Training envs: exo-gym's native ExoKneeResidualSB3VecEnv, {n_envs} sub-envs, {residual}")
            self._exo_gym_said = True
        log_dir = None if no_log else self.save_path
        env = make_native(env_id, n_envs, self.seed, self.env_kwargs, residual, log_dir, self.monitor_kwargs)
        if self.vec_env_wrapper is not None:
            env = self.vec_env_wrapper(env)
        return self._maybe_normalize(env, eval_env)

    # SB3's EvalCallback warns when the training and evaluation VecEnvs differ in type; here
    # they differ by design (native training envs, the zoo's DummyVecEnv for evaluation)
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    _create_envs._exo_gym = True  # type: ignore[attr-defined]
    ExperimentManager._preprocess_hyperparams = _preprocess_hyperparams  # type: ignore[method-assign]
    ExperimentManager.create_envs = _create_envs  # type: ignore[method-assign]
