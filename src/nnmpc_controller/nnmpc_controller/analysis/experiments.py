"""``nnmpc experiment paper``: the paper's experiments rerun, with its numbers beside ours.

What runs (every flight in process on :func:`..harness.fly_closed_loop`, the
simulator's true model with the aerodynamics on, single BLAS thread, seeded):

1. **Tracking matrix**: every controller on R_d1, R_d2, R_d3, starting 1 m
   below the reference at rest. Case 1 is the NNMPC on R_d1 (Figure 14);
   Case 3 is the NNMPC against the traditional NMPC (``nmpc-nominal``) on
   R_d3 (Figures 17 to 19), with the initial response of Figure 19 measured;
   Table 3 is the controller's computing time over each flight with
   (``nnmpc``) and without (``nmpc-node``, the same network in a nonlinear
   MPC) Jacobian linearisation.
2. **Case 2**: the NNMPC on R_d2 with the models trained on sample length
   l = 51 and l = 151 (Figures 15 and 16).
3. **Robustness sweep**: the disturbance d of DESIGN.md §3 at several
   standard deviations σ (σ on the linear accelerations and σ·m·l/I_xx on
   the angular ones, a force of m·σ at arm's length), several seeds each:
   the share of flights whose error after the first 5 s stays within
   :data:`SUCCESS_BOUND_M`, and the RMSE of those.
4. **Ablations**: linearisation about the current state against along the
   shifted prediction (LTV, eq. 29); black-box against gray-box model (same
   flights, same l); prediction horizon against compute time and error.

Output folder: ``results.json`` (everything, with the machine), ``results.md``
(the tables, the paper's numbers beside ours, and which claims agree) and the
figures, drawn by the report code. No rclpy here.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from nnmpc_controller.analysis.harness import fly_closed_loop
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
from nnmpc_controller.analysis.report import save_figure, write_figures
from nnmpc_controller.controllers import ControllerOptions, MPCConfig, make_controller
from nnmpc_controller.execution import SERIAL, Execution, Job, RunStats, run_jobs
from nnmpc_controller.flight import Flight
from quad_common import QuadParams
from quad_common.errors import ConfigError
from quad_common.params import HORIZON_STEPS, TICK_S
from quad_sim import SimConfig
from traj_gen import make_trajectory

if TYPE_CHECKING:
    from nnmpc_controller.control.models import DynamicsModel

__all__ = [
    "PAPER",
    "SUCCESS_BOUND_M",
    "PaperExperimentSpec",
    "fly_flight",
    "format_markdown",
    "run_paper_experiments",
    "update_readme",
]

DT = TICK_S  # the paper's Ts
SUCCESS_BOUND_M = 1.0  # a disturbed flight succeeds when its error after SETTLE_S stays within this
SETTLED_M = 0.3  # Case 3: the initial response has settled once the error stays below this for 1 s
TRAJECTORIES = ("rd1", "rd2", "rd3")
MATRIX_CONTROLLERS = ("nnmpc", "mpc-oracle", "nmpc-node", "nmpc-nominal", "geometric")
ROBUSTNESS_CONTROLLERS = ("nnmpc", "mpc-oracle", "nmpc-nominal", "geometric")
CASE2_MODELS = ("graybox-l51", "graybox-l151")

# What the paper reports (its §4.3), to put beside ours.
PAPER: dict[str, Any] = {
    "table3_s": {  # Table 3: control computing time, s, (with, without) Jacobian linearisation
        "rd1": (287.758, 656.801),
        "rd2": (342.340, 616.832),
        "rd3": (360.976, 564.008),
    },
    "table3_claim": "the linearised NNMPC reduces the calculation time by 40-50 percent",
    "case1": "good tracking in the horizontal plane after the initial 1 m climb (Figure 14; no number given)",
    "case2": "with l = 51 the R_d2 tracking error exceeds 1.5 m at the peaks and troughs; with l = 151 it aligns more closely",
    "case3": "NMPC has a large initial position error (about 2 m); the NNMPC responds significantly faster in the first 5 s",
    "robustness": "under Gaussian disturbance the NNMPC completes tracking tasks where NMPC fails",
}


@dataclass(frozen=True)
class PaperExperimentSpec:
    """Everything that decides the run; ``quick`` is the CI-sized version (under 10 min on 2 cores)."""

    quick: bool = False
    seed: int = 0
    retrain: bool = False
    data: tuple[str, ...] = ("bags/train",)  # --retrain: the excitation flights the Case-2 models learn from
    train_minutes: float = 12.0  # --retrain: budget per model
    model: str | None = None  # the NNMPC's model (default: the shipped one)
    duration: float = field(default=0.0)  # 0: 30 s, or 12 s when quick
    sigmas: tuple[float, ...] = ()  # robustness levels, m/s²; () = the mode's default
    seeds: int = 0  # robustness seeds per level; 0 = the mode's default
    horizons: tuple[int, ...] = ()  # ablation horizons; () = the mode's default

    def __post_init__(self) -> None:
        if self.duration == 0.0:
            object.__setattr__(self, "duration", 12.0 if self.quick else 30.0)
        if not self.sigmas:
            object.__setattr__(self, "sigmas", (0.0, 1.0) if self.quick else (0.0, 0.5, 1.0, 1.5, 2.0, 3.0))
        if self.seeds == 0:
            object.__setattr__(self, "seeds", 2 if self.quick else 5)
        if not self.horizons:
            object.__setattr__(self, "horizons", (10, 20) if self.quick else (5, 10, 15, 20, 30, 40))
        if not (math.isfinite(self.duration) and self.duration > SETTLE_S + 1.0):
            raise ConfigError(
                f"duration {self.duration} must exceed {SETTLE_S + 1.0:g} s (errors are taken after the first {SETTLE_S:g} s)"
            )
        if any(not (math.isfinite(s) and 0.0 <= s <= 50.0) for s in self.sigmas):
            raise ConfigError(f"sigmas {self.sigmas}: each a disturbance std in [0, 50] m/s²")
        if self.seeds < 1:
            raise ConfigError(f"seeds {self.seeds} must be >= 1")
        if any(not (isinstance(n, int) and 5 <= n <= 60) for n in self.horizons):
            raise ConfigError(f"horizons {self.horizons}: each an integer in [5, 60] (the control horizon is 5)")
        if not (math.isfinite(self.train_minutes) and self.train_minutes > 0):
            raise ConfigError(f"train_minutes {self.train_minutes} must be > 0")
        if self.seed < 0:
            raise ConfigError(f"seed {self.seed} must be >= 0")

    @property
    def robustness_trajectories(self) -> tuple[str, ...]:
        return ("rd1",) if self.quick else ("rd1", "rd2")

    @property
    def ablation_trajectories(self) -> tuple[str, ...]:
        return ("rd1", "rd3") if self.quick else TRAJECTORIES


# --- one flight -------------------------------------------------------------------------------


def _disturbance(sigma: float, params: QuadParams, seed: int) -> SimConfig:
    # A force of m·σ at arm's length gives the angular acceleration σ·m·l/I.
    return SimConfig(
        disturbance_std_linear=sigma, disturbance_std_angular=sigma * params.m * params.l / params.Ixx, seed=seed
    )


def _fly(
    controller: str,
    traj_name: str,
    spec: PaperExperimentSpec,
    params: QuadParams,
    *,
    model: str | DynamicsModel | None = None,
    mpc: MPCConfig | None = None,
    sim_config: SimConfig | None = None,
) -> tuple[dict[str, Any], Flight]:
    """Fly one controller on one trajectory; its metrics and the flight."""
    mpc = mpc or MPCConfig()
    options = ControllerOptions(model=model if model is not None else spec.model, mpc=mpc)
    ctrl = make_controller(controller, params, DT, options)
    horizon = mpc.horizon if controller in ("nnmpc", "mpc-oracle") else HORIZON_STEPS
    # The flight ends when the vehicle is lost (no point flying on for minutes of failing IPOPT solves).
    log = fly_closed_loop(
        ctrl,
        make_trajectory(traj_name),
        spec.duration,
        params,
        sim_config=sim_config,
        dt=DT,
        horizon=max(horizon, HORIZON_STEPS),
        stop_error_m=CRASH_DISTANCE_M,
    )
    return _metrics(log, spec.duration, getattr(ctrl, "model_id", None)), log


def _metrics(log: Flight, duration: float, model_id: str | None) -> dict[str, Any]:
    err = position_error(log)
    n_planned = round(duration / DT)
    crashed = bool(len(log.t) < n_planned or not np.all(np.isfinite(log.states)) or np.nanmax(err) > CRASH_DISTANCE_M)
    late = log.t >= SETTLE_S
    tick_seconds = log.tick_seconds
    assert tick_seconds is not None  # the harness measures every tick
    out: dict[str, Any] = {
        "crashed": crashed,
        "crash_time_s": float(log.t[-1]) if crashed else None,
        "rmse_m": tracking_rmse(log),
        # None when the vehicle was lost within the first 5 s: there is no "after".
        "rmse_after_5s_m": tracking_rmse(log, after=SETTLE_S) if late.any() else None,
        "max_error_m": float(np.nanmax(err)),
        "max_error_after_5s_m": float(np.nanmax(err[late])) if late.any() else None,
        "fallback_ticks": fallback_ticks(log),
        "ticks": len(log.t),
        "compute_ms": {**percentiles(list(tick_seconds), 1e3), "mean": float(tick_seconds.mean() * 1e3)},
        "compute_total_s": float(tick_seconds.sum()),
    }
    if model_id:
        out["model_id"] = model_id
    return out


def _initial_response(log: Flight) -> dict[str, Any]:
    """Figure 19's first 5 s: the peak error, its mean, and when the error settles below SETTLED_M for 1 s."""
    err = position_error(log)
    first = log.t < SETTLE_S
    window = round(1.0 / DT)
    settle = None
    for k in range(len(err) - window + 1):
        if np.all(err[k : k + window] < SETTLED_M):
            settle = float(log.t[k])
            break
    return {
        "peak_error_first_5s_m": float(err[first].max()),
        "mean_error_first_5s_m": float(err[first].mean()),
        "settle_time_s": settle,
    }


