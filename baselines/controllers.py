"""Scripted controllers over a batch axis, with Stable-Baselines3's ``predict`` interface.

Every controller here is built from an env (its nominal parameters, ``k_c``, the control
period and ``u_max``) and sees only the observation: no true fault values and no true
plant parameters. Each holds its internal state (observers, adaptive weights,
integrators, previous values for finite differences) as arrays of shape ``(N, ...)`` and
advances it once per :meth:`BatchController.predict` call by one explicit Euler step of
the control period ``dt``. The per-env work is one compiled (numba) loop over the batch.

Controllers (see ``docs/controllers.md`` for every choice and its justification):

``blf-ftc-paper``
    Section 3 of Song & Yang (2023) as printed, with the signs of the model notes (3d):
    BLF backstepping, the nonlinear disturbance observer (23)-(26), an 11-node RBF NN on
    ``X = [x1, x2, e1, e2, mu2]`` with update law (36), and the adaptive fault-tolerant
    gain (38).
``blf-ftc``
    The project's best BLF-based fault-tolerant variant: the same backstepping with the
    NN replaced by a fast disturbance observer on the x3 channel (which absorbs the
    faults), explicit mu1-dot, finite-difference mu2-dot and a larger k3.
``blf``
    The paper's comparison without the fault-tolerant mechanism (Section 4, Figs. 7-8),
    built on ``blf-ftc``: the x3-channel observer is restricted to the leakage band and
    nothing estimates the faults.
``pid``
    PID on the rod position with flow feedforward of the reference velocity.
``blf-chain``
    ``blf-ftc`` designed for the realistic chain (``docs/controllers.md``): the x3
    observer predicts through the nominal command delay and valve lag, the law uses the
    nominal wearer's reflected inertia, a dead-band inverse, a third-order observer of
    position and velocity in place of the sensed ones, and bandwidths per tier
    (:data:`CHAIN_GAINS`). It knows the tier's datasheet ranges, never the drawn values.
    On the ideal tiers it is ``blf-ftc``. On the v1 tiers its model also has the tier's
    nominal hydraulics (:func:`nominal_hydraulics`: orifice flow, air, hoses), the delay
    rounded up and a barrier clip of 0.9.

This module holds the option presets and the registry; the classes are in
:mod:`baselines.blf` and :mod:`baselines.pid`, their common base in :mod:`baselines._base`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from baselines._base import BatchController, exo_env
from baselines.blf import BLFController
from baselines.pid import PIDController
from exo_gym.params import PlantParams

__all__ = ["BLFController", "BatchController", "PIDController", "CONTROLLER_FACTORIES", "make_controller"]


# --- registry -------------------------------------------------------------------------------
#: Paper Section 3 as printed (signs of model notes 3d), paper gains, cm units.
PAPER_OPTIONS: dict[str, Any] = {
    "k1": 60.0,
    "k2": 20.0,
    "k3": 1.5,
    "ko": 20.0,
    "unit_scale": 100.0,
    "x3_mode": "nn",
    "adaptive_gain": True,
    "nn_gain": 30.0,
    "mu1_dot": "observer",
    "mu2_dot": "none",
}

#: The project's variant (docs/controllers.md lists each change and its measurement).
FTC_OPTIONS: dict[str, Any] = {
    "k1": 150.0,
    "k2": 60.0,
    "k3": 1500.0,
    "ko": 100.0,
    "unit_scale": 100.0,
    "x3_mode": "observer",
    "x3_observer_bandwidth_rad_s": 3000.0,
    "adaptive_gain": False,
    "mu1_dot": "explicit",
    "mu2_dot": "finite_difference",
}

#: Without the fault-tolerant mechanism: the x3 observer only in the leakage band.
NO_FTC_OPTIONS: dict[str, Any] = {**FTC_OPTIONS, "x3_observer_bandwidth_rad_s": 100.0}

#: blf-chain's bandwidths per tier, from the sweeps of docs/controllers.md ("blf-chain"); on the
#: ideal tiers blf-chain is blf-ftc.
CHAIN_GAINS: dict[str, dict[str, float]] = {
    "realistic": {
        "k1": 100.0,
        "k2": 30.0,
        "k3": 250.0,
        "x3_observer_bandwidth_rad_s": 600.0,
        "state_observer_rad_s": 600.0,
    },
    "harsh": {"k1": 100.0, "k2": 30.0, "k3": 50.0, "x3_observer_bandwidth_rad_s": 15.0, "state_observer_rad_s": 400.0},
    # tuned on realistic-v1 seeds 0-149 (docs/controllers.md, "blf-chain on v1")
    "realistic-v1": {"k1": 120.0, "k3": 400.0, "ko": 60.0, "x3_observer_bandwidth_rad_s": 1200.0},
    # tuned on harsh-v1 seeds 0-49 (four candidates; terminations 0.62 -> 0.34, no episode succeeds)
    "harsh-v1": {
        "k1": 100.0,
        "k3": 200.0,
        "ko": 60.0,
        "x3_observer_bandwidth_rad_s": 600.0,
        "state_observer_rad_s": 400.0,
    },
}
#: harsh-v2 differs from harsh-v1 only in the stuck-valve durations, which the design does not use.
CHAIN_GAINS["harsh-v2"] = CHAIN_GAINS["harsh-v1"]


def nominal_chain(config: Any) -> dict[str, float]:
    """What the designer of a chain-aware controller knows of an env's chain and wearer: its tier's datasheet ranges.

    The nominal command delay is the lower whole number of the range's midpoint, the
    valve lag its midpoint, the dead-band compensation its *lower* end (the inverse of
    the narrowest plausible band never over-compensates, which would limit-cycle), and
    the limb inertia that of the midpoint wearer. Zero for the ideal tiers.
    """
    tc = getattr(config, "tier_config", None)
    if tc is None:
        return {
            "chain_model_delay_steps": 0,
            "chain_model_tau_s": 0.0,
            "deadband_compensation": 0.0,
            "limb_inertia_kg_m2": 0.0,
        }

    def mid(r: tuple[float, float]) -> float:
        return 0.5 * (r[0] + r[1])

    shank = mid(tc.limb_length_fraction) * mid(tc.body_height_m)
    mass = mid(tc.limb_mass_fraction) * mid(tc.body_mass_kg)
    return {
        "chain_model_delay_steps": int(mid(tc.input_delay_steps)),
        "chain_model_tau_s": mid(tc.valve_tau_s),
        "deadband_compensation": tc.valve_deadband_frac[0] * config.u_max,
        "limb_inertia_kg_m2": mass * (mid(tc.limb_gyration_fraction) * shank) ** 2,
    }


def nominal_hydraulics(config: Any) -> PlantParams | None:
    """The nominal plant with a v1 tier's hydraulics at the midpoints of its datasheet ranges (None off v1).

    Supply and tank pressure, rated-flow factor, the oil's modulus, entrained air and hose
    volume and compliance: what the valve's and the hoses' datasheets and an oil sample
    say. Seal friction is left out (it does not enter the pressure model).
    """
    if not getattr(config, "is_v1", False):
        return None
    tc = config.tier_config

    def mid(r: tuple[float, float]) -> float:
        return 0.5 * (r[0] + r[1])

    p = config.plant
    return replace(
        p,
        supply_pressure_pa=mid(tc.supply_pressure_pa),
        tank_pressure_pa=mid(tc.tank_pressure_pa),
        valve_gain_m3_per_s=p.valve_gain_m3_per_s * mid(tc.valve_flow_scale),
        oil_bulk_modulus_pa=mid(tc.oil_bulk_modulus_pa),
        air_fraction=mid(tc.air_fraction),
        hose_volume_m3=mid(tc.hose_volume_m3),
        hose_bulk_modulus_pa=mid(tc.hose_bulk_modulus_pa),
    )


def _blf_chain(env: Any, **kw: Any) -> BLFController:
    config = getattr(env, "unwrapped", env).config
    tier = getattr(config, "tier_name", None)
    gains = CHAIN_GAINS.get(tier, {}) if tier else {}
    v1 = {}
    if getattr(config, "is_v1", False):
        # on v1 the delay is the upper whole number of the range's midpoint (1-2 periods: 2) and the
        # barrier's gain is capped at the bound (a clip of 0.9, not 0.999: about 5x, not 500x, the
        # gain at e = 0), and the model has the tier's nominal hydraulics
        v1 = {
            "chain_model_delay_steps": math.ceil(0.5 * sum(config.tier_config.input_delay_steps)),
            "barrier_clip": 0.9,
            "model_plant": nominal_hydraulics(config),
            "pressure_lag_s": 0.5 * sum(config.tier_config.pressure_lag_s),
        }
    return BLFController(env, **{**FTC_OPTIONS, **nominal_chain(config), **gains, **v1, "name": "blf-chain", **kw})


#: Name -> factory(env, **overrides). Other policies join the CLI and evaluation through
#: :func:`baselines.policies.register_policy`.
CONTROLLER_FACTORIES: dict[str, Callable[..., BatchController]] = {
    "blf-ftc-paper": lambda env, **kw: BLFController(env, **{**PAPER_OPTIONS, "name": "blf-ftc-paper", **kw}),
    "blf-ftc": lambda env, **kw: BLFController(env, **{**FTC_OPTIONS, "name": "blf-ftc", **kw}),
    "blf": lambda env, **kw: BLFController(env, **{**NO_FTC_OPTIONS, "name": "blf", **kw}),
    "pid": lambda env, **kw: PIDController(env, **{"name": "pid", **kw}),
    "blf-chain": _blf_chain,
}


def make_controller(name: str, env: Any, **overrides: Any) -> BatchController:
    """Build the controller ``name`` for ``env``; keyword overrides replace its defaults.

    Raises:
        ValueError: if ``name`` is not registered (the message lists the valid names), or
            ``env`` is not an exo_gym env.
    """
    if name not in CONTROLLER_FACTORIES:
        raise ValueError(f"unknown controller {name!r}; valid choices are {sorted(CONTROLLER_FACTORIES)}")
    exo_env(env)  # the same error for every controller, before a factory reads the env
    return CONTROLLER_FACTORIES[name](env, **overrides)
