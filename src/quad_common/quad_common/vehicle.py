"""Vehicle descriptions: one YAML file per vehicle, the single source of every vehicle number (issue 14).

Why a file and not :class:`~quad_common.params.QuadParams`: ``QuadParams`` can only say the paper's vehicle
(four rotors in "+" at one arm, one thrust and one drag coefficient, a diagonal inertia, ``u = omega^2``). A real
vehicle ("x" layout, rotor speeds in rad/s, motor lag, RotorPy's drag terms) needs more, and every consumer
(simulator, controllers, training, reports) must read the same numbers. This module holds the typed record,
its validation and the loader. ``Vehicle.to_quad_params`` is what the simulator and the controllers read.

Conventions (each one is a promise a plant adapter relies on):

- **Frames.** Body frame FLU (x forward, y left, z up, REP 103); every rotor's thrust points along body +z.
  World frame ENU, gravity ``gravity`` along world -z. Positions are of the rotor hubs relative to the centre
  of mass [m]; the inertia is about the centre of mass in body axes [kg m^2].
- **Allocation.** Each rotor i has an *allocation variable* ``a_i``: ``u_i`` for ``omega_squared`` and
  ``thrust`` inputs, ``u_i**2`` for ``omega`` inputs (the allocation works in omega^2, so the map stays
  linear). Rotor force ``f_i = k_i a_i`` along body +z, so ``tau = r_i x f_i`` gives
  ``tau_x = k_i y_i a_i`` and ``tau_y = -k_i x_i a_i``; the drag (yaw) torque is ``tau_z = -spin_i c_i a_i``.
  :meth:`Vehicle.mixer` is the (4, N) matrix of ``[T, tau_x, tau_y, tau_z] = M a``.
- **Spin.** ``spin = +1``: the propeller turns counter-clockwise seen from above (its angular velocity points
  along body +z), so the drag torque it puts on the body is ``-c_i a_i`` about body z; ``spin = -1`` the
  opposite. The paper's ``tau_psi = b (-u1 + u2 - u3 + u4)`` is spins ``(+1, -1, +1, -1)``.
- **Input quantity.** ``omega_squared``: ``u = omega^2`` [(rad/s)^2], coefficients per (rad/s)^2 (the paper's).
  ``omega``: ``u = omega`` [rad/s], coefficients still per (rad/s)^2 (``f = k omega^2``; RotorPy's
  ``cmd_motor_speeds``). ``thrust``: ``u = f`` [N] per rotor, so ``k = 1`` and ``c`` is N m per N
  (RotorPy's ``cmd_motor_thrusts``, ``k_m / k_eta``). Limits ``u_min``/``u_max`` are in the input quantity.

RotorPy 3.0.0 (``rotorpy.vehicles.multirotor.Multirotor``), read from its source:

- state ``q`` is ``[x, y, z, w]`` (scalar last, scipy); ``R = Rotation.from_quat(q).as_matrix()`` maps body
  to world, world z up (weight ``[0, 0, -m g]``, ``g = 9.81`` fixed), ``w`` is the body rate in body axes.
- rotor numbering: the order of ``quad_params['rotor_pos']`` (``r1``, ``r2``, ...) indexes ``rotor_directions``,
  ``rotor_speeds`` and ``cmd_motor_speeds``; our ``rotors[i]`` is RotorPy's ``r{i+1}``, same order.
- thrust ``k_eta omega_i^2`` along body +z; moment ``r_i x f_i`` plus the yaw moment
  ``M_z = rotor_directions_i k_m omega_i^2`` (``compute_body_wrench``). So ``rotor_directions`` is the sign of
  the yaw moment on the body and **``rotor_directions = -spin``**: RotorPy's Hummingbird ``[1, -1, 1, -1]`` is
  our spins ``(-1, +1, -1, +1)``. Its allocation ``f_to_TM`` (in forces) times ``diag(k_eta)`` is our mixer.
- :meth:`Vehicle.to_rotorpy_params` builds RotorPy's ``quad_params`` dict from a vehicle by these rules.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from quad_common.errors import InvalidParameterError, VehicleError
from quad_common.params import QuadParams

__all__ = [
    "DEFAULT_VEHICLE",
    "DOCUMENT",
    "INPUT_QUANTITIES",
    "IN_MEMORY",
    "VEHICLES",
    "Aerodynamics",
    "Rotor",
    "RotorPyAero",
    "RotorPyGains",
    "Vehicle",
    "VehicleError",
    "load_vehicle",
    "vehicle_from_mapping",
    "vehicle_params",
]

FloatArray = NDArray[np.float64]
Vector3 = tuple[float, float, float]
Matrix3 = tuple[Vector3, Vector3, Vector3]

VEHICLES: Final[tuple[str, ...]] = ("paper", "hummingbird", "crazyflie")
DEFAULT_VEHICLE: Final[str] = "paper"
INPUT_QUANTITIES: Final[tuple[str, ...]] = ("omega_squared", "omega", "thrust")
IN_MEMORY: Final[str] = "<Vehicle>"  # the path a VehicleError names for a record built in code
DOCUMENT: Final[str] = "<document>"  # the field a VehicleError names when the file as a whole is unusable


@dataclass(frozen=True)
class Rotor:
    """One rotor: hub position (body FLU, m), spin (+1 counter-clockwise seen from above) and coefficients.

    ``thrust_coefficient`` k: N per allocation unit; ``yaw_moment_coefficient`` c >= 0: N m per allocation unit,
    its sign given by ``spin`` (module docstring).
    """

    position: Vector3
    spin: int
    thrust_coefficient: float
    yaw_moment_coefficient: float


@dataclass(frozen=True)
class RotorPyAero:
    """RotorPy 3.0.0's own aerodynamic coefficients, under its ``quad_params`` key names, for a RotorPy plant."""

    c_Dx: float  # parasitic drag along body x [N/(m/s)^2]
    c_Dy: float  # parasitic drag along body y [N/(m/s)^2]
    c_Dz: float  # parasitic drag along body z [N/(m/s)^2]
    k_d: float  # rotor drag (H force) [N/(rad m/s^2)]
    k_z: float  # induced inflow [N/(rad m/s^2)]
    k_h: float  # translational lift [N/(m/s)^2]
    k_flap: float  # flapping moment [N m/(rad m/s^2)]