# --- the experiments ----------------------------------------------------------------------------


def _models(spec: PaperExperimentSpec, out: Path, progress: bool) -> dict[str, str]:
    """The model folders of Case 2 and the structure ablation: shipped, or retrained into ``out/models``."""
    from nnmpc_controller.learning.artifact import shipped_models

    shipped = {name: str(path) for name, path in shipped_models().items()}
    names = (*CASE2_MODELS, "blackbox-l51")
    if not spec.retrain:
        missing = [n for n in names if n not in shipped]
        if missing:
            raise FileNotFoundError(f"shipped model(s) {missing} not found; known: {', '.join(shipped)}")
        return {n: shipped[n] for n in names}
    from nnmpc_controller.learning.dataset import DatasetError, bag_paths
    from nnmpc_controller.learning.training import TrainConfig, train_artifact

    try:
        bag_paths(spec.data)
    except DatasetError as exc:
        raise FileNotFoundError(
            f"--retrain needs the excitation flights in {', '.join(spec.data)} "
            f"(`make data`, or `nnmpc collect --out bags/train --flights 24 --seed 0`): {exc}"
        ) from exc
    models = {}
    for name in names:
        structure, window = name.split("-l")
        config = TrainConfig(structure=structure, window=int(window), max_minutes=spec.train_minutes, seed=spec.seed)
        if progress:
            print(f"nnmpc experiment: retraining {name} ({spec.train_minutes:g} min)", file=sys.stderr)
        path, _ = train_artifact(list(spec.data), out / "models" / name, config, progress=progress)
        models[name] = str(path)
    return models


