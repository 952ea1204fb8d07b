"""``nnmpc bag info BAG [--json]``: what a flight bag holds, per topic with its rate and offered QoS.

The reading is :func:`nnmpc_controller.bags.info.read_bag_info`, the same as ``ros2 bag info``'s; this
prints more: the rate of each topic (messages per second of log time, which is simulated time in this
project's bags), the QoS its publishers offered (as the recorder stored it per channel), whether the
file was finished, and the ``nnmpc_flight`` metadata (vehicle, its hash, plant, rate). ``--json`` prints
the same as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys

from nnmpc_controller.bags.info import BagInfo, TopicInfo, read_bag_info
from nnmpc_controller.bags.recorder import OfferedQos
from nnmpc_controller.errors import BagReadError

__all__ = ["add_parser", "format_info", "qos_text", "run"]


def qos_text(topic: TopicInfo) -> str:
    """``reliable, transient_local, keep_last 1000`` per publisher (``;`` between them), ``-`` when none was stored.

    DDS discovery does not tell a publisher's history and depth: a recorder that learnt the QoS from the
    graph stores them as ``unknown``, printed ``history unknown``.
    """
    if not topic.offered_qos:
        return "-"

    def history(q: OfferedQos) -> str:
        return f"keep_last {q.depth}" if q.history == "keep_last" else f"history {q.history}"

    return "; ".join(f"{q.reliability}, {q.durability}, {history(q)}" for q in topic.offered_qos)


def format_info(info: BagInfo) -> str:
    """The text of ``nnmpc bag info``: the bag, the flight, the span, then a table of the topics."""
    span = "empty" if info.start_ns is None else f"{info.start_ns * 1e-9:.3f} s to {(info.end_ns or 0) * 1e-9:.3f} s"
    flight = " ".join(f"{k}={v}" for k, v in sorted(info.flight.items())) or "(no nnmpc_flight metadata)"
    lines = [
        f"bag:       {info.path} ({info.size_bytes} bytes, {info.storage_id}, "
        f"{'finished' if info.finished else 'not finished: read up to its last complete chunk'})",
        f"flight:    {flight}",
        f"duration:  {info.duration_ns * 1e-9:.3f} s (log time {span})",
        f"messages:  {info.message_count}",
        "",
    ]
    name_w = max([len("topic"), *(len(t.name) for t in info.topics)])
    type_w = max([len("type"), *(len(t.type) for t in info.topics)])
    lines.append(f"{'topic':<{name_w}}  {'type':<{type_w}}  {'count':>7}  {'rate [Hz]':>9}  offered QoS")
    for t in info.topics:
        rate = "-" if t.rate_hz is None else f"{t.rate_hz:.3f}"
        lines.append(f"{t.name:<{name_w}}  {t.type:<{type_w}}  {t.count:>7}  {rate:>9}  {qos_text(t)}")
    return "\n".join(lines) + "\n"


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``bag`` with its verb ``info``."""
    p = subparsers.add_parser(
        "bag",
        help="describe a bag: topics, counts, rates, QoS, the flight's metadata",
        description="Bag tools. 'info': what a bag holds (the same reading as 'ros2 bag info', with more).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  nnmpc bag info bags/demo.mcap\n  nnmpc bag info bags/demo.mcap --json",
    )
    sub = p.add_subparsers(dest="bag_command", required=True, metavar="VERB")
    info = sub.add_parser("info", help="topics with type, count, rate [Hz] and offered QoS; duration; metadata")
    info.add_argument("bag", metavar="BAG", help="an .mcap file")
    info.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    info.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Describe the bag. 0 done, 1 a missing or unreadable bag."""
    try:
        info = read_bag_info(args.bag)
    except BagReadError as exc:
        print(f"nnmpc bag info: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(info.to_json(), indent=2) if args.json else format_info(info), end="\n" if args.json else "")
    return 0
