"""``nnmpc train --sweep FILE``: a grid of training settings, each a trial, the best on validation kept.

FILE is YAML (or JSON) with two parts:

.. code-block:: yaml

    base:                 # what every trial shares: TrainConfig's fields (its defaults, threads 1, for the rest)
      max_minutes: 3      # each trial's time budget
      max_epochs: 60
    grid:                 # every combination of these is a trial, the first key outermost
      hidden: [[64, 64], [128, 128]]
      window: [11, 51]
      learning_rate: [1.0e-3, 2.0e-3]

Each trial trains on the same flights and the same split (:func:`~nnmpc_controller.learning.training.training_data`)
and writes its model folder to ``OUT/trials/trial_NN``. Trials are ranked by one figure that every setting can be
compared on: the mean 1 s open-loop position error on the validation flights, from a start state every
:data:`VALIDATION_STRIDE` ticks (the training loss is not one: its window length is a setting). The best trial's folder is copied to ``OUT/best`` and only that one is evaluated on the
test flights, which no choice saw. ``OUT/sweep.json`` lists every trial's settings and figures.

Serially in process by default; with ``--workers N`` or ``--ray-address`` each trial is a Ray Tune trial
(:func:`~nnmpc_controller.execution.run_trials`: ``OUT/tune`` is Tune's experiment folder), ``threads`` CPUs
each. A trial that ends by ``max_epochs`` or patience gives the same figures wherever it ran; one that ends by its
time budget depends on the machine's speed. No rclpy here.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import shutil
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from nnmpc_controller.execution import SERIAL, Execution, Job, JobsFailed, RunStats, run_trials
from nnmpc_controller.learning.training import (
    TrainConfig,
    TrainingData,
    evaluate_on_test,
    train,
    training_data,
    write_artifact,
)
from quad_common.errors import ConfigError
from quad_common.vehicle import Vehicle

__all__ = [
    "METRIC",
    "VALIDATION_STRIDE",
    "SweepSpec",
    "expected_work",
    "load_sweep",
    "run_sweep",
    "sweep_trial",
    "trial_label",
]

METRIC = "validation_position_error_1s_m"  # what the trials are ranked by, lowest first
# ticks between the start states of the validation figure: at 100 Hz a start every 0.1 s (over the Hummingbird's
# validation flights 2,360 starts, not 23,600: 5 s a trial, not 50), at the paper's 10 Hz every 1 s
VALIDATION_STRIDE = 10
SWEEP_DEFAULTS: dict[str, Any] = {"threads": 1}  # a trial per CPU: N workers run N trials at once
NOT_IN_GRID = {
    "threads": "it sets each trial's CPUs; set it in base",
    "init": "every trial must train on the same split; set it in base",
}
_FIELDS = {f.name: f for f in fields(TrainConfig)}


@dataclass(frozen=True)
class SweepSpec:
    """``base`` settings shared by every trial and the ``grid`` of values to try (TrainConfig field -> values)."""

    grid: Mapping[str, tuple[Any, ...]]
    base: Mapping[str, Any] = field(default_factory=dict)
    source: str = "the sweep"  # where it came from, for error messages

    def __post_init__(self) -> None:
        if not self.grid:
            raise ConfigError(f"{self.source}: grid: empty; give at least one setting and its values", "grid")
        for part, names in (("base", self.base), ("grid", self.grid)):
            unknown = sorted(set(names) - set(_FIELDS))
            if unknown:
                raise ConfigError(
                    f"{self.source}: {part}: unknown training setting(s) {', '.join(unknown)}; "
                    f"known: {', '.join(sorted(_FIELDS))}",
                    part,
                )
        for name, why in NOT_IN_GRID.items():
            if name in self.grid:
                raise ConfigError(f"{self.source}: grid: {name} cannot vary: {why}", name)
        for name, values in self.grid.items():
            if not values:
                raise ConfigError(f"{self.source}: grid: {name}: no values", name)
            if len(set(map(repr, values))) != len(values):
                raise ConfigError(f"{self.source}: grid: {name}: a value is given twice: {list(values)}", name)
        self.trials()  # every trial's settings valid before anything runs

    def trials(self) -> list[tuple[dict[str, Any], TrainConfig]]:
        """Each trial's grid settings and its whole configuration, in grid order (the first key outermost)."""
        names = list(self.grid)
        base = {k: _coerce(k, v, self.source) for k, v in {**SWEEP_DEFAULTS, **self.base}.items()}
        out = []
        for i, values in enumerate(itertools.product(*(self.grid[n] for n in names))):
            settings = {k: _coerce(k, v, self.source) for k, v in zip(names, values)}
            try:
                config = TrainConfig(**{**base, **settings})
            except ConfigError as exc:
                raise ConfigError(f"{self.source}: trial {i} ({trial_label(settings)}): {exc}", exc.field) from exc
            out.append((settings, config))
        return out