def run_paper_experiments(
    spec: PaperExperimentSpec,
    out: Path,
    *,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    execution: Execution = SERIAL,
) -> dict[str, Any]:
    """Run every experiment, write ``out``/results.json, results.md and the figures; returns the results.

    The flights are planned first (the experiments' code run once with a flyer that only records what it
    is asked for), then flown as independent jobs (``execution``: serially, or on Ray), then the same code
    is run again on their results. So the run's flights and their order are the experiments' own, and the
    results do not depend on where each flight ran.
    """
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    t_start = time.monotonic()
    params = QuadParams()
    models = _models(spec, out, progress)
    out.mkdir(parents=True, exist_ok=True)
    planner = _Planner()
    _experiments(planner, spec, params, models, _header(spec))
    jobs = [
        Job(r.label, fly_flight, (r.controller, r.traj_name, spec), r.kwargs, cost=_cost(r)) for r in planner.requests
    ]
    stats = RunStats()
    flown = run_jobs(jobs, execution, progress=progress, stats=stats)
    results = _header(spec)
    results["execution"] = {**execution.describe(), **stats.describe()}
    figures = _experiments(
        _Flown({r.label: f for r, f in zip(planner.requests, flown, strict=True)}), spec, params, models, results, out
    )
    results["agreement"] = _agreement(results)
    results["wall_s"] = time.monotonic() - t_start
    results["figures"] = [str(p.relative_to(out)) for p in figures]
    (out / "results.json").write_text(json.dumps(results, indent=2, allow_nan=True))
    (out / "results.md").write_text(format_markdown(results))
    say(
        f"nnmpc experiment paper: {len(jobs)} flights in {results['wall_s'] / 60:.1f} min -> {out}/results.md, "
        f"results.json, {len(figures)} figures"
    )
    return results


def _experiments(
    fly: _Fly,
    spec: PaperExperimentSpec,
    params: QuadParams,
    models: dict[str, str],
    results: dict[str, Any],
    out: Path | None = None,
) -> list[Path]:
    """Every experiment, in order, into ``results``; the figures in ``out`` (none when None: the plan)."""
    matrix, logs = _tracking_matrix(fly)
    results["tracking"] = matrix
    results["models"]["default"] = matrix["rd1"]["nnmpc"].get("model_id")
    case2_logs = _case2(results, fly, models)
    results["robustness"] = _robustness(fly, spec, params)
    results["ablations"] = _ablations(results, fly, spec, models)
    if out is None:
        return []
    figures = _cases_1_and_3(results, logs, out)
    results["table3"] = _table3(matrix)
    figures += write_figures(
        case2_logs,
        out / "case2",
        per_flight=("states",),
        error_norms="case2_error_norms.png",
        error_title="R_d2: error norms with the models of sample length 51 and 151 (cf. Figures 15, 16)",
    )
    figures.append(_robustness_figure(results["robustness"], spec, out / "robustness.png"))
    figures.append(_horizon_figure(results["ablations"]["horizon"], spec, out / "horizon.png"))
    return figures


def _header(spec: PaperExperimentSpec) -> dict[str, Any]:
    """What the results say about themselves: machine, date, the command, the spec, the paper's numbers."""
    return {
        "machine": machine_description(),
        "date": time.strftime("%Y-%m-%d"),
        "command": _command(spec),
        "spec": {
            **asdict(spec),
            "robustness_trajectories": list(spec.robustness_trajectories),
            "ablation_trajectories": list(spec.ablation_trajectories),
            "success_bound_m": SUCCESS_BOUND_M,
            "settle_s": SETTLE_S,
            "crash_distance_m": CRASH_DISTANCE_M,
        },
        "paper": PAPER,
        "models": {},
    }


