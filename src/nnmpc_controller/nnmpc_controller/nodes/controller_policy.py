"""What the controller node decides around the controller, without ROS: which reference a tick flies, the hold, the diagnostics.

The node (:mod:`.controller`) only adapts messages; the decisions it takes
every tick are here so they can be tested without rclpy:

- :func:`reference_case`: the tick's own reference, the last one shifted
  (late), a hold (stale or none), or wait;
- :class:`PositionHold` and :func:`tick_horizon`: without a usable
  reference, brake to rest, then hold where the vehicle came to rest;
- :class:`OdometryWatch`: the odometry watchdog's state (recovery after a
  fault, the age and period of good messages);
- :func:`run_controller`: one tick of the controller, timed, a controller
  bug costing that tick and not the node, the data-collection dither added;
- :func:`diagnostic_values` and :func:`path_points`: the key/values of the
  tick's diagnostic and the predicted path's stamped points.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers import Controller, braking_horizon, dither
from quad_common import Horizon

__all__ = [
    "COUNTERS",
    "HOLD_REST_SPEED",
    "HOLD_SETTLE_S",
    "REFERENCE_CASES",
    "OdometryWatch",
    "PositionHold",
    "ReferenceCase",
    "TickOutcome",
    "diagnostic_values",
    "path_points",
    "reference_case",
    "run_controller",
    "tick_horizon",
]

# What the node counts, reported when it stops.
COUNTERS = (
    "ticks",
    "bad_odometry",
    "bad_reference",
    "late_reference",
    "no_reference",
    "stale_reference",
    "odom_timeout",
    "safe_commands",
    "fallbacks",
    "guarded",
    "period_mismatch",
)
HOLD_REST_SPEED = 0.1  # m/s: holding latches the position once the vehicle is this slow ...
HOLD_SETTLE_S = 10.0  # ... or this long after the hold began


class ReferenceCase(NamedTuple):
    """How a tick is flown: the count it adds to (None: none), its diagnostic level by name, and the message."""

    counter: str | None
    level: str
    message: str


REFERENCE_CASES: dict[str, ReferenceCase] = {
    "fresh": ReferenceCase(None, "OK", "ok"),
    "stale": ReferenceCase("stale_reference", "WARN", "reference stale: holding position"),
    "late": ReferenceCase("late_reference", "WARN", "reference late: using the last one"),
    "missing": ReferenceCase("no_reference", "WARN", "no reference: holding position"),
}


def reference_case(t_ns: int, reference: Horizon | None, timeout_s: float, force: bool) -> str | None:
    """The key of :data:`REFERENCE_CASES` for odometry of time ``t_ns``, or None: wait for the tick's reference.

    Stale (older than ``timeout_s``) means holding; a reference stamped at or
    after the odometry is the tick's own; with ``force`` (waited long
    enough) the last one is used late, or, with none at all, a hold.
    """
    if reference is not None and t_ns - reference.stamp_ns > timeout_s * 1e9:
        return "stale"
    if reference is not None and reference.stamp_ns >= t_ns:
        return "fresh"
    if force:
        return "late" if reference is not None else "missing"
    return None


class PositionHold:
    """Without a usable reference: brake to rest at ``deceleration``, then hold where the vehicle came to rest.

    While the vehicle is faster than HOLD_REST_SPEED the braking profile
    starts afresh from its current state every tick (so it never has to come
    back to a stopping point it overshot); once it is that slow, or
    HOLD_SETTLE_S after the hold began, the state is latched and held.
    ``state`` is None when not holding; :meth:`release` ends the hold.
    """

    def __init__(self, dt: float, deceleration: float) -> None:
        self.dt = dt
        self.deceleration = deceleration
        self.state: NDArray[np.float64] | None = None  # the vehicle's state the hold brakes from (latched once slow)
        self._stamp_ns = 0  # ... and when
        self._began_ns, self._latched = 0, False

    def release(self) -> None:
        self.state = None

    def horizon(self, state: NDArray[np.float64], t_ns: int, n_points: int) -> Horizon:
        """The hold's reference horizon for a tick at ``t_ns`` with the vehicle at ``state``."""
        if self.state is None:
            self._began_ns, self._latched = t_ns, False
        if not self._latched or self.state is None:
            self.state, self._stamp_ns = np.array(state, dtype=float), t_ns
            slow = np.linalg.norm(state[6:9]) <= HOLD_REST_SPEED
            self._latched = bool(slow or t_ns - self._began_ns >= HOLD_SETTLE_S * 1e9)
        held: NDArray[np.float64] = self.state
        return braking_horizon(held, self._stamp_ns, t_ns, self.dt, n_points, self.deceleration)


