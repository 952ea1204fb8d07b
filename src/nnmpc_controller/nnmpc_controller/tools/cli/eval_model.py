"""``nnmpc eval-model``: a model's open-loop prediction errors against the nominal and true models."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from nnmpc_controller.learning.evaluation import eval_model
from nnmpc_controller.tools.cli.defaults import kwarg_default
from quad_common.errors import VehicleError
from quad_common.vehicle import load_vehicle

__all__ = ["add_parser", "run"]

GROUPS = ("position", "attitude", "velocity", "rates")
MODELS = ("neural", "nominal", "true")


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``eval-model``; its defaults are :func:`eval_model`'s keyword arguments."""
    p = subparsers.add_parser(
        "eval-model",
        help="open-loop prediction errors of a model against the nominal and true models",
        description="Predict open loop from every recorded state under the recorded inputs; errors at 0.5, 1, 2, 3 s "
        "per state group; writes eval.json and figures.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc eval-model --data bags/test --out out/eval            # the shipped model\n"
        "  nnmpc eval-model --model models/mine --data bags/train/excite_0005.mcap --out out/eval",
    )
    stride = kwarg_default(eval_model, "stride")
    p.add_argument(
        "--model", default=None, metavar="MODEL_DIR", help="model folder (default: the shipped model of --vehicle)"
    )
    p.add_argument("--data", nargs="+", required=True, metavar="BAG_OR_DIR")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument(
        "--stride", type=int, default=stride, help=f"ticks between start states (default {stride}: every state)"
    )
    p.add_argument(
        "--store",
        action="store_true",
        default=kwarg_default(eval_model, "store_in_artifact"),
        help="also store the metrics in the model's model.json",
    )
    p.add_argument(
        "--vehicle",
        default="",
        metavar="NAME|PATH",
        help="the vehicle (default: the one the model records); its rigid body is the nominal model",
    )
    p.set_defaults(func=run)
    return p


def _print_table(m: dict[str, Any]) -> None:
    """The open-loop mean errors: one row per state group and model, one column per horizon."""
    horizons = m["horizons_s"]
    print(f"open-loop mean error on {m['errors']['neural']['n_starts']} start states, model {m['model_id']}")
    print(f"{'group':<10}{'model':<9}" + "".join(f"{f'{h:g} s':>11}" for h in horizons))
    for group in GROUPS:
        for name in (n for n in MODELS if n in m["errors"]):  # no "true" model on the RotorPy plant
            row = m["errors"][name][group]
            cells = [row[f"{h:g}"]["mean"] for h in horizons]
            print(
                f"{group:<10}{name:<9}"
                + "".join(f"{'n/a' if v is None else f'{v:.4g}':>11}" for v in cells)
                + f"  {row['unit']}"
            )
    ratio = m.get("position_error_1s_ratio_nominal_over_neural")
    if ratio is not None:
        print(f"1 s position error, nominal / neural: {ratio:.2f}x")


def run(args: argparse.Namespace) -> int:
    """Evaluate; print the error table. 0 done, 1 unreadable data or model."""
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.learning.artifact import ModelArtifactError
    from nnmpc_controller.learning.dataset import DatasetError

    try:
        vehicle = load_vehicle(args.vehicle) if args.vehicle else None
    except VehicleError as exc:
        print(f"nnmpc eval-model: --vehicle: {exc}", file=sys.stderr)
        return 2
    try:
        result = eval_model(
            args.model, args.data, Path(args.out), stride=args.stride, store_in_artifact=args.store, vehicle=vehicle
        )
    except (DatasetError, BagReadError, ModelArtifactError, OSError) as exc:
        print(f"nnmpc eval-model: FAILED: {exc}", file=sys.stderr)
        return 1
    m = result.metrics
    if m["bags_seen_in_training"]:
        print(
            f"nnmpc eval-model: WARNING: {len(m['bags_seen_in_training'])} bag(s) were used in training: "
            f"{', '.join(m['bags_seen_in_training'])}",
            file=sys.stderr,
        )
    _print_table(m)
    print(f"nnmpc eval-model: {result.json_path} and {len(result.figures)} figures", file=sys.stderr)
    return 0
