"""Model-predictive control on the symbolic plant: ``mpc`` (observation-based) and ``oracle`` (privileged).

``mpc`` (:class:`MPCController`) knows the nominal plant (:class:`~exo_gym.params.PlantParams`
of the env's configuration) and, on the realistic tiers, the tier's datasheet ranges
(:class:`~exo_gym.tiers.TierConfig`): it models the chain and the wearer at the ranges'
nominal values (:func:`nominal_design`), never at the episode's draw. Each control period:

1. an extended Kalman filter on the symbolic model (:mod:`exo_gym.symbolic`) advances
   the estimate with the last command and corrects it with the sensed position and the
   two pressures; its state is the model's (rod position and velocity, pressures, spool
   opening, the buffer of delayed commands) augmented with a lumped force on the rod and
   the actuator faults ``h`` and ``delta`` as random walks, so it *estimates* the faults.
   An innovation beyond ``gate_sigma`` standard deviations is not used (a sensor fault);
2. a linear time-varying MPC: the model is rolled out over ``horizon`` periods from the
   estimate with the previous solution shifted by one period, and linearised along that
   predicted trajectory (the exact Jacobian of the predicted positions with respect to the
   future commands, through the command delay and the valve lag); the condensed QP
   minimises the tracking error, the commands and their changes, with the input bounds
   and ``|e| <= k_c`` as a soft constraint (one slack, quadratic and linear penalties);
3. the QP is solved with daqp (dense active set), warm-started from the previous active
   solution; the CasADi functions are built once per controller.

``oracle`` (:class:`OracleMPC`) is the same MPC given the episode's true parameters, true
state (including the spool and the true delay buffer) and true fault values, read from the
env's records: it is **privileged** (``privileged = True``) and only a bound.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from typing import Any

import numpy as np

from baselines._base import BatchController, _finite, exo_env
from exo_gym.params import ActuationParams, LimbParams

__all__ = ["MPCController", "OracleMPC", "nominal_design", "nominal_plant"]


def _mid(r: tuple[float, float]) -> float:
    return 0.5 * (float(r[0]) + float(r[1]))


def nominal_design(config: Any) -> tuple[ActuationParams, LimbParams]:
    """The chain and wearer the MPC models: the tier's datasheet ranges at their nominal values.

    On a v1 tier the wearer also has the midpoint stretch reflex (gain, threshold, time
    constant); the voluntary resistance, whose window a controller cannot know, is left to
    the estimator's lumped force.

    The delay is the range's upper end (measured on realistic seeds 1000-1001: a model delay of 2
    periods against true delays of 2 and 1 gave 0.036 and 0.089 mm RMS; a model delay of 1 lost
    the seed with the longer delay), the valve lag and slew limit the midpoints, the dead band the lower end (as ``blf-chain``: an inverse wider than the
    true band limit-cycles), the wearer the midpoint wearer. The identity for the ideal tiers.
    """
    tc = getattr(config, "tier_config", None)
    if tc is None:
        return ActuationParams(), LimbParams()
    act = ActuationParams(
        valve_tau_s=_mid(tc.valve_tau_s),
        valve_rate_limit_fs_per_s=_mid(tc.valve_rate_limit_fs_per_s),
        valve_deadband_frac=float(tc.valve_deadband_frac[0]),
        input_delay_steps=int(tc.input_delay_steps[1]),
    )
    shank = _mid(tc.limb_length_fraction) * _mid(tc.body_height_m)
    mass = _mid(tc.limb_mass_fraction) * _mid(tc.body_mass_kg)
    limb = LimbParams(
        mass_kg=mass,
        com_distance_m=_mid(tc.limb_com_fraction) * shank,
        inertia_kg_m2=mass * (_mid(tc.limb_gyration_fraction) * shank) ** 2,
        damping_nm_s_per_rad=_mid(tc.knee_damping_nm_s_per_rad),
        passive_scale=_mid(tc.passive_scale),
        hip_flexion_deg=_mid(tc.hip_flexion_deg),
    )
    if getattr(config, "is_v1", False):
        limb = dataclasses.replace(
            limb,
            reflex_gain_nm_s_per_rad=_mid(tc.reflex_gain_nm_s_per_rad),
            reflex_threshold_rad_s=_mid(tc.reflex_threshold_rad_s),
            reflex_tau_s=_mid(tc.reflex_tau_s),
        )
    return act, limb


def nominal_plant(config: Any) -> Any:
    """The plant the MPC models: the configuration's, with a v1 tier's hydraulics and seals at their midpoints.

    :func:`baselines.controllers.nominal_hydraulics` (supply and tank pressure, flow factor,
    oil, air, hoses) plus the seal friction's midpoints (Coulomb force, breakaway ratio and
    velocity). The configuration's nominal plant off v1.
    """
    from baselines.controllers import nominal_hydraulics

    plant = nominal_hydraulics(config)
    if plant is None:
        return config.plant
    tc = config.tier_config
    fc = _mid(tc.coulomb_friction_n)
    return dataclasses.replace(
        plant,
        coulomb_friction_n=fc,
        breakaway_friction_n=fc * _mid(tc.breakaway_ratio),
        breakaway_velocity_m_s=_mid(tc.breakaway_velocity_m_s),
    )


def solve_soft_band_qp(
    H: np.ndarray, f: np.ndarray, Gr: np.ndarray, e0r: np.ndarray, margin: float, a_bar: np.ndarray, times: list
) -> np.ndarray:
    """The condensed QP of the MPC and the safety filter, solved by daqp from the shifted plan ``a_bar``.

    Variables (a_1..a_n, s): inputs in [-1, 1] and one slack s in [0, 1e3]; the predicted
    errors ``e0r + Gr a`` (in units of k_c, at the constrained steps) kept within
    ``+-(margin + s)``. Returns the solution, or ``(clip(a_bar), 0)`` where daqp finds none
    (the solve time is appended to ``times``).
    """
    n, m = a_bar.size, e0r.size
    A = np.zeros((2 * m, n + 1))
    A[:m, :n] = Gr
    A[:m, n] = -1.0
    A[m:, :n] = Gr
    A[m:, n] = 1.0
    bu = np.concatenate([np.ones(n), [1e3], margin - e0r, np.full(m, 1e30)])
    bl = np.concatenate([-np.ones(n), [0.0], np.full(m, -1e30), -margin - e0r])
    start = np.append(np.clip(a_bar, -1.0, 1.0), 0.0)
    return _daqp(H, f, A, bu, bl, np.zeros(n + 1 + 2 * m, dtype=np.int32), start, times)


def _daqp(
    H: np.ndarray, f: np.ndarray, A: np.ndarray, bu: np.ndarray, bl: np.ndarray, sense: np.ndarray,
    start: np.ndarray, times: list,
) -> np.ndarray:  # fmt: skip
    """Solve the QP of :func:`solve_soft_band_qp` with daqp from ``start`` (``start`` where daqp finds no solution)."""
    import daqp

    tic = time.perf_counter()
    sol, _, flag, _ = daqp.solve(H, f, A, bu, bl, sense, primal_start=start)
    times.append(time.perf_counter() - tic)
    return start if flag < 1 or not _all_finite(sol) else sol


def _all_finite(x: np.ndarray) -> bool:
    """``np.all(np.isfinite(x))``, cheaper where it holds: a finite sum has only finite terms."""
    return math.isfinite(x.sum()) or bool(np.isfinite(x).all())


def _clip_unit(x: np.ndarray) -> np.ndarray:
    """``np.clip(x, -1, 1)`` of a finite array, without clip's Python wrapper."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


