"""The realistic tiers: the ranges of :class:`TierConfig`, the defaults :data:`TIERS`, and their draw.

A tier (``realistic``, ``harsh``, ``docs/realism.md``) adds to the ``random`` draw of
:mod:`exo_gym.scenarios`, bit for bit unchanged, a draw of the actuation chain (valve
lag, slew limit, dead band, command delay), the sensing chain (quantisation, noise,
offsets, velocity filter, observation delay), the wearer's limb, and in ``harsh``
sensor faults, a stuck valve and internal-leakage growth, overlapping the actuator
faults. :func:`draw_tier` is compiled and takes its counters from
:data:`~exo_gym.rng.TIER_STREAM` of the episode's stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numba as nb
import numpy as np

from exo_gym._validate import as_int, check_range
from exo_gym.faults import N_WINDOWS
from exo_gym.params import (
    MAX_INPUT_DELAY_STEPS,
    MAX_OBSERVATION_DELAY_STEPS,
    ActuationParams,
    LimbParams,
    PlantParams,
    SensingParams,
)
from exo_gym.records import record_dtype, to_record
from exo_gym.rng import TIER_STREAM, uniform, uniform_in

__all__ = ["NAMUR_LOW_READING_PA", "TIERS", "TierConfig", "V1_STREAM", "V1_TIERS", "draw_tier"]

#: First counter of the v1 effects' draw (inside the tier stream, above what the v0 draw can reach).
V1_STREAM = TIER_STREAM + 4096


@dataclass(frozen=True, slots=True)
class TierConfig:
    """Ranges of a realistic tier's draw; each ``(low, high)`` uniform (sources: ``docs/realism.md``).

    Integer ranges (delays, fault counts) are uniform over ``low..high`` inclusive. A
    signed quantity (offsets) is drawn on its range as given; fault magnitudes are drawn
    on their range with a random sign.
    """

    valve_tau_s: tuple[float, float] = (0.6e-3, 2.5e-3)
    """Spool lag time constant [s] (servo valves of about 64-265 Hz, tau = 1 / (2 pi f_90))."""
    valve_rate_limit_fs_per_s: tuple[float, float] = (0.0, 0.0)
    """Spool slew limit [full scales/s]; (0, 0): no limit."""
    valve_deadband_frac: tuple[float, float] = (0.0, 0.005)
    """Dead-band half-width [fraction of u_max]."""
    input_delay_steps: tuple[int, int] = (1, 2)
    """Command transport delay [control periods of 0.5 ms]."""
    position_resolution_m: tuple[float, float] = (2e-6, 2e-6)
    """Position quantisation step [m] (magnetostrictive rod transducer)."""
    position_noise_m: tuple[float, float] = (1e-6, 2.5e-6)
    """Position noise standard deviation [m]."""
    position_offset_m: tuple[float, float] = (-4e-5, 4e-5)
    """Position calibration offset [m]."""
    velocity_filter_hz: tuple[float, float] = (50.0, 150.0)
    """Cut-off of the velocity estimate's low-pass [Hz]."""
    pressure_noise_pa: tuple[float, float] = (5e3, 12.5e3)
    """Pressure noise standard deviation [Pa] (25 MPa transducers)."""
    pressure_offset_pa: tuple[float, float] = (-62.5e3, 62.5e3)
    """Pressure offset [Pa], drawn per transducer."""
    observation_delay_steps: tuple[int, int] = (0, 0)
    """Observation delay [control periods]."""
    body_mass_kg: tuple[float, float] = (50.0, 100.0)
    """Wearer's body mass [kg]."""
    body_height_m: tuple[float, float] = (1.55, 1.90)
    """Wearer's height [m]."""
    limb_mass_fraction: tuple[float, float] = (0.057, 0.061)
    """Shank and foot mass / body mass (Winter; de Leva)."""
    limb_length_fraction: tuple[float, float] = (0.246, 0.249)
    """Shank length / height (Winter; de Leva)."""
    limb_com_fraction: tuple[float, float] = (0.58, 0.61)
    """Distance of the shank-and-foot centre of mass from the knee / shank length."""
    limb_gyration_fraction: tuple[float, float] = (0.735, 0.735)
    """Radius of gyration of shank and foot about the knee / shank length (Winter)."""
    knee_damping_nm_s_per_rad: tuple[float, float] = (0.2, 1.0)
    """Viscous knee damping [N m s/rad]."""
    passive_scale: tuple[float, float] = (1.0, 1.0)
    """Factor on the Riener & Edrich passive elastic knee moment."""
    hip_flexion_deg: tuple[float, float] = (75.0, 105.0)
    """Hip flexion of the seated wearer [deg]."""
    sensor_faults: tuple[int, int] = (0, 0)
    """Number of sensor faults (channel and mode uniform)."""
    valve_stuck_faults: tuple[int, int] = (0, 0)
    """Number of stuck-valve windows."""
    leak_growth_faults: tuple[int, int] = (0, 0)
    """Number of internal-leakage growth events."""
    fault_onset_s: tuple[float, float] = (1.0, 8.0)
    """Onset of each tier fault [s]."""
    fault_duration_s: tuple[float, float] = (0.5, 2.0)
    """Duration of bias and drift sensor faults [s]."""
    position_bias_m: tuple[float, float] = (5e-5, 3e-4)
    """|Position bias| [m]."""
    pressure_bias_pa: tuple[float, float] = (1.25e5, 5e5)
    """|Pressure bias| [Pa]."""
    position_drift_m_s: tuple[float, float] = (1e-5, 5e-5)
    """|Position drift| [m/s] (accelerated ageing)."""
    pressure_drift_pa_s: tuple[float, float] = (2.5e4, 1e5)
    """|Pressure drift| [Pa/s] (accelerated ageing)."""
    freeze_duration_s: tuple[float, float] = (0.01, 0.2)
    """Duration of a frozen reading [s]."""
    dropout_duration_s: tuple[float, float] = (1e-3, 5e-2)
    """Duration of a dropout [s]."""
    valve_stuck_duration_s: tuple[float, float] = (0.01, 0.1)
    """Duration of a stuck valve [s] (a sticking spool that breaks free; a longer jam is unrecoverable)."""
    leak_growth_m3_per_s_pa: tuple[float, float] = (3e-13, 1.5e-12)
    """Increase of the internal leakage coefficient [m^3/(s Pa)]."""
    leak_growth_ramp_s: tuple[float, float] = (1.0, 5.0)
    """Time over which the leakage grows [s]."""
    # --- v1 effects (docs/realism.md, "v1 tiers"). Each default is the identity: a v0 tier's draw,
    # bit for bit. They are drawn from their own counters (V1_STREAM), so the v0 draws never move.
    supply_pressure_pa: tuple[float, float] = (0.0, 0.0)
    """Supply pressure of the servo valve [Pa]; (0, 0): the paper's linear flow law."""
    tank_pressure_pa: tuple[float, float] = (0.0, 0.0)
    """Tank (return-line) pressure [Pa]."""
    valve_flow_scale: tuple[float, float] = (1.0, 1.0)
    """Factor on the valve's rated flow (ks): the valve-to-valve flow-gain tolerance."""
    coulomb_friction_n: tuple[float, float] = (0.0, 0.0)
    """Coulomb friction of the seals [N]."""
    breakaway_ratio: tuple[float, float] = (1.0, 1.0)
    """Breakaway friction / Coulomb friction (>= 1)."""
    breakaway_velocity_m_s: tuple[float, float] = (0.01, 0.01)
    """Velocity of the breakaway peak [m/s]."""
    oil_bulk_modulus_pa: tuple[float, float] = (0.0, 0.0)
    """Bulk modulus of the air-free oil [Pa]; (0, 0): the constant effective modulus of v0."""
    air_fraction: tuple[float, float] = (0.0, 0.0)
    """Entrained-air volume fraction at atmospheric pressure."""
    hose_volume_m3: tuple[float, float] = (0.0, 0.0)
    """Hose and fitting volume on each side [m^3]."""
    hose_bulk_modulus_pa: tuple[float, float] = (0.0, 0.0)
    """Effective modulus of the hose walls' expansion [Pa]; (0, 0): rigid."""
    pressure_lag_s: tuple[float, float] = (0.0, 0.0)
    """Pressure transducers' first-order time constant [s]."""
    pressure_dropout_reading_pa: tuple[float, float] = (0.0, 0.0)
    """Reading of a pressure channel during a dropout [Pa]."""
    encoder_resolution_rad: tuple[float, float] = (0.0, 0.0)
    """Knee-encoder quantisation [rad] (mapped onto the rod at the current angle)."""
    encoder_noise_rad: tuple[float, float] = (0.0, 0.0)
    """Knee-encoder noise standard deviation [rad]."""
    encoder_offset_rad: tuple[float, float] = (0.0, 0.0)
    """Knee-encoder calibration offset [rad]."""
    hold_velocity_on_dropout: tuple[float, float] = (0.0, 0.0)
    """1: the velocity estimate holds through a flagged position dropout; 0: it differences it (v0)."""
    resistance_torque_nm: tuple[float, float] = (0.0, 0.0)
    """Peak voluntary resistance of the wearer [N m]."""
    resistance_velocity_rad_s: tuple[float, float] = (0.2, 0.2)
    """Knee rate below which the resistance fades [rad/s]."""
    resistance_onset_s: tuple[float, float] = (0.0, 0.0)
    """Start of the resistance window [s]."""
    resistance_duration_s: tuple[float, float] = (0.0, 0.0)
    """Length of the resistance window [s]."""
    reflex_gain_nm_s_per_rad: tuple[float, float] = (0.0, 0.0)
    """Gain of the stretch reflex [N m s/rad]."""
    reflex_threshold_rad_s: tuple[float, float] = (0.0, 0.0)
    """Knee rate above which the stretch reflex fires [rad/s]."""
    reflex_tau_s: tuple[float, float] = (0.04, 0.04)
    """Time constant of the reflex torque [s]."""
    valve_natural_frequency_rad_s: tuple[float, float] = (0.0, 0.0)
    """Natural frequency of a second-order spool [rad/s]; (0, 0): the first-order lag ``valve_tau_s``."""
    valve_damping_ratio: tuple[float, float] = (0.7, 0.7)
    """Damping ratio of the second-order spool."""

    def __post_init__(self) -> None:
        ints = {
            "input_delay_steps": MAX_INPUT_DELAY_STEPS,
            "observation_delay_steps": MAX_OBSERVATION_DELAY_STEPS,
            "sensor_faults": N_WINDOWS,
            "valve_stuck_faults": N_WINDOWS,
            "leak_growth_faults": N_WINDOWS,
        }
        signed = ("position_offset_m", "pressure_offset_pa", "pressure_dropout_reading_pa", "encoder_offset_rad")
        for f in fields(self):
            name = f.name
            if name in ints:
                lo, hi = (as_int(f"TierConfig.{name}", v, 0, ints[name]) for v in _pair(self, name))
                if lo > hi:
                    raise ValueError(f"TierConfig.{name} is inverted: low {lo} > high {hi}")
                object.__setattr__(self, name, (lo, hi))
            else:
                check_range(self, name, -math.inf if name in signed else 0.0)
        if self.body_height_m[0] <= 0 or self.body_mass_kg[0] <= 0:
            raise ValueError("TierConfig.body_height_m and body_mass_kg must be positive")
        _check_draw_targets(self)
        _check_v1_ranges(self)

    def to_record(self) -> np.ndarray:
        """Pack into the compiled draw's named record."""
        return to_record(self)


