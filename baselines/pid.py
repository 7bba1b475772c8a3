"""The ``pid`` controller: PID on the rod position with flow feedforward (:class:`PIDController`) and its compiled loop."""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from baselines._base import BatchController, _finite
from baselines._model import input_for
from exo_gym._jit import BatchKernel
from exo_gym.plant import rhs
from exo_gym.records import struct_dtype
from exo_gym.task import unpack_observation

__all__ = ["PIDController"]


PID_PARAMS_DTYPE = struct_dtype({name: float for name in ("kp", "ki", "kd", "ff", "dt", "umax", "imax", "ka")})
PID_STATE_DTYPE = struct_dtype({"integral": float, "init": float})


@nb.njit(cache=True, inline="always")
def _flow_feedforward(y, v_ref, p1, p2, plant, sig0):  # pragma: no cover - compiled
    """Valve input whose bore-chamber flow matches the reference velocity (dP1/dt = 0)."""
    _, _, a0, _ = rhs(0.0, y, v_ref, p1, p2, 0.0, plant, sig0, 0.0, 0.0, 0.0)
    _, _, ap, _ = rhs(0.0, y, v_ref, p1, p2, 1.0, plant, sig0, 0.0, 0.0, 0.0)
    _, _, an, _ = rhs(0.0, y, v_ref, p1, p2, -1.0, plant, sig0, 0.0, 0.0, 0.0)
    return input_for(-a0, ap - a0, a0 - an)


@nb.njit(cache=True, error_model="numpy")
def _pid_rows(lo, hi, obs, state, reset, prm_, scale, shift, plant, sig0, act):  # pragma: no cover
    prm = prm_[0]
    for i in range(lo, hi):
        st = state[i]
        ob = obs[i]
        if reset[i]:
            st.integral = 0.0
            st.init = 0.0
        y, v, p1, p2, _, dyd, _, e = unpack_observation(ob, scale, shift)
        de = v - dyd
        u_ff = 0.0
        if prm.ff != 0.0:
            u_ff = prm.ff * _flow_feedforward(y, dyd, p1, p2, plant[0], sig0[0])
        u_unsat = u_ff - prm.kp * e - prm.ki * st.integral - prm.kd * de
        umax = prm.umax
        u = min(umax, max(-umax, u_unsat))
        # integrator with clamping and back-calculation anti-windup
        st.integral += prm.dt * (e + prm.ka * (u_unsat - u) / max(prm.ki, 1e-300))
        st.integral = min(prm.imax, max(-prm.imax, st.integral))
        st.init = 1.0
        act[i] = u / umax


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _pid_threaded(n, chunks, obs, state, reset, prm, scale, shift, plant, sig0, act):  # pragma: no cover
    for j in nb.prange(chunks):
        _pid_rows(j * n // chunks, (j + 1) * n // chunks, obs, state, reset, prm, scale, shift, plant, sig0, act)


_pid_kernel = BatchKernel(_pid_rows, _pid_threaded)


class PIDController(BatchController):
    """PID on the rod position with flow feedforward of the reference velocity.

    ``u_c = ff * u_ff - kp e - ki int(e) - kd (dy/dt - dy_ref/dt)``, e = y - y_ref [m], where
    ``u_ff`` is the valve input whose bore-chamber flow equals ``S1 dy_ref/dt`` at the
    current pressures (derived from the plant's RHS at nominal parameters, with the
    direction-dependent valve gain). The integrator is clamped to ``integral_limit_m_s``
    and has back-calculation anti-windup when the input saturates.

    Args:
        env: the env to control.
        kp: proportional gain [valve units / m].
        ki: integral gain [valve units / (m s)].
        kd: derivative gain [valve units / (m/s)].
        feedforward: weight of the flow feedforward (1: full, 0: pure PID).
        integral_limit_m_s: bound on the integral of the error [m s].
        anti_windup: back-calculation gain (0: off).
        name: the registry name.
    """

    _state_dtype = PID_STATE_DTYPE

    def __init__(
        self,
        env: Any,
        *,
        kp: float = 1.5e4,
        ki: float = 1.0e7,
        kd: float = 100.0,
        feedforward: float = 1.0,
        integral_limit_m_s: float = 1e-4,
        anti_windup: float = 1.0,
        name: str = "pid",
    ) -> None:
        super().__init__(env)
        self.name = name
        self.options = {
            "kp": _finite("kp", kp, nonnegative=True),
            "ki": _finite("ki", ki, nonnegative=True),
            "kd": _finite("kd", kd, nonnegative=True),
            "feedforward": _finite("feedforward", feedforward, nonnegative=True),
            "integral_limit_m_s": _finite("integral_limit_m_s", integral_limit_m_s, positive=True),
            "anti_windup": _finite("anti_windup", anti_windup, nonnegative=True),
        }
        o = self.options
        prm = np.zeros(1, dtype=PID_PARAMS_DTYPE)
        prm[0] = (
            o["kp"],
            o["ki"],
            o["kd"],
            o["feedforward"],
            self.dt,
            self.u_max,
            o["integral_limit_m_s"],
            o["anti_windup"],
        )
        self._prm = prm

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:
        _pid_kernel(
            obs.shape[0],
            obs,
            self._state,
            reset,
            self._prm,
            self._scale,
            self._shift,
            self._plant,
            self._sig0,
            self._act,
        )
