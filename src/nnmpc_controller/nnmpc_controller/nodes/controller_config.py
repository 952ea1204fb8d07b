"""The controller node's configuration: every ROS parameter, its default, meaning and range, validated once (no rclpy).

Why a module of its own: the node declares these parameters in a loop from
:data:`NODE_PARAMETERS`; ``--help`` lists them without starting ROS; and the
rules for changing them while running (:func:`apply_changes`: which
parameters may change, which ones the chosen controller reads at all) are
plain functions tested without rclpy. A change is applied to the whole
configuration at once, so related settings (both horizons) can change in one
atomic set, and a refusal names the parameter that failed
(:class:`ParameterRejected`), never the first one of the batch.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

from nnmpc_controller.controllers import (
    CONTROLLER_SETTINGS,
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    Controller,
    ControllerOptions,
    make_controller,
)
from nnmpc_controller.controllers.cascade_mpc import MPCConfig, MPCConfigError
from nnmpc_controller.controllers.fallback import HOLD_DECELERATION
from nnmpc_controller.errors import ModelArtifactError
from quad_common import TICK_S, QuadParams
from quad_common.errors import InvalidParameterError, NnmpcError, VehicleError
from quad_common.params import PHYSICAL_PARAM_SPECS, PLANTS
from quad_common.vehicle import DEFAULT_VEHICLE, VEHICLES, load_vehicle, vehicle_params

__all__ = [
    "CONTROLLER_SETTINGS",
    "MPC_PARAMETERS",
    "NODE_PARAMETERS",
    "ControllerNodeConfig",
    "ParameterRejected",
    "ParameterSpec",
    "apply_changes",
    "build_controller",
    "config_from_values",
    "config_id",
    "help_requested",
    "help_text",
    "needs_rebuild",
    "parameter_defaults",
    "reconfigure",
]


_NO_VALUE: Any = object()


class ParameterRejected(NnmpcError, ValueError):
    """A node parameter that cannot be used (at start-up or changed while running); ``name`` is the ROS parameter."""

    def __init__(self, name: str, reason: str, value: Any = _NO_VALUE) -> None:
        super().__init__(f"parameter '{name}'{'' if value is _NO_VALUE else f' = {value!r}'}: {reason}")
        self.name = name
        self.reason = reason
        self.value = value


@dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter: where it lives in :class:`ControllerNodeConfig`, its meaning, range and mutability."""

    name: str
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = True

    @property
    def limits(self) -> dict[str, Any]:
        """The keyword arguments of ``quad_common.ros_support.declare`` besides name, default and description."""
        return {"low": self.low, "high": self.high, "read_only": self.read_only}


# mpc.<field>: (description, low, high); ranges are checked by rclpy, the rest by MPCConfig.
MPC_PARAMETERS: dict[str, tuple[str, float | None, float | None]] = {
    "horizon": ("prediction steps N of the position stage", 2, 200),
    "horizon_s": (
        "both horizons in seconds, overriding the step counts (0 = use horizon, attitude_horizon)",
        0.0,
        20.0,
    ),
    "control_horizon": ("free input moves Nu (held afterwards)", 1, 50),
    "move_blocking": (
        "where the moves act: none (the first Nu steps), triangular (steps 0, 1, 3, 6, 10, ...) or quadratic (0, 1, 2, 5, 10, ...)",
        None,
        None,
    ),
    "attitude_horizon": ("prediction steps of the attitude stage", 2, 200),
    "q_position": ("Q on x, y, z (the paper's 1.5, 5, 5)", None, None),
    "q_attitude": ("Q on phi, theta, psi (the paper's 1, 1, 1)", None, None),
    "q_velocity": ("Q on the velocity error (the paper's 0)", 0.0, 1e6),
    "r_input": ("R on each rotor's input increment (the paper's 0.1)", 1e-9, 1e6),
    "q_attitude_track": ("attitude stage: weight on the position stage's attitude plan", 0.0, 1e6),
    "q_collective_track": ("attitude stage: weight on the planned collective", 0.0, 1e6),
    "q_rate_track": ("attitude stage: weight on the position stage's planned roll and pitch rates", 0.0, 1e6),
    "disturbance_gain": ("filter gain of the estimated model residual (0 = off)", 0.0, 1.0),
    "disturbance_tau_s": ("time constant over which the residual estimate fades along the horizon [s]", 1e-3, 1e3),
    "disturbance_max": ("bound on each estimated residual acceleration", 1e-6, 1e3),
    "du_max": ("limit on each rotor's input change per tick", 1e-3, 100.0),
    "max_tilt_rad": ("limit on the planned roll and pitch [rad]", 1e-3, 1.5),
    "linearisation": (
        "ltv (along the last prediction), rti (ltv prepared after the command, the first point the predicted state) or current (about the measured state)",
        None,
        None,
    ),
    "linearisation_spacing_s": (
        "ltv and rti: linearise every round(this / dt) steps of the prediction, each point held over its block (0 = every step)",
        0.0,
        10.0,
    ),
    "qp_max_iter": ("OSQP iteration limit per QP", 1, 1_000_000),
    "qp_eps": ("OSQP absolute and relative tolerance", 1e-10, 1.0),
    "time_budget_ms": ("a tick computing longer than this is a failure (fallback ladder)", 0.1, 1e5),
    "max_shift": ("ticks the last plan may be shifted before hover-hold", 0, 50),
}