def _check_v1_ranges(tc: TierConfig) -> None:
    """The v1 ranges' own limits (each endpoint would be refused by the parameter dataclass otherwise)."""
    for name, lo, hi in (
        ("valve_flow_scale", 1e-3, math.inf),
        ("breakaway_ratio", 1.0, math.inf),
        ("breakaway_velocity_m_s", 1e-4, math.inf),
        ("air_fraction", 0.0, 0.2),
        ("hold_velocity_on_dropout", 0.0, 1.0),
        ("resistance_torque_nm", 0.0, 300.0),
        ("resistance_velocity_rad_s", 1e-3, math.inf),
        ("reflex_gain_nm_s_per_rad", 0.0, 100.0),
        ("reflex_tau_s", 1e-4, math.inf),
        ("pressure_dropout_reading_pa", -1e8, 1e8),
        ("encoder_offset_rad", -0.5, 0.5),
    ):
        check_range(tc, name, lo, hi)
    ps, pt = tc.supply_pressure_pa, tc.tank_pressure_pa
    if ps[1] > 0 and (ps[0] <= 0 or pt[1] >= ps[0]):
        raise ValueError(
            f"TierConfig.supply_pressure_pa {ps} must be positive throughout and above tank_pressure_pa {pt} "
            "(or (0, 0): the paper's linear flow law)"
        )
    if tc.valve_natural_frequency_rad_s[1] > 0 and (
        tc.valve_natural_frequency_rad_s[0] <= 0 or tc.valve_tau_s[1] > 0 or tc.valve_rate_limit_fs_per_s[1] > 0
    ):
        raise ValueError(
            "TierConfig.valve_natural_frequency_rad_s: a second-order valve must be positive throughout and takes "
            "no first-order lag or slew limit (valve_tau_s and valve_rate_limit_fs_per_s (0, 0))"
        )
    if tc.air_fraction[1] > 0 and tc.oil_bulk_modulus_pa[0] <= 0:
        raise ValueError(
            "TierConfig.air_fraction needs oil_bulk_modulus_pa > 0 throughout (the air-free oil's modulus)"
        )