def trial_label(settings: Mapping[str, Any]) -> str:
    """``hidden=64x64, window=11``: a trial's grid settings in a line."""

    def text(v: Any) -> str:
        return "x".join(map(str, v)) if isinstance(v, (list, tuple)) else f"{v:g}" if isinstance(v, float) else str(v)

    return ", ".join(f"{k}={text(v)}" for k, v in settings.items())


def _coerce(name: str, value: Any, source: str) -> Any:
    """A value from the file as its TrainConfig field takes it (lists to tuples; YAML's ``1e-3``, a string to
    YAML 1.1, to a float); anything else is named."""
    default = _FIELDS[name].default
    kinds = {tuple: "a list of integers", int: "an integer", float: "a number", str: "a string"}
    bad = ConfigError(f"{source}: {name}: {value!r} is not {kinds.get(type(default), type(default).__name__)}", name)
    if isinstance(default, tuple):
        if not (
            isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        ):
            raise bad
        return tuple(value)
    if isinstance(default, bool) or isinstance(value, bool):
        raise bad
    if isinstance(default, float):
        try:
            number = float(value) if isinstance(value, (int, float, str)) else math.nan
        except ValueError:
            raise bad from None
        if not math.isfinite(number):
            raise bad
        return number
    if not isinstance(value, type(default)):
        raise bad
    return value


def load_sweep(path: Path | str) -> SweepSpec:
    """The sweep of a YAML or JSON file; every problem (the file, its shape, a setting) named."""
    path = Path(path)
    source = f"--sweep {path}"
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read it: {exc.strerror or exc}", "sweep") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not YAML or JSON: {exc}", "sweep") from exc
    if not isinstance(raw, dict) or not set(raw) <= {"base", "grid"} or "grid" not in raw:
        raise ConfigError(f"{source}: need a mapping with 'grid' (and optionally 'base'), got {raw!r:.200}", "sweep")
    base, grid = raw.get("base") or {}, raw["grid"]
    if not isinstance(base, dict):
        raise ConfigError(f"{source}: base: need a mapping of settings, got {base!r:.200}", "base")
    if not isinstance(grid, dict) or not all(isinstance(v, list) for v in grid.values()):
        raise ConfigError(f"{source}: grid: need a mapping of settings to lists of values, got {grid!r:.200}", "grid")
    return SweepSpec({str(k): tuple(v) for k, v in grid.items()}, {str(k): v for k, v in base.items()}, source)


def sweep_trial(config: TrainConfig, data: TrainingData, folder: str) -> dict[str, Any]:
    """One trial: train, write the model folder, and its figures on the validation flights."""
    from nnmpc_controller.learning.evaluation import open_loop_errors
    from nnmpc_controller.learning.neural_ode import NeuralModel

    # On a Ray worker the flights arrive as read-only arrays in the object store's shared memory; trained on
    # private copies, the Hummingbird sweep's trials of window 21 ran in 35 s, not 44-53 s (2 workers, measured)
    data = copy.deepcopy(data)
    result = train(data.split.train, data.split.validation, config, progress=False)
    write_artifact(Path(folder), data, config, result)
    model = NeuralModel.from_network(result.net)
    errors = open_loop_errors(model, data.split.validation, (1.0,), substeps=config.substeps, stride=VALIDATION_STRIDE)
    position = errors["position"]["1"]
    return {
        METRIC: position["mean"],  # None when every prediction blew up
        "validation_nonfinite_predictions": position["n_nonfinite"],
        "validation_starts": errors["n_starts"],
        "best_validation_loss": result.best_validation if math.isfinite(result.best_validation) else None,
        "best_epoch": result.best_epoch,
        "stopped": result.stopped,
        "training_s": result.seconds,
    }


