"""``nnmpc bench controllers --vehicle V --plant P --speeds ...``: tracking against peak speed on any vehicle and plant.

The speed sweeps of the learned-MPC literature (Salzmann et al., "Real-time Neural-MPC", RA-L 2023: circles and
lemniscates at 2-12 m/s) on this stack: each controller flies each shape (traj_gen's ``circle`` and
``lemniscate``, parametrised by size, height and peak speed) at each speed, in process, at the vehicle's rate,
on the chosen plant (``builtin`` or ``rotorpy``), starting at rest on the first point (``drop`` m below it when
asked; the shapes ramp their speed up from rest, as the sweeps of the literature do; a graph flight starts 1 m
below). Per flight: position RMSE over the whole flight and after the first 5 s, the largest error, the
controller's compute time per tick (p50/p99), and whether the vehicle was lost (non-finite, or more than
10 m off: the flight is then cut there and its RMSE is not a tracking figure).

``wind="dryden"`` flies every cell in RotorPy's Dryden gusts (its defaults: no mean wind, 1 m/s turbulence per
axis at 2 m altitude) once per seed of ``seeds`` (the plant's seed, which seeds the gusts): a cell is then the
mean over the seeds, with each seed's row kept. The figure (``.png`` beside the JSON) draws RMSE against speed per
controller and shape. No rclpy here.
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
from quad_sim.rotorpy_plant import RotorPyConfig
from quad_sim.simulator import PLANTS, SimConfig, make_plant
from traj_gen import make_trajectory

__all__ = ["SWEEP_WINDS", "SweepSpec", "format_sweep_table", "run_speed_sweep", "sweep_figure"]

SWEEP_WINDS = ("none", "dryden")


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
    wind: str = "none"  # "dryden": RotorPy's Dryden gusts (its defaults), one flight per seed (plant rotorpy only)
    seeds: tuple[int, ...] = (0,)  # the plant's seeds (the gusts'); a cell is the mean over them

    def __post_init__(self) -> None:
        if self.wind not in SWEEP_WINDS:
            raise ConfigError(f"--wind {self.wind!r}: a sweep flies {' or '.join(SWEEP_WINDS)}", "wind")
        if self.wind != "none" and self.plant != "rotorpy":
            raise ConfigError(f"--wind {self.wind}: RotorPy's wind needs --plant rotorpy, not {self.plant}", "wind")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ConfigError(f"--seeds {list(self.seeds)}: need distinct seeds >= 0", "seeds")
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


def _fly(spec: SweepSpec, controller: str, shape: str, speed: float, seed: int = 0) -> dict[str, Any]:
    vehicle = load_vehicle(spec.vehicle)
    params = vehicle.to_quad_params()
    dt = 1.0 / spec.rate_hz
    trajectory = make_trajectory(shape, speed=speed)
    start = trajectory.start_state(drop=spec.drop)
    options = ControllerOptions(model=spec.model, vehicle=vehicle, plant=spec.plant)  # the oracle knows its plant
    ctrl = make_controller(controller, params, dt, options)
    rotorpy = RotorPyConfig(wind=spec.wind) if spec.plant == "rotorpy" else None
    plant = make_plant(spec.plant, spec.vehicle, params, SimConfig(seed=seed), start, rotorpy)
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
    tick = log.tick_seconds if log.tick_seconds is not None else np.zeros(0)
    lost = bool(len(log.t) < round(spec.duration * spec.rate_hz) or not np.all(np.isfinite(log.states)))
    return {
        "rmse_m": tracking_rmse(log),
        "rmse_after_5s_m": tracking_rmse(log, after=SETTLE_S),
        "max_error_m": float(np.nanmax(err)) if np.isfinite(err).any() else float("nan"),
        "fallback_ticks": fallback_ticks(log),
        "lost": lost,
        "lost_at_s": float(log.t[-1]) if lost else None,
        "tick_ms": percentiles(list(tick), 1e3),
        **_preparation(tick, log.diagnostics.get("prepare_ms")),
    }


def _preparation(tick: Any, prepare_ms: Any) -> dict[str, Any]:
    """The real-time iteration's preparation after each tick, and the tick and it together [ms] (none else)."""
    if prepare_ms is None or len(prepare_ms) != len(tick):
        return {}
    return {
        "prepare_ms": percentiles(list(prepare_ms), 1.0),
        "tick_and_prepare_ms": percentiles(list(1e3 * np.asarray(tick) + prepare_ms), 1.0),
    }


