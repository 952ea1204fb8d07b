"""``nnmpc layout [--vehicle NAME|PATH] [--out FILE]``: the Foxglove layout of the live view and the bags.

The layout is :func:`nnmpc_controller.viz.layout.layout_json` (two tabs: the 3D scene with position, reference
and tracking error; the rotor inputs within the vehicle's limits, tick time, fallback level and diagnostics).
Import it in Foxglove with Layouts -> Import from file. ``docs/foxglove/nnmpc.json`` is this command's output
for the paper vehicle.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nnmpc_controller.tools.cli.defaults import add_vehicle_options

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``layout``."""
    p = subparsers.add_parser(
        "layout",
        help="write the Foxglove layout for the live view and the flight bags",
        description="Print (or write) the Foxglove layout: 3D scene, position against reference, tracking error, "
        "rotor inputs within the vehicle's limits, tick time, fallback level and diagnostics.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc layout --out docs/foxglove/nnmpc.json\n  nnmpc layout --vehicle hummingbird > hb.json",
    )
    add_vehicle_options(p)
    p.add_argument("--out", default="", metavar="FILE", help="write the layout to FILE (default: print it)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Print or write the layout. 0 done, 1 the file cannot be written, 2 a vehicle that cannot be used."""
    from nnmpc_controller.viz.layout import layout_json
    from quad_common.errors import VehicleError

    try:
        text = layout_json(args.vehicle)
    except VehicleError as exc:
        print(f"nnmpc layout: --vehicle: {exc}", file=sys.stderr)
        return 2
    if not args.out:
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        print(f"nnmpc layout: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"nnmpc layout: {out} (vehicle {args.vehicle})")
    return 0
