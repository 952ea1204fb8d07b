"""``nnmpc train``: train a neural ODE on recorded flights and write a model folder."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from nnmpc_controller.learning.neural_ode import STRUCTURES
from nnmpc_controller.learning.training import TrainConfig, train_artifact
from nnmpc_controller.tools.cli.defaults import (
    add_execution_options,
    execution_from,
    field_default,
    kwarg_default,
    number,
    numbers,
)
from quad_common.errors import VehicleError
from quad_common.vehicle import load_vehicle

__all__ = ["add_parser", "run"]

# option dest -> the TrainConfig field it fills, where the names differ
FIELDS = {"lr": "learning_rate"}
# the options that fill TrainConfig: with --sweep the file sets them all
TRAINING_OPTIONS = (
    "structure",
    "hidden",
    "window",
    "stride",
    "substeps",
    "curriculum",
    "batch_size",
    "lr",
    "weight_decay",
    "warm_start_steps",
    "max_epochs",
    "patience",
    "max_minutes",
    "seed",
    "threads",
    "init",
    "lr_warmup_batches",
)


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``train``; its defaults are :class:`TrainConfig`'s (``--split-seed``: :func:`train_artifact`'s)."""
    p = subparsers.add_parser(
        "train",
        help="train a neural ODE model on recorded flights and write a model folder",
        description="Split the flights into train/validation/test by flight, train (makima warm start, window loss of eq. 32), "
        "evaluate on the test flights, and write weights.pt + model.json to --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc train --data bags/train --out models/mine --window 51 --structure graybox\n"
            "  nnmpc train --data bags/train --out models/l151 --window 151 --max-minutes 14\n"
            "  nnmpc train --data bags/train --out models/sweep --sweep docs/sweep_example.yaml --workers 2"
        ),
    )

    def d(name: str) -> Any:
        return field_default(TrainConfig, FIELDS.get(name, name))

    def add(flag: str, kind: type, help_text: str | None = None) -> None:
        """An option filling the TrainConfig field of its name; ``{}`` in the help is its default."""
        default = d(flag.removeprefix("--").replace("-", "_"))
        p.add_argument(
            flag, type=kind, default=default, help=None if help_text is None else help_text.format(number(default))
        )

    p.add_argument("--data", nargs="+", required=True, metavar="BAG_OR_DIR", help="bags, or folders of bags")
    p.add_argument("--out", required=True, metavar="MODEL_DIR")
    p.add_argument(
        "--structure",
        default=d("structure"),
        choices=tuple(STRUCTURES),
        help=f"model structure (default {d('structure')})",
    )
    p.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=list(d("hidden")),
        metavar="N",
        help=f"hidden layer sizes (default: the paper's {numbers(d('hidden'))})",
    )
    add("--window", int, "sample length l in ticks (default {})")
    add("--stride", int, "ticks between window starts (default {})")
    add("--substeps", int, "RK4 steps per tick (default {})")
    p.add_argument(
        "--curriculum",
        type=int,
        nargs="*",
        default=list(d("curriculum")),
        metavar="L",
        help=f"shorter windows trained first (default {numbers(d('curriculum'))})",
    )
    add("--batch-size", int)
    add("--lr", float, "Adam learning rate (default {})")
    add("--weight-decay", float, "lambda of eq. (32) (default {})")
    add("--warm-start-steps", int, "derivative-matching steps (default {})")
    add("--max-epochs", int)
    add("--patience", int, "epochs without validation improvement before stopping")
    add("--max-minutes", float, "time budget (default {})")
    add("--seed", int)
    p.add_argument(
        "--split-seed",
        type=int,
        default=kwarg_default(train_artifact, "split_seed"),
        help="seed of the split by flight",
    )
    add("--threads", int, "torch CPU threads (default {})")
    add("--lr-warmup-batches", int, "batches over which each phase's rate ramps up from 0 (default {}; fine-tuning)")
    _add_init(p)
    _add_vehicle(p)
    _add_sweep(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run, training_defaults={dest: p.get_default(dest) for dest in TRAINING_OPTIONS})
    return p


def _add_init(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--init",
        metavar="MODEL_DIR",
        help="fine-tune: start from this model's weights and normalisation, keeping its split by flight (no warm "
        "start; use with --curriculum and no lengths to train only the final window)",
    )
    p.add_argument(
        "--resplit",
        action="store_true",
        default=not kwarg_default(train_artifact, "keep_split"),
        help="with --init, draw the split again over all the flights, as before 2026-12-24 (the shipped models "
        "were fine-tuned so; its validation then holds flights the starting model trained on)",
    )


