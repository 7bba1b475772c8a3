"""Reset options: every one checked and packed before anything is written.

:func:`prepare_options` turns ``reset(options=...)`` into *pins*, ``(name, packed value)``
pairs that :meth:`exo_gym.engine.Engine.reset` writes into the episode's records. It
writes nothing itself, so a reset whose options are refused changes nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from exo_gym.config import EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES
from exo_gym.faults import FaultSchedule
from exo_gym.params import ActuationParams, LimbParams, PlantParams, SensingParams
from exo_gym.signals import Signal

__all__ = ["RESET_OPTIONS", "prepare_options"]

#: Keys accepted by ``reset(options=...)``.
RESET_OPTIONS: tuple[str, ...] = (
    "faults",
    "plant",
    "reference",
    "disturbances",
    "initial_state",
    "actuation",
    "sensing",
    "limb",
)


def prepare_options(options: Mapping[str, Any] | None, config: EnvConfig) -> list[tuple[str, Any]]:
    """Check every reset option against ``config`` and pack it; write nothing."""
    if options is None:
        return []
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict, got options={options!r}")
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid keys are {list(RESET_OPTIONS)}")
    pins: list[tuple[str, Any]] = []
    for name, cls in (
        ("plant", PlantParams),
        ("faults", FaultSchedule),
        ("actuation", ActuationParams),
        ("sensing", SensingParams),
        ("limb", LimbParams),
    ):
        if name in options:
            v = options[name]
            if not isinstance(v, cls):
                raise TypeError(f"options['{name}'] must be a {cls.__name__}, got {type(v).__name__}")
            if name == "plant":
                nominal = config.plant
                if (v.stroke_min_m, v.stroke_max_m) != (nominal.stroke_min_m, nominal.stroke_max_m):
                    raise ValueError("options['plant'] must keep the env's stroke (the observation is scaled to it)")
            pins.append((name, v.to_record()))
    if "reference" in options:
        ref = options["reference"]
        if not isinstance(ref, Signal):
            raise TypeError(f"options['reference'] must be a Signal (knee angle in rad), got {type(ref).__name__}")
        _check_reference(ref, config)
        pins.append(("reference", ref.to_row()))
    if "disturbances" in options:
        dist = options["disturbances"]
        if not isinstance(dist, Mapping) or set(dist) - set(DISTURBANCE_NAMES):
            raise ValueError(f"options['disturbances'] must map names among {list(DISTURBANCE_NAMES)} to Signals")
        for name, s in dist.items():
            if not isinstance(s, Signal):
                raise TypeError(f"options['disturbances'][{name!r}] must be a Signal, got {type(s).__name__}")
            pins.append((name, s.to_row()))
    if "initial_state" in options:
        x0 = options["initial_state"]
        try:
            x0 = np.asarray(x0, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"options['initial_state'] must be 4 finite numbers (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa]), "
                f"got initial_state={options['initial_state']!r}"
            ) from None
        p = options.get("plant", config.plant)  # checked above: a PlantParams
        if x0.shape != (4,) or not np.isfinite(x0).all():
            raise ValueError(
                "options['initial_state'] must be 4 finite numbers (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa]), "
                f"got initial_state={options['initial_state']!r}"
            )
        v_max = float(config.observation_bounds()[1, 1]) * config.velocity_scale_m_s  # the observation's range
        if (
            not (p.stroke_min_m <= x0[0] <= p.stroke_max_m)
            or abs(x0[1]) > v_max
            or not (0.0 <= x0[2] <= p.relief_pressure_pa and 0.0 <= x0[3] <= p.relief_pressure_pa)
        ):
            raise ValueError(
                f"options['initial_state'] must have y in [{p.stroke_min_m}, {p.stroke_max_m}] m, "
                f"|dy/dt| <= {v_max:g} m/s (the observation's range) and pressures in "
                f"[0, {p.relief_pressure_pa:g}] Pa (the relief pressure), got initial_state={options['initial_state']!r}"
            )
        pins.append(("initial_state", x0))
    return pins


def _check_reference(ref: Signal, config: EnvConfig) -> None:
    """A reference must stay strictly inside the stroke (checked on a fine grid over 20 s)."""
    from exo_gym.geometry import rod_from_angle

    t = np.linspace(0.0, 20.0, 20001)
    theta = ref(t)
    lo, hi = np.radians(55.0), np.radians(130.0)
    p = config.plant
    try:
        y = rod_from_angle(theta, config.geometry)
    except ValueError as exc:
        raise ValueError(f"options['reference'] leaves the linkage's valid range: {exc}") from None
    if theta.min() < lo or theta.max() > hi or y.min() <= p.stroke_min_m or y.max() >= p.stroke_max_m:
        raise ValueError(
            "options['reference'] must stay inside the stroke "
            f"({np.degrees(theta.min()):.1f} to {np.degrees(theta.max()):.1f} deg requested)"
        )
