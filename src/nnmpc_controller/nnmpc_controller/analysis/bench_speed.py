"""The NNMPC tick against its floor, and the graph's speed (``nnmpc bench``'s figures for the issue "Speed").

1. **The tick's profile.** The shipped NNMPC on the 300 (state, reference)
   pairs of an in-process R_d1 flight, one BLAS thread, each tick timed with
   its parts from the controller's own diagnostics (linearisation with both
   discretisations, both QPs with their condensing, OSQP's solves inside).
2. **The floor.** The tick's floating-point work (the network's forward pass
   and reverse-mode Jacobian at every LTV point, the discretisations'
   matrix products, the condensing), divided by the rate this machine
   measures for matrix products of the sizes the network has: the tick
   cannot be faster than that, and the ratio shows how far it is.
3. **Graph flights** (through :func:`~nnmpc_controller.tools.launcher.fly`):
   a 30 s lockstep NNMPC flight with the recorder, split into start-up,
   ticking and stop; the node's compute per tick from the bag's diagnostics;
   and realtime flights at 50 and 100 Hz, whose late and missed ticks come
   from the sim's own account (``/quad/sim_status``). The lockstep flight and
   the 100 Hz one are flown a second time with the nodes composed in one
   process (``--compose``).
4. **The real-time iteration** (``mpc.linearisation = rti``, :meth:`CascadeMPC.prepare`): the same 300 ticks
   with the linearisation, the condensing and the Hessians prepared after each command, the tick and the preparation
   timed apart, alternating tick by tick with the default "ltv" controller in the same process; and the
   lockstep and 100 Hz flights flown with it. No rclpy here.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.analysis.metrics import percentiles

__all__ = ["graph_figures", "odometry_send_times", "print_speed", "tick_figures"]

PARTS = ("lin_ms", "qp_ms", "pos_qp_ms", "att_qp_ms")  # the controller's diagnostics, per tick


def odometry_send_times(bag: Path) -> list[float]:
    """Wall-clock send times (s) of a flight's odometry: the recorder keeps them as publish time."""
    from mcap.reader import make_reader

    with bag.open("rb") as f:
        return [m.publish_time * 1e-9 for _, _, m in make_reader(f).iter_messages(topics=["/quad/odom"])]


def _network_flops(model: Any, points: int) -> float:
    """Multiply-adds x 2 of one forward pass and the reverse-mode Jacobian (n_out rows) at ``points`` points."""
    weights = getattr(model, "weights", None)
    if weights is None:  # not a network: its Jacobians are another model's cost
        return 0.0
    products = sum(w.shape[0] * w.shape[1] for w in weights)
    hidden = sum(w.shape[0] * w.shape[1] for w in weights[:-1])
    n_out = weights[-1].shape[0]
    return float(2.0 * points * (products + n_out * hidden))


def _tick_flops(controller: Any) -> float:
    """The floating-point operations of one LTV cascade tick (leading terms; the QPs' own iterations aside)."""
    cfg = controller.config
    n, na, nu = cfg.horizon, cfg.attitude_horizon, cfg.control_horizon
    flops = _network_flops(controller.model, n)
    for steps, size, inputs in ((n, 14, 3), (na, 11, 4)):  # augmented ZOH matrices: 5 + squarings products
        flops += steps * 7 * 2 * size**3
        flops += steps * 2 * (size - inputs - 1) ** 2 * (1 + nu * inputs)  # the condensing recursion
    return flops


def _matmul_gflops(model: Any, repeats: int = 200) -> float:
    """This machine's float64 matrix-product rate at the network's sizes (one thread): its floor's rate."""
    rng = np.random.default_rng(0)
    weights = getattr(model, "weights", None) or [np.ones((128, 128))]
    pairs = [(rng.standard_normal((120, w.shape[0])), np.ascontiguousarray(w)) for w in weights[:-1]]
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            for a, w in pairs:
                a @ w
        best = min(best, time.perf_counter() - t0)
    work = repeats * sum(2.0 * a.shape[0] * a.shape[1] * w.shape[1] for a, w in pairs)
    return float(work / best / 1e9)


