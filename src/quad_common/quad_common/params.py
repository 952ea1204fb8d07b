"""Physical parameters of the quadrotor (DESIGN.md §3, the paper's Table 1).

One frozen dataclass, validated once. Its field defaults are the one source
of the vehicle's numbers: the nodes declare their parameters from them, and
``quad_sim/config/quad_sim.yaml`` is tested to carry the same values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_common.errors import InvalidParameterError

__all__ = [
    "DEFAULT_PLANT",
    "DT_INTERNAL_S",
    "HORIZON_STEPS",
    "PHYSICAL_PARAM_SPECS",
    "PLANTS",
    "TICK_S",
    "VEHICLE_HORIZON_S",
    "InvalidParameterError",
    "Mixer",
    "ParamSpec",
    "QuadParams",
    "check_rate",
    "reference_steps",
]

# The paper's control period Ts and horizon N (DESIGN.md §7): the defaults of every node's ``dt``/``rate_hz`` and
# ``horizon`` parameters and of the in-process tools. Code takes them from its parameters, never as literals.
TICK_S = 0.1
HORIZON_STEPS = 20  # a reference horizon carries HORIZON_STEPS + 1 points


VEHICLE_HORIZON_S = 0.5  # prediction horizon [s] of every vehicle but the paper's (whose 20 ticks of 0.1 s stay)


def reference_steps(dt: float) -> int:
    """Steps N of the reference horizon traj_gen publishes at tick ``dt`` (N + 1 points): the paper's 20, or
    :data:`VEHICLE_HORIZON_S` in ticks where that is longer (at 100 Hz: 50), so that the controllers' own
    horizons (``MPCConfig.for_vehicle``, ``NMPCConfig.for_vehicle``) are covered by reference points."""
    if not (math.isfinite(dt) and dt > 0):
        raise InvalidParameterError("dt", dt, "must be a finite number > 0")
    return max(HORIZON_STEPS, math.ceil(VEHICLE_HORIZON_S / dt - 1e-9))


# The plants quad_sim can step (quad_sim.simulator.make_plant): this project's equations, or RotorPy's Multirotor.
PLANTS: tuple[str, ...] = ("builtin", "rotorpy")
DEFAULT_PLANT = "builtin"
DT_INTERNAL_S = 0.001  # the builtin plant's RK4 step (quad_sim.SimConfig.dt_internal's default)


def check_rate(rate_hz: float, dt_internal: float = DT_INTERNAL_S) -> float:
    """The loop's tick period [s] for ``rate_hz``, or InvalidParameterError naming ``rate_hz``.

    One rate drives sim, traj_gen, controller and recorder. It must lie in [1, 1000] Hz, give a whole number
    of nanoseconds per tick (stamps are integers) and a whole number of the plant's integration steps
    ``dt_internal`` (a tick that is not a multiple of the step would be integrated with another step).
    """
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not math.isfinite(rate_hz):
        raise InvalidParameterError("rate_hz", rate_hz, "must be a finite number")
    if not 1.0 <= rate_hz <= 1000.0:
        raise InvalidParameterError("rate_hz", rate_hz, "must lie in [1, 1000] Hz")
    period_ns = 1e9 / rate_hz
    if abs(period_ns - round(period_ns)) > 1e-6:
        raise InvalidParameterError("rate_hz", rate_hz, f"gives a tick of {period_ns} ns, not a whole number")
    steps = (1.0 / rate_hz) / dt_internal
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise InvalidParameterError(
            "rate_hz",
            rate_hz,
            f"its tick {1e3 / rate_hz:g} ms is not a whole number of the plant's integration step "
            f"{dt_internal * 1e3:g} ms (dt_internal); e.g. 10, 20, 25, 50, 100, 200, 250, 500 or 1000 Hz",
        )
    return 1.0 / rate_hz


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
    ParamSpec("k", 1e-9, 100.0, "lift constant: rotor force f_i = k u_i [N per input unit, (rad/s)^2 or N]"),
    ParamSpec("b", 0.0, 100.0, "rotor drag constant: yaw torque b u_i [N m per input unit]"),
    ParamSpec("A_k", 0.0, 10.0, "aerodynamic coefficient of eqs. (30)-(31) [kg/s]; 0 turns aerodynamics off"),
    ParamSpec("Ixx", 1e-6, 100.0, "roll inertia [kg m^2]"),
    ParamSpec("Iyy", 1e-6, 100.0, "pitch inertia [kg m^2]"),
    ParamSpec("Izz", 1e-6, 100.0, "yaw inertia [kg m^2]"),
    ParamSpec("u_min", 0.0, 1e8, "lower input limit, in the vehicle's input quantity (omega^2 or N)"),
    ParamSpec("u_max", 0.0, 1e8, "upper input limit, in the vehicle's input quantity (omega^2 or N)"),
)


Mixer = tuple[
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
]


@dataclass(frozen=True)
class QuadParams:
    """Quadrotor constants. Units as in :data:`PHYSICAL_PARAM_SPECS`.

    The defaults are the paper's vehicle. Any other vehicle comes from its vehicle file
    (:meth:`quad_common.vehicle.Vehicle.to_quad_params`), which sets ``mixer`` (the (4, 4) map from the rotor
    inputs to ``[T, tau_x, tau_y, tau_z]``, any layout), the products of inertia and its name. ``mixer = None``
    is the paper's "+" layout built from ``k``, ``l`` and ``b``; with a mixer, ``k``, ``l`` and ``b`` are the
    vehicle's mean thrust coefficient, hub distance and yaw coefficient (the paper's ``A_k`` terms use ``l``).
    """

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
    Ixy: float = 0.0
    Ixz: float = 0.0
    Iyz: float = 0.0
    mixer: Mixer | None = None
    vehicle: str = "paper"  # the vehicle file's name, for messages and artifacts
    input_quantity: str = "omega_squared"  # what u_i is: "omega_squared" [(rad/s)^2] or "thrust" [N]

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
        if self.input_quantity not in ("omega_squared", "thrust"):
            raise InvalidParameterError("input_quantity", self.input_quantity, "must be 'omega_squared' or 'thrust'")
        self._check_inertia_and_mixer()
        hover = self.hover_u
        if not all(self.u_min <= h <= self.u_max for h in hover):
            raise InvalidParameterError(
                "m", self.m, f"hover needs u = {[round(h, 6) for h in hover]}, outside [{self.u_min}, {self.u_max}]"
            )

    def _check_inertia_and_mixer(self) -> None:
        for name in ("Ixy", "Ixz", "Iyz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidParameterError(name, value, "must be a finite number")
        if np.linalg.eigvalsh(self.inertia_matrix()).min() <= 0.0:
            raise InvalidParameterError("Ixx", self.Ixx, "the inertia matrix must be positive definite")
        if self.mixer is not None:
            arr = np.asarray(self.mixer, dtype=float)
            if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
                raise InvalidParameterError("mixer", self.mixer, "must be 4 rows of 4 finite numbers")
            if np.linalg.matrix_rank(arr) < 4:
                raise InvalidParameterError("mixer", self.mixer, "must have rank 4 (thrust and three moments)")

    @property
    def diagonal_inertia(self) -> bool:
        """No products of inertia (the paper's case: the Euler equations decouple)."""
        return self.Ixy == 0.0 and self.Ixz == 0.0 and self.Iyz == 0.0

    def inertia_matrix(self) -> NDArray[np.float64]:
        """The (3, 3) inertia [kg m^2]."""
        return np.array(
            [[self.Ixx, self.Ixy, self.Ixz], [self.Ixy, self.Iyy, self.Iyz], [self.Ixz, self.Iyz, self.Izz]],
            dtype=float,
        )

    def mixer_array(self) -> NDArray[np.float64]:
        """M with ``[T, tau_x, tau_y, tau_z] = M u``: the vehicle's, or the paper's "+" from k, l, b (eqs. 1-2)."""
        if self.mixer is not None:
            return np.array(self.mixer, dtype=float)
        k, lk, b = self.k, self.l * self.k, self.b
        return np.array([[k, k, k, k], [0.0, -lk, 0.0, lk], [-lk, 0.0, lk, 0.0], [-b, b, -b, b]])

    @property
    def hover_u(self) -> tuple[float, float, float, float]:
        """Per-rotor inputs that balance gravity with no moment (least norm): m g / (4 k) each for the paper."""
        if self.mixer is None:
            h = self.hover_input
            return (h, h, h, h)
        mixer = self.mixer_array()
        wrench = np.array([self.m * self.g, 0.0, 0.0, 0.0])
        a, b_, c, d = (float(v) for v in mixer.T @ np.linalg.solve(mixer @ mixer.T, wrench))
        return (a, b_, c, d)

    @property
    def hover_input(self) -> float:
        """Per-rotor input that balances gravity: m g / (4 k) (the mean of :attr:`hover_u` for a general mixer)."""
        if self.mixer is None:
            return self.m * self.g / (4.0 * self.k)
        return float(np.mean(self.hover_u))

    @property
    def thrust_range(self) -> tuple[float, float]:
        """Collective thrust [N] with every rotor at u_min and at u_max."""
        row = float(np.sum(self.mixer_array()[0]))
        return (row * self.u_min, row * self.u_max)

    def with_overrides(self, changes: Mapping[str, float]) -> QuadParams:
        """The same vehicle with some of :data:`PHYSICAL_PARAM_SPECS` changed (a node's parameters).

        Values equal to the current ones are no change. A vehicle with its own mixer refuses ``k``, ``l`` and
        ``b``: they would change nothing its mixer says (edit the vehicle file instead).
        """
        names = {spec.name for spec in PHYSICAL_PARAM_SPECS}
        wanted: dict[str, Any] = {}
        for name, value in changes.items():
            if name not in names:
                raise InvalidParameterError(name, value, "is not a physical parameter")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InvalidParameterError(name, value, "must be a number")
            if float(value) != getattr(self, name):
                wanted[name] = float(value)
        if self.mixer is not None:
            for name in ("k", "l", "b"):
                if name in wanted:
                    raise InvalidParameterError(
                        name,
                        wanted[name],
                        f"vehicle {self.vehicle!r} has its own mixer (any layout): {name} would change nothing; "
                        "edit its vehicle file instead",
                    )
        return replace(self, **wanted) if wanted else self

    @property
    def aero_off(self) -> QuadParams:
        """The same vehicle without the aerodynamic terms (the nominal model)."""
        return replace(self, A_k=0.0)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> QuadParams:
        """Build from a mapping, ignoring keys that are not physical constants."""
        names = {spec.name for spec in PHYSICAL_PARAM_SPECS}
        numbers: dict[str, Any] = {key: float(val) for key, val in values.items() if key in names}
        return cls(**numbers)