#: C compiler flags of the compiled functions: -O2 without fast-math (IEEE arithmetic in the
#: order CasADi writes it, no FMA contraction), so the results are those of CasADi's virtual
#: machine bit for bit (tested); -fno-math-errno only lets sqrt compile to one instruction.
_CFLAGS = ("-O2", "-fno-math-errno", "-ffp-contract=off", "-fPIC", "-shared")


def _compile(name: str, functions: list) -> dict[str, Any]:
    """``functions`` generated to one C file, compiled once and loaded: ``{name: casadi.Function}``.

    The library is cached in the temporary directory under the hash of its source and the
    compiler flags (a second process, or a second controller of the same model, loads it
    instead of compiling again: about 20 s per model at -O2); nothing is written to the
    working directory.
    """
    import casadi as ca

    cg = ca.CodeGenerator(name + ".c", {"with_header": False})
    for f in functions:
        cg.add(f)
    src = cg.dump()
    cc = shutil.which("cc") or shutil.which("gcc") or "cc"
    key = hashlib.sha256("\n".join([src, cc, *_CFLAGS, ca.__version__]).encode()).hexdigest()[:20]
    lib = os.path.join(tempfile.gettempdir(), f"exo_gym_{name}_{key}.so")
    if not os.path.isfile(lib):
        with tempfile.TemporaryDirectory(prefix="exo_gym_mpc_") as tmp:
            c_file = os.path.join(tmp, name + ".c")
            with open(c_file, "w") as fh:
                fh.write(src)
            out = os.path.join(tmp, name + ".so")
            subprocess.run([cc, *_CFLAGS, c_file, "-o", out, "-lm"], check=True, capture_output=True)
            os.replace(out, lib)  # atomic: a concurrent process loads either no library or a whole one
    return {f.name(): ca.external(f.name(), lib) for f in functions}


