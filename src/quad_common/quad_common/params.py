"""Physical parameters of the quadrotor (DESIGN.md §3, the paper's Table 1).

One frozen dataclass, validated once. Its field defaults are the one source
of the vehicle's numbers: the nodes declare their parameters from them, and
``quad_sim/config/quad_sim.yaml`` is tested to carry the same values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from quad_common.errors import InvalidParameterError

__all__ = ["HORIZON_STEPS", "PHYSICAL_PARAM_SPECS", "TICK_S", "InvalidParameterError", "ParamSpec", "QuadParams"]

# The paper's control period Ts and horizon N (DESIGN.md §7): the defaults of every node's ``dt``/``rate_hz`` and
# ``horizon`` parameters and of the in-process tools. Code takes them from its parameters, never as literals.
TICK_S = 0.1
HORIZON_STEPS = 20  # a reference horizon carries HORIZON_STEPS + 1 points


@dataclass(frozen=True)
class ParamSpec:
    """Range and meaning of one scalar parameter (feeds ParameterDescriptor)."""

    name: str
    low: float
    high: float
    description: str


# Ranges are wide enough for any reasonable multirotor, tight enough to catch
# unit mistakes (grams for kilograms) and sign errors.
PHYSICAL_PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("g", 0.1, 30.0, "gravitational acceleration [m/s^2], along -z (ENU)"),
    ParamSpec("m", 0.01, 100.0, "vehicle mass [kg]"),
    ParamSpec("l", 0.01, 5.0, "arm length, centre to rotor [m]"),
    ParamSpec("k", 1e-4, 100.0, "lift constant: rotor force f_i = k u_i [N per (rad/s)^2]"),
    ParamSpec("b", 0.0, 100.0, "rotor drag constant: yaw torque b u_i [N m per (rad/s)^2]"),
    ParamSpec("A_k", 0.0, 10.0, "aerodynamic coefficient of eqs. (30)-(31) [kg/s]; 0 turns aerodynamics off"),
    ParamSpec("Ixx", 1e-4, 100.0, "roll inertia [kg m^2]"),
    ParamSpec("Iyy", 1e-4, 100.0, "pitch inertia [kg m^2]"),
    ParamSpec("Izz", 1e-4, 100.0, "yaw inertia [kg m^2]"),
    ParamSpec("u_min", 0.0, 1e4, "lower input limit, u_i = omega_i^2 [(rad/s)^2]"),
    ParamSpec("u_max", 0.0, 1e4, "upper input limit, u_i = omega_i^2 [(rad/s)^2]"),
)


@dataclass(frozen=True)
class QuadParams:
    """Quadrotor constants. Units as in :data:`PHYSICAL_PARAM_SPECS`."""

    g: float = 9.81
    m: float = 2.0
    l: float = 0.25
    k: float = 1.0
    b: float = 0.2
    A_k: float = 0.2
    Ixx: float = 1.2
    Iyy: float = 1.2
    Izz: float = 2.3
    u_min: float = 0.0
    u_max: float = 9.0

    def __post_init__(self) -> None:
        for spec in PHYSICAL_PARAM_SPECS:
            value = getattr(self, spec.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InvalidParameterError(spec.name, value, "must be a number")
            if not math.isfinite(value):
                raise InvalidParameterError(spec.name, value, "must be finite")
            if not spec.low <= value <= spec.high:
                raise InvalidParameterError(spec.name, value, f"must lie in [{spec.low}, {spec.high}]")
        if self.u_max <= self.u_min:
            raise InvalidParameterError("u_max", self.u_max, f"must exceed u_min = {self.u_min}")
        hover = self.hover_input
        if not self.u_min <= hover <= self.u_max:
            raise InvalidParameterError(
                "m", self.m, f"hover needs u_i = m g / (4 k) = {hover:.3f}, outside [{self.u_min}, {self.u_max}]"
            )

    @property
    def hover_input(self) -> float:
        """Per-rotor input that balances gravity: m g / (4 k)."""
        return self.m * self.g / (4.0 * self.k)

    @property
    def aero_off(self) -> QuadParams:
        """The same vehicle without the aerodynamic terms (the nominal model)."""
        return replace(self, A_k=0.0)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> QuadParams:
        """Build from a mapping, ignoring keys that are not physical constants."""
        names = {f.name for f in fields(cls)}
        return cls(**{key: float(val) for key, val in values.items() if key in names})
