"""``nnmpc recover``: rewrite the readable part of an unfinished bag as a finished one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``recover`` (no option with a default of its own)."""
    p = subparsers.add_parser(
        "recover",
        help="rewrite the readable part of an unfinished bag (a killed recorder's) as a finished one",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc recover bags/crashed.mcap --out bags/crashed.fixed.mcap",
    )
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, help="the finished MCAP to write")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Recover the bag; print the per-topic counts written. 0 done, 1 unreadable."""
    from nnmpc_controller.bags.reader import BagReadError, recover_bag

    try:
        counts = recover_bag(Path(args.bag), Path(args.out))
    except BagReadError as exc:
        print(f"nnmpc recover: FAILED: {exc}", file=sys.stderr)
        return 1
    summary = ", ".join(f"{t}={n}" for t, n in sorted(counts.items()))
    print(f"nnmpc recover: wrote {sum(counts.values())} messages to {args.out}: {summary}", file=sys.stderr)
    return 0
