"""The closed loop without ROS: the same tick semantics as the node graph in lockstep.

At tick k (t = k Ts): the controller sees the measured state and the
reference horizon sampled from t_k, its guarded command is held for Ts, and
the plant advances. Used by tests, benchmarks and data checks; a lockstep
flight through DDS reproduces it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quad_common import QuadParams
from quad_sim import SimConfig, Simulator
from quad_common import Horizon
from traj_gen import Trajectory, sample_horizon

from nnmpc_controller.controllers import Controller, dither, guard_command

__all__ = ["FlightLog", "fly_closed_loop", "horizon_from_trajectory", "tracking_rmse"]


@dataclass(frozen=True)
class FlightLog:
    """Per-tick arrays of one flight: times (K,), states (K, 12), commands (K, 4), references (K, 3),
    compute seconds (K,) and the fallback level the controller reported (K,; 0 when it reports none)."""

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    commands: NDArray[np.float64]
    reference: NDArray[np.float64]
    tick_seconds: NDArray[np.float64]
    fallback_levels: NDArray[np.float64]

    @property
    def position_error(self) -> NDArray[np.float64]:
        """|X_d − X| per tick (m)."""
        return np.linalg.norm(self.states[:, 0:3] - self.reference, axis=1)

    @property
    def fallback_ticks(self) -> int:
        """Ticks on which the controller's fallback ladder answered instead of a fresh solution."""
        return int(np.count_nonzero(self.fallback_levels > 0))


def horizon_from_trajectory(trajectory: Trajectory, t: float, n_points: int, dt: float) -> Horizon:
    """Sample a horizon as traj_gen would publish it, already decoded."""
    points = sample_horizon(trajectory, t, n_points, dt)
    return Horizon(
        round(t * 1e9),
        dt,
        np.array([p.position for p in points]),
        np.array([p.velocity for p in points]),
        np.array([p.acceleration for p in points]),
        np.unwrap([p.yaw for p in points]),
    )


def fly_closed_loop(
    controller: Controller,
    trajectory: Trajectory,
    duration: float,
    params: QuadParams,
    *,
    sim_config: SimConfig | None = None,
    dt: float = 0.1,
    horizon: int = 20,
    initial_state: NDArray[np.float64] | None = None,
    dither_std: float = 0.0,
    dither_seed: int = 0,
    stop_error_m: float | None = None,
) -> FlightLog:
    """Fly ``duration`` s; the flight starts 1 m below the reference's first point unless told.

    ``dither_std`` adds the seeded input dither of data collection (see
    :func:`~nnmpc_controller.controllers.dither`) before the guard, as the node does.
    ``stop_error_m`` ends the flight early, after the tick whose state is
    non-finite or farther than that from the reference (a lost vehicle: the
    log is shorter than ``duration``).
    """
    start = trajectory.start_state() if initial_state is None else np.asarray(initial_state, dtype=float)
    sim = Simulator(params, sim_config or SimConfig(), state=start)
    n = round(duration / dt)
    ts, states, cmds, refs, secs, levels = [], [], [], [], [], []
    controller.reset()
    for k in range(n):
        t = k * dt
        measured = sim.measure()
        ref = horizon_from_trajectory(trajectory, t, horizon + 1, dt)
        t0 = time.perf_counter()
        out = controller.compute(measured, ref)
        u, _ = guard_command(dither(out.u, dither_std, dither_seed, k), params)
        secs.append(time.perf_counter() - t0)
        levels.append(float(out.info.get("fallback_level", 0.0)))
        ts.append(t)
        states.append(sim.state.copy())
        cmds.append(u)
        refs.append(ref.position[0])
        if stop_error_m is not None:
            error = float(np.linalg.norm(sim.state[0:3] - ref.position[0]))
            if not (np.all(np.isfinite(sim.state)) and error <= stop_error_m):
                break
        sim.step(u, dt)
    return FlightLog(np.array(ts), np.array(states), np.array(cmds), np.array(refs), np.array(secs), np.array(levels))


def tracking_rmse(log: FlightLog, after: float = 0.0) -> float:
    """Position RMSE (m) over ticks with t >= after."""
    return float(np.sqrt(np.mean(log.position_error[log.t >= after] ** 2)))