@dataclass(frozen=True)
class RotorPyGains:
    """RotorPy's low-level gains of its published set (its ``cmd_ctbr``..``cmd_acc`` abstractions, SE3Control)."""

    k_w: float  # body-rate P gain
    k_v: float  # world-velocity P gain
    kp_att: float  # attitude P gain
    kd_att: float  # attitude D gain


@dataclass(frozen=True)
class Aerodynamics:
    """The aerodynamic terms: the paper's ``A_k`` for the builtin plant, RotorPy's coefficients where known."""

    A_k: float  # eqs. (30)-(31) of DESIGN.md §3 [kg/s]; 0 turns the builtin plant's aerodynamics off
    rotorpy: RotorPyAero | None = None


@dataclass(frozen=True)
class Vehicle:
    """A multirotor, validated once at construction (units and conventions in the module docstring)."""

    name: str
    source: str  # where the numbers come from (a citation); not part of the content hash
    mass: float  # kg
    gravity: float  # m/s^2, along world -z
    inertia: Matrix3  # kg m^2, about the centre of mass, body axes; symmetric positive definite
    rotors: tuple[Rotor, ...]
    input_quantity: str  # one of INPUT_QUANTITIES
    u_min: float  # lower input limit, in the input quantity
    u_max: float  # upper input limit, in the input quantity
    motor_time_constant: float  # s, first-order rotor lag; 0 = none
    aerodynamics: Aerodynamics
    rotorpy_gains: RotorPyGains | None = None

    def __post_init__(self) -> None:
        _check_scalars(self)
        _check_inertia(self.inertia)
        _check_rotors(self.rotors, self.input_quantity)
        _check_limits(self)
        rank = int(np.linalg.matrix_rank(self.mixer()))
        if rank < 4:
            raise VehicleError(
                IN_MEMORY,
                "rotors",
                f"the mixer has rank {rank} < 4: these positions and spins cannot produce collective thrust "
                "with independent roll, pitch and yaw moments",
            )
        _check_hover(self)

    def inertia_matrix(self) -> FloatArray:
        """The inertia as a (3, 3) array [kg m^2]."""
        return np.array(self.inertia, dtype=float)

    def mixer(self) -> FloatArray:
        """(4, N) map from allocation variables to ``[T, tau_x, tau_y, tau_z]`` [N, N m], body FLU.

        Allocation variables are the inputs for ``omega_squared`` and ``thrust`` and their squares for ``omega``.
        """
        columns = [
            (
                r.thrust_coefficient,
                r.thrust_coefficient * r.position[1],
                -r.thrust_coefficient * r.position[0],
                -r.spin * r.yaw_moment_coefficient,
            )
            for r in self.rotors
        ]
        return np.array(columns, dtype=float).T

    def input_to_allocation(self, u: ArrayLike) -> FloatArray:
        """Inputs (..., N) in the input quantity -> allocation variables (omega -> omega^2, else unchanged)."""
        arr = np.asarray(u, dtype=float)
        return arr * arr if self.input_quantity == "omega" else arr

    def allocation_to_input(self, a: ArrayLike) -> FloatArray:
        """Allocation variables (..., N) -> inputs (omega^2 -> omega, negative allocations to 0 rad/s)."""
        arr = np.asarray(a, dtype=float)
        return np.sqrt(np.maximum(arr, 0.0)) if self.input_quantity == "omega" else arr

    def hover_allocation(self) -> FloatArray:
        """Least-norm allocation that balances gravity with no moment: ``M a = [m g, 0, 0, 0]``."""
        mixer = self.mixer()
        wrench = np.array([self.mass * self.gravity, 0.0, 0.0, 0.0])
        return np.asarray(mixer.T @ np.linalg.solve(mixer @ mixer.T, wrench), dtype=float)

    def hover_input(self) -> FloatArray:
        """Per-rotor hover input (N,) in the input quantity: the paper's m g / (4 k), or omega = sqrt(m g / (4 k))."""
        return self.allocation_to_input(self.hover_allocation())

    def content_hash(self) -> str:
        """sha256 (hex) of every number, the name and the input quantity, canonically serialised.

        The same vehicle gives the same hash in any run and from any key order of its file; ``2`` and ``2.0``
        and ``-0.0`` and ``0.0`` hash alike; the ``source`` citation is left out (it is not physics).
        """
        record = dataclasses.asdict(self)
        record.pop("source")
        text = json.dumps(_canonical(record), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def commanded(self) -> Vehicle:
        """The vehicle as the stack commands it: a linear input quantity (``omega_squared`` or ``thrust``).

        An ``omega`` vehicle (RotorPy's rotor speeds) is commanded in rotor thrust [N]: ``f = k omega^2`` is
        exact and monotone on ``omega >= 0``, so k becomes 1, c becomes c / k and the limits
        ``k omega_min^2 .. k omega_max^2``; the plant turns thrust back into speed (RotorPy's
        ``cmd_motor_thrusts``). Other vehicles are returned unchanged.
        """
        if self.input_quantity != "omega":
            return self
        k = self.rotors[0].thrust_coefficient
        for i, rotor in enumerate(self.rotors):
            if rotor.thrust_coefficient != k:
                raise VehicleError(
                    IN_MEMORY,
                    f"rotors[{i}].thrust_coefficient",
                    "rotor-speed inputs are commanded as thrust, which needs one thrust coefficient for all rotors",
                )
        rotors = tuple(
            dataclasses.replace(r, thrust_coefficient=1.0, yaw_moment_coefficient=r.yaw_moment_coefficient / k)
            for r in self.rotors
        )
        return dataclasses.replace(
            self, rotors=rotors, input_quantity="thrust", u_min=k * self.u_min**2, u_max=k * self.u_max**2
        )

    def to_quad_params(self) -> QuadParams:
        """The stack's :class:`QuadParams` for this vehicle, as :meth:`commanded`; VehicleError names what cannot be.

        A vehicle of the paper's structure (4 rotors in "+" at one arm, 1 at +x, 2 at -y, 3 at -x, 4 at +y,
        spins (+1, -1, +1, -1), one thrust and one yaw coefficient, diagonal inertia, ``u = omega^2``) gives
        ``mixer = None``, so the paper's equations run unchanged; any other 4-rotor vehicle carries its mixer and
        full inertia. The controllers command exactly 4 rotors. Motor lag and RotorPy's coefficients are the
        plant's, not the nominal model's, and are not part of ``QuadParams``.
        """
        v = self.commanded()
        if len(v.rotors) != 4:
            raise VehicleError(IN_MEMORY, "rotors", f"the controllers command exactly 4 rotors, got {len(v.rotors)}")
        rotor, inertia = v.rotors[0], v.inertia
        values: dict[str, Any] = {
            "g": v.gravity,
            "m": v.mass,
            "A_k": v.aerodynamics.A_k,
            "Ixx": inertia[0][0],
            "Iyy": inertia[1][1],
            "Izz": inertia[2][2],
            "u_min": v.u_min,
            "u_max": v.u_max,
            "vehicle": v.name,
            "input_quantity": v.input_quantity,
        }
        if _paper_structure(v):
            values.update(l=rotor.position[0], k=rotor.thrust_coefficient, b=rotor.yaw_moment_coefficient)
        else:
            rows = v.mixer().tolist()
            values.update(
                l=float(np.mean([math.hypot(r.position[0], r.position[1]) for r in v.rotors])),
                k=float(np.mean([r.thrust_coefficient for r in v.rotors])),
                b=float(np.mean([r.yaw_moment_coefficient for r in v.rotors])),
                Ixy=inertia[0][1],
                Ixz=inertia[0][2],
                Iyz=inertia[1][2],
                mixer=tuple(tuple(row) for row in rows),
            )
        try:
            return QuadParams(**values)
        except InvalidParameterError as err:
            raise VehicleError(IN_MEMORY, _QUAD_PARAMS_FIELD.get(err.name, err.name), err.reason) from err

    def to_rotorpy_params(self, *, motor_model: bool = True) -> dict[str, Any]:
        """RotorPy 3.0.0's ``quad_params`` dict for this vehicle (``cmd_motor_speeds`` in rad/s).

        Needs one thrust and one yaw coefficient (RotorPy's ``k_eta``, ``k_m`` are scalars), rotor speeds as
        the input (``omega``, or ``omega_squared`` whose limits are square-rooted) and a motor time constant
        above 0 (RotorPy divides by ``tau_m``). Missing RotorPy coefficients are 0, gains RotorPy's defaults.

        ``motor_model=False`` is for a consumer that never runs RotorPy's motor model, such as its
        ``SE3Control`` (which stores ``tau_m`` and never reads it again): a vehicle without motor lag is then
        accepted and its ``tau_m`` is 0. A plant must keep the default.
        """
        return _rotorpy_params(self, motor_model=motor_model)


def _where(path: str, err: VehicleError) -> VehicleError:
    """The same error, naming ``path`` (checks run on the record, which does not know its file)."""
    return VehicleError(path, err.field, err.reason)


def _finite(value: float, field: str, *, low: float | None = None, strict: bool = False) -> None:
    """Refuse a non-finite value, or one below ``low`` (or equal to it when ``strict``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VehicleError(IN_MEMORY, field, f"must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise VehicleError(IN_MEMORY, field, f"must be finite, got {value!r}")
    if low is not None and (value < low or (strict and value == low)):
        raise VehicleError(IN_MEMORY, field, f"must be {'>' if strict else '>='} {low}, got {value!r}")


def _check_scalars(vehicle: Vehicle) -> None:
    """Name, source, mass, gravity, input quantity, time constant and aerodynamic terms."""
    for field in ("name", "source"):
        value = getattr(vehicle, field)
        if not isinstance(value, str) or not value.strip():
            raise VehicleError(IN_MEMORY, field, f"must be a non-empty string, got {value!r}")
    _finite(vehicle.mass, "mass", low=0.0, strict=True)
    _finite(vehicle.gravity, "gravity", low=0.0, strict=True)
    _finite(vehicle.motor_time_constant, "motor_time_constant", low=0.0)
    if vehicle.input_quantity not in INPUT_QUANTITIES:
        raise VehicleError(
            IN_MEMORY,
            "input_quantity",
            f"unknown input quantity {vehicle.input_quantity!r}; known: {', '.join(INPUT_QUANTITIES)}",
        )
    aero = vehicle.aerodynamics
    _finite(aero.A_k, "aerodynamics.A_k", low=0.0)
    if aero.rotorpy is not None:
        for f in dataclasses.fields(aero.rotorpy):
            _finite(getattr(aero.rotorpy, f.name), f"aerodynamics.rotorpy.{f.name}", low=0.0)
    if vehicle.rotorpy_gains is not None:
        for f in dataclasses.fields(vehicle.rotorpy_gains):
            _finite(getattr(vehicle.rotorpy_gains, f.name), f"rotorpy_gains.{f.name}", low=0.0)


def _check_inertia(inertia: Matrix3) -> None:
    """3x3, finite, exactly symmetric, positive definite (a singular inertia cannot be inverted)."""
    if len(inertia) != 3 or any(len(row) != 3 for row in inertia):
        raise VehicleError(IN_MEMORY, "inertia", "must be a 3x3 matrix")
    for i, row in enumerate(inertia):
        for j, value in enumerate(row):
            _finite(value, f"inertia[{i}][{j}]")
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if inertia[i][j] != inertia[j][i]:
            raise VehicleError(
                IN_MEMORY,
                "inertia",
                f"must be symmetric: inertia[{i}][{j}] = {inertia[i][j]!r} but inertia[{j}][{i}] = {inertia[j][i]!r}",
            )
    eigenvalues = np.linalg.eigvalsh(np.array(inertia, dtype=float))
    if eigenvalues.min() <= 0.0:
        raise VehicleError(
            IN_MEMORY, "inertia", f"must be positive definite (not singular); eigenvalues {eigenvalues.tolist()}"
        )


def _check_rotors(rotors: tuple[Rotor, ...], input_quantity: str) -> None:
    """At least 4 rotors; finite positions; spin +1 or -1; k > 0 (1 for thrust inputs); c >= 0."""
    if len(rotors) < 4:
        raise VehicleError(IN_MEMORY, "rotors", f"needs at least 4 rotors, got {len(rotors)}")
    for i, rotor in enumerate(rotors):
        where = f"rotors[{i}]"
        if len(rotor.position) != 3:
            raise VehicleError(IN_MEMORY, f"{where}.position", "must be [x, y, z]")
        for j, value in enumerate(rotor.position):
            _finite(value, f"{where}.position[{j}]")
        if isinstance(rotor.spin, bool) or rotor.spin not in (1, -1):
            raise VehicleError(IN_MEMORY, f"{where}.spin", f"must be +1 or -1, got {rotor.spin!r}")
        _finite(rotor.thrust_coefficient, f"{where}.thrust_coefficient", low=0.0, strict=True)
        _finite(rotor.yaw_moment_coefficient, f"{where}.yaw_moment_coefficient", low=0.0)
        if input_quantity == "thrust" and rotor.thrust_coefficient != 1.0:
            raise VehicleError(
                IN_MEMORY,
                f"{where}.thrust_coefficient",
                f"must be 1 for thrust inputs (u is the rotor force in N), got {rotor.thrust_coefficient!r}",
            )


def _check_limits(vehicle: Vehicle) -> None:
    """Finite limits, u_max > u_min, and no negative rotor speed or squared speed."""
    _finite(vehicle.u_min, "u_min")
    _finite(vehicle.u_max, "u_max")
    if vehicle.u_max <= vehicle.u_min:
        raise VehicleError(IN_MEMORY, "u_max", f"must exceed u_min = {vehicle.u_min!r}, got {vehicle.u_max!r}")
    if vehicle.input_quantity in ("omega", "omega_squared") and vehicle.u_min < 0.0:
        raise VehicleError(
            IN_MEMORY, "u_min", f"must be >= 0 for {vehicle.input_quantity} inputs, got {vehicle.u_min!r}"
        )


def _check_hover(vehicle: Vehicle) -> None:
    """The hover input must lie inside the limits, or the vehicle cannot hold still."""
    allocation = vehicle.hover_allocation()
    if allocation.min() < 0.0:
        raise VehicleError(
            IN_MEMORY,
            "rotors",
            f"hovering needs a negative allocation {allocation.tolist()}: the rotors cannot balance the weight",
        )
    hover = vehicle.hover_input()
    if hover.max() > vehicle.u_max:
        raise VehicleError(IN_MEMORY, "u_max", f"hover needs u = {hover.tolist()}, above u_max = {vehicle.u_max!r}")
    if hover.min() < vehicle.u_min:
        raise VehicleError(IN_MEMORY, "u_min", f"hover needs u = {hover.tolist()}, below u_min = {vehicle.u_min!r}")


_QUAD_PARAMS_FIELD: Final[dict[str, str]] = {
    "g": "gravity",
    "m": "mass",
    "l": "rotors",
    "k": "rotors",
    "b": "rotors",
    "A_k": "aerodynamics.A_k",
    "Ixx": "inertia",
    "Iyy": "inertia",
    "Izz": "inertia",
    "mixer": "rotors",
    "u_min": "u_min",
    "u_max": "u_max",
}
_PLUS_LAYOUT: Final[tuple[tuple[tuple[float, float], int], ...]] = (
    ((1.0, 0.0), 1),
    ((0.0, -1.0), -1),
    ((-1.0, 0.0), 1),
    ((0.0, 1.0), -1),
)


def _paper_structure(vehicle: Vehicle) -> bool:
    """True for the paper's "+" structure, which QuadParams writes without a mixer (the paper's own equations)."""
    inertia = vehicle.inertia
    if vehicle.input_quantity != "omega_squared" or any(
        inertia[i][j] != 0.0 for i in range(3) for j in range(3) if i != j
    ):
        return False
    first = vehicle.rotors[0]
    arm = first.position[0]
    return all(
        rotor.position == (cx * arm, cy * arm, 0.0)
        and rotor.spin == spin
        and rotor.thrust_coefficient == first.thrust_coefficient
        and rotor.yaw_moment_coefficient == first.yaw_moment_coefficient
        for rotor, ((cx, cy), spin) in zip(vehicle.rotors, _PLUS_LAYOUT)
    )


def _rotorpy_params(vehicle: Vehicle, *, motor_model: bool = True) -> dict[str, Any]:
    """The body of :meth:`Vehicle.to_rotorpy_params`."""
    first = vehicle.rotors[0]
    for i, rotor in enumerate(vehicle.rotors):
        for name in ("thrust_coefficient", "yaw_moment_coefficient"):
            if getattr(rotor, name) != getattr(first, name):
                raise VehicleError(IN_MEMORY, f"rotors[{i}].{name}", f"RotorPy needs one {name} for all rotors")
    if vehicle.input_quantity == "thrust":
        raise VehicleError(IN_MEMORY, "input_quantity", "RotorPy's motor model needs rotor speeds, not thrusts")
    if motor_model and vehicle.motor_time_constant <= 0.0:
        raise VehicleError(IN_MEMORY, "motor_time_constant", "RotorPy's motor model divides by tau_m; needs > 0")
    squared = vehicle.input_quantity == "omega_squared"
    inertia = vehicle.inertia
    aero = vehicle.aerodynamics.rotorpy or RotorPyAero(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    params: dict[str, Any] = {
        "mass": vehicle.mass,
        "Ixx": inertia[0][0],
        "Iyy": inertia[1][1],
        "Izz": inertia[2][2],
        "Ixy": inertia[0][1],
        "Iyz": inertia[1][2],
        "Ixz": inertia[0][2],
        "num_rotors": len(vehicle.rotors),
        "rotor_pos": {f"r{i + 1}": np.array(r.position, dtype=float) for i, r in enumerate(vehicle.rotors)},
        "rotor_directions": np.array([-r.spin for r in vehicle.rotors]),
        "rI": np.zeros(3),
        "k_eta": first.thrust_coefficient,
        "k_m": first.yaw_moment_coefficient,
        "tau_m": vehicle.motor_time_constant,
        "rotor_speed_min": math.sqrt(vehicle.u_min) if squared else vehicle.u_min,
        "rotor_speed_max": math.sqrt(vehicle.u_max) if squared else vehicle.u_max,
        "motor_noise_std": 0.0,
        **dataclasses.asdict(aero),
    }
    if vehicle.rotorpy_gains is not None:
        params.update(dataclasses.asdict(vehicle.rotorpy_gains))
    return params


def _canonical(value: Any) -> Any:
    """Numbers as floats (spins as ints), -0.0 as 0.0, tuples as lists: one spelling for one vehicle."""
    if isinstance(value, dict):
        return {key: _canonical(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(item) for item in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    return float(value) + 0.0


# ---------------------------------------------------------------------------------------------------------------
# Parsing: structure and types here, meaning in Vehicle.__post_init__.

_TOP_FIELDS: Final[tuple[str, ...]] = tuple(f.name for f in dataclasses.fields(Vehicle))
_OPTIONAL_TOP: Final[frozenset[str]] = frozenset({"rotorpy_gains"})
_ROTOR_FIELDS: Final[tuple[str, ...]] = tuple(f.name for f in dataclasses.fields(Rotor))
_AERO_FIELDS: Final[tuple[str, ...]] = ("A_k", "rotorpy")
_ROTORPY_AERO_FIELDS: Final[tuple[str, ...]] = tuple(f.name for f in dataclasses.fields(RotorPyAero))
_GAIN_FIELDS: Final[tuple[str, ...]] = tuple(f.name for f in dataclasses.fields(RotorPyGains))


def _mapping(value: Any, field: str, names: tuple[str, ...], optional: frozenset[str] = frozenset()) -> dict[str, Any]:
    """A mapping with exactly ``names`` (less ``optional`` ones): missing and unknown keys are refused."""
    if not isinstance(value, dict):
        raise VehicleError(IN_MEMORY, field or DOCUMENT, f"must be a mapping, got {type(value).__name__}")
    prefix = f"{field}." if field else ""
    for key in value:
        if key not in names:
            raise VehicleError(IN_MEMORY, f"{prefix}{key}", f"unknown field; expected {', '.join(names)}")
    for key in names:
        if key not in value and key not in optional:
            raise VehicleError(IN_MEMORY, f"{prefix}{key}", "missing field")
    return value


def _number(value: Any, field: str) -> float:
    """A YAML number; a string that looks like one gets a hint (YAML 1.1 reads ``1e-4`` as text)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (YAML reads an exponent without a dot and sign as text: write 1.0e-4, not 1e-4)"
            except ValueError:
                pass
        raise VehicleError(IN_MEMORY, field, f"must be a number, got {type(value).__name__} {value!r}{hint}")
    return float(value)