def tick_figures(quick: bool) -> dict[str, Any]:
    """The NNMPC tick in process: total and parts (p50/p99), and the floor with the ratio to it."""
    from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
    from nnmpc_controller.controllers import make_controller
    from quad_common import QuadParams
    from quad_common.params import HORIZON_STEPS, TICK_S
    from quad_common.ros_support import single_threaded_blas
    from traj_gen import make_trajectory

    single_threaded_blas()
    params, traj = QuadParams(), make_trajectory("rd1")
    ticks = 100 if quick else 300
    log = fly_closed_loop(make_controller("nnmpc", params), traj, ticks * TICK_S, params)
    sequence = [
        (log.states[k], horizon_from_trajectory(traj, log.t[k], HORIZON_STEPS + 1, TICK_S)) for k in range(ticks)
    ]
    warm = make_controller("nnmpc", params)
    for state, ref in sequence[:20]:  # warm up: caches, OSQP's first factorisation
        warm.compute(state, ref)
    controller: Any = make_controller("nnmpc", params)  # the CascadeMPC: its config and model are read below
    totals: list[float] = []
    parts: dict[str, list[float]] = {k: [] for k in PARTS}
    for state, ref in sequence:
        t0 = time.perf_counter()
        out = controller.compute(state, ref)
        totals.append(time.perf_counter() - t0)
        for key in PARTS:
            parts[key].append(out.info.get(key, float("nan")) * 1e-3)
    after_idle = _after_idle(params, sequence)
    flops = _tick_flops(controller)
    rate = _matmul_gflops(controller.model)
    floor_ms = flops / (rate * 1e9) * 1e3
    total = percentiles(totals, 1e3)
    return {
        "nnmpc_tick_ms": total,
        "nnmpc_tick_parts_ms": {k: percentiles(v, 1e3) for k, v in parts.items()},
        "nnmpc_tick_mflop": flops / 1e6,
        "matmul_gflops": rate,
        "nnmpc_tick_floor_ms": floor_ms,
        "nnmpc_tick_over_floor": total["p50"] / floor_ms,
        "rti": _rti_figures(params, sequence),
        "after_idle": after_idle,
    }


IDLE_S = 0.004  # about a lockstep node's wait between its command and the next odometry


def _after_idle(params: Any, sequence: list[Any], block: int = 25) -> dict[str, Any]:
    """The same ticks by two controllers in alternating blocks of ``block``: one computing tick after tick, the
    other after :data:`IDLE_S` asleep before each (a node waits so for its next odometry). On the project's VM
    a thread that has slept computes slower for a while, which is part of why a node's compute exceeds the
    figure in process."""
    from nnmpc_controller.controllers import make_controller

    runs: dict[float, tuple[Any, list[float]]] = {
        0.0: (make_controller("nnmpc", params), []),
        IDLE_S: (make_controller("nnmpc", params), []),
    }
    for start in range(0, len(sequence), block):
        for pause, (controller, times) in runs.items():
            for state, ref in sequence[start : start + block]:
                if pause:
                    time.sleep(pause)
                t0 = time.perf_counter()
                controller.compute(state, ref)
                times.append(time.perf_counter() - t0)
    return {
        "idle_s": IDLE_S,
        "busy_ms": percentiles(runs[0.0][1], 1e3),
        "after_idle_ms": percentiles(runs[IDLE_S][1], 1e3),
    }