class _Fly(Protocol):
    """What the experiments call to get one labelled flight: its metrics row and the flight."""

    def __call__(self, label: str, controller: str, traj_name: str, **kwargs: Any) -> tuple[dict[str, Any], Any]: ...


@dataclass(frozen=True)
class _Request:
    """One flight the experiments asked for: :func:`fly_flight`'s inputs."""

    label: str
    controller: str
    traj_name: str
    kwargs: dict[str, Any]


@dataclass
class _Planner:
    """The plan: records every flight asked for, in order, and flies none. Each gets a stand-in row whose
    every value is None and which says it crashed, so the experiments' code passes over it. A flight asked
    for twice (Case 2's graybox-l51 flight on R_d2 is also the structure ablation's) is flown once."""

    requests: list[_Request] = field(default_factory=list)

    def __call__(self, label: str, controller: str, traj_name: str, **kwargs: Any) -> tuple[dict[str, Any], Any]:
        request = _Request(label, controller, traj_name, kwargs)
        same = [r for r in self.requests if r.label == label]
        if same and same[0] != request:
            raise ValueError(f"two different flights of the run are labelled {label!r}")
        if not same:
            self.requests.append(request)
        row: dict[str, Any] = defaultdict(lambda: None)
        row["crashed"] = True
        return row, None


@dataclass(frozen=True)
class _Flown:
    """The flown plan: each label's row and flight."""

    flights: dict[str, tuple[dict[str, Any], Flight]]

    def __call__(self, label: str, controller: str, traj_name: str, **kwargs: Any) -> tuple[dict[str, Any], Flight]:
        return self.flights[label]


def _cost(request: _Request) -> float:
    mpc = request.kwargs.get("mpc")
    horizon = mpc.horizon / HORIZON_STEPS if isinstance(mpc, MPCConfig) else 1.0
    return flight_cost(request.controller, request.traj_name) * horizon


def fly_flight(
    controller: str, traj_name: str, spec: PaperExperimentSpec, **kwargs: Any
) -> tuple[dict[str, Any], Flight]:
    """One flight of the run (a job: everything it needs is in its arguments)."""
    return _fly(controller, traj_name, spec, QuadParams(), **kwargs)


def _tracking_matrix(fly: _Fly) -> tuple[dict[str, dict[str, Any]], dict[tuple[str, str], Flight]]:
    """1. Every controller on every trajectory: the rows (trajectory -> controller) and the flights."""
    matrix: dict[str, dict[str, Any]] = {}
    logs: dict[tuple[str, str], Flight] = {}
    for traj in TRAJECTORIES:
        matrix[traj] = {}
        for name in MATRIX_CONTROLLERS:
            row, flight = fly(f"{name} on {traj}", name, traj)
            matrix[traj][name] = row
            logs[(name, traj)] = flight
    return matrix, logs


def _cases_1_and_3(results: dict[str, Any], logs: dict[tuple[str, str], Flight], out: Path) -> list[Path]:
    """Case 1 (the NNMPC on R_d1) and Case 3 (its initial response on R_d3 against the NMPC's), from the matrix."""
    matrix = results["tracking"]
    results["case1"] = {
        k: matrix["rd1"]["nnmpc"][k] for k in ("rmse_m", "rmse_after_5s_m", "max_error_after_5s_m", "crashed")
    }
    figures = write_figures({"Case 1: NNMPC on R_d1": logs[("nnmpc", "rd1")]}, out / "case1", error_norms=None)
    results["case3"] = {
        name: {
            **_initial_response(logs[(name, "rd3")]),
            **{k: matrix["rd3"][name][k] for k in ("rmse_m", "rmse_after_5s_m", "crashed")},
        }
        for name in ("nnmpc", "nmpc-nominal", "mpc-oracle")
    }
    figures += write_figures(
        {"NNMPC on R_d3": logs[("nnmpc", "rd3")], "NMPC (nominal model) on R_d3": logs[("nmpc-nominal", "rd3")]},
        out / "case3",
        per_flight=("states",),
        error_norms="case3_error_norms.png",
        error_title="R_d3: error norms of the NNMPC and the traditional NMPC (cf. the paper's Figure 19)",
    )
    return figures


