"""The closed loop without ROS: the same tick semantics as the node graph in lockstep.

At tick k (t = k Ts): the controller sees the measured state and the
reference horizon sampled from t_k, its guarded command is held for Ts, and
the plant advances. Used by tests, benchmarks and data checks; a lockstep
flight through DDS reproduces it.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.controllers import Controller, dither, guard_command
from nnmpc_controller.flight import Flight
from quad_common import Horizon, QuadParams
from quad_common.params import HORIZON_STEPS, TICK_S
from quad_sim import SimConfig, Simulator
from quad_sim.simulator import Plant
from traj_gen import Trajectory, sample_horizon

__all__ = ["fly_closed_loop", "horizon_from_trajectory"]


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
    dt: float = TICK_S,
    horizon: int = HORIZON_STEPS,
    initial_state: NDArray[np.float64] | None = None,
    dither_std: float = 0.0,
    dither_seed: int = 0,
    stop_error_m: float | None = None,
    plant: Plant | None = None,
) -> Flight:
    """Fly ``duration`` s and return the flight (with the measured tick compute times and fallback levels); the flight starts 1 m below the reference's first point unless told.

    A controller with ``prepare()`` (the NNMPC's real-time iteration) is prepared after each tick, as the
    node does once the command is sent: ``tick_seconds`` is the time from the state to the command, and the
    preparation's own is ``diagnostics["prepare_ms"]``.

    ``dither_std`` adds the seeded input dither of data collection (see
    :func:`~nnmpc_controller.controllers.dither`) before the guard, as the node does.
    ``stop_error_m`` ends the flight early, after the tick whose state is
    non-finite or farther than that from the reference (a lost vehicle: the
    log is shorter than ``duration``).
    ``plant`` flies a ready plant (the RotorPy one, say) from its own state and config; ``initial_state``
    and ``sim_config`` are then not read. Default: the builtin :class:`~quad_sim.Simulator`.
    """
    start = trajectory.start_state() if initial_state is None else np.asarray(initial_state, dtype=float)
    sim: Plant = plant if plant is not None else Simulator(params, sim_config or SimConfig(), state=start)
    n = round(duration / dt)
    ts, states, cmds, refs, yaws, secs, levels, prepared = [], [], [], [], [], [], [], []
    # the next tick's work that needs no measurement, where the controller has some
    prepare = getattr(controller, "prepare", None) if getattr(controller, "prepares", False) else None
    controller.reset()
    for k in range(n):
        t = k * dt
        measured = sim.measure()
        ref = horizon_from_trajectory(trajectory, t, horizon + 1, dt)
        t0 = time.perf_counter()
        out = controller.compute(measured, ref)
        u, _ = guard_command(dither(out.u, dither_std, dither_seed, k), params)
        secs.append(time.perf_counter() - t0)
        if prepare is not None:  # as the node does, once the command is out: not in the tick's time
            t0 = time.perf_counter()
            prepare()
            prepared.append(time.perf_counter() - t0)
        levels.append(float(out.info.get("fallback_level", 0.0)))
        ts.append(t)
        states.append(sim.state.copy())
        cmds.append(u)
        refs.append(ref.position[0])
        yaws.append(ref.yaw[0])
        if stop_error_m is not None:
            error = float(np.linalg.norm(sim.state[0:3] - ref.position[0]))
            if not (np.all(np.isfinite(sim.state)) and error <= stop_error_m):
                break
        sim.step(u, dt)
    return Flight(
        t=np.array(ts),
        states=np.array(states).reshape(-1, 12),
        commands=np.array(cmds).reshape(-1, 4),
        reference=np.array(refs).reshape(-1, 3),
        reference_yaw=np.unwrap(np.array(yaws)),  # as a bag's: continuous across the ±π seam
        tick_seconds=np.array(secs),
        fallback_levels=np.array(levels),
        diagnostics={"prepare_ms": 1e3 * np.array(prepared)} if prepare is not None else {},
    )
