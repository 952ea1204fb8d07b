"""``ros2 topic list | info | echo | hz`` on rclpy, printing what ros2cli prints.

- ``list [-t] [-c] [--include-hidden-topics]``: one name per line, ``-t`` adds ``[type]``.
- ``info TOPIC [-v]``: type and endpoint counts; ``-v`` each endpoint's node, type hash, GID and QoS
  (rclpy's ``TopicEndpointInfo`` text, which is what ros2cli prints). Unknown topic: "Unknown topic '/x'".
- ``echo TOPIC [--once] [--timeout S] [--field a.b]``: each message as YAML then ``---``. The QoS
  follows the publishers as ros2cli's does: reliable if all of them are, transient local if all of them
  are (so a latched topic such as ``/quad/reference`` echoes its last sample), else best effort/volatile.
- ``hz TOPIC [--window N] [--duration S]``: ros2cli's "average rate" block once a second, on the wall
  clock, from each message's reception time as the middleware stamps it (ros2cli reads the clock in its
  callback, which a busy CPU delays); ``--duration`` (not in ros2cli) stops S s after the first message
  with a last block, for scripts.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
import time
from collections import deque
from typing import Any

from nnmpc_controller.errors import Ros2CliError
from nnmpc_controller.tools.ros2cli_compat.graph import Graph
from nnmpc_controller.tools.ros2cli_compat.message_yaml import message_to_yaml

__all__ = ["DEFAULT_TRUNCATE_LENGTH", "DEFAULT_WINDOW", "HzStats", "add_parser", "choose_qos", "message_class"]

DEFAULT_WINDOW = 10000  # ros2cli's default window, in messages
DEFAULT_TRUNCATE_LENGTH = 128
_PRINT_PERIOD_NS = 1_000_000_000


class HzStats:
    """Intervals between receipts over the last ``window`` messages, as ros2cli's ``ROSTopicHz`` keeps them."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self._intervals: deque[int] = deque(maxlen=window)
        self._last_ns: int | None = None
        self.received = 0

    def add(self, t_ns: int) -> None:
        """One message received at ``t_ns`` (a clock going backwards restarts the statistics)."""
        self.received += 1
        if self._last_ns is not None and t_ns >= self._last_ns:
            self._intervals.append(t_ns - self._last_ns)
        else:
            self._intervals.clear()
        self._last_ns = t_ns

    def stats(self) -> tuple[float, float, float, float, int] | None:
        """(rate Hz, min s, max s, std dev s, window) over the kept intervals; None before two messages."""
        if not self._intervals:
            return None
        n = len(self._intervals)
        mean = sum(self._intervals) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in self._intervals) / n)
        rate = 1e9 / mean if mean > 0 else 0.0
        return rate, min(self._intervals) * 1e-9, max(self._intervals) * 1e-9, std * 1e-9, n

    def report(self) -> str | None:
        """ros2cli's two lines: ``average rate: 10.000`` then ``\\tmin: ...s max: ...s std dev: ...s window: N``."""
        got = self.stats()
        if got is None:
            return None
        rate, low, high, std, n = got
        return f"average rate: {rate:.3f}\n\tmin: {low:.3f}s max: {high:.3f}s std dev: {std:.5f}s window: {n}"


def message_class(type_name: str) -> Any:
    """The generated Python class of ``pkg/msg/Type``; Ros2CliError naming it if it is not installed."""
    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise Ros2CliError("The passed message type is invalid")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise Ros2CliError(f"The message type '{type_name}' is invalid ({exc})") from exc


def choose_qos(publishers: list[Any]) -> Any:
    """ros2cli's choice for a subscription that should match every publisher (sensor-data depth 5).

    Reliable when every publisher is, transient local when every publisher is (latched topics), else
    best effort and volatile, which match anything.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(publishers) and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=5,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _subscribe_setup(graph: Graph, topic: str) -> tuple[Any, Any]:
    """The topic's message class and the QoS to ask for, once it and a publisher are seen.

    ros2cli's "WARNING: topic [...] does not appear to be published yet" when it never shows up.
    """
    types = graph.topic_types(topic)
    if types is None:
        print(f"WARNING: topic [{topic}] does not appear to be published yet")
        raise Ros2CliError("Could not determine the type for the passed topic")
    if len(types) > 1:
        raise Ros2CliError(f"Cannot echo topic '{topic}', as it contains more than one type: [{', '.join(types)}]")
    publishers = graph.wait_for(lambda: graph.node.get_publishers_info_by_topic(topic) or None) or []
    if publishers:  # the others of a topic with several, before the QoS that must match them all is chosen
        publishers = graph.settle(lambda: graph.node.get_publishers_info_by_topic(topic))
    return message_class(types[0]), choose_qos(publishers)


def _list(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        topics = graph.settle_graph(lambda: graph.topic_names_and_types(args.include_hidden_topics))
    if args.count_topics:
        print(len(topics))
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _info(args: argparse.Namespace) -> int:
    with Graph(args.spin_time) as graph:
        types = graph.topic_types(args.topic_name)
        if types is None:
            raise Ros2CliError(f"Unknown topic '{args.topic_name}'")
        pubs, subs = graph.settle_graph(
            lambda: (
                graph.node.get_publishers_info_by_topic(args.topic_name),
                graph.node.get_subscriptions_info_by_topic(args.topic_name),
            )
        )
    end = "\n\n" if args.verbose else "\n"
    print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
    for label, endpoints in (("Publisher", pubs), ("Subscription", subs)):
        print(f"{label} count: {len(endpoints)}", end=end)
        if args.verbose:
            for info in endpoints:
                print(str(info), end=end)
    return 0


def _select(msg: Any, field: str | None) -> Any:
    for part in filter(None, (field or "").split(".")):
        try:
            msg = getattr(msg, part)
        except AttributeError as exc:
            raise Ros2CliError(f"Invalid field '{field}': {exc}") from exc
    return msg


def _echo(args: argparse.Namespace) -> int:
    limit = None if args.full_length else args.truncate_length
    received: list[Any] = []

    def on_message(msg: Any) -> None:
        if args.once and received:  # the rest of a burst (a latched topic's history) taken in the same spin
            return
        value = _select(msg, args.field)
        if hasattr(value, "get_fields_and_field_types"):
            print(message_to_yaml(value, truncate_length=limit, no_arr=args.no_arr, no_str=args.no_str), end="---\n")
        else:  # a selected field that is not a message: printed as it is, as ros2cli does
            print(value, end="\n---\n")
        sys.stdout.flush()
        received.append(value)

    with Graph(args.spin_time) as graph:
        msg_type, qos = _subscribe_setup(graph, args.topic_name)
        graph.node.create_subscription(msg_type, args.topic_name, on_message, qos)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while not (args.once and received) and (deadline is None or time.monotonic() < deadline):
            graph.spin(0.05)
    if args.once and not received:
        raise Ros2CliError(f"No message on {args.topic_name} within {args.timeout:g} s")
    return 0


def _wait_for_publication(graph: Graph, topic: str, timeout: float) -> None:
    """ros2cli's ``hz`` waits for a topic that is not there yet, saying so once (here: at most ``timeout``)."""
    if graph.topic_types(topic) is not None:
        return
    print(f"WARNING: topic [{topic}] does not appear to be published yet", flush=True)
    if graph.wait_for(lambda: dict(graph.topic_names_and_types(True)).get(topic), timeout=timeout) is None:
        raise Ros2CliError(f"no messages on {topic} within {timeout:g} s")