def _rti_figures(params: Any, sequence: list[Any]) -> dict[str, Any]:
    """ "ltv" against "rti" on the same ticks, alternating tick by tick in this process: the tick, the
    preparation after it, their sum, and the largest command difference (share of the input range)."""
    from dataclasses import replace

    from nnmpc_controller.controllers import ControllerOptions, MPCConfig, make_controller

    # Their time budget lifted: a tick over it on a loaded machine would be a fallback in one and not the other.
    lifted = replace(MPCConfig(), time_budget_ms=1e5)
    ltv: Any = make_controller("nnmpc", params, options=ControllerOptions(mpc=lifted))
    rti: Any = make_controller("nnmpc", params, options=ControllerOptions(mpc=replace(lifted, linearisation="rti")))
    times: dict[str, list[float]] = {"ltv_tick": [], "rti_tick": [], "rti_prepare": []}
    gap = 0.0
    for state, ref in sequence[:20] + sequence:  # the first 20 warm up, as above
        t0 = time.perf_counter()
        u_ltv = ltv.compute(state, ref).u
        t1 = time.perf_counter()
        u_rti = rti.compute(state, ref).u
        t2 = time.perf_counter()
        rti.prepare()
        t3 = time.perf_counter()
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            times[key].append(dt)
        gap = max(gap, float(np.max(np.abs(u_ltv - u_rti))) / (params.u_max - params.u_min))
    n = len(sequence)
    figures: dict[str, Any] = {k: percentiles(v[-n:], 1e3) for k, v in times.items()}
    figures["rti_tick_and_prepare"] = percentiles(np.add(times["rti_tick"], times["rti_prepare"])[-n:].tolist(), 1e3)
    figures["max_command_difference"] = gap
    return figures


def _flight(
    controller: str, mode: str, rate_hz: float, duration: float, compose: bool = False, linearisation: str = ""
) -> dict[str, Any]:
    """One rd1 graph flight: wall time split at the first and last odometry, node compute, the sim's account."""
    from nnmpc_controller.bags.reader import read_flight
    from nnmpc_controller.tools.launcher import FlightSpec, fly

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench.mcap"
        launched = time.time()
        params = {"nnmpc_controller": {"mpc.linearisation": linearisation}} if linearisation else {}
        spec = FlightSpec(
            controller=controller,
            mode=mode,
            rate_hz=rate_hz,
            duration=duration,
            bag=bag,
            compose=compose,
            params=params,
        )
        result = fly(spec, progress=False)
        flight = read_flight(bag)
        sent = odometry_send_times(bag)
    compute = flight.diagnostics.get("compute_ms")
    prepare = flight.diagnostics.get("prepare_ms")
    status = dict(flight.sim_status)
    ticks = int(status.get("ticks", len(flight.t)))
    return {
        "controller": controller,
        "mode": mode,
        "rate_hz": rate_hz,
        "compose": compose,
        "linearisation": linearisation or "default",
        "sim_seconds": duration,
        "wall_s": result.wall_seconds,
        "startup_s": sent[0] - launched,
        "ticking_s": sent[-1] - sent[0],
        "shutdown_s": result.wall_seconds - (sent[-1] - launched),
        "real_time_factor": duration / result.wall_seconds,
        "ticking_real_time_factor": duration / max(sent[-1] - sent[0], 1e-9),
        "node_compute_ms": percentiles(compute[np.isfinite(compute)].tolist(), 1.0) if compute is not None else None,
        "node_prepare_ms": (
            percentiles(prepare[np.isfinite(prepare)].tolist(), 1.0)
            if prepare is not None and np.isfinite(prepare).any()
            else None
        ),
        "ticks": ticks,
        "late_ticks": int(status.get("late_ticks", -1)),
        "missed_ticks": int(status.get("missed_ticks", -1)),
        "late_share": float(status.get("late_ticks", np.nan)) / max(ticks, 1),
    }


def graph_figures(quick: bool) -> dict[str, Any]:
    """A lockstep NNMPC flight (30 s; 5 s quick) and realtime NNMPC flights at 50 and 100 Hz (60 s; 3 s quick),
    each with a process per node; the lockstep and the 100 Hz flights also with the nodes composed."""
    lockstep_s, realtime_s = (5.0, 3.0) if quick else (30.0, 60.0)
    return {
        "lockstep_nnmpc": _flight("nnmpc", "lockstep", 10.0, lockstep_s),
        "lockstep_nnmpc_composed": _flight("nnmpc", "lockstep", 10.0, lockstep_s, compose=True),
        "lockstep_nnmpc_rti": _flight("nnmpc", "lockstep", 10.0, lockstep_s, linearisation="rti"),
        "realtime": [
            _flight("nnmpc", "realtime", 50.0, realtime_s),
            _flight("nnmpc", "realtime", 100.0, realtime_s),
            _flight("nnmpc", "realtime", 100.0, realtime_s, compose=True),
            _flight("nnmpc", "realtime", 100.0, realtime_s, linearisation="rti"),
        ],
    }