def _text(value: Any, field: str) -> str:
    """A YAML string."""
    if not isinstance(value, str):
        raise VehicleError(IN_MEMORY, field, f"must be a string, got {type(value).__name__} {value!r}")
    return value


def _vector3(value: Any, field: str) -> Vector3:
    """A list of three numbers."""
    if not isinstance(value, list) or len(value) != 3:
        raise VehicleError(IN_MEMORY, field, f"must be a list of 3 numbers, got {value!r}")
    x, y, z = (_number(item, f"{field}[{i}]") for i, item in enumerate(value))
    return (x, y, z)


def _rotor(value: Any, field: str) -> Rotor:
    """One entry of ``rotors``."""
    data = _mapping(value, field, _ROTOR_FIELDS)
    spin = data["spin"]
    if isinstance(spin, bool) or not isinstance(spin, int):
        raise VehicleError(IN_MEMORY, f"{field}.spin", f"must be the integer +1 or -1, got {spin!r}")
    return Rotor(
        position=_vector3(data["position"], f"{field}.position"),
        spin=spin,
        thrust_coefficient=_number(data["thrust_coefficient"], f"{field}.thrust_coefficient"),
        yaw_moment_coefficient=_number(data["yaw_moment_coefficient"], f"{field}.yaw_moment_coefficient"),
    )