def _hz(args: argparse.Namespace) -> int:
    stats = HzStats(args.window_size)
    limit_ns = math.inf if args.duration is None else args.duration * 1e9
    first_ns: list[int] = []

    def on_message(_data: bytes, info: dict[str, Any]) -> None:
        # When the middleware took the message (wall clock), not when this callback ran: a CPU that delays
        # the callback does not move the rate. ros2cli's hz reads its clock in the callback.
        now = int(info.get("received_timestamp") or 0) or time.time_ns()
        first_ns[:] = first_ns or [time.time_ns()]
        stats.add(now)

    with Graph(args.spin_time) as graph:
        _wait_for_publication(graph, args.topic_name, limit_ns * 1e-9)
        msg_type, qos = _subscribe_setup(graph, args.topic_name)
        graph.node.create_subscription(msg_type, args.topic_name, on_message, qos, raw=True)
        subscribed_ns = printed_ns = time.time_ns()
        printed_at = 0  # messages received when the last block was printed
        while time.time_ns() - (first_ns[0] if first_ns else subscribed_ns) < limit_ns:
            graph.spin(0.05)
            if stats.received >= 2 and time.time_ns() - printed_ns >= _PRINT_PERIOD_NS:
                print(stats.report(), flush=True)
                printed_ns, printed_at = time.time_ns(), stats.received
    report = stats.report()
    if report is None:
        raise Ros2CliError(f"fewer than two messages on {args.topic_name} in {args.duration:g} s")
    if stats.received != printed_at:  # the last block, over everything received (--duration)
        print(report, flush=True)
    return 0


def _positive_int(text: str) -> int:
    value = int(text) if text.isdigit() else 0
    if value <= 0:
        raise argparse.ArgumentTypeError("value must be a positive integer")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise argparse.ArgumentTypeError("value must be a positive number")
    return value


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser], spin: argparse.ArgumentParser) -> None:
    """Add ``topic`` and its verbs; ``spin`` is the parent parser holding ``--spin-time``."""
    topic = verbs.add_parser("topic", help="various topic related sub-commands")
    sub = topic.add_subparsers(dest="topic_verb", required=True, metavar="VERB")
    p = sub.add_parser("list", parents=[spin], help="output a list of available topics")
    p.add_argument("-t", "--show-types", action="store_true", help="additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true", help="only display the number of topics")
    p.add_argument("--include-hidden-topics", action="store_true", help="consider hidden topics as well")
    p.set_defaults(func=_list)
    p = sub.add_parser("info", parents=[spin], help="print information about a topic")
    p.add_argument("topic_name")
    p.add_argument("-v", "--verbose", action="store_true", help="each endpoint's node, GID and QoS profile")
    p.set_defaults(func=_info)
    p = sub.add_parser("echo", parents=[spin], help="output messages from a topic")
    p.add_argument("topic_name")
    p.add_argument("--once", action="store_true", help="print the first message received and then exit")
    p.add_argument("--timeout", type=_positive_float, default=None, help="give up after N s (with --once: exit 1)")
    p.add_argument("--field", default=None, help="echo a selected field, e.g. pose.pose.position")
    p.add_argument("--truncate-length", "-l", type=int, default=DEFAULT_TRUNCATE_LENGTH, help="(default: 128)")
    p.add_argument("--full-length", "-f", action="store_true", help="do not truncate arrays, bytes and strings")
    p.add_argument("--no-arr", action="store_true", help="don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="don't print string fields of messages")
    p.set_defaults(func=_echo)
    p = sub.add_parser("hz", parents=[spin], help="print the average receiving rate (wall clock)")
    p.add_argument("topic_name")
    p.add_argument("--window", "-w", dest="window_size", type=_positive_int, default=DEFAULT_WINDOW, metavar="WINDOW")
    p.add_argument(
        "--duration", type=_positive_float, default=None, metavar="S", help="stop S s after the first message"
    )
    p.set_defaults(func=_hz)