class _Compiled:
    """A compiled CasADi function called through its buffers (``Function.buffer()``).

    A ``casadi.Function`` called with numpy arrays costs about 80-250 us of conversion on this
    class of machine, and CasADi's virtual machine about 25 ns per instruction; compiled and
    called through its buffers, the call costs what the C code costs. Outputs are dense,
    column-major; the returned arrays are reused by the next call.
    """

    def __init__(self, fun: Any) -> None:
        self.fun = fun
        self._buf, self._eval = self.fun.buffer()
        self._args = [np.zeros(self.fun.nnz_in(i)) for i in range(self.fun.n_in())]
        self._res = [np.zeros(self.fun.nnz_out(i)) for i in range(self.fun.n_out())]
        self._shapes = [self.fun.size_out(i) for i in range(self.fun.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))
        self._views = [
            r.reshape(sh, order="F") if sh[1] > 1 else r for r, sh in zip(self._res, self._shapes, strict=True)
        ]

    def __call__(self, *args: Any) -> list[np.ndarray]:
        for dst, a in zip(self._args, args, strict=True):
            dst[:] = a
        self._eval()
        return self._views


_CACHE: dict[tuple, _Functions] = {}


def _functions(config: Any, chain: bool, delay: int, v1: bool = False) -> _Functions:
    """The compiled functions of one model structure, built once per process."""
    key = (repr(config), chain, delay, v1)
    if key not in _CACHE:
        _CACHE[key] = _Functions(config, chain, delay, v1)
    return _CACHE[key]