_TOPIC = "topic ({})"

# In declaration order; every value is range-checked by rclpy as it is declared, then validated together.
NODE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("controller", f"controller: {', '.join(CONTROLLERS)}"),
    ParameterSpec("dt", "control period Ts [s]", 1e-3, 10.0),
    ParameterSpec(
        "vehicle",
        f"vehicle: {', '.join(VEHICLES)} or a vehicle file path (the physical parameters below override it)",
    ),
    ParameterSpec("plant", "the plant flown (builtin, rotorpy): mpc-oracle's model is its dynamics"),
    *(ParameterSpec(s.name, f"vehicle: {s.description}", s.low, s.high) for s in PHYSICAL_PARAM_SPECS),
    ParameterSpec("reference_wait_s", "wall s to wait for the tick's reference before using the last one", 0.0, 60.0),
    ParameterSpec(
        "first_reference_wait_s",
        "wall s to wait for the very first reference (DDS matching under load) before holding position",
        0.0,
        600.0,
    ),
    ParameterSpec(
        "input_dither_std", "data collection: std of Gaussian dither added to each rotor input (0 = off)", 0.0, 3.0
    ),
    ParameterSpec("input_dither_seed", "seed of the input dither", 0, 2**62),
    ParameterSpec(
        "odom_timeout_s",
        "simulated s of odometry age that gives the safe command (0.2: two lost 10 Hz ticks; checked every 25 ms and on every /clock step)",
        0.01,
        60.0,
        read_only=False,
    ),
    ParameterSpec(
        "reference_timeout_s",
        "simulated s after which the last reference is stale: hold position",
        0.0,
        3600.0,
        read_only=False,
    ),
    ParameterSpec(
        "hold_deceleration", "m/s^2: without a usable reference, brake to rest at this rate, then hold there", 0.1, 20.0
    ),
    ParameterSpec(
        "recover_ticks", "consecutive good odometry messages before leaving the safe command", 1, 1000, read_only=False
    ),
    ParameterSpec("model_path", "model artifact folder ('' = the shipped default model)", read_only=False),
    *(
        ParameterSpec(f"mpc.{key}", f"MPC: {d}", low, high, read_only=False)
        for key, (d, low, high) in MPC_PARAMETERS.items()
    ),
    *(
        ParameterSpec(t, _TOPIC.format(t))
        for t in ("cmd_topic", "diagnostics_topic", "predicted_path_topic", "odom_topic", "reference_topic")
    ),
    ParameterSpec(
        "first_command_waits_for",
        "'/topic@node' entries: the first command waits (at most 2 s of wall time) until this node sees each node "
        "subscribed and its writer matched to it (nnmpc fly: the recorder on the outputs)",
    ),
)
_SPECS = {spec.name: spec for spec in NODE_PARAMETERS}
_PHYSICAL = frozenset(s.name for s in PHYSICAL_PARAM_SPECS)


