"""``nnmpc report``: metrics, figures in the style of the paper's Figures 14-19, and a one-page report.

Every bag goes through :func:`nnmpc_controller.bags.reader.read_flight`. Several
bags in one call are compared side by side: one metrics table and the error
norms overlaid, which is how controllers are compared against each other.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.analysis.metrics import SETTLE_S, attitude_error, fallback_ticks, position_error
from nnmpc_controller.bags.reader import read_flight
from nnmpc_controller.flight import Flight, flight_params
from nnmpc_controller.tools.progress import Progress
from quad_common import QuadParams
from quad_common.errors import ConfigError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["ReportResult", "flight_metrics", "save_figure", "write_figures", "write_report"]


def _rms(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def flight_metrics(flight: Flight, params: QuadParams | None = None, settle_s: float = SETTLE_S) -> dict[str, float]:
    """The numbers a user asks for after a flight; NaN where the bag lacks what they need."""
    params = params or flight_params(flight)
    e_pos, e_att = position_error(flight), attitude_error(flight)
    late = flight.t >= flight.t[0] + settle_s
    dt = float(np.median(np.diff(flight.t))) if flight.t.size > 1 else 0.0
    u = flight.commands
    at_limit = np.any((u <= params.u_min + 1e-9) | (u >= params.u_max - 1e-9), axis=1)
    metrics = {
        "duration_s": float(flight.t[-1] - flight.t[0] + dt),
        "ticks": int(flight.t.size),
        "position_rmse_m": _rms(e_pos),
        "position_max_error_m": float(np.nanmax(e_pos)) if np.isfinite(e_pos).any() else float("nan"),
        f"position_rmse_after_{settle_s:g}s_m": _rms(e_pos[late]),
        f"position_max_error_after_{settle_s:g}s_m": float(np.nanmax(e_pos[late]))
        if np.isfinite(e_pos[late]).any()
        else float("nan"),
        "attitude_rmse_rad": _rms(e_att),
        f"attitude_rmse_after_{settle_s:g}s_rad": _rms(e_att[late]),
        "control_effort_rms": _rms((u - np.array(params.hover_u)).reshape(-1)),
        "saturation_time_s": float(np.count_nonzero(at_limit) * dt),
        "ticks_without_command": int(np.count_nonzero(np.isnan(u).any(axis=1))),
        "unusable_messages": int(flight.unusable),
    }
    compute = flight.diagnostics.get("compute_ms")
    if compute is not None and np.isfinite(compute).any():
        c = compute[np.isfinite(compute)]
        metrics.update(
            tick_ms_p50=float(np.percentile(c, 50)), tick_ms_p99=float(np.percentile(c, 99)), tick_ms_max=float(c.max())
        )
    level = flight.diagnostics.get("level")
    if level is not None:
        metrics.update(warn_ticks=int(np.count_nonzero(level == 1)), error_ticks=int(np.count_nonzero(level == 2)))
    if flight.fallback_levels is not None:  # the NNMPC's ladder, when its diagnostics carry it
        metrics["fallback_ticks"] = fallback_ticks(flight)
    for key in ("late_ticks", "missed_ticks"):  # the sim's account: realtime ticks that held the last command
        if key in flight.sim_status:
            metrics[key] = int(flight.sim_status[key])
    return metrics


@dataclass(frozen=True)
class ReportResult:
    out: Path
    report: Path
    metrics: dict[str, dict[str, float]]
    figures: list[Path]


def _label(bag: Path, others: list[Path]) -> str:
    names = [b.stem for b in others]
    return bag.stem if names.count(bag.stem) == 1 else str(bag)


def write_report(
    bags: list[Path], out: Path, *, progress: bool = False, params: QuadParams | None = None
) -> ReportResult:
    """Read every bag, write metrics.json, the figures and report.md into ``out``.

    ``params``: the vehicle to judge saturation and effort by (default: each bag's own, from its metadata).
    """
    out.mkdir(parents=True, exist_ok=True)
    flights: dict[str, Flight] = {}
    with Progress(max(len(bags), 1), enabled=progress) as bar:
        for i, bag in enumerate(bags):
            bar.update(i, f"reading {bag.name}")
            flights[_label(bag, bags)] = read_flight(bag)
        bar.update(len(bags), "read")
    metrics = {name: flight_metrics(f, params) for name, f in flights.items()}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=True))
    figures = write_figures(flights, out)

    report = out / "report.md"
    report.write_text(_markdown(metrics, figures, out))
    return ReportResult(out, report, metrics, figures)


def slug(name: str) -> str:
    """A file-name-safe form of a flight's label."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def save_figure(fig: Figure, path: Path) -> Path:
    """Lay out, write (PNG, 110 dpi) and close one figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(
    flights: dict[str, Flight],
    out: Path,
    *,
    per_flight: tuple[str, ...] = ("path3d", "states", "inputs"),
    error_norms: str | None = "error_norms.png",
    error_title: str = "tracking error norms (cf. the paper's Figure 19)",
) -> list[Path]:
    """The paper-style figures of ``flights`` (label -> flight) into ``out``; returns their paths.

    Per flight, any of ``path3d`` (3D path against the reference), ``states``
    (x/y/z and φ/θ/ψ against time, cf. Figure 14) and ``inputs`` (rotor inputs
    against their limits); and one figure overlaying every flight's error
    norms E_x and E_η (cf. Figure 19) unless ``error_norms`` is None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unknown = set(per_flight) - {"path3d", "states", "inputs"}
    if unknown:
        raise ConfigError(f"unknown per-flight figure(s) {sorted(unknown)}: choose from path3d, states, inputs")
    out.mkdir(parents=True, exist_ok=True)
    figures: list[Path] = []

    def save(fig: Figure, name: str) -> None:
        figures.append(save_figure(fig, out / name))

    for name, f in flights.items():
        stem = slug(name)
        if "path3d" in per_flight:
            fig = plt.figure(figsize=(6, 5))
            ax = fig.add_subplot(projection="3d")
            ax.plot(*f.reference.T, "--", color="tab:orange", label="reference")
            ax.plot(*f.states[:, 0:3].T, color="tab:blue", label="flown")
            ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
            ax.set_title(f"{name}: path")
            ax.legend()
            save(fig, f"{stem}_path3d.png")
        if "states" in per_flight:
            fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
            for i, axis in enumerate("xyz"):
                axes[i, 0].plot(f.t, f.reference[:, i], "--", color="tab:orange", label="reference")
                axes[i, 0].plot(f.t, f.states[:, i], color="tab:blue", label="flown")
                axes[i, 0].set_ylabel(f"{axis} [m]")
            ref_att = np.column_stack([np.zeros_like(f.t), np.zeros_like(f.t), f.reference_yaw])
            for i, angle in enumerate(("φ", "θ", "ψ")):
                axes[i, 1].plot(f.t, ref_att[:, i], "--", color="tab:orange")
                axes[i, 1].plot(f.t, f.states[:, 3 + i], color="tab:blue")
                axes[i, 1].set_ylabel(f"{angle} [rad]")
            axes[0, 0].legend()
            axes[2, 0].set_xlabel("t [s]"), axes[2, 1].set_xlabel("t [s]")
            fig.suptitle(f"{name}: position and attitude (cf. the paper's Figure 14)")
            save(fig, f"{stem}_states.png")
        if "inputs" in per_flight:
            fig, ax = plt.subplots(figsize=(8, 3.5))
            for i in range(4):
                ax.step(f.t, f.commands[:, i], where="post", label=f"u{i + 1}")
            params = flight_params(f)
            for limit in (params.u_min, params.u_max):
                ax.axhline(limit, color="k", linestyle=":", linewidth=1)
            unit = "u = ω² [(rad/s)²]" if params.input_quantity == "omega_squared" else "rotor thrust [N]"
            ax.set_xlabel("t [s]"), ax.set_ylabel(unit)
            ax.set_title(f"{name}: rotor inputs and their limits")
            ax.legend(ncol=4)
            save(fig, f"{stem}_inputs.png")

    if error_norms is not None:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        for name, f in flights.items():
            ax1.plot(f.t, position_error(f), label=name)
            ax2.plot(f.t, attitude_error(f), label=name)
        ax1.set_ylabel("E_x = |X_d − X| [m]"), ax2.set_ylabel("E_η = |η_d − η| [rad]"), ax2.set_xlabel("t [s]")
        ax1.axvline(SETTLE_S, color="k", linestyle=":", linewidth=1)
        ax2.axvline(SETTLE_S, color="k", linestyle=":", linewidth=1)
        ax1.legend()
        fig.suptitle(error_title)
        save(fig, error_norms)
    return figures


def _markdown(metrics: dict[str, dict[str, float]], figures: list[Path], out: Path) -> str:
    keys = list(dict.fromkeys(k for m in metrics.values() for k in m))
    lines = ["# Flight report", "", "| metric | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
    for key in keys:
        cells = []
        for m in metrics.values():
            v = m.get(key, float("nan"))
            cells.append(
                "—" if isinstance(v, float) and math.isnan(v) else (f"{v:.4g}" if isinstance(v, float) else str(v))
            )
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    lines += ["", f"Errors are against the reference; 'after {SETTLE_S:g} s' leaves out the initial climb.", ""]
    lines += [f"![{p.stem}]({p.relative_to(out)})" for p in figures]
    return "\n".join(lines) + "\n"