def _check_draw_targets(tc: TierConfig) -> None:
    """Refuse a range any of whose values the parameter it is drawn into would refuse.

    Each range below is drawn into one field of :class:`~exo_gym.params.ActuationParams`,
    :class:`~exo_gym.params.SensingParams` or :class:`~exo_gym.params.LimbParams`, whose
    valid values form an interval: both ends of the range are checked by that class's own
    validation, so the limits are written once, there. (The limb's mass, centre-of-mass
    distance and inertia are products of the non-negative ranges above.)
    """
    targets = {
        "valve_tau_s": (ActuationParams, "valve_tau_s"),
        "valve_rate_limit_fs_per_s": (ActuationParams, "valve_rate_limit_fs_per_s"),
        "valve_deadband_frac": (ActuationParams, "valve_deadband_frac"),
        "input_delay_steps": (ActuationParams, "input_delay_steps"),
        "position_resolution_m": (SensingParams, "position_resolution_m"),
        "position_noise_m": (SensingParams, "position_noise_m"),
        "position_offset_m": (SensingParams, "position_offset_m"),
        "velocity_filter_hz": (SensingParams, "velocity_filter_hz"),
        "pressure_noise_pa": (SensingParams, "pressure_noise_pa"),
        "pressure_offset_pa": (SensingParams, "pressure_offset_bore_pa"),
        "observation_delay_steps": (SensingParams, "observation_delay_steps"),
        "knee_damping_nm_s_per_rad": (LimbParams, "damping_nm_s_per_rad"),
        "passive_scale": (LimbParams, "passive_scale"),
        "hip_flexion_deg": (LimbParams, "hip_flexion_deg"),
        "supply_pressure_pa": (PlantParams, "supply_pressure_pa"),
        "coulomb_friction_n": (PlantParams, "coulomb_friction_n"),
        "breakaway_velocity_m_s": (PlantParams, "breakaway_velocity_m_s"),
        "oil_bulk_modulus_pa": (PlantParams, "oil_bulk_modulus_pa"),
        "hose_volume_m3": (PlantParams, "hose_volume_m3"),
        "hose_bulk_modulus_pa": (PlantParams, "hose_bulk_modulus_pa"),
        "pressure_lag_s": (SensingParams, "pressure_lag_s"),
        "pressure_dropout_reading_pa": (SensingParams, "pressure_dropout_reading_pa"),
        "encoder_resolution_rad": (SensingParams, "encoder_resolution_rad"),
        "encoder_noise_rad": (SensingParams, "encoder_noise_rad"),
        "encoder_offset_rad": (SensingParams, "encoder_offset_rad"),
        "hold_velocity_on_dropout": (SensingParams, "hold_velocity_on_dropout"),
        "resistance_torque_nm": (LimbParams, "resistance_torque_nm"),
        "resistance_velocity_rad_s": (LimbParams, "resistance_velocity_rad_s"),
        "reflex_gain_nm_s_per_rad": (LimbParams, "reflex_gain_nm_s_per_rad"),
        "reflex_threshold_rad_s": (LimbParams, "reflex_threshold_rad_s"),
        "reflex_tau_s": (LimbParams, "reflex_tau_s"),
        "valve_natural_frequency_rad_s": (ActuationParams, "valve_natural_frequency_rad_s"),
        "valve_damping_ratio": (ActuationParams, "valve_damping_ratio"),
    }
    for name, (cls, target) in targets.items():
        for end in getattr(tc, name):
            try:
                cls(**{target: end})
            except ValueError as exc:
                raise ValueError(
                    f"TierConfig.{name}={getattr(tc, name)!r} is drawn into {cls.__name__}.{target}, "
                    f"which refuses {end!r}: {exc}"
                ) from None