def tick_horizon(
    case: str, reference: Horizon | None, t_ns: int, state: NDArray[np.float64], hold: PositionHold, n_points: int
) -> Horizon:
    """The horizon a tick of ``case`` (:func:`reference_case`) flies.

    Its own reference (which ends a hold), the last one shifted to now, or the
    hold's: with as many points as the stale reference had, or ``n_points``.
    """
    if reference is not None and case == "fresh":
        hold.release()
        return reference
    if reference is not None and case == "late":
        return reference.shifted(t_ns)
    return hold.horizon(state, t_ns, len(reference) if reference is not None else n_points)


class OdometryWatch:
    """The odometry watchdog: good messages still needed after a fault, and when the last good one came.

    A fault (bad odometry, a timeout) asks for ``recover_ticks`` consecutive
    good messages before the controller is used again.
    """

    def __init__(self, dt: float) -> None:
        self.period_ns = round(dt * 1e9)
        self.last_ns: int | None = None  # stamp of the last good message
        self.recovering = 0  # good messages still needed after a fault

    def fault(self, recover_ticks: int) -> None:
        self.recovering = recover_ticks

    def good(self, t_ns: int) -> tuple[str, int | None]:
        """A good message at ``t_ns``: its verdict and the ns since the last good one (None for the first).

        "recovering": still the safe command; "resumed": control again (reset
        the controller); "period_mismatch": not one ``dt`` after the last; "ok".
        """
        gap, self.last_ns = (None if self.last_ns is None else t_ns - self.last_ns), t_ns
        if self.recovering > 0:
            self.recovering -= 1
            return ("recovering" if self.recovering > 0 else "resumed"), gap
        return ("period_mismatch" if gap is not None and gap != self.period_ns else "ok"), gap

    def age_ns(self, now_ns: int) -> int | None:
        """ns since the last good message (None: none yet)."""
        return None if self.last_ns is None else now_ns - self.last_ns


def diagnostic_values(
    t_ns: int, guard: str, model_id: str, info: Mapping[str, Any], u: NDArray[np.float64]
) -> list[tuple[str, str]]:
    """The tick diagnostic's key/values, in order: stamp, guard, model, the controller's info, the published inputs."""
    values: dict[str, Any] = {
        "tick_stamp_ns": t_ns,
        "guard": guard or "none",
        **({"model_id": model_id} if model_id else {}),
        **info,
        **{f"u{i + 1}": v for i, v in enumerate(u)},
    }
    return [(k, f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in values.items()]


def path_points(t_ns: int, positions: Any, dt: float) -> list[tuple[int, tuple[float, float, float]]] | None:
    """The predicted path as (stamp ns, position): point j at t + j dt. None if it is not a finite (n, 3) array."""
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or not np.all(np.isfinite(positions)):
        return None
    return [(t_ns + round(j * dt * 1e9), (float(p[0]), float(p[1]), float(p[2]))) for j, p in enumerate(positions)]


class TickOutcome(NamedTuple):
    """One tick of the controller, before the output guard.

    ``level``/``message``: the diagnostic's level (by name) at least and its
    message, when the tick itself decides them (a fallback, a failure), else None.
    """

    u: NDArray[np.float64]
    info: dict[str, Any]
    level: str | None
    message: str | None
    predicted_positions: NDArray[np.float64] | None


def run_controller(
    controller: Controller,
    state: NDArray[np.float64],
    reference: Horizon,
    *,
    tick: int,
    dither_std: float,
    dither_seed: int,
) -> TickOutcome:
    """``controller.compute`` for tick number ``tick``, timed (``compute_ms``), any exception of it caught.

    A fallback (``fallback_level`` > 0) is a WARN naming the solver's status;
    a controller that raises gives NaN inputs (the guard turns them into
    hover) and an ERROR. ``dither_std`` > 0 adds the seeded input dither.
    """
    start = time.perf_counter()
    level: str | None = None
    message: str | None = None
    positions: NDArray[np.float64] | None = None
    info: dict[str, Any]
    try:
        out = controller.compute(state, reference)
        u, info = out.u, {**out.info, **({"qp_status": out.status} if out.status else {})}
        if info.get("fallback_level", 0.0) > 0:
            level, message = "WARN", f"fallback level {int(info['fallback_level'])}: {out.status}"
        positions = out.predicted_positions
    except Exception as exc:
        u, info, level, message = np.full(4, np.nan), {}, "ERROR", f"controller failed: {exc}"
    info["compute_ms"] = (time.perf_counter() - start) * 1e3
    if dither_std > 0.0:
        u = dither(u, dither_std, dither_seed, tick)
    return TickOutcome(u, info, level, message, positions)
