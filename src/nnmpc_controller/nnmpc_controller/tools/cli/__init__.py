"""The ``nnmpc`` command: one entry point with a subcommand per job (DESIGN.md §8).

Each subcommand is one module of this package with ``add_parser(subparsers)``
and ``run(args) -> int`` (the exit status); the options' defaults come from the
dataclasses they fill (:mod:`nnmpc_controller.tools.cli.defaults`).
"""

from __future__ import annotations

import argparse

from nnmpc_controller.tools.cli import (
    bag,
    bench,
    collect,
    eval_model,
    experiment,
    fly,
    layout,
    recover,
    replay,
    report,
    train,
)
from nnmpc_controller.tools.cli.fly import flight_summary

__all__ = ["SUBCOMMANDS", "build_parser", "flight_summary", "main"]

SUBCOMMANDS = (fly, report, replay, recover, bag, layout, collect, train, eval_model, bench, experiment)

_EPILOG = (
    "examples:\n  nnmpc fly --trajectory rd1 --duration 30 --bag bags/rd1.mcap\n  nnmpc report bags/rd1.mcap --out bags/rd1_report\n"
    "  nnmpc bag info bags/rd1.mcap\n"
    "  nnmpc collect --out bags/train && nnmpc train --data bags/train --out models/mine\n  nnmpc bench"
)


def build_parser() -> argparse.ArgumentParser:
    """The ``nnmpc`` parser with every subcommand, in the order of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="nnmpc",
        description="Neural-ODE MPC flight stack for a simulated quadrotor (ROS 2 Jazzy).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in SUBCOMMANDS:
        command.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: the command line) and run the subcommand; its exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))