def _pair(obj: object, name: str) -> tuple:
    v = getattr(obj, name)
    if not (isinstance(v, (tuple, list)) and len(v) == 2):
        raise ValueError(f"{type(obj).__name__}.{name} must be a (low, high) pair, got {v!r}")
    return tuple(v)


#: The tiers' default ranges (``docs/realism.md`` gives each value's source).
TIERS: dict[str, TierConfig] = {
    "realistic": TierConfig(),
    "harsh": TierConfig(
        valve_tau_s=(2.5e-3, 8e-3),
        valve_rate_limit_fs_per_s=(170.0, 500.0),
        valve_deadband_frac=(0.01, 0.03),
        input_delay_steps=(2, 4),
        position_resolution_m=(2.8e-5, 2.8e-5),
        position_noise_m=(3.8e-5, 7.6e-5),
        position_offset_m=(-6.3e-5, 6.3e-5),
        velocity_filter_hz=(20.0, 50.0),
        pressure_noise_pa=(12.5e3, 25e3),
        pressure_offset_pa=(-125e3, 125e3),
        observation_delay_steps=(0, 1),
        knee_damping_nm_s_per_rad=(0.5, 3.0),
        sensor_faults=(1, 3),
        valve_stuck_faults=(0, 1),
        leak_growth_faults=(0, 1),
    ),
}

