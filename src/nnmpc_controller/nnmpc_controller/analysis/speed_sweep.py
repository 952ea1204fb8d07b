"""``nnmpc bench controllers --vehicle V --plant P --speeds ...``: tracking against peak speed on any vehicle and plant.

The speed sweeps of the learned-MPC literature (Salzmann et al., "Real-time Neural-MPC", RA-L 2023: circles and
lemniscates at 2-12 m/s) on this stack: each controller flies each shape (traj_gen's ``circle`` and
``lemniscate``, parametrised by size, height and peak speed) at each speed, in process, at the vehicle's rate,
on the chosen plant (``builtin`` or ``rotorpy``), starting at rest on the first point (``drop`` m below it when
asked; the shapes ramp their speed up from rest, as the sweeps of the literature do; a graph flight starts 1 m
below). Per flight: position RMSE over the whole flight and after the first 5 s, the largest error, the
controller's compute time per tick (p50/p99), and whether the vehicle was lost (non-finite, or more than
10 m off: the flight is then cut there and its RMSE is not a tracking figure). No rclpy here.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.analysis.metrics import (
    CRASH_DISTANCE_M,
    SETTLE_S,
    fallback_ticks,
    machine_description,
    percentiles,
    position_error,
    tracking_rmse,
)
from nnmpc_controller.controllers import CONTROLLERS, ControllerOptions, make_controller
from nnmpc_controller.execution import SERIAL, Execution, Job, run_jobs
from quad_common.errors import ConfigError, InvalidParameterError, VehicleError
from quad_common.params import check_rate, reference_steps
from quad_common.vehicle import load_vehicle
from quad_sim.simulator import PLANTS, SimConfig, make_plant
from traj_gen import make_trajectory

__all__ = ["SweepSpec", "format_sweep_table", "run_speed_sweep"]


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep. ``duration`` covers the ramp up to speed (traj_gen's ``ramp_s``) and several laps."""

    vehicle: str = "hummingbird"
    plant: str = "builtin"
    rate_hz: float = 100.0
    controllers: tuple[str, ...] = ("rotorpy-se3", "geometric", "nmpc-nominal")
    shapes: tuple[str, ...] = ("circle",)
    speeds: tuple[float, ...] = (2.0, 4.0, 8.0)
    duration: float = 20.0
    model: str | None = None
    drop: float = 0.0  # m below the first point at the start (the launcher's flights: 1.0)

    def __post_init__(self) -> None:
        unknown = [c for c in self.controllers if c not in CONTROLLERS]
        if unknown:
            raise ConfigError(f"--controllers: unknown {unknown}; known: {', '.join(CONTROLLERS)}", "controllers")
        bad_shapes = [s for s in self.shapes if s not in ("circle", "lemniscate")]
        if bad_shapes:
            raise ConfigError(f"--trajectories: a speed sweep flies circle and lemniscate, not {bad_shapes}", "shapes")
        if not self.speeds or not all(math.isfinite(v) and v > 0 for v in self.speeds):
            raise ConfigError(f"--speeds {list(self.speeds)}: need positive peak speeds [m/s]", "speeds")
        if not (math.isfinite(self.drop) and self.drop >= 0.0):
            raise ConfigError(f"drop {self.drop}: need a finite height >= 0 m", "drop")
        if not (math.isfinite(self.duration) and self.duration > SETTLE_S):
            raise ConfigError(f"--duration {self.duration}: need more than {SETTLE_S:g} s", "duration")
        if self.plant not in PLANTS:
            raise ConfigError(f"--plant {self.plant!r}: unknown plant; known: {', '.join(PLANTS)}", "plant")
        try:
            load_vehicle(self.vehicle).to_quad_params()
            check_rate(self.rate_hz)
        except VehicleError as exc:
            raise ConfigError(f"--vehicle: {exc}", "vehicle") from exc
        except InvalidParameterError as exc:
            raise ConfigError(f"--rate-hz {self.rate_hz}: {exc.reason}", "rate_hz") from exc