def print_speed(results: dict[str, Any]) -> None:
    """The figures of :func:`tick_figures` and :func:`graph_figures`, against the issue's targets."""
    t = results["nnmpc_tick_ms"]
    print(f"nnmpc tick in process (paper vehicle, 10 Hz, 1 BLAS thread): p50 {t['p50']:.2f} ms, p99 {t['p99']:.2f} ms")
    for key, r in results["nnmpc_tick_parts_ms"].items():
        print(f"  {key:<10} p50 {r['p50']:.2f} ms  p99 {r['p99']:.2f} ms")
    print(
        f"  floor: {results['nnmpc_tick_mflop']:.1f} MFLOP at {results['matmul_gflops']:.1f} GFLOP/s "
        f"(float64 products at the network's sizes) = {results['nnmpc_tick_floor_ms']:.2f} ms; "
        f"tick p50 / floor = {results['nnmpc_tick_over_floor']:.1f}"
    )
    a = results["after_idle"]
    print(
        f"  the same ticks each after {1e3 * a['idle_s']:g} ms asleep (a node's wait for its odometry), alternating with "
        f"ticks right after another: p50 {a['after_idle_ms']['p50']:.2f} / p99 {a['after_idle_ms']['p99']:.2f} ms "
        f"against {a['busy_ms']['p50']:.2f} / {a['busy_ms']['p99']:.2f} ms"
    )
    r = results["rti"]
    print(
        "  rti (mpc.linearisation = rti), alternating tick by tick with the default ltv: "
        f"tick p50 {r['rti_tick']['p50']:.2f} / p99 {r['rti_tick']['p99']:.2f} ms against ltv's "
        f"{r['ltv_tick']['p50']:.2f} / {r['ltv_tick']['p99']:.2f} ms; its preparation after the command "
        f"{r['rti_prepare']['p50']:.2f} / {r['rti_prepare']['p99']:.2f} ms, both together "
        f"{r['rti_tick_and_prepare']['p50']:.2f} / {r['rti_tick_and_prepare']['p99']:.2f} ms; "
        f"commands at most {100 * r['max_command_difference']:.2f} % of the input range apart"
    )
    for key in ("lockstep_nnmpc", "lockstep_nnmpc_composed", "lockstep_nnmpc_rti"):
        lf = results[key]
        print(
            f"lockstep nnmpc rd1 flight{_how(lf)}, {lf['sim_seconds']:g} s: {lf['wall_s']:.2f} s wall "
            f"(x{lf['real_time_factor']:.1f}) = start-up {lf['startup_s']:.2f} s + ticking {lf['ticking_s']:.2f} s "
            f"(x{lf['ticking_real_time_factor']:.1f}) + stop {lf['shutdown_s']:.2f} s; {_node_times(lf)}"
        )
    for rt in results["realtime"]:
        print(
            f"realtime nnmpc at {rt['rate_hz']:g} Hz{_how(rt)}, {rt['sim_seconds']:g} s: {rt['late_ticks']} late "
            f"({100 * rt['late_share']:.1f} %) and {rt['missed_ticks']} missed of {rt['ticks']} ticks; {_node_times(rt)}"
        )


def _node_times(flight: dict[str, Any]) -> str:
    c, p = flight["node_compute_ms"], flight.get("node_prepare_ms")
    text = f"node compute p50 {c['p50']:.2f} ms p99 {c['p99']:.2f} ms"
    if p is not None:
        text += f" (odometry to command), then its preparation p50 {p['p50']:.2f} ms p99 {p['p99']:.2f} ms"
    return text


def _how(flight: dict[str, Any]) -> str:
    how = " (--compose)" if flight.get("compose") else ""
    return how + (" (mpc.linearisation rti)" if flight.get("linearisation") == "rti" else "")