class _Functions:
    """The model's period in scaled, augmented coordinates with its Jacobians (built once, compiled)."""

    def __init__(self, config: Any, chain: bool, delay: int, v1: bool = False) -> None:
        import casadi as ca

        from exo_gym.symbolic import SymbolicModel

        m = SymbolicModel(config, chain=chain, input_delay_steps=delay, v1=v1)
        self.model = m
        self.dt = m.dt
        nx, n_p = m.nx, m.n_p
        at = {n: i for i, n in enumerate(m.param_names)}
        self.i_force, self.i_h, self.i_delta = at["sig.fe_n[0]"], at["fault.h"], at["fault.delta"]
        # scaled coordinates: mm, cm/s, MPa, valve units / 100, the reflex in rad/s; force / 10 N, h, delta / 10
        sx = [1e-3, 1e-2, 1e6, 1e6] + ([100.0] * (1 + delay) if chain else []) + ([1.0] if v1 else [])
        self.sx = np.array(sx)
        self.sz = np.array(sx + [10.0, 1.0, 10.0])
        nz = nx + 3
        z = ca.SX.sym("z", nz)
        u = ca.SX.sym("u")
        t0 = ca.SX.sym("t0")
        p = ca.SX.sym("p", n_p)
        x = z[:nx] * self.sx
        pe = [p[j] for j in range(n_p)]
        pe[self.i_force], pe[self.i_h], pe[self.i_delta] = z[nx] * 10.0, z[nx + 1], z[nx + 2] * 10.0
        pe = ca.vertcat(*pe)
        xn = m.F(x, u, t0, pe)[0]
        zn = ca.vertcat(xn / self.sx, z[nx:])
        J, Bu = ca.jacobian(zn, z), ca.jacobian(zn, u)
        d = ca.densify
        #: (z_next, dz_next/dz, dz_next/du) as an SX function: the EKF's transition and the MPC's linearisation
        self.step_sx = ca.Function("exo_mpc_step", [z, u, t0, p], [d(zn), d(J), d(Bu)])
        #: the same, with the Jacobians' rows and columns of the plant and command states only (the
        #: random walks' columns multiply zeros in the rollout); the same expressions, pruned
        self.step_x_sx = ca.Function("exo_mpc_step_x", [z, u, t0, p], [d(zn), d(J[:nx, :nx]), d(Bu[:nx])])
        self.tag = hashlib.sha256(repr((repr(config), chain, delay, v1)).encode()).hexdigest()[:12]
        self.accel = _Compiled(ca.Function("exo_mpc_accel", [z, t0, p], [d(m.f(x, 0.0, t0, pe)[1])]))
        self.nx, self.nz = nx, nz
        self._rollouts: dict[tuple[int, float], _Compiled] = {}
        self._qps: dict[tuple, _Compiled] = {}
        self._ekf: _Compiled | None = None

    @property
    def step(self) -> _Compiled:
        """:attr:`step_sx` compiled (on first use)."""
        if getattr(self, "_step", None) is None:
            self._step = _Compiled(_compile(f"mpc_step_{self.tag}", [self.step_sx])["exo_mpc_step"])
        return self._step

    def ekf_graph(self) -> Any:
        """One period of the extended Kalman filter, ``(z, u, p, P, q, r, y, allow, g2) -> (z+, P+, used)``.

        Prediction through :attr:`step_sx` (``P = A P A' + diag(q)``), then the correction with
        the sensed position and pressures ``y`` (scaled as ``z``; measurement noise variances
        ``r``): channel ``j`` is not used when its innovation exceeds ``sqrt(g2)`` standard
        deviations and ``allow[j]`` is 1. The unused channels' rows of the measurement matrix are
        zero (so their gains are zero); Joseph form; ``h`` kept in [0.2, 1].
        """
        import casadi as ca

        nz, nx = self.nz, self.nx
        z, u, p = ca.SX.sym("z", nz), ca.SX.sym("u"), ca.SX.sym("p", self.model.n_p)
        Pv, q, r = ca.SX.sym("P", nz * nz), ca.SX.sym("q", nz), ca.SX.sym("r", 3)
        y, allow, g2 = ca.SX.sym("y", 3), ca.SX.sym("allow", 3), ca.SX.sym("g2")
        zn, A, _ = self.step_sx(z, u, 0.0, p)
        P = ca.mtimes(ca.mtimes(A, ca.reshape(Pv, nz, nz)), A.T) + ca.diag(q)
        idx = (0, 2, 3)
        innov = y - ca.vertcat(*[zn[i] for i in idx])
        w = ca.vertcat(
            *[
                ca.if_else(ca.logic_and(innov[j] ** 2 > g2 * (P[idx[j], idx[j]] + r[j]), allow[j] != 0), 0.0, 1.0)
                for j in range(3)
            ]
        )
        Hm = np.zeros((3, nz))
        Hm[0, 0] = Hm[1, 2] = Hm[2, 3] = 1.0
        H = ca.mtimes(ca.diag(w), ca.DM(Hm))
        Rw = ca.diag(w * r)
        S = ca.mtimes(ca.mtimes(H, P), H.T) + Rw + ca.diag(1.0 - w)
        K = ca.solve(S, ca.mtimes(H, P)).T
        zc = zn + ca.mtimes(K, w * innov)
        IKH = ca.DM.eye(nz) - ca.mtimes(K, H)
        Pc = ca.mtimes(ca.mtimes(IKH, P), IKH.T) + ca.mtimes(ca.mtimes(K, Rw), K.T)
        h = zc[nx + 1]
        h = ca.if_else(0.2 > h, 0.2, h)  # max(h, 0.2) and min(., 1.0) as Python's (a NaN stays NaN)
        h = ca.if_else(1.0 < h, 1.0, h)
        zc = ca.vertcat(zc[: nx + 1], h, zc[nx + 2 :])
        d = ca.densify
        return ca.Function("exo_mpc_ekf", [z, u, p, Pv, q, r, y, allow, g2], [d(zc), d(ca.vec(Pc)), d(w)])

    @property
    def ekf(self) -> _Compiled:
        """:meth:`ekf_graph` compiled (on first use)."""
        if self._ekf is None:
            self._ekf = _Compiled(_compile(f"mpc_ekf_{self.tag}", [self.ekf_graph()])["exo_mpc_ekf"])
        return self._ekf

    def rollout_graph(self, horizon: int, u_max: float, reference: bool = False) -> Any:
        """``(z0, a_bar, t0, p) -> (positions [m], their Jacobian in the actions, velocities [m/s], theirs)``.

        The model is rolled out under ``a_bar`` (actions, ``u_c = u_max a``) and linearised
        along that predicted trajectory: ``G[j, i] = dy_{j+1} / da_i`` through the chain rule
        of the periods' Jacobians, ``M_{j+1} = A_j M_j + B_j E_j`` (an MX graph over the period).
        The sensitivities of the random walks (force, h, delta) to the actions are zero, so the
        product runs over the plant and command states only; ``reference=True`` builds it over
        the whole augmented state (the same numbers, but for the sign of exact zeros).
        """
        import casadi as ca

        n = int(horizon)
        nr = self.nz if reference else self.nx
        step = self.step_sx if reference else self.step_x_sx
        z0 = ca.MX.sym("z0", self.nz)
        a = ca.MX.sym("a", n)
        t0 = ca.MX.sym("t0")
        p = ca.MX.sym("p", self.model.n_p)
        z, M = z0, ca.MX(nr, n)
        ys, rows, vs, vrows = [], [], [], []
        for j in range(n):
            zn, A, B = step(z, u_max * a[j], t0 + j * self.dt, p)
            E = np.zeros((1, n))
            E[0, j] = u_max
            M = ca.mtimes(A, M) + ca.mtimes(B, ca.DM(E))
            ys.append(zn[0] * self.sx[0])
            rows.append(M[0, :] * self.sx[0])
            vs.append(zn[1] * self.sx[1])
            vrows.append(M[1, :] * self.sx[1])
            z = zn
        outs = [ca.densify(o) for o in (ca.vertcat(*ys), ca.vertcat(*rows), ca.vertcat(*vs), ca.vertcat(*vrows))]
        return ca.Function("exo_mpc_rollout", [z0, a, t0, p], outs)

    def rollout(self, horizon: int, u_max: float) -> _Compiled:
        """:meth:`rollout_graph`, compiled to C (with the period's code) once per horizon and input scale."""
        key = (int(horizon), float(u_max))
        if key not in self._rollouts:
            f = self.rollout_graph(horizon, u_max)
            lib = _compile(f"mpc_rollout_{self.tag}_{key[0]}", [f])
            self._rollouts[key] = _Compiled(lib["exo_mpc_rollout"])
        return self._rollouts[key]

    def qp(self, horizon: int, u_max: float, weights: tuple, rows: np.ndarray) -> _Compiled:
        """The MPC's condensed QP in daqp's form, compiled: :meth:`rollout_graph` and the cost on it.

        ``(z0, a_bar, t0, p, c, u_last) -> (H, f, A', bu, bl, start)`` with ``c`` = the
        reference's position, velocity and acceleration now, ``weights`` = ``(k_c, w_v, w_slack,
        w_slack_linear, w_rate, Hu)`` (:class:`MPCController`) and ``rows`` the constrained
        periods; the constraints as :func:`solve_soft_band_qp` builds them (``A'``: the
        constraint matrix transposed, i.e. row-major).
        """
        kc, wv, w_slack, w_lin, w_rate, Hu = weights
        key = (int(horizon), float(u_max), kc, wv, w_slack, w_lin, w_rate, Hu.tobytes(), rows.tobytes())
        if key not in self._qps:
            import casadi as ca

            n = int(horizon)
            roll = self.rollout_graph(n, u_max)
            z0, ab, t0 = ca.MX.sym("z0", self.nz), ca.MX.sym("a", n), ca.MX.sym("t0")
            p, c, u_last = ca.MX.sym("p", self.model.n_p), ca.MX.sym("c", 3), ca.MX.sym("u_last")
            ys, G, vs, Gv = roll(z0, ab, t0, p)
            tk = ca.DM(self.dt * np.arange(1, n + 1))
            ref = c[0] + c[1] * tk + 0.5 * c[2] * tk * tk
            vref = c[1] + c[2] * tk
            Gs = G / kc
            e0 = (ys - ref - ca.mtimes(G, ab)) / kc
            Gvs = Gv * wv
            ev0 = (vs - vref - ca.mtimes(Gv, ab)) * wv
            Hn = 2.0 * (ca.mtimes(Gs.T, Gs) + ca.mtimes(Gvs.T, Gvs)) + ca.DM(Hu)
            H = ca.blockcat([[Hn, ca.DM.zeros(n, 1)], [ca.DM.zeros(1, n), ca.DM(2.0 * w_slack)]])
            fn = 2.0 * (ca.mtimes(Gs.T, e0) + ca.mtimes(Gvs.T, ev0))
            fn = ca.vertcat(fn[0] - 2.0 * w_rate * u_last, fn[1:], w_lin)
            idx = [int(i) for i in rows]
            m = len(idx)
            Gr, e0r = Gs[idx, :], e0[idx]
            A = ca.vertcat(ca.horzcat(Gr, -ca.DM.ones(m, 1)), ca.horzcat(Gr, ca.DM.ones(m, 1)))
            bu = ca.vertcat(ca.DM.ones(n), 1e3, 1.0 - e0r, ca.DM.ones(m) * 1e30)
            bl = ca.vertcat(-ca.DM.ones(n), 0.0, -ca.DM.ones(m) * 1e30, -1.0 - e0r)
            start = ca.vertcat(ca.fmin(ca.fmax(ab, -1.0), 1.0), 0.0)
            d = ca.densify
            f = ca.Function("exo_mpc_qp", [z0, ab, t0, p, c, u_last], [d(H), d(fn), d(A.T), d(bu), d(bl), d(start)])
            lib = _compile(f"mpc_qp_{self.tag}_{hashlib.sha256(repr(key).encode()).hexdigest()[:8]}", [f])
            self._qps[key] = _Compiled(lib["exo_mpc_qp"])
        return self._qps[key]


