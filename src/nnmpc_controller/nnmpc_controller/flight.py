"""The one flight record: per-tick arrays of one flight, whoever flew or recorded it.

The bag reader (:func:`nnmpc_controller.bags.reader.read_flight`) and the
in-process harness (:func:`nnmpc_controller.analysis.harness.fly_closed_loop`)
make flights; training, evaluation, the report, the benchmarks and the paper
experiments read them. It lives at the package root, beside the subpackages
rather than in one of them, because producers and consumers sit in three of
them (``bags``, ``analysis``, ``learning``) and none should import another
for a data type; it needs numpy only (no rclpy, no simulator), so anything
may import it without a cycle. What a consumer derives from a flight (errors,
training segments) lives with that consumer: :mod:`nnmpc_controller.analysis.metrics`
and :mod:`nnmpc_controller.learning.dataset`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from quad_common import N_INPUT, N_STATE, QuadParams
from quad_common.errors import NnmpcError
from quad_common.vehicle import Vehicle

__all__ = ["Flight", "FlightRecordError", "flight_params", "flight_vehicle"]

FloatArray = NDArray[np.float64]


class FlightRecordError(NnmpcError, ValueError):
    """Arrays that do not form a flight; ``field`` names the offending one."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(f"flight field '{field_name}': {reason}")
        self.field = field_name
        self.reason = reason


@dataclass(frozen=True, eq=False)
class Flight:
    """Per-tick arrays; row k of every array belongs to tick k (the state measured at t[k]).

    Attributes:
        t: tick times, s (K,).
        states: the DESIGN.md 12-states (K, 12): world-frame velocity, unwrapped yaw.
        commands: rotor inputs u = ω² answering each tick, held until the next (K, 4); NaN where none was recorded.
        reference: reference position at each tick (K, 3); NaN where there was none (the default).
        reference_yaw: reference yaw at each tick, rad (K,); NaN where there was none (the default).
        tick_seconds: the controller's compute time per tick as the harness measured it, s (K,);
            None for a bag (the node's own figure is ``diagnostics["compute_ms"]``).
        fallback_levels: the fallback level the controller reported per tick (K,; 0 = a fresh solution,
            NaN where a bag's diagnostics lack it); None when the source carries no levels.
        diagnostics: numeric controller diagnostics per tick from a bag, name -> (K,), NaN where absent
            (``compute_ms``, ``level`` as 0 OK / 1 WARN / 2 ERROR, and what the controller reports).
        counts: messages per topic in the bag (empty for an in-process flight).
        unusable: bag messages skipped because they could not be decoded into the arrays (e.g. NaN odometry).
        name: where the flight came from (a bag's path); training splits and fingerprints flights by it.
        meta: what was flown, from a bag's metadata record (``vehicle``, ``vehicle_hash``, ``plant``,
            ``rate_hz``, ...); empty for an in-process flight or a bag recorded before it existed (the paper's).
        sim_status: the sim's last tick account in a bag (``/quad/sim_status``: ``ticks``, ``late_ticks``,
            ``missed_ticks``, ``commands``, ...); empty for an in-process flight or an older bag.
    """

    t: FloatArray
    states: FloatArray
    commands: FloatArray
    reference: FloatArray = None  # type: ignore[assignment]  # None: NaN, filled in by __post_init__
    reference_yaw: FloatArray = None  # type: ignore[assignment]  # None: NaN, filled in by __post_init__
    tick_seconds: FloatArray | None = None
    fallback_levels: FloatArray | None = None
    diagnostics: Mapping[str, FloatArray] = field(default_factory=dict)
    counts: Mapping[str, int] = field(default_factory=dict)
    unusable: int = 0
    name: str = ""
    meta: Mapping[str, str] = field(default_factory=dict)
    sim_status: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if np.ndim(self.t) != 1:
            raise FlightRecordError("t", f"shape {np.shape(self.t)}, need (K,)")
        k = len(self.t)
        shapes: dict[str, tuple[int, ...]] = {
            "t": (k,),
            "states": (k, N_STATE),
            "commands": (k, N_INPUT),
            "reference": (k, 3),
            "reference_yaw": (k,),
        }
        nan_defaults = {"reference": (k, 3), "reference_yaw": (k,)}
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value is None:
                value = np.full(nan_defaults[name], np.nan)
            self._set_checked(name, value, shape)
        for name in ("tick_seconds", "fallback_levels"):
            if getattr(self, name) is not None:
                self._set_checked(name, getattr(self, name), (k,))
        for name, values in self.diagnostics.items():
            if np.shape(values) != (k,):
                raise FlightRecordError(f"diagnostics[{name!r}]", f"shape {np.shape(values)}, need ({k},)")

    def _set_checked(self, name: str, value: object, shape: tuple[int, ...]) -> None:
        array = np.array(value, dtype=float)  # a copy, read-only: the record is frozen, its arrays too
        if array.shape != shape:
            raise FlightRecordError(name, f"shape {array.shape}, need {shape} for {shape[0]} ticks")
        array.flags.writeable = False
        object.__setattr__(self, name, array)

    @property
    def dt(self) -> float:
        """The tick period, s: the median step of ``t`` (NaN for fewer than 2 ticks)."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else float("nan")


def flight_params(flight: Flight) -> QuadParams:
    """The stack's parameters of the vehicle a flight flew (:func:`flight_vehicle`; the paper's if it has none):
    a report's saturation and effort figures are then the vehicle's own limits and hover."""
    if "vehicle_hash" not in flight.meta:
        return QuadParams()
    return flight_vehicle(flight).to_quad_params()


def flight_vehicle(flight: Flight) -> Vehicle:
    """The vehicle file a flight flew (its bag's metadata; the paper's if it has none).

    The vehicle is loaded from where the flight loaded it, else by its name, and must have the recorded
    content hash.

    Raises:
        FlightRecordError: naming ``vehicle`` when no file of the recorded content is found.
    """
    from quad_common.errors import VehicleError
    from quad_common.vehicle import DEFAULT_VEHICLE, load_vehicle

    meta = flight.meta
    if "vehicle_hash" not in meta:
        return load_vehicle(DEFAULT_VEHICLE)
    for where in dict.fromkeys((meta.get("vehicle", ""), meta.get("vehicle_name", ""))):
        if not where:
            continue
        try:
            vehicle = load_vehicle(where)
        except VehicleError:
            continue
        if vehicle.content_hash() == meta["vehicle_hash"]:
            return vehicle
    raise FlightRecordError(
        "vehicle",
        f"{flight.name or 'the flight'} flew vehicle {meta.get('vehicle_name')!r} (hash {meta['vehicle_hash'][:12]}) "
        f"from {meta.get('vehicle')!r}, and no vehicle file of that content is found there or by that name",
    )
