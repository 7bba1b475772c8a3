"""Physical parameters of the EHA knee joint, in SI units.

Every field carries its unit in its name and a docstring saying where the value comes
from. Table 1 of Song & Yang (2023) is printed in mixed cm / N/cm^2 / kg units; the
conversions are done here once. Values that differ from the printed ones are marked
"deviation" and explained in ``docs/deviations.md``.

Variants are made with :func:`dataclasses.replace`, which re-runs validation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["GeometryParams", "PlantParams", "VALVE_MODELS"]

#: Valve flow laws understood by the kernel (index = code used in the packed array).
VALVE_MODELS: tuple[str, ...] = ("velocity_sign", "input_sign")

_CM = 1e-2
_CM2 = 1e-4
_CM3 = 1e-6


def _require_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive finite number, got {value!r}")


def _require_nonnegative(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a non-negative finite number, got {value!r}")


@dataclass(frozen=True, slots=True)
class GeometryParams:
    """Knee linkage of paper Fig. 1 and Eqs. (10)-(11).

    The joint angle is ``theta = theta2(y) + theta_offset`` with
    ``theta2(y) = arccos((l6^2 + l5^2 - (y + l7)^2) / (2 l6 l5))``.
    """

    l1_m: float = 6 * _CM
    """Mechanical length l1 (Table 1: 6 cm)."""
    l2_m: float = 26 * _CM
    """Mechanical length l2 (Table 1: 26 cm)."""
    l3_m: float = 7 * _CM
    """Mechanical length l3 (Table 1: 7 cm)."""
    l4_m: float = 5 * _CM
    """Mechanical length l4 (Table 1: 5 cm)."""
    l7_m: float = 13 * _CM
    """Mechanical length l7, cylinder length at zero stroke (Table 1: 13 cm)."""

    def __post_init__(self) -> None:
        _require_positive(self, "l1_m", "l2_m", "l3_m", "l4_m", "l7_m")

    @property
    def l5_m(self) -> float:
        """l5 = hypot(l1, l2): not printed, derived (deviations page, item G1)."""
        return math.hypot(self.l1_m, self.l2_m)

    @property
    def l6_m(self) -> float:
        """l6 = hypot(l3, l4): not printed, derived (deviations page, item G1)."""
        return math.hypot(self.l3_m, self.l4_m)

    @property
    def theta1_rad(self) -> float:
        """theta1 = atan(l1 / l2): not printed, derived (deviations page, item G2)."""
        return math.atan2(self.l1_m, self.l2_m)

    @property
    def theta3_rad(self) -> float:
        """theta3 = atan(l4 / l3): not printed, derived (deviations page, item G2)."""
        return math.atan2(self.l4_m, self.l3_m)

    @property
    def theta_offset_rad(self) -> float:
        """theta1 + theta3 [rad]."""
        return self.theta1_rad + self.theta3_rad


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Hydraulic and mechanical parameters of the EHA (paper Eqs. 1-4, Table 1), SI."""

    mass_kg: float = 15.0
    """Equivalent load on the piston rod m (Table 1: 15 kg)."""
    friction_n_s_per_m: float = 950.0
    """Combined viscous friction c (Table 1: 950, unit unprinted; read as N s/m)."""
    area_bore_m2: float = 7 * _CM2
    """Piston area of the non-rod chamber S1 (Table 1: 7 cm^2)."""
    area_rod_m2: float = 3 * _CM2
    """Piston area of the rod chamber S2 (Table 1: 3 cm^2)."""
    bulk_modulus_pa: float = 9e8
    """Effective bulk modulus beta_e (Table 1: 9e4 N/cm^2 = 9e8 Pa)."""
    valve_gain_m3_per_s: float = 0.95 * _CM3
    """Valve flow/signal gain k_s per valve unit (Table 1: 0.95, read as cm^3/s per unit)."""
    volume_bore_m3: float = 85 * _CM3
    """Initial volume of the non-rod chamber V1 at y = 0 (Table 1: 85 cm^3)."""
    volume_rod_m3: float = 65 * _CM3
    """Initial volume of the rod chamber V2 at y = 0. Deviation: printed 6.5 cm^3, which
    gives a negative volume for y > 2.17 cm; 65 cm^3 (a dropped digit) is chosen."""
    stroke_min_m: float = 0.0516
    """Lower end stop of the rod. Not in the paper: y at theta = 54.9 deg (knee ROM)."""
    stroke_max_m: float = 0.1379
    """Upper end stop of the rod. Not in the paper: y at theta = 130 deg (knee ROM)."""
    charge_pressure_pa: float = 0.5e6
    """Lowest chamber pressure, held by ideal anti-cavitation check valves fed at this
    charge pressure. Not in the paper (deviations page, item P1: without them the
    paper's leakages empty the chambers)."""
    relief_pressure_pa: float = 21e6
    """Highest chamber pressure, held by ideal relief valves. Not in the paper (item P1)."""
    internal_leak_coeff_m3_per_s_pa: float = 0.0
    """Pressure-driven internal leakage Cli*(P1 - P2) on top of the paper's Qli(t).
    Zero in the paper; randomised in the ``random`` scenario."""
    initial_pressure_rod_pa: float = 2e6
    """Rod-chamber pressure P2 at reset; P1 is set so that x3 = 0 (paper: x3(0) = 0)."""
    valve_model: str = "velocity_sign"
    """Flow law: ``velocity_sign`` is paper Eq. (3) (gain switches with sign of dy/dt);
    ``input_sign`` switches with the sign of u (common in the EHA literature)."""

    def __post_init__(self) -> None:
        _require_positive(
            self,
            "mass_kg",
            "area_bore_m2",
            "area_rod_m2",
            "bulk_modulus_pa",
            "valve_gain_m3_per_s",
            "volume_bore_m3",
            "volume_rod_m3",
            "stroke_max_m",
            "relief_pressure_pa",
            "initial_pressure_rod_pa",
        )
        _require_nonnegative(
            self, "friction_n_s_per_m", "stroke_min_m", "charge_pressure_pa", "internal_leak_coeff_m3_per_s_pa"
        )
        if self.stroke_min_m >= self.stroke_max_m:
            raise ValueError(
                f"PlantParams.stroke_min_m ({self.stroke_min_m}) must be below stroke_max_m ({self.stroke_max_m})"
            )
        if self.volume_rod_m3 - self.area_rod_m2 * self.stroke_max_m <= 0:
            raise ValueError(
                "PlantParams.volume_rod_m3 must exceed area_rod_m2 * stroke_max_m so that the rod chamber keeps "
                f"a positive volume over the stroke (got {self.volume_rod_m3} <= "
                f"{self.area_rod_m2 * self.stroke_max_m})"
            )
        if self.charge_pressure_pa >= self.relief_pressure_pa:
            raise ValueError("PlantParams.charge_pressure_pa must be below relief_pressure_pa")
        if self.valve_model not in VALVE_MODELS:
            raise ValueError(f"PlantParams.valve_model must be one of {VALVE_MODELS}, got {self.valve_model!r}")

    @property
    def area_ratio(self) -> float:
        """Rho = S1 / S2 (paper Eq. 3)."""
        return self.area_bore_m2 / self.area_rod_m2

    def initial_pressures_pa(self) -> tuple[float, float]:
        """(P1, P2) at reset: P2 as set, P1 such that P1 S1 = P2 S2 (x3 = 0)."""
        p2 = self.initial_pressure_rod_pa
        return p2 * self.area_rod_m2 / self.area_bore_m2, p2

    def to_array(self) -> np.ndarray:
        """Pack into the float64 row the compiled kernel reads (layout: ``plant.P_*``)."""
        values = []
        for f in fields(self):
            v = getattr(self, f.name)
            values.append(float(VALVE_MODELS.index(v)) if f.name == "valve_model" else float(v))
        return np.asarray(values, dtype=np.float64)


#: Order of the packed plant row; the kernel indexes it with these constants.
PLANT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(PlantParams))