def _add_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sweep",
        metavar="FILE",
        help="train a grid of settings (YAML or JSON: base and grid, every TrainConfig field) as trials, serially or "
        "on Ray Tune (--workers, --ray-address), and keep the best on the validation flights in OUT/best; the "
        "trials' settings come from FILE only",
    )
    add_execution_options(p, "trials of --sweep")


def _add_vehicle(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicle",
        default="",
        metavar="NAME|PATH",
        help="the vehicle the bags must have flown (default: whatever their metadata records; the paper's for "
        "older bags); the model records it",
    )


def run(args: argparse.Namespace) -> int:
    """Train and write the model folder. 0 done, 1 failed, 2 bad options, 130 interrupted."""
    if args.sweep:
        return run_sweep_command(args)
    if args.workers != 1 or args.ray_address:
        print(
            "nnmpc train: --workers and --ray-address run the trials of --sweep; one model trains in this process "
            "(--threads sets its CPUs)",
            file=sys.stderr,
        )
        return 2
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.learning.artifact import ModelArtifactError
    from nnmpc_controller.learning.dataset import DatasetError

    try:
        config = _train_config(args)
        expected = load_vehicle(args.vehicle) if args.vehicle else None
        out, result = train_artifact(
            args.data,
            Path(args.out),
            config,
            split_seed=args.split_seed,
            keep_split=not args.resplit,
            progress=not args.quiet,
            expected=expected,
        )
    except VehicleError as exc:
        print(f"nnmpc train: --vehicle: {exc}", file=sys.stderr)
        return 2
    except (ValueError, DatasetError, BagReadError, ModelArtifactError, OSError) as exc:
        print(f"nnmpc train: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            f"\nnnmpc train: interrupted; the last checkpoint is in {Path(args.out) / 'checkpoints'}", file=sys.stderr
        )
        return 130
    print(
        f"nnmpc train: {result.stopped}; best validation loss {result.best_validation:.5f} "
        f"in {result.seconds / 60:.1f} min -> {out}",
        file=sys.stderr,
    )
    return 0


def _train_config(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig that :data:`TRAINING_OPTIONS` fill (lists as tuples, no ``--init`` as "")."""

    def value(dest: str) -> Any:
        v = getattr(args, dest)
        if dest == "init":
            return str(v) if v else ""
        return tuple(v) if isinstance(v, list) else v

    return TrainConfig(**{FIELDS.get(dest, dest): value(dest) for dest in TRAINING_OPTIONS})


def run_sweep_command(args: argparse.Namespace) -> int:
    """``--sweep FILE``: every trial, the best in OUT/best. 0 done, 1 failed (a trial, the data), 2 bad
    options or file, 130 interrupted."""
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.execution import JobsFailed
    from nnmpc_controller.learning.artifact import ModelArtifactError
    from nnmpc_controller.learning.dataset import DatasetError
    from nnmpc_controller.learning.sweep import METRIC, load_sweep, run_sweep
    from quad_common.errors import ConfigError

    # Explicit: a command started in the background by a shell inherits SIGINT as ignored, and Python then
    # installs no handler of its own; Ctrl-C (a kill -INT) must still stop the sweep and its Ray workers.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    given = [f"--{d.replace('_', '-')}" for d, v in args.training_defaults.items() if getattr(args, d) != v]
    if given:
        print(f"nnmpc train: --sweep: {', '.join(given)}: set it in the sweep file's base (or grid)", file=sys.stderr)
        return 2
    try:
        spec = load_sweep(args.sweep)
        expected = load_vehicle(args.vehicle) if args.vehicle else None
        report = run_sweep(
            args.data,
            Path(args.out),
            spec,
            execution_from(args),
            split_seed=args.split_seed,
            keep_split=not args.resplit,
            progress=not args.quiet,
            expected=expected,
        )
    except (ConfigError, VehicleError) as exc:
        print(f"nnmpc train: {exc}", file=sys.stderr)
        return 2
    except JobsFailed as exc:
        print(f"nnmpc train --sweep: FAILED: {exc}\n(the rest is in {Path(args.out) / 'sweep.json'})", file=sys.stderr)
        return 1
    except (ValueError, DatasetError, BagReadError, ModelArtifactError, OSError) as exc:
        print(f"nnmpc train --sweep: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            f"\nnnmpc train --sweep: interrupted; finished trials are in {Path(args.out) / 'trials'}", file=sys.stderr
        )
        return 130
    best = report["best"]
    if best is None:
        print(
            f"nnmpc train --sweep: no trial gave a finite {METRIC}; see {Path(args.out) / 'sweep.json'}",
            file=sys.stderr,
        )
        return 1
    print(
        f"nnmpc train --sweep: {len(report['trials'])} trials; best: trial {best['trial']} ({best['name']}), "
        f"{METRIC} {best[METRIC]:.4f} -> {Path(args.out) / 'best'}",
        file=sys.stderr,
    )
    return 0