#: Pressure a 4-20 mA, 0-25 MPa transducer reads at the NAMUR NE43 low-alarm current of 3.6 mA [Pa].
NAMUR_LOW_READING_PA = (3.6 - 4.0) / 16.0 * 25e6

#: The v1 effects of the realistic tier (``docs/realism.md``, "v1 tiers", gives each source).
#: Pressures are absolute (the tank's 0-0.3 MPa gauge back pressure is 0.1-0.4 MPa absolute).
_V1_REALISTIC = {
    "supply_pressure_pa": (7e6, 10e6),
    "tank_pressure_pa": (0.1e6, 0.4e6),
    "valve_flow_scale": (0.9, 1.1),
    "coulomb_friction_n": (20.0, 60.0),
    "breakaway_ratio": (1.2, 1.5),
    "breakaway_velocity_m_s": (0.005, 0.015),
    "oil_bulk_modulus_pa": (1.4e9, 1.8e9),
    "air_fraction": (0.001, 0.005),
    "hose_volume_m3": (0.0, 6e-6),
    "hose_bulk_modulus_pa": (300e6, 1000e6),
    "pressure_lag_s": (0.3e-3, 0.7e-3),
    "pressure_dropout_reading_pa": (NAMUR_LOW_READING_PA, NAMUR_LOW_READING_PA),
    "hold_velocity_on_dropout": (1.0, 1.0),
    "resistance_torque_nm": (0.0, 5.0),
    "resistance_velocity_rad_s": (0.2, 0.5),
    "resistance_onset_s": (0.5, 6.0),
    "resistance_duration_s": (1.0, 4.0),
}
#: The v1 effects of the harsh tier: a wider supply range, worn seals, more air and longer hoses,
#: slower transducers whose broken loop reads 3.2-3.6 mA, a knee encoder mapped through the
#: linkage at the current angle, and a spastic wearer who resists.
_V1_HARSH = {
    **_V1_REALISTIC,
    "supply_pressure_pa": (5e6, 14e6),
    "tank_pressure_pa": (0.3e6, 0.6e6),
    "valve_flow_scale": (0.8, 1.2),
    "coulomb_friction_n": (60.0, 150.0),
    "breakaway_ratio": (1.5, 2.0),
    "air_fraction": (0.005, 0.02),
    "hose_volume_m3": (6e-6, 28e-6),
    "hose_bulk_modulus_pa": (100e6, 300e6),
    "pressure_lag_s": (0.7e-3, 1.1e-3),
    "pressure_dropout_reading_pa": ((3.2 - 4.0) / 16.0 * 25e6, NAMUR_LOW_READING_PA),
    "valve_rate_limit_fs_per_s": (83.0, 250.0),
    "position_resolution_m": (0.0, 0.0),
    "position_noise_m": (0.0, 0.0),
    "position_offset_m": (0.0, 0.0),
    "encoder_resolution_rad": (2 * math.pi / 16384, 2 * math.pi / 16384),
    "encoder_noise_rad": (5.2e-4, 1.05e-3),
    "encoder_offset_rad": (-8.7e-4, 8.7e-4),
    "resistance_torque_nm": (5.0, 30.0),
    "reflex_gain_nm_s_per_rad": (2.0, 12.0),
    "reflex_threshold_rad_s": (0.35, 1.05),
    "reflex_tau_s": (0.05, 0.12),
}
TIERS["realistic-v1"] = replace(TIERS["realistic"], **_V1_REALISTIC)
TIERS["harsh-v1"] = replace(TIERS["harsh"], **_V1_HARSH)
#: harsh-v1 with the stuck-valve window shortened from 10-100 ms to 10-50 ms: a spool that jams
#: longer leaves no controller, not even one that knows the episode's draw, inside the bound
#: (docs/realism.md, "The hardest tier's bound"). Every other draw is harsh-v1's, bit for bit.
TIERS["harsh-v2"] = replace(TIERS["harsh-v1"], valve_stuck_duration_s=(0.01, 0.05))
#: The tiers whose draw includes the v1 effects.
V1_TIERS: tuple[str, ...] = ("realistic-v1", "harsh-v1", "harsh-v2")

