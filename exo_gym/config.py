"""The configuration shared by the envs of a batch, validated once.

:class:`EnvConfig` holds every constructor argument of the single env, the vector env
and the SB3 VecEnv; its ``__post_init__`` validates and normalises them (numpy scalars
are accepted), so the three front ends only pass keyword arguments through.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from exo_gym._validate import as_int, as_number
from exo_gym.params import GeometryParams, PlantParams
from exo_gym.records import struct_dtype
from exo_gym.scenarios import SCENARIOS, TIERS, RandomScenarioConfig, TierConfig
from exo_gym.task import N_OBS, OBS_FIELDS
from exo_gym.tiers import V1_TIERS

__all__ = ["CFG_DTYPE", "EnvConfig", "make_config"]

_N = N_OBS
#: The kernel's shared configuration record.
CFG_DTYPE = struct_dtype(
    {
        "dt_s": float,
        "n_substeps": float,
        "k_c_m": float,
        "u_max": float,
        "l5_m": float,
        "l6_m": float,
        "l7_m": float,
        "theta_offset_rad": float,
        "cos_theta_offset": float,  # cos and sin of theta_offset_rad (plant._limb_torque)
        "sin_theta_offset": float,
        "termination_multiple": float,
        "w_track": float,
        "w_barrier": float,
        "w_violation": float,
        "w_effort": float,
        "delta_max": float,
        "random_draw": float,
        "tier_draw": float,
        "exact_sines": float,
        "obs_scale": (float, (_N,)),
        "obs_shift": (float, (_N,)),
        "obs_low": (float, (_N,)),
        "obs_high": (float, (_N,)),
    }
)


@dataclass(frozen=True, slots=True)
class EnvConfig:
    """Everything shared by the envs of a batch (see :class:`exo_gym.env.ExoKneeEHAEnv` for each argument)."""

    scenario: str = "random"
    """One of :data:`exo_gym.scenarios.SCENARIOS`."""
    plant: PlantParams = PlantParams()
    """Nominal plant (Table 1 with corrections): what a model-based controller knows."""
    geometry: GeometryParams = GeometryParams()
    """Knee linkage."""
    random_config: RandomScenarioConfig = RandomScenarioConfig()
    """Ranges of the ``random`` draw (also under the tiers)."""
    tier_config: TierConfig | None = None
    """Ranges of the tier draw; default :data:`exo_gym.scenarios.TIERS` for the tier scenarios."""
    control_period_s: float = 5e-4
    """Control period dt [s]."""
    n_substeps: int = 2
    """RK4 substeps per control period."""
    k_c_m: float = 5e-4
    """Tracking-error bound k_c [m]."""
    u_max: float = 800.0
    """Valve input at action 1 [valve units]."""
    termination_multiple: float = 10.0
    """Termination at |e| > termination_multiple * k_c."""
    reward_weights: tuple[float, float, float, float] = (0.25, 0.25, 0.5, 0.01)
    """(track, barrier, violation, effort) weights of the reward (:mod:`exo_gym.task`)."""
    delta_max: float = 10.0
    """Saturation of the summed bias faults [valve units]."""
    velocity_scale_m_s: float = 0.5
    """Observation scale of velocities [m/s]."""
    pressure_scale_pa: float = 1e7
    """Observation scale of pressures [Pa]."""
    accel_scale_m_s2: float = 5.0
    """Observation scale of the reference acceleration [m/s^2]."""
    exact_sines: bool = False
    """Every sinusoid by ``sin`` and ``cos`` as the first kernel computed them (the loads at every
    RK4 stage time, the reference at every period) instead of by rotation, and the limb's
    linkage by its cosines and sines instead of their algebraic form (the ideal step about
    2.5x slower): trajectories bit for bit those of releases before December 20, 2026 (the
    default differs from them by at most about 1e-10 m; docs/performance.md).
    ``exact_load_sines``, its name in the release of December 20, is accepted with a
    ``DeprecationWarning``."""

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, str) or self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        for name, cls in (
            ("plant", PlantParams),
            ("geometry", GeometryParams),
            ("random_config", RandomScenarioConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        tier = self.tier_name
        if self.tier_config is None:
            object.__setattr__(self, "tier_config", TIERS[tier] if tier else None)
        elif not isinstance(self.tier_config, TierConfig):
            raise TypeError(f"tier_config must be a TierConfig, got {type(self.tier_config).__name__}")
        elif tier is None:
            raise ValueError(f"tier_config applies to the tier scenarios only, not to scenario {self.scenario!r}")
        dt = as_number("control_period_s", self.control_period_s, positive=True)
        if dt > 0.01:
            raise ValueError(f"control_period_s must be at most 0.01 s (the hydraulics ring at ~93 Hz), got {dt}")
        values: dict[str, Any] = {
            "control_period_s": dt,
            "n_substeps": as_int("n_substeps", self.n_substeps, 1, 1000),
            "k_c_m": as_number("k_c_m", self.k_c_m, positive=True),
            "u_max": as_number("u_max", self.u_max, positive=True),
            "termination_multiple": as_number("termination_multiple", self.termination_multiple, lo=1.0),
            "delta_max": as_number("delta_max", self.delta_max, positive=True),
            "velocity_scale_m_s": as_number("velocity_scale_m_s", self.velocity_scale_m_s, positive=True),
            "pressure_scale_pa": as_number("pressure_scale_pa", self.pressure_scale_pa, positive=True),
            "accel_scale_m_s2": as_number("accel_scale_m_s2", self.accel_scale_m_s2, positive=True),
        }
        if not isinstance(self.exact_sines, (bool, np.bool_)):
            raise TypeError(f"exact_sines must be True or False, got {self.exact_sines!r}")
        values["exact_sines"] = bool(self.exact_sines)
        w = self.reward_weights
        if isinstance(w, (str, bytes)) or not hasattr(w, "__len__") or len(w) != 4:
            raise ValueError(
                f"reward_weights must be four non-negative numbers (track, barrier, violation, effort), got {w!r}"
            )
        values["reward_weights"] = tuple(
            as_number(f"reward_weights[{j}]", v, nonnegative=True) for j, v in enumerate(w)
        )
        for name, v in values.items():
            object.__setattr__(self, name, v)

    @property
    def tier_name(self) -> str | None:
        """The tier (``realistic``, ``harsh``, ``realistic-v1``, ``harsh-v1``, ``harsh-v2``) of a tier scenario (also ``paper-<tier>``), else None."""
        name = self.scenario.removeprefix("paper-")
        return name if name in TIERS else None

    @property
    def is_v1(self) -> bool:
        """Whether the scenario has the v1 effects (:data:`exo_gym.tiers.V1_TIERS` and their ``paper-`` variants)."""
        return self.tier_name in V1_TIERS

    @property
    def random_draw(self) -> bool:
        """Whether a reset draws the ``random`` scenario (else the paper's episode)."""
        return not self.scenario.startswith("paper")

    def observation_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(scale, shift) of the observation: ``obs = (si - shift) / scale``, ``si = obs * scale + shift``."""
        p = self.plant
        y_mid = 0.5 * (p.stroke_min_m + p.stroke_max_m)
        y_half = 0.5 * (p.stroke_max_m - p.stroke_min_m)
        v, pa, acc = self.velocity_scale_m_s, self.pressure_scale_pa, self.accel_scale_m_s2
        scale = np.array([y_half, v, pa, pa, y_half, v, acc, self.k_c_m])
        shift = np.array([y_mid, 0.0, 0.0, 0.0, y_mid, 0.0, 0.0, 0.0])
        return scale, shift

    def observation_bounds(self) -> np.ndarray:
        """(2, 8) low/high of the observation box, in normalised units."""
        p_hi = 1.05 * self.plant.relief_pressure_pa / self.pressure_scale_pa + 0.5
        hi = np.array([1.0, 10.0, p_hi, p_hi, 1.0, 10.0, 10.0, self.termination_multiple + 10.0])
        lo = -hi
        # pressures: from 0; the v1 tiers from -1.5 MPa, so that a NAMUR dropout reading shows as itself
        lo[2] = lo[3] = -1.5e6 / self.pressure_scale_pa if self.is_v1 else 0.0
        return np.stack([lo, hi])

    def kernel_record(self) -> np.ndarray:
        """The kernel's configuration record (:data:`CFG_DTYPE`), shape (1,)."""
        g = self.geometry
        scale, shift = self.observation_affine()
        bound = self.observation_bounds()
        w_track, w_barrier, w_violation, w_effort = self.reward_weights
        rec = np.zeros(1, dtype=CFG_DTYPE)
        values = {
            "dt_s": self.control_period_s,
            "n_substeps": self.n_substeps,
            "k_c_m": self.k_c_m,
            "u_max": self.u_max,
            "l5_m": g.l5_m,
            "l6_m": g.l6_m,
            "l7_m": g.l7_m,
            "theta_offset_rad": g.theta_offset_rad,
            "cos_theta_offset": math.cos(g.theta_offset_rad),
            "sin_theta_offset": math.sin(g.theta_offset_rad),
            "termination_multiple": self.termination_multiple,
            "w_track": w_track,
            "w_barrier": w_barrier,
            "w_violation": w_violation,
            "w_effort": w_effort,
            "delta_max": self.delta_max,
            "random_draw": float(self.random_draw),
            "tier_draw": float(self.tier_name is not None),
            "exact_sines": float(self.exact_sines),
            "obs_scale": scale,
            "obs_shift": shift,
            "obs_low": bound[0],
            "obs_high": bound[1],
        }
        assert set(values) == set(CFG_DTYPE.names)
        for name, v in values.items():
            rec[0][name] = v
        return rec

    def observation_to_si(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Convert (a batch of) observations back to SI: m, m/s, Pa, m/s^2 (error in m)."""
        scale, shift = self.observation_affine()
        si = np.asarray(obs, dtype=np.float64) * scale + shift
        return {name: si[..., j] for j, name in enumerate(OBS_FIELDS)}


_FIELDS = tuple(EnvConfig.__dataclass_fields__)


def make_config(scenario: str = "random", **kwargs: Any) -> EnvConfig:
    """An :class:`EnvConfig` from the front ends' keyword arguments, naming any unknown one."""
    if "exact_load_sines" in kwargs:
        if "exact_sines" in kwargs:
            raise TypeError("pass exact_sines only (exact_load_sines is its deprecated name)")
        warnings.warn(
            "exact_load_sines is deprecated: use exact_sines (it also restores the reference's sin)",
            DeprecationWarning,
            stacklevel=3,
        )
        kwargs["exact_sines"] = kwargs.pop("exact_load_sines")
    unknown = set(kwargs) - set(_FIELDS)
    if unknown:
        raise TypeError(f"unknown argument(s) {sorted(unknown)}; valid are {sorted(_FIELDS)}")
    return EnvConfig(scenario=scenario, **kwargs)


assert math.isfinite(EnvConfig().k_c_m)