def _fly(spec: SweepSpec, controller: str, shape: str, speed: float) -> dict[str, Any]:
    vehicle = load_vehicle(spec.vehicle)
    params = vehicle.to_quad_params()
    dt = 1.0 / spec.rate_hz
    trajectory = make_trajectory(shape, speed=speed)
    start = trajectory.start_state(drop=spec.drop)
    options = ControllerOptions(model=spec.model, vehicle=vehicle, plant=spec.plant)  # the oracle knows its plant
    ctrl = make_controller(controller, params, dt, options)
    plant = make_plant(spec.plant, spec.vehicle, params, SimConfig(), start)
    log = fly_closed_loop(
        ctrl,
        trajectory,
        spec.duration,
        params,
        dt=dt,
        horizon=reference_steps(dt),  # as traj_gen publishes it at this tick
        initial_state=start,
        plant=plant,
        stop_error_m=CRASH_DISTANCE_M,
    )
    err = position_error(log)
    lost = bool(len(log.t) < round(spec.duration * spec.rate_hz) or not np.all(np.isfinite(log.states)))
    return {
        "rmse_m": tracking_rmse(log),
        "rmse_after_5s_m": tracking_rmse(log, after=SETTLE_S),
        "max_error_m": float(np.nanmax(err)) if np.isfinite(err).any() else float("nan"),
        "fallback_ticks": fallback_ticks(log),
        "lost": lost,
        "lost_at_s": float(log.t[-1]) if lost else None,
        "tick_ms": percentiles(list(log.tick_seconds if log.tick_seconds is not None else []), 1e3),
    }


def run_speed_sweep(
    spec: SweepSpec,
    *,
    out: Path | None = None,
    log: Callable[[str], None] | None = None,
    execution: Execution = SERIAL,
    progress: bool = True,
) -> dict[str, Any]:
    """Fly every (controller, shape, speed), each an independent job (``execution``: serially, or on Ray);
    print the table; write JSON (and ``.md`` beside it) to ``out``."""
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    results: dict[str, Any] = {"machine": machine_description(), "spec": asdict(spec), "flights": {}}
    cells = [(shape, c, v) for shape in spec.shapes for c in spec.controllers for v in spec.speeds]
    say(f"speed sweep: {len(cells)} flights ({spec.vehicle}, {spec.plant}, {spec.rate_hz:g} Hz)")
    jobs = [Job(f"{c} on the {shape} at {v:g} m/s", _fly, (spec, c, shape, v), cost=v) for shape, c, v in cells]
    rows = run_jobs(jobs, execution, progress=progress, title="speed sweep: ")
    for (shape, controller, speed), row in zip(cells, rows, strict=True):
        results["flights"].setdefault(shape, {}).setdefault(controller, {})[f"{speed:g}"] = row
    results["execution"] = execution.describe()
    table = format_sweep_table(results)
    print(table)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2, allow_nan=True))
        out.with_suffix(".md").write_text(table + "\n")
        print(f"wrote {out} and {out.with_suffix('.md')}")
    return results


def format_sweep_table(results: dict[str, Any]) -> str:
    """Markdown: per shape, one row per controller, per speed the RMSE after 5 s and the tick p50/p99."""
    spec = results["spec"]
    speeds = [f"{v:g}" for v in spec["speeds"]]
    lines = [
        f"{spec['vehicle']} on the {spec['plant']} plant at {spec['rate_hz']:g} Hz, {spec['duration']:g} s flights "
        f"from rest {spec['drop']:g} m below the first point "
        f"({results['machine']}). Cells: position RMSE after 5 s [m] / compute per tick p50, p99 [ms]; "
        "'lost at t' where the vehicle left 10 m or went non-finite."
    ]
    for shape, rows in results["flights"].items():
        lines += ["", f"| {shape} | " + " | ".join(f"{v} m/s" for v in speeds) + " |"]
        lines.append("|---|" + "---|" * len(speeds))
        for controller, cells in rows.items():
            text = []
            for v in speeds:
                c = cells[v]
                t = c["tick_ms"]
                head = f"lost at {c['lost_at_s']:.1f} s" if c["lost"] else f"{c['rmse_after_5s_m']:.3f}"
                text.append(f"{head} / {t['p50']:.2f}, {t['p99']:.2f}")
            lines.append(f"| {controller} | " + " | ".join(text) + " |")
    return "\n".join(lines)
