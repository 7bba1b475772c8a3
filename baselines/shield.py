"""A predictive safety filter that wraps any policy: ``SafetyFilter`` (``--shield mpc``).

Each control period the filter asks the wrapped policy for its action ``a_p`` and passes on
the action closest to it for which the symbolic model predicts that the rod stays within
the error bound over the horizon, with some later plan of actions (Wabersich & Zeilinger,
"Linear model predictive safety certification for learning-based control", CDC 2018). It
is :class:`baselines.mpc.MPCController`'s estimator and linearised prediction with another
QP::

    minimise    (a_0 - a_p)^2 + w_plan sum_j (a_j - abar_j)^2 + w_slack s^2 + w_lin s
    subject to  -1 <= a_j <= 1,   s >= 0,
                |e_j(a)| <= margin k_c + s k_c   for the periods the actions can reach,

where ``e_j(a)`` is the predicted tracking error linearised along the previous plan
``abar`` (shifted by one period, its first entry replaced by ``a_p``). When ``a_p`` is
certified (the solution's first action is ``a_p`` to within ``tol``), ``a_p`` passes
unchanged; otherwise the filter *intervenes* with the solution's first action (with the
model's dead-band inverse). The filter knows what ``mpc`` knows: the nominal plant and the
tier's datasheet ranges, never the episode's draw; it can be no better than that model
(the later plan is a certificate, not a commitment: a policy that always pushes towards the
bound is held near it, not brought back to the reference).

Reported per call of :func:`baselines.evaluation.evaluate` with ``shield="mpc"``: the
intervention rate (the fraction of control periods in which the filter changed the
action) next to the usual metrics, whose violation fraction is the filtered loop's own.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from baselines._base import _finite
from baselines.mpc import MPCController, _clip_unit, solve_soft_band_qp

__all__ = ["SHIELDS", "SafetyFilter", "make_shield"]


class SafetyFilter(MPCController):
    """Predictive safety filter on the MPC's model around ``policy`` (module docstring).

    Args:
        env: the env (its configuration and nominal parameters only).
        policy: the wrapped policy: an object with SB3's ``predict`` over a batch.
        margin: the bound the filter certifies, as a fraction of ``k_c`` (default 0.8: the
            model's error and the sensors' noise take the rest).
        w_plan: weight of the later actions' distance to the previous plan (keeps the
            backup plan smooth; small against the first action's unit weight).
        tol: a first action within ``tol`` of ``a_p`` counts as certified (no intervention).
        horizon, **kw: :class:`~baselines.mpc.MPCController`'s estimator and model options.
    """

    def __init__(
        self,
        env: Any,
        policy: Any,
        *,
        margin: float = 0.8,
        w_plan: float = 1e-3,
        tol: float = 1e-4,
        horizon: int = 20,
        name: str | None = None,
        **kw: Any,
    ) -> None:
        if not callable(getattr(policy, "predict", None)):
            raise TypeError(f"policy must have SB3's predict(observation, ...), got {type(policy).__name__}")
        base = getattr(policy, "name", type(policy).__name__)
        super().__init__(env, horizon=horizon, name=name or f"{base}+shield", **kw)
        self.policy = policy
        self.margin = _finite("margin", margin, positive=True)
        if self.margin > 1.0:
            raise ValueError(f"margin must be in (0, 1] (a fraction of k_c), got {margin!r}")
        self.w_plan = _finite("w_plan", w_plan, nonnegative=True)
        self.tol = _finite("tol", tol, nonnegative=True)
        self.interventions = 0
        self.periods = 0

    @property
    def intervention_rate(self) -> float:
        """Fraction of the filtered control periods in which the action was changed (NaN before any)."""
        return self.interventions / self.periods if self.periods else math.nan

    def reset(self, n_envs: int | None = None) -> None:
        """Reset the estimator, the plan and the wrapped policy (for ``n_envs`` envs)."""
        super().reset(n_envs)
        if hasattr(self.policy, "reset"):
            self.policy.reset(n_envs)

    def set_active(self, rows: np.ndarray | None) -> None:
        """:meth:`MPCController.set_active`, passed on to the wrapped policy when it has one."""
        super().set_active(rows)
        inner = getattr(self.policy, "set_active", None)
        if callable(inner):
            inner(rows)

    def _policy_actions(self, obs: np.ndarray, reset: np.ndarray) -> np.ndarray:
        try:
            out = self.policy.predict(obs, episode_start=reset.copy(), deterministic=True)
        except TypeError:
            out = self.policy.predict(obs)
        a = out[0] if isinstance(out, tuple) else out
        return np.asarray(a, dtype=np.float64).reshape(obs.shape[0])

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:
        a_policy = self._policy_actions(obs, reset)
        si_all = obs.astype(np.float64) * self._scale + self._shift
        for i in self._active_rows(obs.shape[0]):
            tic = time.perf_counter()
            r = self._rows_state[i]
            if reset[i] or not r:
                self._begin(r, si_all[i])
            else:
                self._ekf(r, si_all[i])
            a = self._certify(r, r["z"], si_all[i], float(a_policy[i]))
            self._act[i] = a
            self.step_times_s.append(time.perf_counter() - tic)

    def _certify(self, r: dict[str, Any], z0: np.ndarray, si: np.ndarray, a_p: float) -> float:
        fn, n = self._fn, self.horizon
        h = float(z0[fn.nx + 1])
        width = self._db_comp
        # the policy's action as the model sees it (the model has no dead band: its inverse is taken off)
        a_model = self._model_action(a_p, h, width)
        a_bar = np.empty(n)
        a_bar[0] = a_model
        a_bar[1:-1] = r["a"][2:]
        a_bar[-1] = r["a"][-1]
        ys, G, _, _ = fn.rollout(n, self.u_max)(z0, a_bar, 0.0, self._p_nom)
        tk = self._tk
        ref = si[4] + si[5] * tk + 0.5 * si[6] * tk * tk
        kc = self.k_c
        Gs = G / kc
        e0 = (ys - ref - G @ a_bar) / kc
        o = self.options
        H = np.zeros((n + 1, n + 1))
        H[0, 0] = 2.0
        H[np.arange(1, n), np.arange(1, n)] = 2.0 * self.w_plan
        H[n, n] = 2.0 * o["w_slack"]
        f = np.zeros(n + 1)
        f[0] = -2.0 * a_model
        f[1:n] = -2.0 * self.w_plan * a_bar[1:]
        f[n] = o["w_slack_linear"]
        # no certificate computed (daqp finds no solution): the shifted plan, i.e. the policy's action
        sol = solve_soft_band_qp(H, f, Gs[self._rows], e0[self._rows], self.margin, a_bar, self.solve_times_s)
        self.periods += 1
        plan = _clip_unit(sol[:n])
        if abs(plan[0] - a_model) <= self.tol:
            plan[0] = a_model
            r["a"], r["u_last"] = plan, a_model
            return a_p
        self.interventions += 1
        r["a"], r["u_last"] = plan, float(plan[0])
        return self._compensate(float(plan[0]), h, width)

    def _model_action(self, a: float, h: float, width: float) -> float:
        """The inverse of :meth:`_compensate`: the action a dead-band-free model sees for the env's action ``a``."""
        if width <= 0.0 or a == 0.0:
            return a
        shift = width / (max(h, 0.2) * self.u_max)
        return math.copysign(max(abs(a) - shift, 0.0), a)


#: Shield name -> factory(env, policy, **options).
SHIELDS = {"mpc": SafetyFilter}


def make_shield(name: str, policy: Any, env: Any, **options: Any) -> SafetyFilter:
    """The shield ``name`` around ``policy`` for ``env`` (raises ValueError for an unknown name)."""
    if name not in SHIELDS:
        raise ValueError(f"unknown shield {name!r}; valid choices are {sorted(SHIELDS)}")
    return SHIELDS[name](env, policy, **options)