def expected_work(config: TrainConfig) -> float:
    """A trial's relative cost, to start the longest first: an epoch's work (windows per tick of data, 1 / stride,
    times the window's RK4 steps and the network's products) times its epochs. Its time budget is not modelled."""
    sizes = (17, *config.hidden, 12)  # roughly the features in and the rows out, of either structure
    products = sum(a * b for a, b in itertools.pairwise(sizes))
    return float(config.max_epochs * config.window * config.substeps * products / config.stride)


def run_sweep(
    sources: Sequence[Path | str],
    out: Path | str,
    spec: SweepSpec,
    execution: Execution = SERIAL,
    *,
    split_seed: int = 0,
    keep_split: bool = True,
    progress: bool = True,
    expected: Vehicle | None = None,
) -> dict[str, Any]:
    """Every trial of ``spec`` on the bags of ``sources``; writes ``out`` (see the module) and returns sweep.json's
    content. Raises :class:`~nnmpc_controller.execution.JobsFailed` after writing it when a trial failed twice."""
    out = Path(out)
    if (out / "trials").exists() or (out / "sweep.json").exists():
        raise ConfigError(f"--out {out}: already holds a sweep; choose another folder or remove it", "out")
    trials = spec.trials()
    data = training_data(
        sources, init=trials[0][1].init, split_seed=split_seed, keep_split=keep_split, expected=expected
    )
    if progress:
        print(f"nnmpc train --sweep: {data.describe()}; {len(trials)} trials", file=sys.stderr)
    folders = [out / "trials" / f"trial_{i:02d}" for i in range(len(trials))]
    jobs = [
        Job(trial_label(settings), sweep_trial, (config, data, str(folder.resolve())), cost=expected_work(config))
        for (settings, config), folder in zip(trials, folders)
    ]
    stats = RunStats()
    failed: JobsFailed | None = None
    try:
        results: list[dict[str, Any] | None] = list(
            run_trials(
                jobs,
                execution,
                storage=out,
                name="tune",
                cpus_per_trial=trials[0][1].threads,
                progress=progress,
                title="sweep: ",
                stats=stats,
            )
        )
    except JobsFailed as exc:
        failed, results = exc, exc.results
    report = _report(trials, folders, results, failed, data, execution, stats)
    (out / "sweep.json").write_text(json.dumps(report, indent=2))  # first: an evaluation that fails loses nothing
    best = report["best"]
    if best is not None:
        shutil.copytree(folders[best["trial"]], out / "best", dirs_exist_ok=True)
        evaluate_on_test(out / "best", data.split, progress)
    if failed is not None:
        raise failed
    return report


def _report(
    trials: Sequence[tuple[dict[str, Any], TrainConfig]],
    folders: Sequence[Path],
    results: Sequence[dict[str, Any] | None],
    failed: JobsFailed | None,
    data: TrainingData,
    execution: Execution,
    stats: RunStats,
) -> dict[str, Any]:
    """sweep.json: every trial (settings, figures or error, folder), the best by :data:`METRIC`, how it ran."""
    errors = {f.index: f.error for f in failed.failures} if failed is not None else {}
    rows = []
    for i, ((settings, config), folder, result) in enumerate(zip(trials, folders, results)):
        row: dict[str, Any] = {"trial": i, "name": trial_label(settings), "settings": settings, "folder": str(folder)}
        row.update(
            {"config": config.to_json()}, **({"result": result} if result is not None else {"error": errors.get(i)})
        )
        rows.append(row)

    def figure(row: dict[str, Any]) -> float:
        value = (row.get("result") or {}).get(METRIC)
        return math.inf if value is None else float(value)

    ranked = sorted((r for r in rows if math.isfinite(figure(r))), key=lambda r: (figure(r), r["trial"]))
    return {
        "metric": METRIC,
        "data": {"flights": data.split.names(), "split_seed": data.split_seed, "vehicle": data.vehicle},
        "best": None
        if not ranked
        else {"trial": ranked[0]["trial"], "name": ranked[0]["name"], METRIC: figure(ranked[0])},
        "ranking": [r["trial"] for r in ranked],
        "trials": rows,
        "execution": {**execution.describe(), **stats.describe()},
    }
