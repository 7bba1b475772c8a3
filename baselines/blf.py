"""The BLF controllers (``blf-ftc-paper``, ``blf-ftc``, ``blf``, ``blf-chain``): :class:`BLFController`.

The options and presets are in :mod:`baselines.controllers`; the compiled law is in
:mod:`baselines._blf_kernels`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines._base import BatchController, _finite
from baselines._blf_kernels import BLF_PARAMS_DTYPE, BLF_STATE_DTYPE, N_RBF, N_RBF_INPUTS, X3_MODES, _blf_kernel
from exo_gym.params import MAX_INPUT_DELAY_STEPS, PlantParams

__all__ = ["N_RBF", "N_RBF_INPUTS", "X3_MODES", "BLFController"]


def _delay_steps(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= MAX_INPUT_DELAY_STEPS:
        raise ValueError(f"chain_model_delay_steps must be an integer in 0..{MAX_INPUT_DELAY_STEPS}, got {value!r}")
    return int(value)


def _default_rbf_centres(nominal: Any, k_c_m: float) -> np.ndarray:
    """11 centres on the diagonal of the typical ranges of X = [x1, x2, e1, e2, mu2], SI."""
    lo = np.array([nominal.stroke_min_m, -0.3, -k_c_m, -0.01, -30.0])
    hi = np.array([nominal.stroke_max_m, 0.3, k_c_m, 0.01, 30.0])
    frac = np.linspace(0.0, 1.0, N_RBF)[:, None]
    return lo + frac * (hi - lo)


class BLFController(BatchController):
    """BLF backstepping with a nonlinear disturbance observer (Song & Yang 2023, Section 3).

    The signs are those of the model notes, section 3d; with ``u_c = eta_hat * gamma / g4``
    and the direction-dependent ``g4`` (model notes 3e). Lengths are converted to
    controller units by ``unit_scale`` (100: centimetres, as the paper's gains presumably
    were; 1: SI) before the law is applied, which matters because the barrier term
    ``e1 / (k_c^2 - e1^2)`` and the adaptive laws are not unit-invariant.

    Args:
        env: the env to control.
        k1: step-1 gain [1/s] (paper: 60).
        k2: step-2 gain [1/s] (paper: 20).
        k3: step-3 gain [1/s] (paper: 1.5).
        ko: bandwidth of the disturbance observer (25) [rad/s] (paper: 20).
        unit_scale: controller length units per metre (100 = cm; the paper's figures are in cm).
        x3_mode: ``"nn"`` (paper: RBF NN (35)-(36)) or ``"observer"`` (a disturbance observer
            on ``dx3/dt - g3 - g4 u_c``).
        x3_observer_bandwidth_rad_s: bandwidth of that observer (``x3_mode="observer"``).
        adaptive_gain: use the adaptive fault-tolerant gain eta_hat of (38); if False, eta = 1.
        epsilon: leakage of (38), ``d eta/dt = -e3 gamma - epsilon eta`` [1/s].
        eta0: eta_hat(0) (1: a healthy actuator, eta = 1/h).
        eta_bounds: projection of eta_hat onto this interval after every update
            (``(-inf, inf)`` for no projection).
        nn_gain: Xi = nn_gain * I (paper: 30).
        nn_leakage: lambda of (36) [1/s].
        rbf_centres_si: (11, 5) centres of the RBF nodes in SI units of X = [x1 m, x2 m/s,
            e1 m, e2 m/s, mu2 m/s^2]; default: the diagonal of typical ranges.
        rbf_widths_si: (5,) widths b_d of ``Omega_j = exp(-sum_d ((X_d - c_jd) / b_d)^2)``,
            SI; default: half the span of the centres in each input.
        mu1_dot: ``"observer"`` (paper: the observer estimates F = -g1 - g2 - mu1_dot) or
            ``"explicit"`` (mu1_dot computed from measured x2 and the reference, the observer
            estimates -g1 - g2 only).
        mu2_dot: ``"none"`` (paper: left to the NN) or ``"finite_difference"``.
        barrier_clip: |e1| / k_c is clipped to this value inside the barrier term (the BLF is
            undefined at the bound; the plant may cross it).
        chain_model_tau_s: nominal valve lag [s] of the x3 observer's model (0 with a zero
            delay and no dead-band compensation: the ideal chain of the paper).
        chain_model_delay_steps: nominal command delay [control periods] of that model.
        deadband_compensation: valve units added to |u_c| (inverse of a nominal dead band).
        limb_inertia_kg_m2: the nominal wearer's shank-and-foot inertia about the knee; the
            law then uses the rod's effective mass ``m + I / J(y)^2`` (0: no limb).
        state_observer_rad_s: bandwidth of a third-order observer of position, velocity and
            acceleration bias that replaces the sensed position and velocity (0: off).
        model_plant: the plant of the controller's model (default: the env's nominal plant);
            a chain-aware design passes the nominal v1 hydraulics of its tier's datasheet.
        pressure_lag_s: nominal time constant of the pressure transducers [s]; the law inverts
            that first-order lag on the sensed pressures (0: takes them as they are).
        name: the registry name reported by ``repr`` and the CLI.
    """

    _state_dtype = BLF_STATE_DTYPE

    def __init__(
        self,
        env: Any,
        *,
        k1: float = 60.0,
        k2: float = 20.0,
        k3: float = 1.5,
        ko: float = 20.0,
        unit_scale: float = 100.0,
        x3_mode: str = "nn",
        x3_observer_bandwidth_rad_s: float = 3000.0,
        adaptive_gain: bool = True,
        epsilon: float = 0.01,
        eta0: float = 1.0,
        eta_bounds: tuple[float, float] = (-math.inf, math.inf),
        nn_gain: float = 30.0,
        nn_leakage: float = 0.01,
        rbf_centres_si: np.ndarray | None = None,
        rbf_widths_si: np.ndarray | None = None,
        mu1_dot: str = "observer",
        mu2_dot: str = "none",
        barrier_clip: float = 0.999,
        chain_model_tau_s: float = 0.0,
        chain_model_delay_steps: int = 0,
        deadband_compensation: float = 0.0,
        limb_inertia_kg_m2: float = 0.0,
        state_observer_rad_s: float = 0.0,
        model_plant: PlantParams | None = None,
        pressure_lag_s: float = 0.0,
        name: str = "blf",
    ) -> None:
        super().__init__(env)
        if model_plant is not None:
            if not isinstance(model_plant, PlantParams):
                raise TypeError(f"model_plant must be a PlantParams, got {type(model_plant).__name__}")
            self.nominal = model_plant
            self._plant = model_plant.to_record().reshape(1)
        self.name = name
        if x3_mode not in X3_MODES:
            raise ValueError(f"x3_mode must be one of {X3_MODES}, got {x3_mode!r}")
        if mu1_dot not in ("observer", "explicit"):
            raise ValueError(f"mu1_dot must be 'observer' or 'explicit', got {mu1_dot!r}")
        if mu2_dot not in ("none", "finite_difference"):
            raise ValueError(f"mu2_dot must be 'none' or 'finite_difference', got {mu2_dot!r}")
        if not isinstance(adaptive_gain, bool):
            raise ValueError(f"adaptive_gain must be a bool, got {adaptive_gain!r}")
        s = _finite("unit_scale", unit_scale, positive=True)
        zmax = _finite("barrier_clip", barrier_clip, positive=True)
        if zmax >= 1.0:
            raise ValueError(f"barrier_clip must lie in (0, 1), got {barrier_clip!r}")
        lo_eta, hi_eta = (float(b) for b in eta_bounds)
        if not lo_eta < hi_eta:
            raise ValueError(f"eta_bounds must be an increasing pair, got {eta_bounds!r}")
        if rbf_centres_si is None:
            centres = _default_rbf_centres(self.nominal, self.k_c)
        else:
            centres = np.asarray(rbf_centres_si, dtype=float)
        if centres.shape != (N_RBF, N_RBF_INPUTS) or not np.isfinite(centres).all():
            raise ValueError(
                f"rbf_centres_si must be a finite ({N_RBF}, {N_RBF_INPUTS}) array, got shape {centres.shape}"
            )
        if rbf_widths_si is None:
            widths = 0.5 * (centres.max(axis=0) - centres.min(axis=0))
        else:
            widths = np.asarray(rbf_widths_si, dtype=float)
        if widths.shape != (N_RBF_INPUTS,) or not (np.isfinite(widths).all() and (widths > 0).all()):
            raise ValueError(f"rbf_widths_si must be {N_RBF_INPUTS} positive numbers, got {widths!r}")
        self.options = {
            "k1": _finite("k1", k1, positive=True),
            "k2": _finite("k2", k2, positive=True),
            "k3": _finite("k3", k3, positive=True),
            "ko": _finite("ko", ko, positive=True),
            "unit_scale": s,
            "x3_mode": x3_mode,
            "x3_observer_bandwidth_rad_s": _finite(
                "x3_observer_bandwidth_rad_s", x3_observer_bandwidth_rad_s, positive=True
            ),
            "adaptive_gain": adaptive_gain,
            "epsilon": _finite("epsilon", epsilon, nonnegative=True),
            "eta0": _finite("eta0", eta0),
            "eta_bounds": (lo_eta, hi_eta),
            "nn_gain": _finite("nn_gain", nn_gain, nonnegative=True),
            "nn_leakage": _finite("nn_leakage", nn_leakage, nonnegative=True),
            "mu1_dot": mu1_dot,
            "mu2_dot": mu2_dot,
            "barrier_clip": zmax,
            "chain_model_tau_s": _finite("chain_model_tau_s", chain_model_tau_s, nonnegative=True),
            "chain_model_delay_steps": _delay_steps(chain_model_delay_steps),
            "deadband_compensation": _finite("deadband_compensation", deadband_compensation, nonnegative=True),
            "limb_inertia_kg_m2": _finite("limb_inertia_kg_m2", limb_inertia_kg_m2, nonnegative=True),
            "state_observer_rad_s": _finite("state_observer_rad_s", state_observer_rad_s, nonnegative=True),
            "pressure_lag_s": _finite("pressure_lag_s", pressure_lag_s, nonnegative=True),
        }
        o = self.options
        prm = np.zeros(1, dtype=BLF_PARAMS_DTYPE)
        values = {
            "k1": o["k1"],
            "k2": o["k2"],
            "k3": o["k3"],
            "ko": o["ko"],
            "kc": s * self.k_c,
            "scale": s,
            "dt": self.dt,
            "cm": self.nominal.friction_n_s_per_m / self.nominal.mass_kg,
            "x3_mode": float(X3_MODES.index(x3_mode)),
            "w3": o["x3_observer_bandwidth_rad_s"],
            "adaptive": 1.0 if adaptive_gain else 0.0,
            "epsilon": o["epsilon"],
            "eta0": o["eta0"],
            "eta_min": lo_eta,
            "eta_max": hi_eta,
            "nn_leakage": o["nn_leakage"],
            "nn_gain": o["nn_gain"],
            "mu2_dot": 1.0 if mu2_dot == "finite_difference" else 0.0,
            "mu1_dot": 1.0 if mu1_dot == "explicit" else 0.0,
            "zmax": zmax,
            "umax": self.u_max,
            "chain": 1.0
            if (o["chain_model_tau_s"] > 0 or o["chain_model_delay_steps"] > 0 or o["deadband_compensation"] > 0)
            else 0.0,
            "chain_tau": o["chain_model_tau_s"],
            "chain_delay": float(o["chain_model_delay_steps"]),
            "deadband": o["deadband_compensation"],
            "limb_inertia": o["limb_inertia_kg_m2"],
            "mass": self.nominal.mass_kg,
            "l5": self.config.geometry.l5_m,
            "l6": self.config.geometry.l6_m,
            "l7": self.config.geometry.l7_m,
            "offset": self.config.geometry.theta_offset_rad,
            "state_obs": o["state_observer_rad_s"],
            "p_lag_g": -math.expm1(-self.dt / o["pressure_lag_s"]) if o["pressure_lag_s"] > 0 else 0.0,
        }
        # the NN works in controller units too: X scales with s (mu2 and x2 are lengths per time^k)
        values["centres"] = centres * s
        values["inv_widths"] = 1.0 / (widths * s)
        assert set(values) == set(BLF_PARAMS_DTYPE.names)
        for name, v in values.items():
            prm[0][name] = v
        self._prm = prm
        self.rbf_centres_si = centres
        self.rbf_widths_si = widths

    def _run(self, obs: np.ndarray, reset: np.ndarray) -> None:
        _blf_kernel(obs.shape[0], obs, self._state, reset, self._prm, self._scale, self._shift, self._plant, self._sig0,
           self._act)  # fmt: skip

    @property
    def eta_hat(self) -> np.ndarray:
        """Current adaptive gain estimates, shape (N,)."""
        return self._state["eta"].copy()

    @property
    def nn_weights(self) -> np.ndarray:
        """Current NN weights Psi_hat, shape (N, 11)."""
        return self._state["psi"].copy()

    @property
    def x3_disturbance_estimate(self) -> np.ndarray:
        """Current x3-channel disturbance estimate [controller units / s^3], shape (N,)."""
        return self._state["d3"].copy()
