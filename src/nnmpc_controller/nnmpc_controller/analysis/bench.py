"""``nnmpc bench``: speed of the parts and of the lockstep graph, as p50/p99 with ratios.

Figures: one call of the dynamics function, one 0.1 s simulator tick (100 RK4
steps), one geometric-controller tick, and the real-time factor of a whole 30 s
rd1 flight through DDS against the same flight in-process (the graph's
overhead); then :mod:`.bench_speed`'s: the NNMPC tick's profile and its floor,
a lockstep NNMPC flight, and realtime NNMPC flights at 50 and 100 Hz.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.analysis.bench_speed import graph_figures, odometry_send_times, print_speed, tick_figures
from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import machine_description, percentiles
from nnmpc_controller.controllers import make_controller
from quad_common import QuadParams, hover_state, state_derivative
from quad_common.params import HORIZON_STEPS, TICK_S
from quad_sim import Simulator
from traj_gen import make_trajectory

__all__ = ["run_bench"]


def _time_calls(fn: Callable[[], object], n: int) -> list[float]:
    out: list[float] = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def run_bench(*, quick: bool = False, out: Path | None = None) -> int:
    from nnmpc_controller.tools.launcher import FlightSpec, fly

    params = QuadParams()
    rng = np.random.default_rng(0)
    s = hover_state((0, 0, 3)) + rng.normal(0, 0.1, 12)
    u = np.full(4, params.hover_input)
    n = 2000 if quick else 20000
    results: dict[str, Any] = {"machine": machine_description()}
    results["dynamics_call_us"] = percentiles(_time_calls(lambda: state_derivative(s, u, params), n), 1e6)
    sim = Simulator(params, state=hover_state((0, 0, 3)))
    results["sim_tick_ms"] = percentiles(_time_calls(lambda: sim.step(u, TICK_S), 100 if quick else 600), 1e3)

    traj = make_trajectory("rd1")
    ctrl = make_controller("geometric", params)
    ref = horizon_from_trajectory(traj, 1.0, HORIZON_STEPS + 1, TICK_S)
    results["geometric_tick_ms"] = percentiles(_time_calls(lambda: ctrl.compute(s, ref), n // 4), 1e3)

    duration = 10.0 if quick else 30.0
    t0 = time.perf_counter()
    fly_closed_loop(make_controller("geometric", params), traj, duration, params)
    in_process = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench.mcap"
        launched = time.time()
        flight = fly(FlightSpec(controller="geometric", duration=duration, bag=bag), progress=False)
        sent = odometry_send_times(bag)
    flying = sent[-1] - sent[0]
    results["lockstep_flight"] = {
        "sim_seconds": duration,
        "graph_wall_s": flight.wall_seconds,
        "graph_real_time_factor": duration / flight.wall_seconds,
        "startup_s": sent[0] - launched,
        "ticking_s": flying,
        "ticking_real_time_factor": duration / flying,
        "shutdown_s": flight.wall_seconds - (sent[-1] - launched),
        "in_process_wall_s": in_process,
        "graph_over_in_process": flight.wall_seconds / in_process,
    }

    print(f"nnmpc bench on {results['machine']}")
    print(f"{'figure':<28}{'p50':>10}{'p99':>10}{'max':>10}{'n':>8}")
    for key in ("dynamics_call_us", "sim_tick_ms", "geometric_tick_ms"):
        r = results[key]
        print(f"{key:<28}{r['p50']:>10.3f}{r['p99']:>10.3f}{r['max']:>10.3f}{r['n']:>8}")
    lf = results["lockstep_flight"]
    print(
        f"lockstep rd1 flight, {duration:g} s sim: graph {lf['graph_wall_s']:.2f} s wall "
        f"(x{lf['graph_real_time_factor']:.1f} real time) = start-up {lf['startup_s']:.2f} s "
        f"+ ticking {lf['ticking_s']:.2f} s (x{lf['ticking_real_time_factor']:.1f}) + shutdown {lf['shutdown_s']:.2f} s; "
        f"in-process {lf['in_process_wall_s']:.2f} s, graph/in-process = {lf['graph_over_in_process']:.2f}"
    )
    speed = {**tick_figures(quick), **graph_figures(quick)}
    results.update(speed)
    print_speed(speed)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2))
        print(f"wrote {out}")
    return 0
