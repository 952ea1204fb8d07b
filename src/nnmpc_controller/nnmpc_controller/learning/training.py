"""Training the neural ODE on flight windows (the paper's §4.2, eq. 32), CPU only, seeded.

Two phases:

1. **Derivative-matching warm start.** Modified Akima interpolation of each
   flight's states gives x_dot estimates at the ticks; the network is
   regressed onto them (mean squared error on normalised outputs). Cheap,
   and it starts the window phase near a model that integrates sensibly.
2. **Window training (eq. 32).** Each window's first state is integrated
   through the window under its recorded inputs (RK4, inputs held per tick,
   ``substeps`` per tick); the loss is the mean absolute error over the
   window, per state divided by that state's spread in the training data so
   metres, radians and rates weigh alike, plus λ‖θ‖². Adam, gradient-norm
   clipping, learning rate halved on a validation plateau, early stopping on
   the validation loss (the best weights are kept), a checkpoint after every
   epoch and a time budget.

No rclpy here.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.flight import Flight
from nnmpc_controller.learning.dataset import DatasetError, Split, Windows, cut_windows, makima_derivatives
from nnmpc_controller.learning.neural_ode import (
    PAPER_HIDDEN,
    ModelConfig,
    Normalisation,
    RigidBody,
    build_network,
    network_pairs,
    rollout,
)
from nnmpc_controller.tools.progress import Progress
from quad_common.errors import ConfigError
from quad_common.vehicle import DEFAULT_VEHICLE, Vehicle, load_vehicle

__all__ = [
    "TrainConfig",
    "TrainResult",
    "TrainingData",
    "evaluate_on_test",
    "flights_vehicle",
    "state_loss_scale",
    "train",
    "train_artifact",
    "training_data",
    "write_artifact",
]


@dataclass(frozen=True)
class TrainConfig:
    """Every training setting; stored in the artifact. Defaults give the shipped model."""

    structure: str = "graybox"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    window: int = 51
    stride: int = 5
    substeps: int = 1
    batch_size: int = 64
    learning_rate: float = 2e-3
    weight_decay: float = 1e-7  # λ of eq. (32)
    warm_start_steps: int = 3000
    warm_start_batch: int = 512
    curriculum: tuple[int, ...] = (2, 11)  # shorter windows trained first (2 = one-tick prediction)
    curriculum_share: float = 0.6  # of the time budget, for the curriculum's windows
    final_lr_factor: float = (
        0.05  # learning rate of the phases after the first, relative (long windows diverge at higher rates)
    )
    max_epochs: int = 400
    patience: int = 30
    backtrack_factor: float = 1.5  # an epoch whose validation loss exceeds this times the best is undone
    max_backtracks: int = 6
    max_minutes: float = 12.0
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 2
    init: str = ""  # a model folder to start from (fine-tuning: its weights, normalisation and split, no warm start)
    # batches over which each window phase's rate ramps up from 0 (again after an undone epoch): Adam's first
    # steps move every weight by about the full rate, whatever its gradient, which throws a trained model off
    lr_warmup_batches: int = 0

    def __post_init__(self) -> None:
        ModelConfig.check(self.structure, tuple(self.hidden))  # validates structure and sizes
        checks = {
            "window": self.window >= 2,
            "stride": self.stride >= 1,
            "substeps": self.substeps >= 1,
            "batch_size": self.batch_size >= 1,
            "learning_rate": math.isfinite(self.learning_rate) and self.learning_rate > 0,
            "weight_decay": math.isfinite(self.weight_decay) and self.weight_decay >= 0,
            "warm_start_steps": self.warm_start_steps >= 0,
            "warm_start_batch": self.warm_start_batch >= 1,
            "max_epochs": self.max_epochs >= 0,
            "curriculum": all(isinstance(n, int) and n >= 2 for n in self.curriculum),
            "curriculum_share": 0.0 < self.curriculum_share < 1.0,
            "final_lr_factor": 0.0 < self.final_lr_factor <= 1.0,
            "patience": self.patience >= 1,
            "max_minutes": math.isfinite(self.max_minutes) and self.max_minutes > 0,
            "grad_clip": math.isfinite(self.grad_clip) and self.grad_clip > 0,
            "backtrack_factor": math.isfinite(self.backtrack_factor) and self.backtrack_factor > 1.0,
            "max_backtracks": self.max_backtracks >= 0,
            "threads": self.threads >= 1,
            "lr_warmup_batches": self.lr_warmup_batches >= 0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(
                f"training setting(s) out of range: {', '.join(f'{n}={getattr(self, n)!r}' for n in bad)}"
            )

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "hidden": list(self.hidden), "curriculum": list(self.curriculum)}


@dataclass
class TrainResult:
    net: Any
    history: list[dict[str, Any]] = field(default_factory=list)
    best_validation: float = math.inf
    best_epoch: int = 0
    seconds: float = 0.0
    stopped: str = ""
    loss_scale: tuple[float, ...] = ()


_REDRAW_S = 0.25  # the progress line is redrawn at most this often


def state_loss_scale(windows: Windows, floor: float = 0.05) -> np.ndarray:
    """Per-state spread (std) of the training states, floored: the divisor of the window loss."""
    return np.asarray(np.maximum(windows.states.reshape(-1, windows.states.shape[-1]).std(0), floor))


def _finite_or_none(value: float) -> float | None:
    """JSON has no NaN: a diverged loss is recorded as null."""
    return float(value) if math.isfinite(value) else None


def _window_loss(net: Any, states: Any, inputs: Any, dt: float, substeps: int, scale: Any) -> Any:
    import torch

    pred = rollout(net, states[:, 0], inputs, dt, substeps, lambda xs: torch.stack(xs, 1))
    return torch.mean(torch.abs(pred[:, 1:] - states[:, 1:]) / scale)


def train(
    train_flights: Sequence[Flight],
    validation_flights: Sequence[Flight],
    config: TrainConfig = TrainConfig(),
    *,
    checkpoint_dir: Path | None = None,
    progress: bool = True,
) -> TrainResult:
    """Fit the neural ODE to ``train_flights``; early-stop on ``validation_flights``."""
    import torch

    if not train_flights or not validation_flights:
        raise DatasetError("training needs at least one training and one validation flight")
    periods = {round(f.dt, 9) for f in (*train_flights, *validation_flights)}
    if len(periods) > 1:
        raise DatasetError(f"the flights tick at different periods {sorted(periods)} s; train on one rate")
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    torch.set_num_threads(config.threads)
    model_config = _model_config(config, train_flights[0])
    out_rows = slice(0, 12) if config.structure == "blackbox" else slice(6, 12)
    tr_final = cut_windows(train_flights, config.window, config.stride)  # fail early if the windows do not fit
    cut_windows(validation_flights, config.window, config.window)

    # Phase 1: makima derivative estimates, normalisation, warm start (or, fine-tuning, the given model).
    xs, us, ds = (np.concatenate(a) for a in zip(*(makima_derivatives(f) for f in train_flights)))
    if config.init:
        net = _initial_network(config, model_config)
        norm = Normalisation.of_network(net)
    else:
        norm = Normalisation.fit(*network_pairs(model_config, xs, us, ds))
        net = build_network(model_config, norm)
    result = TrainResult(net=net)
    start = time.monotonic()
    budget_s = 60.0 * config.max_minutes
    warm_loss = _warm_start(net, (xs, us, ds[:, out_rows]), norm, out_rows, config, rng, progress)
    result.history.append(
        {"phase": "warm_start", "epoch": -1, "train": warm_loss, **({"init": config.init} if config.init else {})}
    )

    # Phase 2: windows, the curriculum's short ones first, then the window of eq. (32).
    lengths = [n for n in config.curriculum if n < config.window] + [config.window]
    scale_np = state_loss_scale(tr_final)
    result.loss_scale = tuple(float(v) for v in scale_np)
    run = _Run(
        tuple(train_flights),
        tuple(validation_flights),
        config,
        torch.tensor(scale_np, dtype=torch.float32),
        checkpoint_dir,
        progress,
    )
    deadline = start + budget_s
    for i, length in enumerate(lengths):
        final = i == len(lengths) - 1
        # the curriculum's phases share the first curriculum_share of the budget, the final one the rest
        phase_deadline = (
            deadline if final else start + budget_s * config.curriculum_share * (i + 1) / (len(lengths) - 1)
        )
        # multi-tick windows diverge at the one-tick phase's rate: they run at the reduced one
        lr = config.learning_rate * (config.final_lr_factor if length > 2 else 1.0)
        phase = _Phase(length=length, stride=config.stride if final else 1, lr=lr, deadline=phase_deadline, final=final)
        _fit_windows(net, run, phase, result)
    result.seconds = time.monotonic() - start
    return result


def _model_config(config: TrainConfig, flight: Flight) -> ModelConfig:
    """The architecture trained: the residual structure's rigid body is that of the flights' vehicle."""
    from nnmpc_controller.flight import flight_params

    rigid = RigidBody.of_params(flight_params(flight)) if config.structure == "residual" else None
    return ModelConfig(config.structure, tuple(config.hidden), rigid_body=rigid)


def _warm_start(
    net: Any,
    data: tuple[np.ndarray, np.ndarray, np.ndarray],
    norm: Normalisation,
    out_rows: slice,
    config: TrainConfig,
    rng: np.random.Generator,
    progress: bool,
) -> float | None:
    """Regress the network's outputs onto the makima derivative targets; the last batch's loss (None: no steps)."""
    import torch

    steps = 0 if config.init else config.warm_start_steps
    if steps == 0:
        return None
    x_t, u_t, d_t = (torch.tensor(a, dtype=torch.float32) for a in data)
    out_std = torch.tensor(norm.out_std, dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    with Progress(steps, enabled=progress, min_interval_s=_REDRAW_S) as bar:
        for step in range(steps):
            idx = torch.from_numpy(rng.integers(0, len(x_t), min(config.warm_start_batch, len(x_t))))
            pred = net(x_t[idx], u_t[idx])[:, out_rows]
            loss = torch.mean(((pred - d_t[idx]) / out_std) ** 2)
            opt.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]  # torch's Tensor.backward is unannotated
            opt.step()
            bar.update(step + 1, f"warm start {step + 1}/{steps} derivative MSE {loss.item():.4f}")
    return _finite_or_none(float(loss.item()))


@dataclass(frozen=True)
class _Run:
    """What every phase of window training shares."""

    train_flights: tuple[Flight, ...]
    validation_flights: tuple[Flight, ...]
    config: TrainConfig
    scale: Any  # the per-state loss divisor, a torch tensor (12,)
    checkpoint_dir: Path | None
    progress: bool


@dataclass(frozen=True)
class _Phase:
    """One phase of window training: windows of ``length`` ticks every ``stride``, at rate ``lr``, until ``deadline``."""

    length: int
    stride: int
    lr: float
    deadline: float  # time.monotonic() value
    final: bool  # the last phase, whose best validation loss is the result's

    @property
    def label(self) -> str:
        return f"l={self.length}"


@dataclass
class _Best:
    """The best weights of a phase so far, and the counters that decide when it stops."""

    state: dict[str, Any]
    loss: float
    epoch: int = 0
    stale: int = 0
    backtracks: int = 0
    steps: int = 0  # optimiser steps since Adam's state was last (re)started: the warm-up's clock


def _fit_windows(net: Any, run: _Run, phase: _Phase, result: TrainResult) -> None:
    """One phase of window training; leaves the phase's best weights in ``net``."""
    import torch

    config = run.config
    rng = np.random.default_rng([config.seed, phase.length])
    tr = cut_windows(run.train_flights, phase.length, phase.stride)
    va = cut_windows(run.validation_flights, phase.length, max(phase.stride, phase.length // 4))
    train_data = (torch.tensor(tr.states, dtype=torch.float32), torch.tensor(tr.inputs, dtype=torch.float32))
    val_data = (torch.tensor(va.states, dtype=torch.float32), torch.tensor(va.inputs, dtype=torch.float32))
    opt = torch.optim.Adam(net.parameters(), lr=phase.lr)
    plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=max(1, config.patience // 3))

    def validate() -> float:
        with torch.no_grad():
            return float(_window_loss(net, *val_data, tr.dt, config.substeps, run.scale))

    best = _Best(copy.deepcopy(net.state_dict()), validate())
    if not math.isfinite(best.loss):
        best.loss = math.inf  # the starting weights diverge on these windows: any finite epoch is better
    result.history.append({"phase": phase.label, "epoch": 0, "validation": _finite_or_none(best.loss), "lr": phase.lr})
    stopped = "max_epochs"
    with Progress(max(config.max_epochs, 1), enabled=run.progress, min_interval_s=_REDRAW_S) as bar:
        for epoch in range(1, config.max_epochs + 1):

            def show(done: float, text: str, epoch: int = epoch) -> None:
                bar.update(epoch - 1 + done, f"{phase.label} epoch {epoch} {text} val(best) {best.loss:.5f}")

            train_loss = _train_epoch(net, opt, train_data, tr.dt, run, phase, rng, show, best)
            val = validate()
            plateau.step(val)
            result.history.append(
                {
                    "phase": phase.label,
                    "epoch": epoch,
                    "train": _finite_or_none(train_loss),
                    "validation": _finite_or_none(val),
                    "lr": opt.param_groups[0]["lr"],
                }
            )
            stop = _after_epoch(net, opt, run, phase, result, best, epoch, val)
            if stop:
                stopped = stop
                break
    net.load_state_dict(best.state)
    if phase.final:
        result.best_validation, result.best_epoch, result.stopped = best.loss, best.epoch, stopped
    result.history.append(
        {
            "phase": phase.label,
            "epoch": -1,
            "best_validation": _finite_or_none(best.loss),
            "best_epoch": best.epoch,
            "stopped": stopped,
        }
    )


def _train_epoch(
    net: Any,
    opt: Any,
    data: tuple[Any, Any],
    dt: float,
    run: _Run,
    phase: _Phase,
    rng: np.random.Generator,
    show: Callable[[float, str], None],
    best: _Best,
) -> float:
    """One pass over the training windows in a seeded order (stopped early at the deadline); the mean batch loss.

    The first ``lr_warmup_batches`` steps since Adam's state was (re)started run at k / n of the rate."""
    import torch

    config = run.config
    states, inputs = data
    batch_size = config.batch_size if phase.final else max(config.batch_size, 256)
    n_batches = max(1, math.ceil(len(states) / batch_size))
    perm = torch.from_numpy(rng.permutation(len(states)))
    total = 0.0
    b = 0
    for b in range(n_batches):
        idx = perm[b * batch_size : (b + 1) * batch_size]
        loss = _window_loss(net, states[idx], inputs[idx], dt, config.substeps, run.scale)
        reg = sum(torch.sum(p * p) for p in net.parameters())
        opt.zero_grad()
        (loss + config.weight_decay * reg).backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
        best.steps += 1
        _warmed_step(opt, best.steps / config.lr_warmup_batches if best.steps < config.lr_warmup_batches else 1.0)
        total += float(loss.detach())
        show((b + 1) / n_batches, f"batch {b + 1}/{n_batches} loss {total / (b + 1):.5f}")
        if time.monotonic() > phase.deadline:
            break
    return total / (b + 1)


def _warmed_step(opt: Any, factor: float) -> None:
    """``opt.step()`` at ``factor`` times each group's rate, which stays as the plateau schedule set it."""
    if factor >= 1.0:
        opt.step()
        return
    rates = [group["lr"] for group in opt.param_groups]
    for group, lr in zip(opt.param_groups, rates):
        group["lr"] = lr * factor
    opt.step()
    for group, lr in zip(opt.param_groups, rates):
        group["lr"] = lr


def _after_epoch(
    net: Any, opt: Any, run: _Run, phase: _Phase, result: TrainResult, best: _Best, epoch: int, val: float
) -> str | None:
    """Keep, undo or checkpoint the epoch just trained; why the phase stops now, or None to go on."""
    config = run.config
    if not math.isfinite(val) or val > config.backtrack_factor * best.loss:
        # A diverging epoch (long rollouts are sharp): undo it and halve the rate, rather than
        # keep training from a blown-up network. Stops when the rate has been halved too often.
        net.load_state_dict(best.state)
        for group in opt.param_groups:
            group["lr"] *= 0.5
        opt.state.clear()
        best.steps = 0  # a fresh Adam state: warm up again
        best.backtracks += 1
        result.history[-1]["backtracked"] = True
        if best.backtracks > config.max_backtracks:
            return f"diverged {best.backtracks} times; kept the best weights"
        best.stale += 1
        return "time budget" if time.monotonic() > phase.deadline else None
    if val < best.loss * (1 - 1e-3):
        best.loss, best.epoch, best.stale = val, epoch, 0
        best.state = copy.deepcopy(net.state_dict())
    else:
        best.stale += 1
    if run.checkpoint_dir is not None:
        _save_checkpoint(net, opt, run, phase, result, best, epoch)
    if best.stale >= config.patience:
        return f"early stop: no validation improvement in {config.patience} epochs"
    return "time budget" if time.monotonic() > phase.deadline else None


def _save_checkpoint(
    net: Any, opt: Any, run: _Run, phase: _Phase, result: TrainResult, best: _Best, epoch: int
) -> None:
    """The phase's current and best weights, the optimiser and the history, overwritten after every epoch."""
    import torch

    assert run.checkpoint_dir is not None
    run.checkpoint_dir.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "phase": phase.label,
            "epoch": epoch,
            "model": net.state_dict(),
            "best_model": best.state,
            "optimizer": opt.state_dict(),
            "history": result.history,
            "config": run.config.to_json(),
        },
        run.checkpoint_dir / "checkpoint.pt",
    )


def _initial_network(config: TrainConfig, model_config: ModelConfig) -> Any:
    """The network of ``config.init``, which must have the structure and sizes being trained."""
    from nnmpc_controller.learning.artifact import load_network

    net = load_network(config.init)
    got = (net.config.structure, tuple(net.config.hidden))
    if got != (model_config.structure, tuple(model_config.hidden)):
        raise ConfigError(
            f"--init {config.init}: a {got[0]} network with hidden {list(got[1])}, "
            f"but training {model_config.structure} with hidden {list(model_config.hidden)}"
        )
    if net.config.rigid_body != model_config.rigid_body:
        raise ConfigError(f"--init {config.init}: its rigid body is not that of the flights' vehicle")
    return net


def flights_vehicle(flights: Sequence[Flight], expected: Vehicle | None = None) -> tuple[dict[str, str], str]:
    """The one vehicle (name, hash, source) and plant the flights were flown with, from their bags' metadata.

    A bag without the record was flown before vehicles existed: the paper's vehicle on the builtin plant.

    Raises:
        DatasetError: flights of two vehicles or plants (naming a bag of each), or not ``expected``.
    """
    from nnmpc_controller.learning.artifact import vehicle_identity

    paper = vehicle_identity(load_vehicle(DEFAULT_VEHICLE))
    seen: dict[tuple[str, str], str] = {}
    ident: dict[str, str] = paper
    for f in flights:
        meta = f.meta
        entry = (
            {"name": meta["vehicle_name"], "hash": meta["vehicle_hash"], "source": meta.get("vehicle", "")}
            if "vehicle_hash" in meta
            else paper
        )
        key = (entry["hash"], meta.get("plant", "builtin"))
        seen.setdefault(key, f.name)
        ident = entry
    if len(seen) > 1:
        (k1, b1), (k2, b2) = list(seen.items())[:2]
        raise DatasetError(
            f"the bags fly more than one vehicle or plant: {b1} (vehicle hash {k1[0][:12]}, plant {k1[1]}) and "
            f"{b2} (vehicle hash {k2[0][:12]}, plant {k2[1]}); a model learns one"
        )
    if expected is not None and expected.content_hash() != ident["hash"]:
        raise DatasetError(
            f"--vehicle {expected.name!r} (hash {expected.content_hash()[:12]}): the bags were flown with vehicle "
            f"{ident['name']!r} (hash {ident['hash'][:12]})"
        )
    return ident, next(iter(seen))[1]


def _input_lag(flights: Sequence[Flight], plant: str, expected: Vehicle | None) -> float:
    """The motor time constant the flights' inputs go through (:mod:`~nnmpc_controller.learning.motor_lag`):
    the vehicle file's on a plant whose rotors lag, 0 on one without motor dynamics (the builtin). The flights
    are one vehicle's (:func:`flights_vehicle` checked them, and ``expected`` against them)."""
    from nnmpc_controller.flight import flight_vehicle
    from nnmpc_controller.learning.motor_lag import MOTOR_LAG_PLANTS

    if plant not in MOTOR_LAG_PLANTS:
        return 0.0
    record = expected if expected is not None else flight_vehicle(flights[0])
    return float(record.motor_time_constant)


def _init_split(init: str, vehicle: dict[str, str], plant: str, lag_s: float) -> dict[str, str]:
    """The split of the model ``--init`` fine-tunes, as {arrays-only flight hash: role}, after checking that it
    learned the flights' vehicle and plant with the same input lag (a model of another one is no start)."""
    from nnmpc_controller.learning.artifact import load_artifact

    start = load_artifact(init)
    mine = start.vehicle
    if (mine["hash"], str(start.meta.get("plant", "builtin"))) != (vehicle["hash"], plant):
        raise DatasetError(
            f"--init {init}: learned vehicle {mine['name']!r} (hash {mine['hash'][:12]}) on plant "
            f"{start.meta.get('plant', 'builtin')}, but the bags fly {vehicle['name']!r} (hash {vehicle['hash'][:12]}) "
            f"on plant {plant}"
        )
    if not math.isclose(start.input_lag_s, lag_s, abs_tol=1e-12):
        raise DatasetError(
            f"--init {init}: its inputs went through a motor lag of {start.input_lag_s} s, these flights' through "
            f"{lag_s} s"
        )
    data = start.meta.get("data", {})
    by_role = start.split_hashes()
    # a model from before split_sha256: each name needs a hash of its own (two bags of one file name share one)
    shared = "split_sha256" not in data and len(data.get("per_flight_sha256", {})) != data.get("n_flights")
    for role, hashes in by_role.items():
        for name, sha in zip(data.get("split", {}).get(role, []), hashes):
            if sha is None or shared:
                raise DatasetError(
                    f"--init {init}: model.json does not tell which data flight {name} was ({Path(name).name} has "
                    "no hash of its own in data.per_flight_sha256), so its split cannot be kept"
                )
    return {sha: role for role, hashes in by_role.items() for sha in hashes if sha is not None}


def _data_record(flights: Sequence[Flight], split: Split, split_seed: int, lag_s: float) -> dict[str, Any]:
    """model.json's ``data``: which flights, their split (by name and by arrays' hash) and the input lag."""
    from nnmpc_controller.learning.dataset import fingerprint, usable_ticks

    arrays = {f.name: fingerprint([f], names=False) for f in flights}  # each flight's arrays only, hashed once
    return {
        "fingerprint_sha256": fingerprint(flights),
        "n_flights": len(flights),
        "n_ticks": int(sum(usable_ticks(f) for f in flights)),
        "split": split.names(),
        "split_seed": split_seed,
        "per_flight_sha256": {Path(name).name: sha for name, sha in arrays.items()},
        # each role's flights by their arrays' hash: what a fine-tuning run (--init) keeps in its role
        "split_sha256": {
            role: [arrays[f.name] for f in getattr(split, role)] for role in ("train", "validation", "test")
        },
        # the model's input is each tick's mean thrust through this motor lag (learning.motor_lag); 0: the command
        "input_motor_lag_s": lag_s,
    }


def evaluate_on_test(out: Path, split: Split, progress: bool) -> None:
    """The test flights' open-loop errors, stored in the artifact's metrics."""
    from nnmpc_controller.learning.evaluation import eval_model

    if not split.test:
        print(
            "nnmpc train: no test flight (none of the starting model's given, too few new): not evaluated",
            file=sys.stderr,
        )
        return
    ev = eval_model(out, [Path(f.name) for f in split.test], out / "eval", store_in_artifact=True)
    if progress:
        pos = ev.metrics["errors"]
        print(
            "nnmpc train: test flights, 1 s open-loop position error: "
            f"neural {pos['neural']['position']['1']['mean']:.4f} m, nominal {pos['nominal']['position']['1']['mean']:.4f} m "
            f"(ratio {ev.metrics.get('position_error_1s_ratio_nominal_over_neural', float('nan')):.1f}x)",
            file=sys.stderr,
        )


@dataclass(frozen=True)
class TrainingData:
    """The flights of a training run, split by flight: what :func:`train_artifact` and a sweep's trials share."""

    flights: tuple[Flight, ...]  # as recorded
    raw: Split  # the split of the recorded flights (model.json's record)
    split: Split  # the same flights with the input lag applied: what the network trains, validates and tests on
    split_seed: int
    vehicle: dict[str, str]
    plant: str
    lag_s: float

    def describe(self) -> str:
        from nnmpc_controller.learning.dataset import usable_ticks

        return (
            f"{len(self.flights)} flights ({sum(usable_ticks(f) for f in self.flights)} ticks): "
            f"{len(self.split.train)} train, {len(self.split.validation)} validation, {len(self.split.test)} test"
        )


def training_data(
    sources: Sequence[Path | str],
    *,
    init: str = "",
    split_seed: int = 0,
    keep_split: bool = True,
    expected: Vehicle | None = None,
) -> TrainingData:
    """Bags -> flights -> their split by flight (a fine-tuning run's, ``init``, keeps its model's unless
    ``keep_split`` is false) with the vehicle's input lag applied. ``expected`` must be the bags' vehicle."""
    from nnmpc_controller.learning.dataset import bag_paths, load_flights, split_by_flight, split_keeping
    from nnmpc_controller.learning.motor_lag import lagged_flight

    flights = load_flights(bag_paths(sources))
    vehicle, plant = flights_vehicle(flights, expected)
    lag_s = _input_lag(flights, plant, expected)
    # fine-tuning keeps the starting model's split, so its training flights stay out of validation and test
    roles = _init_split(init, vehicle, plant, lag_s) if init else None
    raw = (
        split_keeping(flights, roles, seed=split_seed)
        if roles is not None and keep_split
        else split_by_flight(flights, seed=split_seed)
    )
    split = Split(*(tuple(lagged_flight(f, lag_s) for f in part) for part in (raw.train, raw.validation, raw.test)))
    return TrainingData(tuple(flights), raw, split, split_seed, vehicle, plant, lag_s)


def write_artifact(out: Path, data: TrainingData, config: TrainConfig, result: TrainResult) -> Path:
    """The model folder of a finished training run: weights, model.json (settings, data record, history)."""
    from nnmpc_controller.learning.artifact import save_artifact

    training = {
        **config.to_json(),
        "seconds": round(result.seconds, 1),
        "stopped": result.stopped,
        "best_epoch": result.best_epoch,
        "best_validation_loss": _finite_or_none(result.best_validation),
        "loss_scale": list(result.loss_scale),
    }
    return save_artifact(
        out,
        result.net,
        dt=data.split.train[0].dt,
        substeps=config.substeps,
        data=_data_record(data.flights, data.raw, data.split_seed, data.lag_s),
        training=training,
        history=result.history,
        vehicle=data.vehicle,
        plant=data.plant,
    )


def train_artifact(
    sources: Sequence[Path | str],
    out: Path | str,
    config: TrainConfig = TrainConfig(),
    *,
    split_seed: int = 0,
    keep_split: bool = True,
    progress: bool = True,
    evaluate: bool = True,
    expected: Vehicle | None = None,
) -> tuple[Path, TrainResult]:
    """Bags -> split by flight -> :func:`train` -> artifact at ``out``, evaluated on the test flights.

    Fine-tuning (``config.init``) keeps the starting model's split (:func:`split_keeping`) unless ``keep_split``
    is false, which draws it again over all the flights (how the shipped models were fine-tuned).

    The test flights' open-loop errors (``model_eval``) are stored in the
    artifact's metrics; checkpoints go to ``out/checkpoints``. The artifact records the vehicle and plant the
    bags were flown with (:func:`flights_vehicle`); ``expected`` (``--vehicle``) must be that vehicle.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out}: exists and is not a folder")
    data = training_data(sources, init=config.init, split_seed=split_seed, keep_split=keep_split, expected=expected)
    if progress:
        print(
            f"nnmpc train: {data.describe()}; {config.structure}, window l = {config.window}",
            file=sys.stderr,
        )
    result = train(
        data.split.train, data.split.validation, config, checkpoint_dir=out / "checkpoints", progress=progress
    )
    write_artifact(out, data, config, result)
    if evaluate:
        evaluate_on_test(out, data.split, progress)
    return out, result
