"""``nnmpc collect``: excitation flights for training, each recorded to its own bag."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from nnmpc_controller.learning.collect import DITHER_SHARE, CollectSpec, collect
from nnmpc_controller.tools.cli.defaults import (
    add_execution_options,
    add_vehicle_options,
    execution_from,
    field_default,
    number,
    numbers,
)
from quad_common.errors import ConfigError

__all__ = ["add_parser", "run"]

_USAGE = frozenset({"vehicle", "plant", "rate_hz", "workers", "ray_address"})  # settings whose refusal exits 2

# option -> the CollectSpec field it fills (where the names differ; --no-aero negates aerodynamics)
FIELDS = {"dither": "dither_std"}


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``collect``; its defaults are :class:`CollectSpec`'s."""
    p = subparsers.add_parser(
        "collect",
        help="record excitation flights (baseline controller, random trajectories, input dither) for training",
        description="Fly seeded excitation flights through the graph, each recorded to DIR/excite_SEED.mcap.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc collect --out bags/train --flights 24 --seed 0\n  nnmpc collect --out /tmp/few --flights 2 --duration 20\n"
            "  nnmpc collect --out bags/train_nnmpc --flights 12 --seed 200 --controller nnmpc --v-max 10 14 --a-max 5 8 \\\n"
            "      --f-max 0.25 --xy-span 10 --z-center 14 --z-amplitude 12     # flown by the NNMPC, near its envelope"
        ),
    )

    def d(name: str) -> Any:
        return field_default(CollectSpec, name)

    def add_number(flag: str, kind: type, help_text: str) -> None:
        """An option filling the CollectSpec field of its name (or FIELDS'); the help ends in its default."""
        dest = flag.removeprefix("--").replace("-", "_")
        default = d(FIELDS.get(dest, dest))
        p.add_argument(flag, type=kind, default=default, help=f"{help_text} (default {number(default)})")

    p.add_argument("--out", required=True, metavar="DIR", help="folder for the bags")
    add_number("--flights", int, "number of flights")
    add_number("--seed", int, "first seed; flight i uses seed + i")
    add_number("--duration", float, "simulated seconds per flight")
    p.add_argument(
        "--dither",
        type=float,
        default=d("dither_std"),
        help="std of the rotor-input dither, in the vehicle's input units (default: "
        f"{number(DITHER_SHARE * 100)} %% of its input span, {number(DITHER_SHARE * 9.0)} for the paper's 0..9)",
    )
    p.add_argument(
        "--v-max",
        type=float,
        nargs=2,
        default=d("v_max"),
        metavar=("LOW", "HIGH"),
        help=f"speed bound drawn per flight (default {numbers(d('v_max'))} m/s; flights peak at about half of it)",
    )
    p.add_argument(
        "--a-max",
        type=float,
        nargs=2,
        default=d("a_max"),
        metavar=("LOW", "HIGH"),
        help=f"acceleration bound drawn per flight (default {numbers(d('a_max'))} m/s^2)",
    )
    add_number("--yaw-amplitude", float, "yaw excitation bound [rad]")
    add_number("--f-max", float, "highest harmonic of the trajectories [Hz]")
    add_number("--xy-span", float, "horizontal amplitude bound [m]")
    add_number("--z-center", float, "centre height of the trajectories [m]")
    add_number("--z-amplitude", float, "height amplitude bound [m]")
    p.add_argument(
        "--controller",
        default=d("controller"),
        help=f"who flies the excitation (default {d('controller')}, the baseline)",
    )
    p.add_argument(
        "--model", default=d("model"), help="model folder for --controller nnmpc (default: the shipped model)"
    )
    p.add_argument(
        "--no-aero", action="store_true", default=not d("aerodynamics"), help="fly without the aerodynamic terms"
    )
    p.add_argument(
        "--separate-processes",
        action="store_true",
        default=not d("compose"),
        help="fly each flight with a process per node, as nnmpc fly does (default: the nodes composed in one "
        "process, nnmpc fly --compose: the same bags, about 1.5x less CPU)",
    )
    add_vehicle_options(p, plant=d("plant"), rate_hz=d("rate_hz"))
    add_execution_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Collect; print the ticks and peak speed. 0 done, 1 failed, 130 interrupted."""
    from nnmpc_controller.bags.reader import BagReadError
    from nnmpc_controller.errors import FlightSpecError
    from nnmpc_controller.execution import JobsFailed
    from nnmpc_controller.tools.launcher import FlightError

    try:
        spec = CollectSpec(
            out=Path(args.out),
            flights=args.flights,
            seed=args.seed,
            duration=args.duration,
            dither_std=args.dither,
            v_max=tuple(args.v_max),
            a_max=tuple(args.a_max),
            yaw_amplitude=args.yaw_amplitude,
            f_max=args.f_max,
            xy_span=args.xy_span,
            z_center=args.z_center,
            z_amplitude=args.z_amplitude,
            controller=args.controller,
            model=args.model,
            aerodynamics=not args.no_aero,
            vehicle=args.vehicle,
            plant=args.plant,
            rate_hz=args.rate_hz,
            compose=not args.separate_processes,
        )
        flights = collect(spec, progress=not args.quiet, execution=execution_from(args))
    except ConfigError as exc:
        # A vehicle, plant or rate that cannot be flown is a usage error (2), as for nnmpc fly; the other
        # settings keep their status 1.
        print(f"nnmpc collect: {'' if exc.field in _USAGE else 'FAILED: '}{exc}", file=sys.stderr)
        return 2 if exc.field in _USAGE else 1
    except FlightSpecError as exc:
        print(f"nnmpc collect: {exc}", file=sys.stderr)
        return 2
    except JobsFailed as exc:
        print(f"nnmpc collect: FAILED: {exc}\n(the other flights' bags are complete)", file=sys.stderr)
        return 1
    except (ValueError, FlightError, BagReadError, OSError) as exc:
        print(f"nnmpc collect: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc collect: interrupted; the bags written so far are complete", file=sys.stderr)
        return 130
    ticks = sum(f["ticks"] for f in flights)
    peak = max(f["peak_speed_mps"] for f in flights)
    print(
        f"nnmpc collect: {len(flights)} flights, {ticks} ticks ({ticks / args.rate_hz / 60:.1f} min), peak speed {peak:.1f} m/s -> {args.out}",
        file=sys.stderr,
    )
    return 0