class MPCController(BatchController):
    """EKF + linear time-varying MPC on the symbolic model, nominal knowledge only (module docstring).

    Args:
        env: the env to control.
        horizon: prediction horizon [control periods] (default 20: 10 ms).
        w_input: weight of the squared action (a = u_c / u_max) against ``(e / k_c)^2``.
        w_rate: weight of the squared change of the action between periods.
        w_velocity, velocity_bandwidth_rad_s: weight of the squared velocity error measured in units of
            ``k_c * velocity_bandwidth_rad_s`` (damps the lightly damped load the short horizon cannot see).
        w_slack: quadratic weight of the bound's slack (in units of k_c).
        w_slack_linear: linear weight of the slack (an exact penalty while the bound can be held).
        constraint_from: first predicted period carrying the soft bound (the earlier ones
            cannot be influenced through the delay and lag); default: model delay + 2.
        q_force_n, q_h, q_delta: random-walk standard deviations per period of the lumped force [N],
            of h and of delta [valve units]; default 2, 0.01, 0.2 on the ideal tiers, 0.5, 0.002, 0.05
            on the realistic ones.
        q_pressure_pa, q_velocity_m_s, q_position_m: process noise per period of the plant states.
        gate_sigma: innovations beyond this many standard deviations are not used (a sensor fault);
            after ``gate_reset_steps`` consecutive rejections a channel is used again.
        model_delay_steps: the command delay of the model [periods] (default: :func:`nominal_design`'s).
        name: registry name.
    """

    privileged = False
    _state_dtype = np.dtype([("init", float)])

    def __init__(
        self,
        env: Any,
        *,
        horizon: int = 20,
        w_input: float = 1e-3,
        w_rate: float = 0.3,
        w_velocity: float = 1.0,
        velocity_bandwidth_rad_s: float = 100.0,
        w_slack: float = 100.0,
        w_slack_linear: float = 10.0,
        constraint_from: int | None = None,
        q_force_n: float | None = None,
        q_h: float | None = None,
        q_delta: float | None = None,
        q_pressure_pa: float = 1e4,
        q_velocity_m_s: float = 1e-4,
        q_position_m: float = 1e-7,
        gate_sigma: float = 6.0,
        gate_reset_steps: int = 40,
        model_delay_steps: int | None = None,
        name: str = "mpc",
    ) -> None:
        super().__init__(env)
        self.name = name
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or not 2 <= horizon <= 200:
            raise ValueError(f"horizon must be an integer in 2..200, got {horizon!r}")
        self.horizon = int(horizon)
        self.options = {
            "w_input": _finite("w_input", w_input, nonnegative=True),
            "w_rate": _finite("w_rate", w_rate, nonnegative=True),
            "w_slack": _finite("w_slack", w_slack, positive=True),
            "w_slack_linear": _finite("w_slack_linear", w_slack_linear, nonnegative=True),
            "gate_sigma": _finite("gate_sigma", gate_sigma, positive=True),
        }
        self.gate_reset_steps = int(gate_reset_steps)
        #: velocity error weight: (v - v_ref) counts as much as a position error of v / omega_v
        self._w_vel = math.sqrt(_finite("w_velocity", w_velocity, nonnegative=True)) / (
            self.k_c * _finite("velocity_bandwidth_rad_s", velocity_bandwidth_rad_s, positive=True)
        )
        self.chain = self.config.tier_config is not None
        # the estimator's random walks: fast on the ideal tiers, slower on the chain, whose unmodelled
        # delay and lag it would otherwise read as faults (realistic seed 1000: q_h 0.01 ran h to 0.05)
        fast = {"q_force_n": 2.0, "q_h": 0.01, "q_delta": 0.2}
        slow = {"q_force_n": 0.5, "q_h": 0.002, "q_delta": 0.05}
        walks = slow if self.chain else fast
        q_force_n = walks["q_force_n"] if q_force_n is None else q_force_n
        q_h = walks["q_h"] if q_h is None else q_h
        q_delta = walks["q_delta"] if q_delta is None else q_delta
        self.act_nom, self.limb_nom = nominal_design(self.config)
        if model_delay_steps is not None:
            self.act_nom = dataclasses.replace(self.act_nom, input_delay_steps=int(model_delay_steps))
        self.chain = self.config.tier_config is not None
        self.v1 = bool(getattr(self.config, "is_v1", False))
        self.delay = int(self.act_nom.input_delay_steps)
        self._fn = _functions(self.config, self.chain, self.delay, self.v1)
        m = self._fn.model
        # the dead band is inverted on the output (its flat zone would give the linearisation a zero gain)
        self._db_comp = self.act_nom.valve_deadband_frac * self.u_max
        self._i_db = m.param_names.index("act.valve_deadband_frac")
        self._p_nom = m.nominal_params(
            dataclasses.replace(self.act_nom, valve_deadband_frac=0.0), self.limb_nom, plant=nominal_plant(self.config)
        )
        self.constraint_from = self.delay + 2 if constraint_from is None else int(constraint_from)
        tc = self.config.tier_config
        nx, nz = self._fn.nx, self._fn.nz
        sz = self._fn.sz
        q = np.zeros(nz)
        q[:4] = [q_position_m, q_velocity_m_s, q_pressure_pa, q_pressure_pa]
        if self.chain:
            q[4] = 1.0  # the spool: lag and dead band differ from the nominal ones
            q[5 : 5 + self.delay] = 1e-6  # the buffer holds the controller's own past commands
        if self.v1:
            q[nx - 1] = 0.05  # the reflex [rad/s]: the wearer's gain and threshold differ from the nominal ones
        q[nx:] = [q_force_n, q_h, q_delta]
        self._Q = np.diag((q / sz) ** 2)
        if tc is None:
            sy, sp = 1e-6, 1e3
        else:
            sy = tc.position_noise_m[1] + tc.position_resolution_m[1] / math.sqrt(12.0)
            sp = tc.pressure_noise_pa[1]
        self._R = np.diag([(sy / sz[0]) ** 2, (sp / sz[2]) ** 2, (sp / sz[3]) ** 2])
        self._Hm = np.zeros((3, nz))
        self._Hm[0, 0] = self._Hm[1, 2] = self._Hm[2, 3] = 1.0
        p0 = np.zeros(nz)
        p0[:4] = [5e-6, 0.01, 2e5, 2e5]
        if self.chain:
            p0[4] = 20.0
            p0[5 : 5 + self.delay] = 1e-3
        if self.v1:
            p0[nx - 1] = 0.1
        p0[nx:] = [50.0, 0.05, 2.0]
        self._P0 = np.diag((p0 / sz) ** 2)
        # the condensed QP's constant parts
        n = self.horizon
        D = np.eye(n) - np.eye(n, k=-1)
        self._D = D
        self._Hu = 2.0 * (self.options["w_input"] * np.eye(n) + self.options["w_rate"] * D.T @ D)
        self._rows = np.arange(self.constraint_from - 1, n) if self.constraint_from <= n else np.arange(n - 1, n)
        self._tk = self.dt * np.arange(1, n + 1)
        o = self.options
        #: the compiled EKF's and QP's constant inputs
        self._qd, self._rd, self._g2 = np.diag(self._Q).copy(), np.diag(self._R).copy(), o["gate_sigma"] ** 2
        self._meas_scale = tuple(float(v) for v in sz[[0, 2, 3]])
        self._meas, self._allow = np.zeros(3), np.zeros(3)
        self._weights = (self.k_c, self._w_vel, o["w_slack"], o["w_slack_linear"], o["w_rate"], self._Hu)
        self._sense = np.zeros(n + 1 + 2 * self._rows.size, dtype=np.int32)
        self._qp: dict[int, _Compiled] = {}
        self.solve_times_s: list[float] = []
        self.step_times_s: list[float] = []
        #: times the estimator diverged and was started again from the measurement (all envs)
        self.estimator_resets = 0
        self._rows_state: list[dict[str, Any]] = []
        self._active: np.ndarray | None = None

    # -- per-env state ------------------------------------------------------------------------------
    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._rows_state = [{} for _ in range(n)]
        self._active = None

    def reset(self, n_envs: int | None = None) -> None:
        """Reset every env's estimate and plan (optionally for a new batch size); every env active again."""
        super().reset(n_envs)
        self._active = None

    def set_active(self, rows: np.ndarray | None) -> None:
        """From the next call on, compute only the envs where ``rows`` ((N,) bool) is True; None: all.

        The batched evaluation calls it when episodes end (:func:`baselines.evaluation.run_batch`):
        a finished env's action is discarded, and this controller costs about a millisecond per env
        and period in Python. An inactive env's action is 0 and its estimate and plan stay as they
        were; a batch of another size makes every env active again.
        """
        self._active = None if rows is None else np.asarray(rows, dtype=np.bool_).reshape(-1).copy()

    def _active_rows(self, n: int) -> Any:
        """The envs to compute in a call over ``n`` observations (:meth:`set_active`); the others' actions set to 0."""
        act = getattr(self, "_active", None)
        if act is None or act.shape[0] != n:
            return range(n)
        self._act[~act] = 0.0
        return np.flatnonzero(act).tolist()

    def _begin(self, r: dict[str, Any], si: np.ndarray) -> None:
        fn = self._fn
        nx = fn.nx
        x = np.zeros(nx)
        x[:4] = si[:4]
        z = np.zeros(fn.nz)
        z[:nx] = x / fn.sx
        z[nx + 1] = 1.0
        # the lumped force that balances the sensed pressures against the reference's acceleration
        a0 = float(fn.accel(z, 0.0, self._p_nom)[0][0])
        z1 = z.copy()
        z1[nx] = 0.1
        a1 = float(fn.accel(z1, 0.0, self._p_nom)[0][0])
        if a0 != a1:
            z[nx] = 0.1 * (a0 - si[6]) / (a0 - a1)
        r.update(
            z=z,
            P=np.asfortranarray(self._P0).copy(order="F"),
            a=np.zeros(self.horizon),
            u_last=0.0,
            k=0,
            gated=np.zeros(3, dtype=int),
        )

    def _ekf(self, r: dict[str, Any], si: np.ndarray) -> None:
        fn = self._fn
        g = r["gated"]
        allow = self._allow
        for j in range(3):
            allow[j] = 1.0 if g[j] < self.gate_reset_steps else 0.0
        ms = self._meas_scale
        meas = self._meas
        meas[0], meas[1], meas[2] = si[0] / ms[0], si[2] / ms[1], si[3] / ms[2]
        P = r["P"].reshape(-1, order="F")
        z, Pv, used = fn.ekf(
            r["z"], self.u_max * r["u_last"], self._p_nom, P, self._qd, self._rd, meas, allow, self._g2
        )
        for j in range(3):
            g[j] = 0 if used[j] != 0.0 else g[j] + 1
        r["z"], r["P"] = z.copy(), Pv.reshape((fn.nz, fn.nz), order="F").copy(order="F")

    def _solve(
        self, r: dict[str, Any], fn: _Functions, z0: np.ndarray, p: np.ndarray, t0: float, si: np.ndarray
    ) -> float:
        n = self.horizon
        a_bar = np.empty(n)
        a_bar[:-1] = r["a"][1:]
        a_bar[-1] = r["a"][-1]
        qp = self._qp.get(id(fn))
        if qp is None:
            qp = self._qp[id(fn)] = fn.qp(n, self.u_max, self._weights, self._rows)
        H, f, At, bu, bl, start = qp(z0, a_bar, t0, p, si[4:7], r["u_last"])
        sol = _daqp(H.T, f, At.T, bu, bl, self._sense, start, self.solve_times_s)
        a = _clip_unit(sol[:n])
        r["a"] = a
        return float(a[0])

    def _step_env(self, i: int, si: np.ndarray, first: bool) -> float:
        r = self._rows_state[i]
        if first or not r:
            self._begin(r, si)
        else:
            self._ekf(r, si)
            if not (_all_finite(r["z"]) and _all_finite(r["P"])):
                # the estimate diverged (the nominal model far from the episode's plant): start the
                # filter again from this period's measurement, keeping the plan; counted
                a_prev, u_prev, k = r["a"], r["u_last"], r["k"]
                self._begin(r, si)
                r["a"], r["u_last"], r["k"] = a_prev, u_prev, k
                self.estimator_resets += 1
        a = self._solve(r, self._fn, r["z"], self._p_nom, 0.0, si)
        r["u_last"] = a
        r["k"] += 1
        return self._compensate(a, r["z"][self._fn.nx + 1], self._db_comp)

    def _compensate(self, a: float, h: float, width: float) -> float:
        """The dead-band inverse: the command moved out by the band's width (over the effectiveness h)."""
        if width <= 0.0 or a == 0.0:
            return a
        return min(max(float(a + math.copysign(width / (max(h, 0.2) * self.u_max), a)), -1.0), 1.0)  # np.clip's result

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:
        si_all = obs.astype(np.float64) * self._scale + self._shift
        for i in self._active_rows(obs.shape[0]):
            tic = time.perf_counter()
            self._act[i] = self._step_env(i, si_all[i], bool(reset[i]))
            self.step_times_s.append(time.perf_counter() - tic)

    # -- what the estimator believes --------------------------------------------------------------
    def estimates(self, i: int = 0) -> dict[str, float]:
        """Env ``i``'s current estimates: position [m], velocity [m/s], lumped force [N], h, delta [valve units]."""
        r = self._rows_state[i]
        fn = self._fn
        z = r["z"]
        return {
            "y_m": z[0] * fn.sx[0],
            "v_m_s": z[1] * fn.sx[1],
            "force_n": z[fn.nx] * 10.0,
            "h": z[fn.nx + 1],
            "delta": z[fn.nx + 2] * 10.0,
        }