@dataclass(frozen=True)
class ControllerNodeConfig:
    """Every parameter of the controller node; validated once, on construction.

    ``mpc.dt`` is always the node's ``dt``: the MPC ticks with the node.
    """

    controller: str = DEFAULT_CONTROLLER
    dt: float = TICK_S  # the paper's Ts; the simulator's rate_hz and traj_gen's dt must agree
    vehicle: QuadParams = field(default_factory=QuadParams)
    vehicle_name: str = DEFAULT_VEHICLE  # the ``vehicle`` parameter: a shipped name or a file path
    plant: str = "builtin"
    reference_wait_s: float = 0.5
    first_reference_wait_s: float = 5.0
    input_dither_std: float = 0.0
    input_dither_seed: int = 0
    odom_timeout_s: float = 0.2
    reference_timeout_s: float = 1.0
    hold_deceleration: float = HOLD_DECELERATION
    recover_ticks: int = 3
    model_path: str = ""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    cmd_topic: str = "/quad/rotor_cmd"
    diagnostics_topic: str = "/nnmpc/diagnostics"
    predicted_path_topic: str = "/nnmpc/predicted_path"
    odom_topic: str = "/quad/odom"
    reference_topic: str = "/quad/reference"
    first_command_waits_for: tuple[tuple[str, str], ...] = ()  # (topic, node) pairs; ROS: ['/topic@node', ...]

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ParameterRejected("controller", f"unknown; known: {', '.join(CONTROLLERS)}", self.controller)
        for f in fields(self):
            spec = _SPECS.get(f.name)
            value = getattr(self, f.name)
            if spec is None or spec.low is None or spec.high is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterRejected(f.name, "must be a finite number", value)
            if not spec.low <= value <= spec.high:
                raise ParameterRejected(f.name, f"must lie in [{spec.low}, {spec.high}]", value)
        if self.plant not in PLANTS:
            raise ParameterRejected("plant", f"unknown plant; known: {', '.join(PLANTS)}", self.plant)
        if self.mpc.dt != self.dt:
            raise ParameterRejected("dt", f"must be the MPC's dt {self.mpc.dt}", self.dt)

    @property
    def options(self) -> ControllerOptions:
        """What :func:`make_controller` is told beyond the vehicle and dt."""
        return ControllerOptions(
            model=self.model_path or None, mpc=self.mpc, vehicle=load_vehicle(self.vehicle_name), plant=self.plant
        )

    def reference_wait(self, have_reference: bool) -> float:
        """Wall s to wait for a tick's own reference: longer for the very first (DDS matching under load)."""
        return self.reference_wait_s if have_reference else max(self.reference_wait_s, self.first_reference_wait_s)

    @property
    def reference_points(self) -> int:
        """Points of a horizon the node makes itself (the hold): the configured horizon's N + 1."""
        return self.mpc.horizon + 1


def parameter_defaults(vehicle: str = DEFAULT_VEHICLE, dt: float = TICK_S) -> dict[str, Any]:
    """Every ROS parameter's default, as ROS declares it (tuples as lists of floats), for ``vehicle`` at ``dt``.

    The physical parameters' defaults are the vehicle's own numbers (its file), so a node given only
    ``vehicle:=hummingbird`` flies the Hummingbird, and the ``mpc.*`` defaults are the vehicle's at that tick
    (``MPCConfig.for_vehicle``: the paper's own for the paper); the rest do not depend on the vehicle.

    Raises:
        ParameterRejected: naming ``vehicle`` when it cannot be loaded or flown.
    """
    base = ControllerNodeConfig()
    try:
        params = vehicle_params(vehicle)
    except VehicleError as exc:
        raise ParameterRejected("vehicle", str(exc), vehicle) from exc
    mpc = MPCConfig.for_vehicle(params, float(dt))
    values: dict[str, Any] = {}
    for spec in NODE_PARAMETERS:
        if spec.name.startswith("mpc."):
            value = getattr(mpc, spec.name[4:])
            values[spec.name] = [float(v) for v in value] if isinstance(value, tuple) else value
        elif spec.name in _PHYSICAL:
            values[spec.name] = float(getattr(params, spec.name))
        elif spec.name == "vehicle":
            values[spec.name] = vehicle
        elif spec.name == "dt":
            values[spec.name] = float(dt)
        elif spec.name == "first_command_waits_for":
            values[spec.name] = [""]  # ROS needs one element to type a string array; "" is none
        else:
            values[spec.name] = getattr(base, spec.name)
    return values