def _table3(matrix: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Table 3: the compute time over each flight with (``nnmpc``) and without (``nmpc-node``) linearisation."""
    table: dict[str, Any] = {}
    for traj in TRAJECTORIES:
        with_s = matrix[traj]["nnmpc"]["compute_total_s"]
        without_s = matrix[traj]["nmpc-node"]["compute_total_s"]
        p_with, p_without = PAPER["table3_s"][traj]
        table[traj] = {
            "with_linearisation_s": with_s,
            "without_linearisation_s": without_s,
            "ratio": with_s / without_s,
            "without_crashed": matrix[traj]["nmpc-node"]["crashed"],
            "ticks": matrix[traj]["nnmpc"]["ticks"],
            "ticks_without": matrix[traj]["nmpc-node"]["ticks"],
            "paper_with_s": p_with,
            "paper_without_s": p_without,
            "paper_ratio": p_with / p_without,
        }
    return table


def _case2(results: dict[str, Any], fly: _Fly, models: dict[str, str]) -> dict[str, Flight]:
    """2. Case 2: the NNMPC on R_d2 with the models of sample length 51 and 151; their flights, by title."""
    case2: dict[str, Any] = {}
    case2_logs = {}
    for name in CASE2_MODELS:
        row, flight = fly(f"nnmpc ({name}) on rd2", "nnmpc", "rd2", model=models[name])
        case2[name] = {**row, "window": int(name.split("-l")[1])}
        results["models"][name] = row.get("model_id")
        case2_logs[f"NNMPC on R_d2, model trained with l = {name.split('-l')[1]}"] = flight
    case2["default"] = {**results["tracking"]["rd2"]["nnmpc"], "window": 51}
    results["case2"] = case2
    return case2_logs


def _robustness(fly: _Fly, spec: PaperExperimentSpec, params: QuadParams) -> dict[str, Any]:
    """3. The robustness sweep: trajectory -> controller -> σ -> the share of flights within SUCCESS_BOUND_M."""
    rob: dict[str, Any] = {}
    for traj in spec.robustness_trajectories:
        rob[traj] = {}
        for name in ROBUSTNESS_CONTROLLERS:
            rob[traj][name] = {
                f"{sigma:g}": _robustness_level(fly, spec, params, name, traj, sigma) for sigma in spec.sigmas
            }
    return rob


def _robustness_level(
    fly: _Fly, spec: PaperExperimentSpec, params: QuadParams, name: str, traj: str, sigma: float
) -> dict[str, Any]:
    """One controller on one trajectory at one disturbance level, ``spec.seeds`` seeded flights."""
    flights = []
    for i in range(spec.seeds):
        seed = spec.seed + 1000 * i + 1
        row, _ = fly(
            f"{name} on {traj}, sigma {sigma:g}, seed {seed}", name, traj, sim_config=_disturbance(sigma, params, seed)
        )
        ok = (not row["crashed"]) and row["max_error_after_5s_m"] <= SUCCESS_BOUND_M
        flights.append(
            {
                "seed": seed,
                "success": ok,
                "crashed": row["crashed"],
                "fallback_ticks": row["fallback_ticks"],
                "rmse_after_5s_m": row["rmse_after_5s_m"],
                "max_error_after_5s_m": row["max_error_after_5s_m"],
            }
        )
    good = [f["rmse_after_5s_m"] for f in flights if f["success"]]
    return {
        "sigma": sigma,
        "flights": len(flights),
        "successes": len(good),
        "success_share": len(good) / len(flights),
        "crashes": sum(f["crashed"] for f in flights),
        "rmse_of_successes_m": float(np.mean(good)) if good else None,
        "per_flight": flights,
    }


def _ablations(results: dict[str, Any], fly: _Fly, spec: PaperExperimentSpec, models: dict[str, str]) -> dict[str, Any]:
    """4. Linearisation point, model structure and prediction horizon, each against the matrix's NNMPC."""
    matrix = results["tracking"]
    abl: dict[str, Any] = {"linearisation": {}, "structure": {}, "horizon": {}}
    for traj in spec.ablation_trajectories:
        row, _ = fly(
            f"nnmpc, linearised about the current state, {traj}", "nnmpc", traj, mpc=MPCConfig(linearisation="current")
        )
        abl["linearisation"].setdefault("current", {})[traj] = row
        abl["linearisation"].setdefault("ltv", {})[traj] = matrix[traj]["nnmpc"]
        for name in ("graybox-l51", "blackbox-l51"):
            row, _ = fly(f"nnmpc ({name}) on {traj}", "nnmpc", traj, model=models[name])
            abl["structure"].setdefault(name, {})[traj] = row
            results["models"][name] = row.get("model_id")
        for n in spec.horizons:
            row, _ = fly(f"nnmpc, horizon {n}, {traj}", "nnmpc", traj, mpc=MPCConfig(horizon=n, attitude_horizon=n))
            abl["horizon"].setdefault(str(n), {})[traj] = row
    return abl


def _command(spec: PaperExperimentSpec) -> str:
    parts = ["nnmpc experiment paper --out DIR"]
    if spec.quick:
        parts.append("--quick")
    if spec.retrain:
        parts.append(f"--retrain --data {' '.join(spec.data)} --train-minutes {spec.train_minutes:g}")
    if spec.seed:
        parts.append(f"--seed {spec.seed}")
    if spec.model:
        parts.append(f"--model {spec.model}")
    return " ".join(parts)


# --- figures -------------------------------------------------------------------------------------


def _robustness_figure(rob: dict[str, Any], spec: PaperExperimentSpec, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajs = list(rob)
    fig, axes = plt.subplots(2, len(trajs), figsize=(5.5 * len(trajs), 6), squeeze=False, sharex=True)
    for j, traj in enumerate(trajs):
        for name, rows in rob[traj].items():
            sig = [r["sigma"] for r in rows.values()]
            axes[0, j].plot(sig, [100 * r["success_share"] for r in rows.values()], "o-", label=name)
            axes[1, j].plot(
                sig,
                [np.nan if r["rmse_of_successes_m"] is None else r["rmse_of_successes_m"] for r in rows.values()],
                "o-",
                label=name,
            )
        axes[0, j].set_title(f"{traj}: {spec.seeds} seeds per level")
        axes[0, j].set_ylabel(f"flights within {SUCCESS_BOUND_M:g} m [%]")
        axes[1, j].set_ylabel("RMSE after 5 s of those [m]")
        axes[1, j].set_xlabel("disturbance σ [m/s²]")
        axes[0, j].set_ylim(-5, 105)
    axes[0, 0].legend()
    fig.suptitle("robustness to the Gaussian disturbance d")
    return save_figure(fig, path)


def _horizon_figure(rows: dict[str, Any], spec: PaperExperimentSpec, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [int(n) for n in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, traj in enumerate(spec.ablation_trajectories):
        ax1.plot(ns, [rows[str(n)][traj]["compute_ms"]["p50"] for n in ns], "o-", color=f"C{i}", label=f"{traj} p50")
        ax1.plot(ns, [rows[str(n)][traj]["compute_ms"]["p99"] for n in ns], "x:", color=f"C{i}", label=f"{traj} p99")
        rmse = [np.nan if rows[str(n)][traj]["crashed"] else rows[str(n)][traj]["rmse_after_5s_m"] for n in ns]
        ax2.plot(ns, rmse, "o-", color=f"C{i}", label=traj)
    ax1.set_xlabel("horizon N (both stages)"), ax1.set_ylabel("tick compute [ms]"), ax1.legend(fontsize=8)
    ax2.set_xlabel("horizon N (both stages)"), ax2.set_ylabel("RMSE after 5 s [m] (crashed: no point)"), ax2.legend()
    fig.suptitle("NNMPC: prediction horizon against compute time and tracking error")
    return save_figure(fig, path)


# --- agreement with the paper and the markdown -----------------------------------------------------


def _agreement(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Each of the paper's claims, whether our run agrees, and the numbers that decide it."""
    out = []
    t3 = results["table3"]
    reductions = {traj: 1.0 - row["ratio"] for traj, row in t3.items()}
    paper_red = {traj: 1.0 - row["paper_ratio"] for traj, row in t3.items()}
    out.append(
        {
            "claim": "Table 3: Jacobian linearisation cuts the computing time (paper: by 36-56 %, 'by 40-50 percent')",
            "agrees": all(r > 0 for r in reductions.values()),
            "ours": ", ".join(f"{t} {100 * r:.0f} %" for t, r in reductions.items()),
            "paper": ", ".join(f"{t} {100 * r:.0f} %" for t, r in paper_red.items()),
            "measured": True,  # decided by compute times: not the same from run to run
        }
    )
    c2 = results["case2"]
    l51, l151 = c2["graybox-l51"], c2["graybox-l151"]
    out.append(
        {
            "claim": "Case 2: the model trained on l = 151 tracks R_d2 better than l = 51",
            "agrees": (not l151["crashed"]) and (l51["crashed"] or l151["rmse_after_5s_m"] < l51["rmse_after_5s_m"]),
            "ours": f"RMSE after 5 s: l = 51 {_m(l51)}, l = 151 {_m(l151)}",
            "paper": "qualitative (Figures 15, 16)",
        }
    )
    out.append(
        {
            "claim": "Case 2: with l = 51 the R_d2 error exceeds 1.5 m at the peaks",
            "agrees": bool(l51["crashed"] or l51["max_error_after_5s_m"] > 1.5),
            "ours": f"largest error after 5 s with l = 51: {_m(l51, 'max_error_after_5s_m', 2)}",
            "paper": "> 1.5 m",
        }
    )
    c3 = results["case3"]
    nn, nm = c3["nnmpc"], c3["nmpc-nominal"]
    out.append(
        {
            "claim": "Case 3 / Figure 19: the NNMPC's initial response on R_d3 settles sooner than the NMPC's",
            "agrees": _settle(nn) < _settle(nm),
            "ours": f"settled below {SETTLED_M:g} m (for 1 s) at {_s(nn['settle_time_s'])} (NNMPC) vs {_s(nm['settle_time_s'])} (NMPC)",
            "paper": "NMPC's initial error about 2 m, the NNMPC significantly faster",
        }
    )
    out.append(
        {
            "claim": "Case 3 / Figure 19: the NNMPC's peak error in R_d3's first 5 s is below the NMPC's (paper: NMPC about 2 m)",
            "agrees": nn["peak_error_first_5s_m"] < nm["peak_error_first_5s_m"],
            "ours": f"{nn['peak_error_first_5s_m']:.2f} m (NNMPC) vs {nm['peak_error_first_5s_m']:.2f} m (NMPC)",
            "paper": "NMPC about 2 m, the NNMPC less (Figure 19)",
        }
    )
    out.append(
        {
            "claim": "Case 3: the NNMPC tracks R_d3 better than the traditional NMPC",
            "agrees": (not nn["crashed"]) and (nm["crashed"] or nn["rmse_after_5s_m"] < nm["rmse_after_5s_m"]),
            "ours": f"RMSE after 5 s {_m(nn)} vs {_m(nm)}",
            "paper": "qualitative (Figures 17, 18)",
        }
    )
    rob = results["robustness"]
    levels = [f"{s:g}" for s in results["spec"]["sigmas"] if s > 0]
    wins = partial(_successes, rob, levels)
    out.append(
        {
            "claim": "Robustness: under disturbance the NNMPC completes tracking where NMPC fails (flights within "
            f"{SUCCESS_BOUND_M:g} m, all σ > 0)",
            "agrees": bool(levels) and all(wins(t, "nnmpc") > wins(t, "nmpc-nominal") for t in rob),
            "ours": "; ".join(
                f"{t}: NNMPC {wins(t, 'nnmpc')}, NMPC {wins(t, 'nmpc-nominal')} of "
                f"{sum(rob[t]['nnmpc'][lv]['flights'] for lv in levels)}"
                for t in rob
            ),
            "paper": "qualitative",
        }
    )
    return out


def _successes(robustness: dict[str, Any], levels: list[str], traj: str, name: str) -> int:
    """Successful flights of controller ``name`` on trajectory ``traj``, summed over the disturbance ``levels``."""
    return sum(robustness[traj][name][lv]["successes"] for lv in levels)


def _settle(row: dict[str, Any]) -> float:
    return math.inf if row["settle_time_s"] is None else row["settle_time_s"]


def _s(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def _m(row: dict[str, Any], key: str = "rmse_after_5s_m", digits: int = 3) -> str:
    return f"crashed at {row['crash_time_s']:.1f} s" if row["crashed"] else f"{row[key]:.{digits}f} m"


def format_markdown(results: dict[str, Any], figure_prefix: str = "") -> str:
    """The results as markdown tables; figures are linked as ``figure_prefix`` + their path in the results folder."""
    sections = (
        _md_header,
        _md_tracking,
        _md_table3,
        _md_case2,
        _md_case3,
        _md_robustness,
        _md_ablations,
        _md_agreement,
    )
    lines = [line for section in sections for line in section(results)]
    lines += [f"![{Path(fig).stem}]({figure_prefix}{fig})" for fig in results["figures"]]
    return "\n".join(lines) + "\n"


def _md_header(results: dict[str, Any]) -> list[str]:
    spec = results["spec"]
    return [
        f"Generated by `{results['command']}` on {results['date']}: {results['machine']}; "
        f"{results['wall_s'] / 60:.1f} min of wall time. Flights of {spec['duration']:g} s in process, aerodynamics on, "
        f"starting 1 m below the reference at rest; errors after the first {spec['settle_s']:g} s unless said; "
        f'a flight farther than {spec["crash_distance_m"]:g} m from the reference is lost ("crashed") and ends. '
        f"Models: " + ", ".join(f"{k} `{v}`" for k, v in results["models"].items()) + ".",
        "",
    ]


def _md_tracking(results: dict[str, Any]) -> list[str]:
    L = [
        "**Tracking** (Case 1 is the NNMPC on R_d1, Case 3 the NNMPC against the NMPC on R_d3): RMSE after 5 s / largest error after 5 s.",
        "",
    ]
    trajs = list(results["tracking"])
    L += ["| controller | " + " | ".join(trajs) + " | tick p50 / p99 (R_d1) |", "|---|" + "---|" * (len(trajs) + 1)]
    for name in results["tracking"][trajs[0]]:
        cells = []
        for traj in trajs:
            r = results["tracking"][traj][name]
            cells.append(_m(r) if r["crashed"] else f"{r['rmse_after_5s_m']:.3f} / {r['max_error_after_5s_m']:.2f} m")
        c = results["tracking"]["rd1"][name]["compute_ms"]
        L.append(f"| {name} | " + " | ".join(cells) + f" | {c['p50']:.2f} / {c['p99']:.2f} ms |")
    return [*L, ""]


def _md_table3(results: dict[str, Any]) -> list[str]:
    L = [
        "**Table 3**: the controller's computing time over one flight, with Jacobian linearisation (`nnmpc`) and "
        "without (`nmpc-node`: IPOPT on the same network), against the paper's (MATLAB, its flight length not given; "
        "compare the ratios).",
        "",
    ]
    L += [
        "| trajectory | ours with | ours without | ours with / without | paper with | paper without | paper with / without |",
        "|---|---|---|---|---|---|---|",
    ]
    for traj, r in results["table3"].items():
        without = f"{r['without_linearisation_s']:.2f} s" + (
            f" (lost at tick {r['ticks_without']})" if r["without_crashed"] else ""
        )
        L.append(
            f"| {traj} | {r['with_linearisation_s']:.2f} s | {without} | {r['ratio']:.3f} | {r['paper_with_s']:.3f} s | "
            f"{r['paper_without_s']:.3f} s | {r['paper_ratio']:.3f} |"
        )
    return [*L, ""]


def _md_case2(results: dict[str, Any]) -> list[str]:
    L = [
        "**Case 2** (the NNMPC on R_d2 with models trained on sample lengths 51 and 151, same 24 excitation flights; "
        "the shipped default for reference):",
        "",
    ]
    L += [
        "| model | l | RMSE after 5 s | largest error after 5 s | largest error | tick p50 |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results["case2"].items():
        L.append(
            f"| {name} | {r['window']} | {_m(r)} | {_m(r, 'max_error_after_5s_m', 2)} | {r['max_error_m']:.2f} m | "
            f"{r['compute_ms']['p50']:.2f} ms |"
        )
    return [*L, "", f"The paper: {PAPER['case2']}.", ""]


def _md_case3(results: dict[str, Any]) -> list[str]:
    L = [f"**Case 3, initial response** (Figure 19): R_d3's first {results['spec']['settle_s']:g} s.", ""]
    L += [
        f"| controller | peak error, first 5 s | mean error, first 5 s | settled below {SETTLED_M:g} m (for 1 s) at | RMSE after 5 s |",
        "|---|---|---|---|---|",
    ]
    for name, r in results["case3"].items():
        L.append(
            f"| {name} | {r['peak_error_first_5s_m']:.2f} m | {r['mean_error_first_5s_m']:.2f} m | {_s(r['settle_time_s'])} | {_m(r)} |"
        )
    return [*L, "", f"The paper: {PAPER['case3']}.", ""]


def _md_robustness(results: dict[str, Any]) -> list[str]:
    L = [
        f"**Robustness** to the Gaussian disturbance d (σ on the linear accelerations, σ·m·l/I_xx on the angular ones, "
        f"resampled every tick), {results['spec']['seeds']} seeds per level: flights whose error after 5 s stays within "
        f"{SUCCESS_BOUND_M:g} m, and the mean RMSE after 5 s of those.",
        "",
    ]
    for traj, rows in results["robustness"].items():
        sigmas = list(next(iter(rows.values())))
        L += [
            f"| {traj}: controller | " + " | ".join(f"σ = {s} m/s²" for s in sigmas) + " |",
            "|---|" + "---|" * len(sigmas),
        ]
        for name, by_sigma in rows.items():
            cells = []
            for r in by_sigma.values():
                rm = "—" if r["rmse_of_successes_m"] is None else f"{r['rmse_of_successes_m']:.3f} m"
                cells.append(
                    f"{r['successes']}/{r['flights']}, {rm}" + (f", {r['crashes']} lost" if r["crashes"] else "")
                )
            L.append(f"| {name} | " + " | ".join(cells) + " |")
        L += [""]
    return L


def _md_ablations(results: dict[str, Any]) -> list[str]:
    abl = results["ablations"]
    atrajs = results["spec"]["ablation_trajectories"]
    L = ["**Ablations** (the NNMPC; RMSE after 5 s, tick p50 / p99 over the flight):", ""]
    L += [
        "| variant | " + " | ".join(atrajs) + " | tick p50 / p99 (" + atrajs[0] + ") |",
        "|---|" + "---|" * (len(atrajs) + 1),
    ]

    def row(label: str, by_traj: dict[str, Any]) -> str:
        c = by_traj[atrajs[0]]["compute_ms"]
        return f"| {label} | " + " | ".join(_m(by_traj[t]) for t in atrajs) + f" | {c['p50']:.2f} / {c['p99']:.2f} ms |"

    L.append(row("linearised along the shifted prediction (LTV, eq. 29; default)", abl["linearisation"]["ltv"]))
    L.append(row("linearised about the current state only", abl["linearisation"]["current"]))
    L.append(row("gray-box model, l = 51, 24 excitation flights", abl["structure"]["graybox-l51"]))
    L.append(row("black-box model, l = 51, the same flights", abl["structure"]["blackbox-l51"]))
    for n, by_traj in abl["horizon"].items():
        L.append(row(f"horizon N = {n} (both stages)", by_traj))
    return [*L, ""]


def _md_agreement(results: dict[str, Any]) -> list[str]:
    L = [
        "**Against the paper's claims** (decided by the numbers above):",
        "",
        "| claim | agrees | ours | paper |",
        "|---|---|---|---|",
    ]
    for a in results["agreement"]:
        L.append(f"| {a['claim']} | {'yes' if a['agrees'] else '**no**'} | {a['ours']} | {a['paper']} |")
    return [*L, ""]


# --- README ---------------------------------------------------------------------------------------

README_BEGIN = "<!-- BEGIN generated by nnmpc experiment paper: do not edit by hand -->"
README_END = "<!-- END generated by nnmpc experiment paper -->"
README_FIGURES = ("case3/case3_error_norms.png", "robustness.png", "horizon.png")


def update_readme(readme: Path, results_dir: Path, figures_dir: Path | None = None) -> Path:
    """Replace the README's generated block with the results' tables and a few figures (copied next to it)."""
    results = json.loads((results_dir / "results.json").read_text())
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ConfigError(f"{readme} has no generated block: add the lines\n{README_BEGIN}\n{README_END}")
    figures_dir = figures_dir or readme.parent / "docs" / "results"
    figures_dir.mkdir(parents=True, exist_ok=True)
    kept = []
    for fig in README_FIGURES:
        if fig in results["figures"]:
            shutil.copyfile(results_dir / fig, figures_dir / Path(fig).name)
            kept.append(Path(fig).name)
    prefix = str(figures_dir.relative_to(readme.parent)) + "/"
    body = format_markdown({**results, "figures": kept}, figure_prefix=prefix)
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    readme.write_text(head + README_BEGIN + "\n" + body + README_END + tail)
    return readme