TIER_CONFIG_DTYPE = record_dtype(TierConfig)


@nb.njit(cache=True, error_model="numpy")
def _count(lo_hi, key, c):  # pragma: no cover - compiled
    """Integer uniform on low..high inclusive."""
    return int(lo_hi[0]) + int(uniform(key, c) * (lo_hi[1] - lo_hi[0] + 1.0))


@nb.njit(cache=True, error_model="numpy")
def _add_window(w, on, off, value):  # pragma: no cover - compiled
    for j in range(N_WINDOWS):
        if w[j, 0] == np.inf:
            w[j, 0] = on
            w[j, 1] = off
            w[j, 2] = value
            return


@nb.njit(cache=True, error_model="numpy")
def _signed(lo_hi, key, c):  # pragma: no cover - compiled
    return (1.0 if uniform(key, c + 1) < 0.5 else -1.0) * uniform_in(lo_hi, key, c)


@nb.njit(cache=True, error_model="numpy")
def _sensor_fault(f, channel, mode, tc, key, c):  # pragma: no cover - compiled
    """Add one sensor fault of (channel 0..2, mode 0..3) to schedule f."""
    on = uniform_in(tc.fault_onset_s, key, c)
    if mode == 2:
        dur = uniform_in(tc.freeze_duration_s, key, c + 1)
    elif mode == 3:
        dur = uniform_in(tc.dropout_duration_s, key, c + 1)
    else:
        dur = uniform_in(tc.fault_duration_s, key, c + 1)
    if mode == 0:
        v = _signed(tc.position_bias_m if channel == 0 else tc.pressure_bias_pa, key, c + 2)
    elif mode == 1:
        v = _signed(tc.position_drift_m_s if channel == 0 else tc.pressure_drift_pa_s, key, c + 2)
    else:
        v = 0.0
    off = on + dur
    if channel == 0:
        w = (f.position_bias, f.position_drift, f.position_freeze, f.position_dropout)[mode]
    elif channel == 1:
        w = (f.pressure_bore_bias, f.pressure_bore_drift, f.pressure_bore_freeze, f.pressure_bore_dropout)[mode]
    else:
        w = (f.pressure_rod_bias, f.pressure_rod_drift, f.pressure_rod_freeze, f.pressure_rod_dropout)[mode]
    _add_window(w, on, off, v)