def run_speed_sweep(
    spec: SweepSpec,
    *,
    out: Path | None = None,
    log: Callable[[str], None] | None = None,
    execution: Execution = SERIAL,
    progress: bool = True,
) -> dict[str, Any]:
    """Fly every (controller, shape, speed, seed), each an independent job (``execution``: serially, or on Ray);
    print the table; write JSON, ``.md`` and the ``.png`` figure beside it to ``out``."""
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    results: dict[str, Any] = {"machine": machine_description(), "spec": asdict(spec), "flights": {}}
    cells = [(shape, c, v) for shape in spec.shapes for c in spec.controllers for v in spec.speeds]
    wind = "" if spec.wind == "none" else f", {spec.wind} wind, seeds {list(spec.seeds)}"
    say(
        f"speed sweep: {len(cells) * len(spec.seeds)} flights ({spec.vehicle}, {spec.plant}, {spec.rate_hz:g} Hz{wind})"
    )
    runs = [(cell, seed) for cell in cells for seed in spec.seeds]
    seed_label = "" if len(spec.seeds) == 1 else " (seed {})"
    jobs = [
        Job(f"{c} on the {shape} at {v:g} m/s{seed_label.format(seed)}", _fly, (spec, c, shape, v, seed), cost=v)
        for (shape, c, v), seed in runs
    ]
    rows = run_jobs(jobs, execution, progress=progress, title="speed sweep: ")
    for i, (shape, controller, speed) in enumerate(cells):
        seed_rows = rows[i * len(spec.seeds) : (i + 1) * len(spec.seeds)]
        row = seed_rows[0] if len(spec.seeds) == 1 else _over_seeds(spec.seeds, seed_rows)
        results["flights"].setdefault(shape, {}).setdefault(controller, {})[f"{speed:g}"] = row
    results["execution"] = execution.describe()
    table = format_sweep_table(results)
    print(table)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2, allow_nan=True))
        out.with_suffix(".md").write_text(table + "\n")
        sweep_figure(results, out.with_suffix(".png"))
        print(f"wrote {out}, {out.with_suffix('.md')} and {out.with_suffix('.png')}")
    return results


def _over_seeds(seeds: tuple[int, ...], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One cell from its seeds' flights: mean RMSEs (and their spread), the worst error, lost if any seed was lost
    (at its earliest), tick p50 the median of the seeds' and p99 the largest; each seed's row under ``seeds``."""
    lost = [r for r in rows if r["lost"]]

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    return {
        "rmse_m": mean("rmse_m"),
        "rmse_after_5s_m": mean("rmse_after_5s_m"),
        "rmse_after_5s_std_m": float(np.std([r["rmse_after_5s_m"] for r in rows])),
        "max_error_m": float(np.nanmax([r["max_error_m"] for r in rows])),
        "fallback_ticks": int(sum(r["fallback_ticks"] for r in rows)),
        "lost": bool(lost),
        "lost_at_s": min(r["lost_at_s"] for r in lost) if lost else None,
        **{key: _timing_over_seeds(rows, key) for key in _TIMINGS if all(key in r for r in rows)},
        "seeds": {str(seed): r for seed, r in zip(seeds, rows, strict=True)},
    }


_TIMINGS = ("tick_ms", "prepare_ms", "tick_and_prepare_ms")


def _timing_over_seeds(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """p50 the median of the seeds' and p99 and max the largest."""
    return {
        "p50": float(np.median([r[key]["p50"] for r in rows])),
        "p99": float(max(r[key]["p99"] for r in rows)),
        "max": float(max(r[key]["max"] for r in rows)),
        "n": int(sum(r[key]["n"] for r in rows)),
    }


def sweep_figure(results: dict[str, Any], path: Path) -> Path:
    """RMSE after 5 s against peak speed, one panel per shape, one line per controller (lost flights left out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nnmpc_controller.analysis.report import save_figure

    shapes = list(results["flights"])
    fig, axes = plt.subplots(1, len(shapes), figsize=(5.2 * len(shapes), 3.8), squeeze=False)
    for ax, shape in zip(axes[0], shapes, strict=True):
        for controller, cells in results["flights"][shape].items():
            points = [(float(v), c["rmse_after_5s_m"]) for v, c in cells.items() if not c["lost"]]
            if points:
                ax.plot(*zip(*points, strict=True), marker="o", label=controller)
        ax.set(xlabel="peak speed [m/s]", ylabel="position RMSE after 5 s [m]", title=shape, yscale="log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    spec = results["spec"]
    wind = "" if spec.get("wind", "none") == "none" else f", {spec['wind']} wind ({len(spec['seeds'])} seeds)"
    fig.suptitle(f"{spec['vehicle']} on the {spec['plant']} plant at {spec['rate_hz']:g} Hz{wind}", fontsize=10)
    return save_figure(fig, path)


def _wind_text(spec: dict[str, Any]) -> str:
    if spec.get("wind", "none") == "none":
        return ""
    return f" in RotorPy's {spec['wind']} wind (cells: the mean over seeds {spec['seeds']})"


def format_sweep_table(results: dict[str, Any]) -> str:
    """Markdown: per shape, one row per controller, per speed the RMSE after 5 s and the tick p50/p99."""
    spec = results["spec"]
    speeds = [f"{v:g}" for v in spec["speeds"]]
    lines = [
        f"{spec['vehicle']} on the {spec['plant']} plant at {spec['rate_hz']:g} Hz{_wind_text(spec)}, "
        f"{spec['duration']:g} s flights "
        f"from rest {spec['drop']:g} m below the first point "
        f"({results['machine']}). Cells: position RMSE after 5 s [m] / compute per tick p50, p99 [ms] (from the "
        "state to the command; for a controller that prepares the next tick after it, the real-time iteration, "
        "the tick and its preparation together in brackets); 'lost at t' where the vehicle left 10 m or went "
        "non-finite."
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
                both = c.get("tick_and_prepare_ms")
                extra = f" ({both['p50']:.2f}, {both['p99']:.2f})" if both else ""
                text.append(f"{head} / {t['p50']:.2f}, {t['p99']:.2f}{extra}")
            lines.append(f"| {controller} | " + " | ".join(text) + " |")
    return "\n".join(lines)