def config_from_values(values: Mapping[str, Any]) -> ControllerNodeConfig:
    """The configuration from ROS parameter values (names of :data:`NODE_PARAMETERS`; missing ones: defaults).

    Raises:
        ParameterRejected: naming the parameter whose value cannot be used.
    """
    vehicle_name = str(values.get("vehicle", DEFAULT_VEHICLE))
    defaults = parameter_defaults(vehicle_name, float(values.get("dt", TICK_S)))
    merged = {**defaults, **values}
    try:
        vehicle = vehicle_params(vehicle_name).with_overrides({k: merged[k] for k in _PHYSICAL})
    except InvalidParameterError as exc:
        raise ParameterRejected(exc.name, exc.reason, exc.value) from exc
    for name in values:  # a setting given at start-up that this controller does not read is refused as at runtime
        if (name == "model_path" or name.startswith("mpc.")) and values[name] != defaults.get(name):
            _refuse_unread(str(merged["controller"]), name)
    given = {k[4:]: v for k, v in merged.items() if k.startswith("mpc.")}
    mpc = _mpc_config(
        MPCConfig.for_vehicle(vehicle, float(merged["dt"])),
        given,
        {k for k, v in given.items() if v != defaults[f"mpc.{k}"]},
    )
    own = {f.name for f in fields(ControllerNodeConfig)} - {"vehicle", "vehicle_name", "mpc", "first_command_waits_for"}
    return ControllerNodeConfig(
        vehicle=vehicle,
        vehicle_name=vehicle_name,
        mpc=mpc,
        first_command_waits_for=_subscriber_waits(merged["first_command_waits_for"]),
        **{k: merged[k] for k in own},
    )


def _subscriber_waits(entries: Any) -> tuple[tuple[str, str], ...]:
    """``['/topic@node', ...]`` as (topic, node) pairs; empty entries are none (ParameterRejected on a bad one)."""
    if isinstance(entries, str) or not isinstance(entries, (list, tuple)):
        raise ParameterRejected("first_command_waits_for", "must be a list of '/topic@node'", entries)
    pairs = []
    for entry in entries:
        topic, at, node = str(entry).partition("@")
        if not entry:
            continue
        if not (at and topic.startswith("/") and node) or "@" in node or "/" in node:
            raise ParameterRejected("first_command_waits_for", f"entry {entry!r} is not '/topic@node'", entries)
        pairs.append((topic, node))
    return tuple(pairs)


def _refuse_unread(controller: str, name: str) -> None:
    """Raise ParameterRejected when ``name`` (``mpc.*`` or ``model_path``) is not read by ``controller``."""
    setting = "mpc" if name.startswith("mpc.") else name
    reads = CONTROLLER_SETTINGS.get(controller, frozenset({"mpc", "model_path"}))
    if setting in ("mpc", "model_path") and setting not in reads:
        what = "MPC settings" if setting == "mpc" else "learned model"
        raise ParameterRejected(name, f"controller '{controller}' has no {what}")


def apply_changes(config: ControllerNodeConfig, changes: Mapping[str, Any]) -> ControllerNodeConfig:
    """The configuration with ``changes`` (ROS name -> value) applied together, or the reason they cannot be.

    Only parameters declared writable may change (rclpy refuses the read-only
    ones first; names not in :data:`NODE_PARAMETERS` are rclpy's own and
    ignored here); a setting the node's controller does not read is refused
    rather than accepted to no effect. The controller itself is rebuilt by the
    caller when :func:`needs_rebuild` says so.

    Raises:
        ParameterRejected: naming the parameter that failed.
    """
    mpc_changes: dict[str, Any] = {}
    own: dict[str, Any] = {}
    for name, value in changes.items():
        spec = _SPECS.get(name)
        if spec is None:  # rclpy's own (use_sim_time, ...): not this configuration's
            continue
        if spec.read_only:
            raise ParameterRejected(name, "is read-only: set it at start-up")
        _refuse_unread(config.controller, name)
        setting = "mpc" if name.startswith("mpc.") else name
        if setting == "mpc":
            mpc_changes[name[4:]] = value
        else:
            own[name] = value
    mpc = _mpc_config(config.mpc, mpc_changes, set(mpc_changes)) if mpc_changes else config.mpc
    return replace(config, mpc=mpc, **own)


def needs_rebuild(old: ControllerNodeConfig, new: ControllerNodeConfig) -> bool:
    """Whether the controller must be built again for ``new`` (what it reads changed)."""
    return old.mpc != new.mpc or old.model_path != new.model_path