@nb.njit(cache=True, error_model="numpy")
def _draw_v1(plant, act, sen, limb, tc, key):  # pragma: no cover - compiled
    """The v1 effects' draw (counters from V1_STREAM); the identity ranges reproduce the v0 records."""
    c = np.int64(V1_STREAM)  # an int64, not a literal: every call compiles one uniform_in
    plant.supply_pressure_pa = uniform_in(tc.supply_pressure_pa, key, c)
    plant.tank_pressure_pa = uniform_in(tc.tank_pressure_pa, key, c + 1)
    plant.valve_gain_m3_per_s *= uniform_in(tc.valve_flow_scale, key, c + 2)
    plant.coulomb_friction_n = uniform_in(tc.coulomb_friction_n, key, c + 3)
    plant.breakaway_friction_n = plant.coulomb_friction_n * uniform_in(tc.breakaway_ratio, key, c + 4)
    plant.breakaway_velocity_m_s = uniform_in(tc.breakaway_velocity_m_s, key, c + 5)
    plant.oil_bulk_modulus_pa = uniform_in(tc.oil_bulk_modulus_pa, key, c + 6)
    plant.air_fraction = uniform_in(tc.air_fraction, key, c + 7)
    plant.hose_volume_m3 = uniform_in(tc.hose_volume_m3, key, c + 8)
    plant.hose_bulk_modulus_pa = uniform_in(tc.hose_bulk_modulus_pa, key, c + 9)
    sen.pressure_lag_s = uniform_in(tc.pressure_lag_s, key, c + 10)
    sen.pressure_dropout_reading_pa = uniform_in(tc.pressure_dropout_reading_pa, key, c + 11)
    sen.encoder_resolution_rad = uniform_in(tc.encoder_resolution_rad, key, c + 12)
    sen.encoder_noise_rad = uniform_in(tc.encoder_noise_rad, key, c + 13)
    sen.encoder_offset_rad = uniform_in(tc.encoder_offset_rad, key, c + 14)
    sen.hold_velocity_on_dropout = uniform_in(tc.hold_velocity_on_dropout, key, c + 15)
    limb.resistance_torque_nm = uniform_in(tc.resistance_torque_nm, key, c + 16)
    limb.resistance_velocity_rad_s = uniform_in(tc.resistance_velocity_rad_s, key, c + 17)
    limb.resistance_on_s = uniform_in(tc.resistance_onset_s, key, c + 18)
    limb.resistance_off_s = limb.resistance_on_s + uniform_in(tc.resistance_duration_s, key, c + 19)
    limb.reflex_gain_nm_s_per_rad = uniform_in(tc.reflex_gain_nm_s_per_rad, key, c + 20)
    limb.reflex_threshold_rad_s = uniform_in(tc.reflex_threshold_rad_s, key, c + 21)
    limb.reflex_tau_s = uniform_in(tc.reflex_tau_s, key, c + 22)
    act.valve_natural_frequency_rad_s = uniform_in(tc.valve_natural_frequency_rad_s, key, c + 23)
    act.valve_damping_ratio = uniform_in(tc.valve_damping_ratio, key, c + 24)


