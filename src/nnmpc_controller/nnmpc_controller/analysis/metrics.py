"""The one metrics module: the constants and error measures that the report, the benchmarks and the experiments share.

Each of them used to keep its own copy (or import another's private name), so
"the error after the initial climb" or "lost" could quietly mean different
things in different tables. Everything here works on the one
:class:`~nnmpc_controller.flight.Flight` record, whether a bag or the harness
made it. numpy only: no rclpy, no simulator.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.flight import Flight

__all__ = [
    "CONTROLLER_COST",
    "CRASH_DISTANCE_M",
    "SETTLE_S",
    "TRAJECTORY_COST",
    "attitude_error",
    "fallback_ticks",
    "flight_cost",
    "machine_description",
    "percentiles",
    "position_error",
    "tracking_rmse",
]

SETTLE_S = 5.0  # the paper's initial phase: Case 1 starts 1 m below the reference; errors "after" leave it out
CRASH_DISTANCE_M = 10.0  # farther than this from the reference (or a non-finite state): the vehicle is lost


def _wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def position_error(flight: Flight) -> NDArray[np.float64]:
    """|X_d − X| per tick (m), the paper's E_x; NaN where no reference was recorded."""
    error: NDArray[np.float64] = np.linalg.norm(flight.states[:, 0:3] - flight.reference, axis=1)
    return error


def attitude_error(flight: Flight) -> NDArray[np.float64]:
    """|eta_d - eta| per tick (rad), the paper's E_eta, with eta_d = (0, 0, reference yaw).

    The reference fixes only the heading; roll and pitch count as error from level.
    """
    yaw_err = _wrap(flight.states[:, 5] - flight.reference_yaw)
    return np.sqrt(flight.states[:, 3] ** 2 + flight.states[:, 4] ** 2 + yaw_err**2)


def tracking_rmse(flight: Flight, after: float = 0.0) -> float:
    """Position RMSE (m) over ticks with t >= after."""
    return float(np.sqrt(np.mean(position_error(flight)[flight.t >= after] ** 2)))


def fallback_ticks(flight: Flight) -> int:
    """Ticks on which the controller's fallback ladder answered instead of a fresh solution (0 without levels)."""
    if flight.fallback_levels is None:
        return 0
    return int(np.count_nonzero(np.nan_to_num(flight.fallback_levels) > 0))


def percentiles(samples: Sequence[float], scale: float) -> dict[str, float]:
    """p50, p99, max (times ``scale``) and the count of timing samples."""
    arr = np.asarray(samples) * scale
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
        "n": int(arr.size),
    }


def machine_description() -> str:
    """CPU model, core count and Python version: timing figures mean nothing without them."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{model}, {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}"


# A flight's expected run time by controller, relative to the NNMPC's: the order in which parallel runs
# start their flights (the slowest first), nothing more.
CONTROLLER_COST = {"nmpc-node": 6.0, "nmpc-nominal": 3.0, "mpc-oracle": 1.5, "nnmpc": 1.0, "geometric": 0.3}
# ... times this on a trajectory where the controller's solver takes longer than on R_d1. IPOPT meets its CPU-time
# budget (1 s a tick) on R_d3's saturating peaks: in `experiment paper --quick` (2026-12-25), nmpc-node took 25.2 s
# on R_d3 against 5.1 and 5.0 s on R_d1 and R_d2, half the run's 50.5 s; nmpc-nominal 2.1 against 1.2-1.4 s.
# Without it the R_d3 flight, tied with the other two, started third and ran alone at the end.
TRAJECTORY_COST = {("nmpc-node", "rd3"): 5.0, ("nmpc-nominal", "rd3"): 1.5}


def flight_cost(controller: str, trajectory: str) -> float:
    """A flight's expected run time relative to the NNMPC's on R_d1 (:data:`CONTROLLER_COST`,
    :data:`TRAJECTORY_COST`): what parallel runs order their flights by, the longest first."""
    return CONTROLLER_COST.get(controller, 1.0) * TRAJECTORY_COST.get((controller, trajectory), 1.0)
