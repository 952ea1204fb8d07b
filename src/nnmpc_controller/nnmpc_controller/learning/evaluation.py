"""Open-loop evaluation of dynamics models on recorded flights (``nnmpc eval-model``).

From every recorded state that has ``max(horizons)`` of usable flight after
it, each model predicts open loop under the recorded inputs; the error at
each horizon is the Euclidean norm of the difference per state group
(position m, attitude rad, velocity m/s, rates rad/s), summarised as mean,
median, p90 and max over the start states. The learned model is compared
with the nominal Newton-Euler model (no aerodynamics) and with the true
model (the simulator's), which must give zero error on simulated data. The
figures follow the paper's Figures 7 to 12: states with open-loop
predictions restarted every second, the training loss, and error against
horizon. On a plant with motor lag every model is given each tick's mean thrust through the lag, the input
the learned model trained on (:mod:`~nnmpc_controller.learning.motor_lag`). No rclpy here.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.control.models import DynamicsModel, PhysicsModel
from nnmpc_controller.flight import Flight
from nnmpc_controller.learning.dataset import DatasetError, fingerprint, load_flights, segments
from nnmpc_controller.learning.motor_lag import lagged_flight
from nnmpc_controller.learning.training import flights_vehicle
from quad_common import STATE_NAMES, QuadParams
from quad_common.vehicle import Vehicle

__all__ = ["GROUPS", "HORIZONS_S", "PHYSICS_STEP_S", "EvalResult", "eval_model", "evaluate_models", "open_loop_errors"]

FloatArray = NDArray[np.float64]
HORIZONS_S: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
PHYSICS_STEP_S = 1e-3  # the longest RK4 step of the physics models (the paper's 0.1 s tick in 100 steps)
GROUPS: dict[str, tuple[slice, str]] = {
    "position": (slice(0, 3), "m"),
    "attitude": (slice(3, 6), "rad"),
    "velocity": (slice(6, 9), "m/s"),
    "rates": (slice(9, 12), "rad/s"),
}


@dataclass(frozen=True)
class _Starts:
    x0: FloatArray  # (n, 12)
    inputs: FloatArray  # (n, K, 4)
    truth: FloatArray  # (n, K + 1, 12)


def _starts(flights: Sequence[Flight], ticks: int, stride: int) -> _Starts:
    x0, us, xs = [], [], []
    for fl in flights:
        for _, states, inputs in segments(fl):
            for k in range(0, len(states) - ticks, stride):
                x0.append(states[k])
                us.append(inputs[k : k + ticks])
                xs.append(states[k : k + ticks + 1])
    if not x0:
        raise DatasetError(f"no recorded state has {ticks} usable ticks after it")
    return _Starts(np.array(x0), np.array(us), np.array(xs))


def open_loop_errors(
    model: DynamicsModel,
    flights: Sequence[Flight],
    horizons: Sequence[float] = HORIZONS_S,
    *,
    substeps: int = 1,
    stride: int = 1,
) -> dict[str, Any]:
    """Error statistics per state group and horizon: ``{group: {"1.0": {"mean", "median", "p90", "max"}}}``."""
    dt = flights[0].dt
    steps = [round(h / dt) for h in horizons]
    data = _starts(flights, max(steps), stride)
    pred = model.predict(data.x0, data.inputs, dt, substeps)
    out: dict[str, Any] = {"n_starts": len(data.x0)}
    for group, (sl, unit) in GROUPS.items():
        out[group] = {"unit": unit}
        for h, k in zip(horizons, steps):
            err = np.linalg.norm(pred[:, k, sl] - data.truth[:, k, sl], axis=1)
            finite = err[np.isfinite(err)]
            # a prediction that blew up is counted, not averaged (JSON has no inf); stats are over the rest
            stats: dict[str, Any] = {"n_nonfinite": int(err.size - finite.size)}
            for name, fn in (
                ("mean", np.mean),
                ("median", np.median),
                ("p90", lambda e: np.percentile(e, 90)),
                ("max", np.max),
            ):
                stats[name] = float(fn(finite)) if finite.size else None
            out[group][f"{h:g}"] = stats
    return out


def evaluate_models(
    models: dict[str, tuple[DynamicsModel, int]],
    flights: Sequence[Flight],
    horizons: Sequence[float] = HORIZONS_S,
    stride: int = 1,
) -> dict[str, Any]:
    """``open_loop_errors`` of every ``name -> (model, substeps)`` on the same start states."""
    return {name: open_loop_errors(m, flights, horizons, substeps=s, stride=stride) for name, (m, s) in models.items()}


@dataclass(frozen=True)
class EvalResult:
    metrics: dict[str, Any]
    json_path: Path
    figures: list[Path]


def eval_model(
    model_dir: Path | str | None,
    bags: Sequence[Path | str],
    out: Path | str,
    *,
    params: QuadParams | None = None,
    horizons: Sequence[float] = HORIZONS_S,
    stride: int = 1,
    store_in_artifact: bool = False,
    figures: bool = True,
    vehicle: Vehicle | None = None,
) -> EvalResult:
    """Evaluate the artifact at ``model_dir`` on ``bags``; write JSON and figures to ``out``.

    ``model_dir`` None: the shipped model of ``vehicle`` (the paper's without one)."""
    from nnmpc_controller.learning.artifact import default_model_path, load_artifact, update_metrics

    if stride < 1:
        raise DatasetError(f"--stride {stride}: must be >= 1")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out}: exists and is not a folder")
    recorded = load_flights(bags)
    if model_dir is None and vehicle is not None:  # the shipped model of that vehicle, on the bags' plant first
        model_dir = default_model_path(vehicle, recorded[0].meta.get("plant", "builtin") if recorded else "builtin")
    loaded = load_artifact(model_dir, vehicle=vehicle)
    record = vehicle or loaded.vehicle_record()
    _, plant = flights_vehicle(recorded, record)  # the bags must fly the model's vehicle
    # every model is given the inputs the learned one trained on (each tick's mean thrust through the motor lag
    # on a plant with one): the nominal model then misses only what it does not model, not the lag
    flights = [lagged_flight(f, loaded.input_lag_s) for f in recorded]
    dts = {round(f.dt, 9) for f in flights}
    if len(dts) != 1:
        raise DatasetError(f"the bags tick at different periods {sorted(dts)} s: evaluate one rate at a time")
    # The neural ODE is continuous in time: at another rate than it was trained at it is integrated with the
    # same RK4 step length (substeps per tick scaled), not refused.
    (bag_dt,) = dts
    substeps = max(1, round(loaded.substeps * bag_dt / loaded.dt))
    params = params or record.to_quad_params()
    physics_steps = max(1, math.ceil(bag_dt / PHYSICS_STEP_S - 1e-9))
    models: dict[str, tuple[DynamicsModel, int]] = {
        "neural": (loaded.model, substeps),
        "nominal": (PhysicsModel(params.aero_off), physics_steps),
    }
    if plant == "builtin":  # the builtin plant's own equations are the truth; RotorPy's are not ours to run here
        models["true"] = (PhysicsModel(params), physics_steps)
    errors = evaluate_models(models, flights, horizons, stride)
    split = loaded.split_hashes()
    trained_on = {h for key in ("train", "validation") for h in split.get(key, []) if h is not None}
    # by content, so a renamed or copied training bag is still recognised
    overlap = sorted(f.name for f in recorded if {fingerprint([f]), fingerprint([f], names=False)} & trained_on)
    pos1 = {name: errors[name]["position"].get("1", {}).get("mean") for name in models}
    metrics: dict[str, Any] = {
        "model": str(loaded.path),
        "input_motor_lag_s": loaded.input_lag_s,
        "model_id": loaded.model_id,
        "bags": [f.name for f in flights],
        "bags_seen_in_training": overlap,
        "horizons_s": list(horizons),
        "errors": errors,
    }
    if pos1.get("neural") and pos1.get("nominal"):
        metrics["position_error_1s_ratio_nominal_over_neural"] = float(pos1["nominal"] / pos1["neural"])
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "eval.json"
    json_path.write_text(json.dumps(metrics, indent=1, allow_nan=False))
    figs = _figures(loaded, models, flights, errors, horizons, out) if figures else []
    if store_in_artifact:
        update_metrics(loaded.path, {k: v for k, v in metrics.items() if k != "model"})
    return EvalResult(metrics, json_path, figs)


