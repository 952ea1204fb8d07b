"""``nnmpc bench controllers``: every controller's compute time on one state sequence, and its tracking on R_d1-R_d3.

1. **Compute time.** A closed-loop rd1 flight of the NNMPC gives a sequence
   of (state, reference) pairs; every controller is fed the same sequence in
   order (so warm starts work as in flight), single-threaded (one BLAS
   thread), and each ``compute`` is timed: p50, p99, max, and the ratio to
   the NNMPC's.
2. **Tracking.** Each controller flies rd1, rd2 and rd3 in process with the
   aerodynamics on (the simulator's true model), starting 1 m below the
   reference at rest (DESIGN.md §5); position RMSE over the whole flight and
   after the first 5 s, the largest error, fallback ticks, and whether it
   crashed (non-finite state, or more than 10 m off).

The issue-5 targets are checked and printed with the numbers; the JSON has
everything, with the machine it ran on. No rclpy here.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import (
    CRASH_DISTANCE_M,
    SETTLE_S,
    fallback_ticks,
    flight_cost,
    machine_description,
    percentiles,
    position_error,
    tracking_rmse,
)
from nnmpc_controller.controllers import CONTROLLERS, ControllerOptions, make_controller
from nnmpc_controller.execution import SERIAL, Execution, Job, run_jobs
from quad_common import QuadParams
from quad_common.errors import ConfigError
from quad_common.params import HORIZON_STEPS, TICK_S
from traj_gen import make_trajectory

__all__ = ["ControllerBenchSpec", "run_controller_bench"]


@dataclass(frozen=True)
class ControllerBenchSpec:
    controllers: tuple[str, ...] = ("nnmpc", "mpc-oracle", "nmpc-node", "nmpc-nominal", "geometric")
    trajectories: tuple[str, ...] = ("rd1", "rd2", "rd3")
    duration: float = 30.0
    timing_ticks: int = 300
    model: str | None = None

    def __post_init__(self) -> None:
        unknown = [c for c in self.controllers if c not in CONTROLLERS]
        if unknown:
            raise ConfigError(f"unknown controller(s) {unknown}; known: {', '.join(CONTROLLERS)}")
        if "nnmpc" not in self.controllers:
            raise ConfigError("the benchmark reports ratios to 'nnmpc': include it")
        if not (self.duration > SETTLE_S):
            raise ConfigError(
                f"duration {self.duration} must exceed {SETTLE_S:g} s (RMSE is reported after the first {SETTLE_S:g} s)"
            )
        if self.timing_ticks < 10:
            raise ConfigError(f"timing_ticks {self.timing_ticks} must be >= 10")


def _sequence(
    params: QuadParams, spec: ControllerBenchSpec, options: ControllerOptions
) -> list[tuple[np.ndarray, Any]]:
    """(state, reference) pairs of a closed-loop NNMPC rd1 flight."""
    traj = make_trajectory("rd1")
    dt = TICK_S
    log = fly_closed_loop(make_controller("nnmpc", params, dt, options), traj, spec.timing_ticks * dt, params)
    return [(log.states[k], horizon_from_trajectory(traj, log.t[k], HORIZON_STEPS + 1, dt)) for k in range(len(log.t))]


def _time_controller(ctrl: Any, sequence: list[tuple[np.ndarray, Any]]) -> list[float]:
    ctrl.reset()
    times = []
    for state, ref in sequence:
        t0 = time.perf_counter()
        ctrl.compute(state, ref)
        times.append(time.perf_counter() - t0)
    return times


def _track(
    name: str, traj_name: str, params: QuadParams, duration: float, options: ControllerOptions
) -> dict[str, Any]:
    ctrl = make_controller(name, params, TICK_S, options)
    log = fly_closed_loop(ctrl, make_trajectory(traj_name), duration, params)
    err = position_error(log)
    crashed = bool(not np.all(np.isfinite(log.states)) or np.nanmax(err) > CRASH_DISTANCE_M)
    return {
        "rmse_m": tracking_rmse(log),
        "rmse_after_5s_m": tracking_rmse(log, after=SETTLE_S),
        "max_error_m": float(np.nanmax(err)),
        "fallback_ticks": fallback_ticks(log),
        "crashed": crashed,
    }


def _targets(results: dict[str, Any]) -> list[tuple[str, bool, str]]:
    """The issue's targets, each (what, met, the numbers)."""
    timing, tracking = results["timing_ms"], results["tracking"]
    out = []
    nn = timing["nnmpc"]
    out.append(("nnmpc tick p99 <= 10 ms", nn["p99"] <= 10.0, f"p99 {nn['p99']:.2f} ms"))
    if "nmpc-node" in timing:
        ratio = timing["nmpc-node"]["p50"] / nn["p50"]
        out.append(("nnmpc >= 10x faster per tick than nmpc-node (p50)", ratio >= 10.0, f"{ratio:.1f}x"))
    for traj, rows in tracking.items():
        nn_rmse = rows["nnmpc"]["rmse_after_5s_m"]
        if "mpc-oracle" in rows:
            oracle = rows["mpc-oracle"]["rmse_after_5s_m"]
            out.append(
                (
                    f"{traj}: nnmpc within 25% of mpc-oracle",
                    nn_rmse <= 1.25 * oracle,
                    f"{nn_rmse:.3f} vs {oracle:.3f} m",
                )
            )
        if "nmpc-nominal" in rows:
            nominal = rows["nmpc-nominal"]["rmse_after_5s_m"]
            out.append(
                (
                    f"{traj}: nnmpc >= 30% below nmpc-nominal",
                    nn_rmse <= 0.7 * nominal,
                    f"{nn_rmse:.3f} vs {nominal:.3f} m",
                )
            )
    return out