def _aerodynamics(value: Any) -> Aerodynamics:
    """The ``aerodynamics`` section: ``A_k`` and, optionally, RotorPy's coefficients."""
    data = _mapping(value, "aerodynamics", _AERO_FIELDS, frozenset({"rotorpy"}))
    rotorpy = None
    if data.get("rotorpy") is not None:
        terms = _mapping(data["rotorpy"], "aerodynamics.rotorpy", _ROTORPY_AERO_FIELDS)
        rotorpy = RotorPyAero(**{k: _number(terms[k], f"aerodynamics.rotorpy.{k}") for k in _ROTORPY_AERO_FIELDS})
    return Aerodynamics(A_k=_number(data["A_k"], "aerodynamics.A_k"), rotorpy=rotorpy)


def _build(data: dict[str, Any]) -> Vehicle:
    """Typed fields from a checked mapping; Vehicle's own checks then judge the values."""
    rotors = data["rotors"]
    if not isinstance(rotors, list):
        raise VehicleError(IN_MEMORY, "rotors", f"must be a list of rotors, got {type(rotors).__name__}")
    inertia = data["inertia"]
    if not isinstance(inertia, list) or len(inertia) != 3:
        raise VehicleError(IN_MEMORY, "inertia", f"must be a list of 3 rows of 3 numbers, got {inertia!r}")
    r0, r1, r2 = (_vector3(row, f"inertia[{i}]") for i, row in enumerate(inertia))
    gains = None
    if data.get("rotorpy_gains") is not None:
        g = _mapping(data["rotorpy_gains"], "rotorpy_gains", _GAIN_FIELDS)
        gains = RotorPyGains(**{k: _number(g[k], f"rotorpy_gains.{k}") for k in _GAIN_FIELDS})
    return Vehicle(
        name=_text(data["name"], "name"),
        source=_text(data["source"], "source"),
        mass=_number(data["mass"], "mass"),
        gravity=_number(data["gravity"], "gravity"),
        inertia=(r0, r1, r2),
        rotors=tuple(_rotor(item, f"rotors[{i}]") for i, item in enumerate(rotors)),
        input_quantity=_text(data["input_quantity"], "input_quantity"),
        u_min=_number(data["u_min"], "u_min"),
        u_max=_number(data["u_max"], "u_max"),
        motor_time_constant=_number(data["motor_time_constant"], "motor_time_constant"),
        aerodynamics=_aerodynamics(data["aerodynamics"]),
        rotorpy_gains=gains,
    )


