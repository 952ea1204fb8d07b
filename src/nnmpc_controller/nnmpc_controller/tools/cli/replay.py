"""``nnmpc replay``: republish a bag's messages on their topics with the recorded timing."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nnmpc_controller.bags.reader import BagReadError
from nnmpc_controller.bags.replay import ReplaySpec, replay
from nnmpc_controller.tools.cli.defaults import field_default, number

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``replay``; its defaults are :class:`ReplaySpec`'s."""
    p = subparsers.add_parser(
        "replay",
        help="republish a bag's messages on their topics with the recorded timing",
        description="Republish a recorded flight (serialized, as recorded) paced by its log times.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "examples:\n  nnmpc replay bags/demo.mcap\n  nnmpc replay bags/demo.mcap --rate 5 --topics /quad/odom /quad/reference\n"
            "  nnmpc replay bags/demo.mcap --clock --loop   # drive /clock from the bag, forever\n"
            "  nnmpc replay bags/demo.mcap --strict        # fail if a topic's type is not installed (e.g. /tf)"
        ),
    )
    rate = field_default(ReplaySpec, "rate")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--rate", type=float, default=rate, help=f"playback speed factor (default {number(rate)})")
    p.add_argument(
        "--topics",
        nargs="+",
        default=list(field_default(ReplaySpec, "topics")),
        metavar="TOPIC",
        help="only these topics",
    )
    p.add_argument(
        "--loop",
        action="store_true",
        default=field_default(ReplaySpec, "loop"),
        help="start again at the end, until interrupted",
    )
    p.add_argument(
        "--clock",
        action="store_true",
        default=field_default(ReplaySpec, "clock"),
        help="publish /clock from the log times (the bag's own /clock is left out)",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        default=field_default(ReplaySpec, "strict"),
        help="a topic whose message type is not installed here is an error (default: left out, named once)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Replay the bag. 0 done, 1 unreadable bag or bad option, 130 interrupted."""
    try:
        spec = ReplaySpec(
            Path(args.bag),
            rate=args.rate,
            topics=tuple(args.topics),
            loop=args.loop,
            clock=args.clock,
            strict=args.strict,
        )
        sent = replay(spec, progress=not args.quiet)
    except (BagReadError, ValueError) as exc:
        print(f"nnmpc replay: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc replay: interrupted", file=sys.stderr)
        return 130
    print(f"nnmpc replay: sent {sent} messages from {args.bag}", file=sys.stderr)
    return 0
