"""PPO-Lagrangian with a PID-controlled multiplier (Stooke, Achiam & Abbeel, ICML 2020), on SB3's PPO.

The constrained problem: maximise the return subject to the expected cost rate
``J_C = E[c]`` staying within a budget ``d``; here ``c`` is the env's constraint signal,
``info["cost"] = 1`` on a control tick with ``|e| >= k_c``, averaged over the ticks of an
agent step (``info["mean_cost"]``, given by the residual wrapper and the native residual
VecEnv), so ``J_C`` is the violation fraction and ``d = 0.01`` means "at most 1 % of the
ticks outside the bound".

After every rollout the multiplier follows the rollout's cost rate (Stooke et al.,
Algorithm 2, with the integral clamped at 0 and a derivative on rising cost only)::

    delta = J_C - d
    I     = max(0, I + delta)
    lam   = max(0, Kp * delta + Ki * I + Kd * max(0, J_C - J_C_previous))

and the next rollout's rewards are ``(r - lam * c) / (1 + lam)``: the Lagrangian of the
step, scaled so the rewards keep their range as ``lam`` grows.

Why the cost goes through the reward and not a second critic: SB3's PPO has one value
head, and the rollout buffer, the zoo's callbacks, saving and loading all assume it. A
separate cost critic needs a second value network, buffer and advantage, i.e. a fork of
``OnPolicyAlgorithm``. With a penalised reward the critic re-learns when ``lam`` moves;
the PID's proportional term reacts within one rollout, and its integral changes slowly,
which keeps that drift small (the oscillation that motivates the PID form).

Known as ``ppo_lag`` to ``python -m train`` (``train/hyperparams/ppo_lag.yml``); the saved
model is a plain PPO policy (``baselines.agents`` loads it as PPO). The multiplier and its
integral are saved with the model, so ``-i`` resumes them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["CostPenalty", "PPOLagrangian", "pid_update"]


def pid_update(
    cost: float, budget: float, integral: float, previous: float | None, kp: float, ki: float, kd: float
) -> tuple[float, float]:
    """One PID step of the multiplier: ``(lam, integral)`` after a rollout of cost rate ``cost``."""
    if not np.isfinite(cost):
        raise ValueError(f"the rollout's cost rate must be finite, got {cost!r}")
    delta = cost - budget
    integral = max(0.0, integral + delta)
    rise = 0.0 if previous is None else max(0.0, cost - previous)
    return max(0.0, kp * delta + ki * integral + kd * rise), integral


class CostPenalty(VecEnvWrapper):
    """Rewards ``(r - lam * c) / (1 + lam)`` with ``c`` = ``info[cost_key]``; sums the costs seen.

    Args:
        venv: the training VecEnv; every step's infos must hold ``cost_key`` (or ``"cost"``).
        cost_key: the info entry of the step's cost (default ``"mean_cost"``).
    """

    def __init__(self, venv: VecEnv, cost_key: str = "mean_cost") -> None:
        super().__init__(venv)
        self.cost_key = cost_key
        self.lam = 0.0
        self.cost_sum = 0.0
        self.cost_count = 0

    def reset(self) -> np.ndarray:
        """Reset the wrapped VecEnv."""
        return self.venv.reset()

    def step_wait(self):
        """Step, and penalise each reward by its step's cost."""
        obs, rewards, dones, infos = self.venv.step_wait()
        try:
            cost = np.array([info[self.cost_key] if self.cost_key in info else info["cost"] for info in infos])
        except KeyError:
            raise ValueError(
                f"CostPenalty: the training env's infos hold neither {self.cost_key!r} nor 'cost' "
                "(use the residual wrapper or the native residual VecEnv, which give 'mean_cost')"
            ) from None
        self.cost_sum += float(cost.sum())
        self.cost_count += cost.size
        penalised = ((rewards - self.lam * cost) / (1.0 + self.lam)).astype(np.float32)
        return obs, penalised, dones, infos

    def take_cost_rate(self) -> float:
        """The mean cost per agent step since the last call (NaN if none), and start again."""
        rate = self.cost_sum / self.cost_count if self.cost_count else float("nan")
        self.cost_sum, self.cost_count = 0.0, 0
        return rate


class PPOLagrangian(PPO):
    """PPO on ``(r - lam c) / (1 + lam)`` with ``lam`` PID-controlled on the cost rate (module docstring).

    Args:
        cost_budget: the budget ``d`` on the mean cost per step (default 0.01).
        lagrangian_kp, lagrangian_ki, lagrangian_kd: the PID gains (defaults 1, 0.5, 0).
        cost_key: the info entry of the step's cost (default ``"mean_cost"``).
        lagrangian_multiplier: the initial ``lam`` (default 0).
        *args, **kwargs: as for ``stable_baselines3.PPO``.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        cost_budget: float = 0.01,
        lagrangian_kp: float = 1.0,
        lagrangian_ki: float = 0.5,
        lagrangian_kd: float = 0.0,
        cost_key: str = "mean_cost",
        lagrangian_multiplier: float = 0.0,
        **kwargs: Any,
    ) -> None:
        for name, v in (("cost_budget", cost_budget), ("lagrangian_kp", lagrangian_kp),
                        ("lagrangian_ki", lagrangian_ki), ("lagrangian_kd", lagrangian_kd),
                        ("lagrangian_multiplier", lagrangian_multiplier)):  # fmt: skip
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        self.cost_budget = float(cost_budget)
        self.lagrangian_kp, self.lagrangian_ki, self.lagrangian_kd = map(float, (lagrangian_kp, lagrangian_ki, lagrangian_kd))  # fmt: skip
        self.cost_key = cost_key
        self.lagrangian_multiplier = float(lagrangian_multiplier)
        self.lagrangian_integral = 0.0
        self.last_cost_rate: float | None = None
        super().__init__(policy, env, *args, **kwargs)

    def _wrap_env(self, env: Any, *args: Any, **kwargs: Any) -> VecEnv:  # SB3 calls it with the user's env
        venv = super()._wrap_env(env, *args, **kwargs)
        if not isinstance(venv, CostPenalty):
            venv = CostPenalty(venv, self.cost_key)
        venv.lam = self.lagrangian_multiplier
        return venv

    def _penalty(self) -> CostPenalty:
        assert isinstance(self.env, CostPenalty)
        return self.env

    def collect_rollouts(self, env: VecEnv, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        """PPO's rollout on the penalised rewards, then one PID step of the multiplier."""
        penalty = self._penalty()
        penalty.lam = self.lagrangian_multiplier
        penalty.take_cost_rate()
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        rate = penalty.take_cost_rate()
        if np.isfinite(rate):
            self.lagrangian_multiplier, self.lagrangian_integral = pid_update(
                rate, self.cost_budget, self.lagrangian_integral, self.last_cost_rate,
                self.lagrangian_kp, self.lagrangian_ki, self.lagrangian_kd,
            )  # fmt: skip
            self.last_cost_rate = rate
            self.logger.record("lagrangian/cost_rate", rate)
            self.logger.record("lagrangian/multiplier", self.lagrangian_multiplier)
            self.logger.record("lagrangian/budget", self.cost_budget)
        return ok