def _logged_loss(entry: dict[str, Any], key: str) -> float:
    """One epoch's logged loss; a diverged epoch is recorded as null, plotted as NaN (a gap)."""
    return np.nan if entry.get(key) is None else float(entry[key])


def _figures(
    loaded: Any,
    models: dict[str, tuple[DynamicsModel, int]],
    flights: Sequence[Flight],
    errors: dict[str, Any],
    horizons: Sequence[float],
    out: Path,
) -> list[Path]:
    """Figures 7-12 of the paper for this model, and the error against the horizon."""
    import matplotlib

    matplotlib.use("Agg")
    paths = _prediction_figures(models, flights, out)
    loss = _loss_figure(loaded, out)
    if loss is not None:
        paths.append(loss)
    paths.append(_horizon_figure(errors, horizons, out))
    return paths


def _prediction_figures(
    models: dict[str, tuple[DynamicsModel, int]], flights: Sequence[Flight], out: Path
) -> list[Path]:
    """Figures 7-10 and 12: one test segment, open-loop predictions restarted every second."""
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    t, xs, us = max((seg for f in flights for seg in segments(f)), key=lambda s: len(s.t))
    span = min(len(t) - 1, 300)
    every = max(1, round(1.0 / flights[0].dt))
    t, xs, us = t[: span + 1], xs[: span + 1], us[:span]
    preds: dict[str, list[tuple[FloatArray, FloatArray]]] = {}
    for name in ("neural", "nominal"):
        model, sub = models[name]
        pieces = []
        for k in range(0, span, every):
            n = min(every, span - k)
            p = model.predict(xs[k][None], us[k : k + n][None], flights[0].dt, sub)[0]
            pieces.append((t[k : k + n + 1], p))
        preds[name] = pieces
    titles = {
        "position": "Position [x, y, z] (cf. Fig. 7, 12)",
        "attitude": "Angle [phi, theta, psi] (cf. Fig. 8)",
        "velocity": "Linear velocity (cf. Fig. 9)",
        "rates": "Angular velocity [p, q, r] (cf. Fig. 10)",
    }
    for group, (sl, unit) in GROUPS.items():
        fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
        for ax, i in zip(axes, range(sl.start, sl.stop)):
            ax.plot(t, xs[:, i], color="tab:blue", lw=1.6, label="measured")
            for name, color, style in (("neural", "tab:orange", "--"), ("nominal", "tab:green", ":")):
                for j, (tt, p) in enumerate(preds[name]):
                    label = f"{name} model, 1 s open loop" if j == 0 else None
                    ax.plot(tt, p[:, i], color=color, ls=style, lw=1.2, label=label)
            ax.set_ylabel(f"{STATE_NAMES[i]} [{unit}]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(titles[group])
        paths.append(_save(fig, out / f"prediction_{group}.png"))
    return paths


def _loss_figure(loaded: Any, out: Path) -> Path | None:
    """Figure 11: the training loss over every phase (None when the artifact has no history)."""
    import matplotlib.pyplot as plt

    history = [h for h in loaded.meta.get("history", []) if h.get("epoch", -1) > 0]
    if not history:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(1, len(history) + 1)
    ax.semilogy(x, [_logged_loss(h, "train") for h in history], label="training window loss")
    ax.semilogy(x, [_logged_loss(h, "validation") for h in history], label="validation window loss")
    for k, (a, b) in enumerate(itertools.pairwise(history)):
        if a["phase"] != b["phase"]:
            ax.axvline(k + 1.5, color="grey", lw=0.8)
            ax.text(k + 1.6, ax.get_ylim()[1] * 0.8, b["phase"], fontsize=8, color="grey")
    ax.set_xlabel("epoch (all phases)")
    ax.set_ylabel("normalised MAE")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title("Trend of loss (cf. Fig. 11)")
    return _save(fig, out / "loss.png")


def _horizon_figure(errors: dict[str, Any], horizons: Sequence[float], out: Path) -> Path:
    """Mean open-loop error against the horizon, per state group and model."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
    for ax, (group, (_, unit)) in zip(axes, GROUPS.items()):
        for name in ("neural", "nominal"):
            means = [errors[name][group][f"{h:g}"]["mean"] for h in horizons]
            ax.plot(horizons, [np.nan if v is None else v for v in means], marker="o", label=name)
        ax.set_title(group)
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel(f"mean error [{unit}]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend()
    return _save(fig, out / "error_vs_horizon.png")


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write at 110 dpi and close one figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