def vehicle_from_mapping(data: Any, *, path: str = IN_MEMORY) -> Vehicle:
    """A Vehicle from a parsed YAML document; every VehicleError names ``path`` and the field."""
    try:
        return _build(_mapping(data, "", _TOP_FIELDS, _OPTIONAL_TOP))
    except VehicleError as err:
        raise _where(path, err) from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice (plain YAML keeps the last one silently)."""


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    keys = [loader.construct_object(key_node, deep=deep) for key_node, _ in node.value]
    for i, key in enumerate(keys):
        if key in keys[:i]:
            raise VehicleError(IN_MEMORY, str(key), f"given twice (line {node.start_mark.line + 1})")
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def _packaged(name: str) -> Traversable:
    """The installed file of a shipped vehicle (read through importlib.resources, so any install works)."""
    return resources.files("quad_common") / "vehicles" / f"{name}.yaml"


def vehicle_params(
    name_or_path: str | os.PathLike[str] = DEFAULT_VEHICLE, overrides: Mapping[str, float] | None = None
) -> QuadParams:
    """The stack's :class:`QuadParams` of a shipped or file vehicle, with a node's physical parameters applied.

    Raises:
        VehicleError: the vehicle cannot be loaded or flown, or an override is refused (naming the file and
            the parameter).
    """
    base = load_vehicle(name_or_path).to_quad_params()
    try:
        return base.with_overrides(overrides or {})
    except InvalidParameterError as err:
        raise VehicleError(os.fspath(name_or_path), err.name, err.reason) from None


def load_vehicle(name_or_path: str | os.PathLike[str] = DEFAULT_VEHICLE) -> Vehicle:
    """A shipped vehicle by bare name (see :data:`VEHICLES`), or any file given by path.

    Anything with a path separator or a ``.yaml``/``.yml`` suffix is a path; a bare word is a shipped name.
    """
    text_arg = os.fspath(name_or_path)
    is_path = (
        isinstance(name_or_path, os.PathLike)
        or "/" in text_arg
        or os.sep in text_arg
        or text_arg.endswith((".yaml", ".yml"))
    )
    if not is_path and text_arg not in VEHICLES:
        raise VehicleError(text_arg, "name", f"unknown vehicle {text_arg!r}; known: {', '.join(VEHICLES)}")
    path: Path | Traversable = Path(text_arg) if is_path else _packaged(text_arg)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise VehicleError(str(path), DOCUMENT, f"cannot read the file: {err.strerror or err}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass: no arbitrary objects
    except VehicleError as err:
        raise _where(str(path), err) from None
    except yaml.YAMLError as err:
        raise VehicleError(str(path), DOCUMENT, f"malformed YAML: {err}") from None
    return vehicle_from_mapping(data, path=str(path))