def build_controller(config: ControllerNodeConfig) -> Controller:
    """The configured controller. Raises ParameterRejected naming ``model_path`` if its model cannot be loaded."""
    try:
        return make_controller(config.controller, config.vehicle, config.dt, config.options)
    except ModelArtifactError as exc:
        raise ParameterRejected("model_path", str(exc)) from exc


def config_id(config: ControllerNodeConfig) -> str:
    """``<controller>-<10 hex digits>``: what the controller is built from (its name, vehicle, dt, plant, MPC
    settings, model folder), as a digest.

    The node publishes it in every diagnostic (``config_id``), so a ``ros2 param set`` that rebuilt the
    controller shows in the next diagnostic as the id of the new configuration. The digest is of the
    frozen dataclasses' ``repr`` (floats written exactly), so equal configurations give equal ids; the
    name in front keeps it from ever reading as a number (the bag reader turns numeric values into columns).
    """
    built_from = (config.controller, config.vehicle, config.dt, config.plant, config.mpc, config.model_path)
    return f"{config.controller}-{hashlib.sha256(repr(built_from).encode()).hexdigest()[:10]}"


def reconfigure(
    config: ControllerNodeConfig, controller: Controller, changes: Mapping[str, Any]
) -> tuple[ControllerNodeConfig, Controller]:
    """``changes`` applied (:func:`apply_changes`) and the controller rebuilt once if what it reads changed.

    Returns the new configuration and controller (``controller`` itself when
    nothing it reads changed). Raises ParameterRejected naming the parameter
    that failed; a combination the controller itself refuses names the batch.
    """
    new = apply_changes(config, changes)
    # Setting what the controller reads rebuilds it even when the value is the same: re-setting model_path
    # to its folder reloads a model retrained in place (the node always did so).
    touches = any(name == "model_path" or name.startswith("mpc.") for name in changes)
    if not (touches or needs_rebuild(config, new)):
        return new, controller
    try:
        return new, build_controller(new)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ParameterRejected):
            raise
        raise ParameterRejected(", ".join(changes), f"the controller refused them: {exc}") from exc


def _mpc_config(base: MPCConfig, values: Mapping[str, Any], changed: set[str]) -> MPCConfig:
    """``base`` with ``values`` (MPCConfig field -> ROS value); a refusal names the changed field its rule involves."""
    converted: dict[str, Any] = {}
    for key, value in values.items():
        try:
            converted[key] = _mpc_value(key, value)
        except (TypeError, ValueError) as exc:
            raise ParameterRejected(f"mpc.{key}", f"not a value for this setting ({exc})", value) from exc
    try:
        return replace(base, **converted)
    except MPCConfigError as exc:
        involved = [name for name in exc.fields if name in changed] or [exc.name]
        raise ParameterRejected(f"mpc.{involved[0]}", str(exc)) from exc


def _mpc_value(key: str, value: Any) -> Any:
    """A ROS parameter value as MPCConfig wants it (arrays as tuples of floats)."""
    if key in ("q_position", "q_attitude"):
        return tuple(float(v) for v in value)
    return value


def help_requested(argv: Sequence[str]) -> bool:
    """Whether the command line asks for ``-h``/``--help`` (before any ``--ros-args``, which are ROS's)."""
    own = list(argv)[: list(argv).index("--ros-args")] if "--ros-args" in argv else list(argv)
    return "-h" in own or "--help" in own


def help_text(prog: str = "node") -> str:
    """Usage and every parameter with its default and meaning, for ``--help`` (no ROS needed)."""
    defaults = parameter_defaults()
    lines = [
        f"usage: {prog} [-h] [--ros-args -p NAME:=VALUE ...]",
        "",
        "The nnmpc_controller node: odometry + reference horizon -> rotor command, once per odometry tick.",
        "",
        "parameters (default; range; 'rw' = may be changed while running):",
    ]
    for spec in NODE_PARAMETERS:
        limits = f"; [{spec.low:g}, {spec.high:g}]" if spec.low is not None and spec.high is not None else ""
        rw = "; rw" if not spec.read_only else ""
        lines.append(f"  {spec.name} = {defaults[spec.name]!r}{limits}{rw}")
        lines.append(f"      {spec.description}")
    return "\n".join(lines) + "\n"
