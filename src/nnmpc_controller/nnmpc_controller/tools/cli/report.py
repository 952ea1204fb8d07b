"""``nnmpc report``: metrics, figures and a one-page report of one or more flight bags."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``report`` (no option with a default of its own)."""
    p = subparsers.add_parser(
        "report",
        help="metrics, figures and a one-page report of one or more flight bags",
        description="Read flight bags; write metrics.json, PNG figures and report.md. Several bags are compared side by side.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc report bags/demo.mcap --out bags/demo_report\n  nnmpc report bags/a.mcap bags/b.mcap --out out/compare",
    )
    p.add_argument("bags", nargs="+", metavar="BAG", help="MCAP flight bags")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--vehicle",
        default="",
        metavar="NAME|PATH",
        help="the vehicle whose limits and hover judge saturation and effort (default: the one each bag records; "
        "the paper's for bags without the record)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Write the report; print each flight's headline errors. 0 done, 1 unreadable bag."""
    from nnmpc_controller.analysis.report import write_report
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.flight import FlightRecordError
    from quad_common.errors import VehicleError
    from quad_common.vehicle import vehicle_params

    try:
        params = vehicle_params(args.vehicle) if args.vehicle else None
    except VehicleError as exc:
        print(f"nnmpc report: --vehicle: {exc}", file=sys.stderr)
        return 2
    try:
        result = write_report([Path(b) for b in args.bags], Path(args.out), progress=not args.quiet, params=params)
    except (BagReadError, FlightRecordError) as exc:
        print(f"nnmpc report: FAILED: {exc}", file=sys.stderr)
        return 1
    for name, m in result.metrics.items():
        print(
            f"  {name}: position RMSE {m['position_rmse_m']:.3f} m, after 5 s {m['position_rmse_after_5s_m']:.3f} m, "
            f"max {m['position_max_error_m']:.3f} m"
        )
    print(f"nnmpc report: {result.report} ({len(result.figures)} figures, metrics.json)")
    return 0