@nb.njit(cache=True, error_model="numpy")
def draw_tier(plant, act, sen, limb, faults, tc, key):  # pragma: no cover - compiled
    """Overwrite the chain, limb and tier-fault records with one draw of a tier (counters from TIER_STREAM)."""
    _draw_v1(plant, act, sen, limb, tc, key)
    c = np.int64(TIER_STREAM)  # an int64, not a literal: every call compiles one uniform_in
    act.valve_tau_s = uniform_in(tc.valve_tau_s, key, c)
    act.valve_rate_limit_fs_per_s = uniform_in(tc.valve_rate_limit_fs_per_s, key, c + 1)
    act.valve_deadband_frac = uniform_in(tc.valve_deadband_frac, key, c + 2)
    act.input_delay_steps = _count(tc.input_delay_steps, key, c + 3)
    sen.position_resolution_m = uniform_in(tc.position_resolution_m, key, c + 4)
    sen.position_noise_m = uniform_in(tc.position_noise_m, key, c + 5)
    sen.position_offset_m = uniform_in(tc.position_offset_m, key, c + 6)
    sen.velocity_filter_hz = uniform_in(tc.velocity_filter_hz, key, c + 7)
    sen.pressure_noise_pa = uniform_in(tc.pressure_noise_pa, key, c + 8)
    sen.pressure_offset_bore_pa = uniform_in(tc.pressure_offset_pa, key, c + 9)
    sen.pressure_offset_rod_pa = uniform_in(tc.pressure_offset_pa, key, c + 10)
    sen.observation_delay_steps = _count(tc.observation_delay_steps, key, c + 11)
    body = uniform_in(tc.body_mass_kg, key, c + 12)
    height = uniform_in(tc.body_height_m, key, c + 13)
    shank = uniform_in(tc.limb_length_fraction, key, c + 14) * height
    limb.mass_kg = uniform_in(tc.limb_mass_fraction, key, c + 15) * body
    limb.com_distance_m = uniform_in(tc.limb_com_fraction, key, c + 16) * shank
    gyration = uniform_in(tc.limb_gyration_fraction, key, c + 17) * shank
    limb.inertia_kg_m2 = limb.mass_kg * gyration * gyration
    limb.damping_nm_s_per_rad = uniform_in(tc.knee_damping_nm_s_per_rad, key, c + 18)
    limb.passive_scale = uniform_in(tc.passive_scale, key, c + 19)
    limb.hip_flexion_deg = uniform_in(tc.hip_flexion_deg, key, c + 20)
    c += 32
    for _ in range(_count(tc.sensor_faults, key, c)):
        channel = min(int(uniform(key, c + 1) * 3.0), 2)
        mode = min(int(uniform(key, c + 2) * 4.0), 3)
        _sensor_fault(faults, channel, mode, tc, key, c + 3)
        c += 8
    c += 1
    for _ in range(_count(tc.valve_stuck_faults, key, c)):
        on = uniform_in(tc.fault_onset_s, key, c + 1)
        _add_window(faults.valve_stuck, on, on + uniform_in(tc.valve_stuck_duration_s, key, c + 2), 0.0)
        c += 3
    c += 1
    for _ in range(_count(tc.leak_growth_faults, key, c)):
        on = uniform_in(tc.fault_onset_s, key, c + 1)
        ramp = uniform_in(tc.leak_growth_ramp_s, key, c + 2)
        _add_window(faults.leak_growth, on, on + ramp, uniform_in(tc.leak_growth_m3_per_s_pa, key, c + 3))
        c += 4
