"""``nnmpc bench``: speed of the parts and of the lockstep graph, as p50/p99 with ratios.

Figures: one call of the dynamics function, one 0.1 s simulator tick (100 RK4
steps, compiled, and on Python floats alternating with it), one geometric-controller tick, and the real-time factor of a whole 30 s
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


def _sim_tick_figures(params: QuadParams, u: np.ndarray, n: int) -> dict[str, Any]:
    """One 0.1 s simulator tick (``Simulator.step``: the compiled loop), and alternating with it the same 100 RK4
    steps on Python floats (the simulator's loop before the compiled one, and its fallback on the ground)."""
    sim = Simulator(params, state=hover_state((0, 0, 3)))
    sim.prepare(TICK_S)
    n_sub = round(TICK_S / sim.config.dt_internal)
    compiled: list[float] = []
    floats: list[float] = []
    for i in range(n):
        state = sim.state.copy()
        for first in (i % 2, 1 - i % 2):  # which one goes first alternates too
            t0 = time.perf_counter()
            if first:
                sim.step(u, TICK_S)
            else:
                sim._integrate_floats(state, u, TICK_S / n_sub, n_sub, None)
            (compiled if first else floats).append(time.perf_counter() - t0)
    return {"sim_tick_ms": percentiles(compiled, 1e3), "sim_tick_floats_ms": percentiles(floats, 1e3)}


def _scene_figures(n: int) -> dict[str, Any]:
    """The recorder's scene at each of ``n`` ticks of rd1 at 10 Hz (the reference and the prediction held first);
    then its MarkerArray alone, by hand (``marker_array_cdr``, without the painter's cache of the vehicle's
    markers) and by rosbags' serializer (the one the scene used before), alternating tick by tick."""
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore

    from nnmpc_controller.nodes.controller_messages import path_cdr
    from nnmpc_controller.viz.scene import SCENE_TYPE, ScenePainter
    from nnmpc_controller.viz.scene_cdr import marker_array_cdr
    from quad_common import load_vehicle
    from quad_common.conversions import state_to_odometry
    from quad_common.horizon_cdr import horizon_to_cdr
    from traj_gen.trajectories import sample_horizon

    painter, traj = ScenePainter(load_vehicle("paper")), make_trajectory("rd1")
    store = get_typestore(Stores.ROS2_JAZZY)
    scene_s: list[float] = []
    hand_s: list[float] = []
    store_s: list[float] = []
    for k in range(n):
        t_ns = k * round(TICK_S * 1e9)
        points = sample_horizon(traj, k * TICK_S, HORIZON_STEPS + 1, TICK_S)
        painter.hold("/quad/reference", horizon_to_cdr(points, t_ns, TICK_S))
        predicted = np.array([p.position for p in points[1:]], dtype=float)
        path = path_cdr(t_ns, predicted, TICK_S)
        assert path is not None  # finite positions, stamps within builtin_interfaces/Time
        painter.hold("/nnmpc/predicted_path", path)
        state = hover_state(tuple(points[0].position))
        odometry = serialize_message(state_to_odometry(state, t_ns))
        t0 = time.perf_counter()
        painter.scene(odometry)
        t1 = time.perf_counter()
        marker_array_cdr(painter.markers().markers)
        t2 = time.perf_counter()
        store.serialize_cdr(painter.markers(), SCENE_TYPE)
        scene_s.append(t1 - t0)
        hand_s.append(t2 - t1)
        store_s.append(time.perf_counter() - t2)
    return {
        "scene_ms": percentiles(scene_s, 1e3),
        "scene_array_hand_ms": percentiles(hand_s, 1e3),
        "scene_array_type_store_ms": percentiles(store_s, 1e3),
    }


def run_bench(*, quick: bool = False, out: Path | None = None) -> int:
    from nnmpc_controller.tools.launcher import FlightSpec, fly

    params = QuadParams()
    rng = np.random.default_rng(0)
    s = hover_state((0, 0, 3)) + rng.normal(0, 0.1, 12)
    u = np.full(4, params.hover_input)
    n = 2000 if quick else 20000
    results: dict[str, Any] = {"machine": machine_description()}
    results["dynamics_call_us"] = percentiles(_time_calls(lambda: state_derivative(s, u, params), n), 1e6)
    results.update(_sim_tick_figures(params, u, 100 if quick else 600))

    traj = make_trajectory("rd1")
    ctrl = make_controller("geometric", params)
    ref = horizon_from_trajectory(traj, 1.0, HORIZON_STEPS + 1, TICK_S)
    results["geometric_tick_ms"] = percentiles(_time_calls(lambda: ctrl.compute(s, ref), n // 4), 1e3)

    results.update(_scene_figures(100 if quick else 600))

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
    scene_keys = ("scene_ms", "scene_array_hand_ms", "scene_array_type_store_ms")
    for key in ("dynamics_call_us", "sim_tick_ms", "sim_tick_floats_ms", "geometric_tick_ms", *scene_keys):
        r = results[key]
        print(f"{key:<28}{r['p50']:>10.3f}{r['p99']:>10.3f}{r['max']:>10.3f}{r['n']:>8}")
    compiled, floats = results["sim_tick_ms"]["p50"], results["sim_tick_floats_ms"]["p50"]
    print(
        f"sim_tick_ms: 100 RK4 steps compiled by CasADi (the simulator's loop), against the same steps on Python "
        f"floats (sim_tick_floats_ms), alternating: p50 {floats / compiled:.1f}x faster"
    )
    hand, store = results["scene_array_hand_ms"]["p50"], results["scene_array_type_store_ms"]["p50"]
    print(
        f"scene_ms: the recorder's /nnmpc/scene, decodes included; its MarkerArray alone by hand "
        f"(uncached) against rosbags' serializer: p50 {store / hand:.2f}x faster"
    )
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