def run_controller_bench(
    spec: ControllerBenchSpec,
    *,
    out: Path | None = None,
    log: Callable[[str], None] | None = None,
    execution: Execution = SERIAL,
    progress: bool = True,
) -> dict[str, Any]:
    """Run both parts, print the table and the targets, write JSON to ``out``; returns the results."""
    from threadpoolctl import threadpool_limits

    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    params = QuadParams()
    options = ControllerOptions(model=spec.model)
    results: dict[str, Any] = {
        "machine": machine_description(),
        "spec": {
            "controllers": list(spec.controllers),
            "trajectories": list(spec.trajectories),
            "duration_s": spec.duration,
            "timing_ticks": spec.timing_ticks,
            "model_id": getattr(make_controller("nnmpc", params, TICK_S, options), "model_id", None),
        },
    }
    with threadpool_limits(limits=1, user_api="blas"):
        say(f"bench controllers: state sequence of {spec.timing_ticks} NNMPC rd1 ticks")
        sequence = _sequence(params, spec, options)
        results["timing_ms"] = {}
        for name in spec.controllers:
            say(f"bench controllers: timing {name}")
            ctrl = make_controller(name, params, TICK_S, options)
            results["timing_ms"][name] = percentiles(_time_controller(ctrl, sequence), 1e3)
        nn_p50 = results["timing_ms"]["nnmpc"]["p50"]
        for row in results["timing_ms"].values():
            row["p50_over_nnmpc"] = row["p50"] / nn_p50
    # The tracking flights are independent jobs (``execution``: serially, or on Ray); the timing above stays
    # serial, alone on the machine.
    cells = [(traj, name) for traj in spec.trajectories for name in spec.controllers]
    say(f"bench controllers: {len(cells)} tracking flights of {spec.duration:g} s")
    jobs = [
        Job(
            f"{name} on {traj}",
            _track,
            (name, traj, params, spec.duration, options),
            cost=flight_cost(name, traj),
        )
        for traj, name in cells
    ]
    rows = run_jobs(jobs, execution, progress=progress, title="bench controllers: ")
    results["tracking"] = {traj: {} for traj in spec.trajectories}
    for (traj, name), row in zip(cells, rows, strict=True):
        results["tracking"][traj][name] = row
    results["execution"] = execution.describe()
    results["targets"] = [{"target": t, "met": met, "value": v} for t, met, v in _targets(results)]
    print(format_table(results))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2))
        print(f"wrote {out}")
    return results


def format_table(results: dict[str, Any]) -> str:
    names = list(results["timing_ms"])
    trajs = list(results["tracking"])
    lines = [f"nnmpc bench controllers on {results['machine']} (model {results['spec']['model_id']})", ""]
    head = f"{'controller':<14}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}{'p50/nnmpc':>11}"
    head += "".join(f"{t + ' RMSE>5s':>15}" for t in trajs)
    lines += [head, "-" * len(head)]
    for name in names:
        t = results["timing_ms"][name]
        row = f"{name:<14}{t['p50']:>9.2f}{t['p99']:>9.2f}{t['max']:>9.2f}{t['p50_over_nnmpc']:>10.1f}x"
        for traj in trajs:
            r = results["tracking"][traj][name]
            cell = f"{r['rmse_after_5s_m']:.3f}" + (" crash" if r["crashed"] else "")
            row += f"{cell:>15}"
        lines.append(row)
    lines += ["", "targets:"]
    lines += [f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['value']}" for t in results["targets"]]
    return "\n".join(lines)