class OracleMPC(MPCController):
    """Privileged: :class:`MPCController`'s MPC with the episode's true model, state and faults (a bound only).

    Reads, at every period, the true plant, chain, limb and disturbance signals, the true
    state with the spool opening and the true command buffer, and the period's true fault
    values from the env's records (``env.unwrapped._engine``); no estimator. The env is
    the one it controls (``evaluate`` builds it for the vector env it runs).
    """

    privileged = True

    def __init__(self, env: Any, **kw: Any) -> None:
        kw.setdefault("name", "oracle")
        super().__init__(env, **kw)
        self._env = exo_env(env)

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:
        if self._env._engine.n != obs.shape[0]:
            raise ValueError(
                f"the oracle reads the env it was built from ({self._env._engine.n} envs) and got {obs.shape[0]} "
                "observations: evaluate it in one batch (batch_size >= number of seeds)"
            )
        super()._run(obs, reset)

    def _step_env(self, i: int, si: np.ndarray, first: bool) -> float:
        r = self._rows_state[i]
        if first or not r:
            r.update(a=np.zeros(self.horizon), u_last=0.0)
        b = self._env._engine.b
        k = int(b.k[i])
        # the episode's draw is read once per episode (a new one: another episode counter or base
        # key, or the period count gone back), the leakage draws and fault values every period
        episode = (int(b.episodes[i]), int(b.base_keys[i]))
        if r.get("episode") != episode or k < r.get("k", -1):
            d = int(b.act[i]["input_delay_steps"]) if self.chain else 0
            r["fn"] = _functions(self.config, self.chain, d, self.v1)
            r["p_episode"] = r["fn"].model.params_from_env(self._env, i)
            r["episode"] = episode
        r["k"] = k
        fn = r["fn"]
        p = fn.model.params_from_env(self._env, i, episode=r["p_episode"])
        x0 = fn.model.state_from_env(self._env, i)
        z0 = np.concatenate([np.asarray(x0) / fn.sx, [p[fn.i_force] / 10.0, p[fn.i_h], p[fn.i_delta] / 10.0]])
        width = p[self._i_db] * self.u_max
        p[self._i_db] = 0.0
        a = self._solve(r, fn, z0, p, k * self.dt, si)
        r["u_last"] = a
        return self._compensate(a, p[fn.i_h], width)
