"""``nnmpc replay``: republish a bag's messages on their topics with the recorded timing.

Messages go out as recorded (serialized CDR, no decode), paced by their log
time (simulated) divided by ``rate`` on the wall clock. With ``clock=True``
the replay drives ``/clock`` itself from the log times (and leaves the bag's
own ``/clock`` out), so nodes with ``use_sim_time`` follow the recording.
``/rosout`` and ``/parameter_events`` belong to the nodes that made them and
are not replayed unless asked for by ``topics``.

A topic whose message type is not installed here (``tf2_msgs/msg/TFMessage``, which
the recorder derives for ``/tf`` but no PyPI wheel ships) cannot be published by
rclpy. It is left out and named once on stderr; ``strict=True`` makes it an error.
A topic named in ``topics`` with a missing type is always an error.
"""

from __future__ import annotations

import importlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from nnmpc_controller.bags.reader import BagReadError, read_raw_messages
from nnmpc_controller.tools.progress import Progress
from quad_common.errors import ConfigError

__all__ = ["ReplaySpec", "recorded_messages", "replay", "split_publishable"]

NOT_REPLAYED_BY_DEFAULT = frozenset({"/rosout", "/parameter_events"})


@dataclass(frozen=True)
class ReplaySpec:
    bag: Path
    rate: float = 1.0
    topics: tuple[str, ...] = ()
    loop: bool = False
    clock: bool = False
    match_wait_s: float = 3.0  # at most this long for every topic to have a subscriber before sending
    strict: bool = False  # a topic whose type is not installed is an error, not left out

    def __post_init__(self) -> None:
        if not (self.rate > 0 and self.rate < 1e6):
            raise ConfigError(f"--rate {self.rate!r}: must be > 0")


def recorded_messages(bag: Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, type, log time ns, CDR bytes) in log-time order, from a finished or truncated bag."""
    return sorted(read_raw_messages(bag), key=lambda row: row[2])


def _message_class(msg_type: str) -> type:
    package, _, name = msg_type.rpartition("/")
    try:
        return getattr(importlib.import_module(package.replace("/", ".")), name)
    except (ImportError, AttributeError) as exc:
        raise BagReadError(f"message type {msg_type!r} is not installed here ({exc})") from exc


def split_publishable(
    rows: list[tuple[str, str, int, bytes]], *, strict: bool, named: frozenset[str] = frozenset()
) -> tuple[list[tuple[str, str, int, bytes]], dict[str, type], dict[str, str]]:
    """(rows to send, message class per topic, why each left-out topic is left out).

    Raises BagReadError when a left-out topic was asked for by name or ``strict`` is set.
    """
    classes: dict[str, type] = {}
    left_out: dict[str, str] = {}
    for topic, msg_type in sorted({(r[0], r[1]) for r in rows}):
        try:
            classes[topic] = _message_class(msg_type)
        except BagReadError as exc:
            if strict or topic in named:
                raise BagReadError(f"{topic}: {exc}") from exc
            left_out[topic] = f"message type {msg_type!r} is not installed here"
    return [r for r in rows if r[0] in classes], classes, left_out


def replay(spec: ReplaySpec, *, progress: bool = True) -> int:
    """Publish the bag; returns the number of messages sent. Stops on KeyboardInterrupt."""
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from quad_common.conversions import ns_to_stamp
    from quad_common.ros_support import apply_ros_env_defaults, graph_qos

    wanted = set(spec.topics)
    rows = [
        r
        for r in recorded_messages(spec.bag)
        if (r[0] in wanted if wanted else r[0] not in NOT_REPLAYED_BY_DEFAULT) and not (spec.clock and r[0] == "/clock")
    ]
    if not rows:
        raise BagReadError(f"{spec.bag}: nothing to replay" + (f" on {sorted(wanted)}" if wanted else ""))
    missing = wanted - {r[0] for r in rows}
    if missing:
        raise BagReadError(f"{spec.bag}: no messages on {sorted(missing)}")
    rows, classes, left_out = split_publishable(rows, strict=spec.strict, named=frozenset(wanted))
    for topic, why in left_out.items():
        print(f"nnmpc replay: leaving out {topic}: {why}", file=sys.stderr)
    if not rows:
        raise BagReadError(f"{spec.bag}: no topic with an installed message type to replay")
    apply_ros_env_defaults()
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node("nnmpc_replay")
    sent = 0
    bar = Progress(len(rows), enabled=progress)
    try:
        publishers = {
            topic: node.create_publisher(cls, topic, graph_qos(latched=True)) for topic, cls in classes.items()
        }
        clock_pub = node.create_publisher(Clock, "/clock", graph_qos()) if spec.clock else None
        # Give subscribers a moment to match before the first message goes out: until every topic
        # has one (a recorder discovers the new topics, then subscribes), for at most match_wait_s.
        deadline = time.monotonic() + spec.match_wait_s
        time.sleep(0.2)
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in publishers.values()):
            time.sleep(0.02)
        while True:
            start_wall, start_log = time.monotonic(), rows[0][2]
            last_clock = None
            for i, (topic, _, log_ns, data) in enumerate(rows):
                due = start_wall + (log_ns - start_log) * 1e-9 / spec.rate
                while (remaining := due - time.monotonic()) > 0:
                    time.sleep(min(remaining, 0.05))
                if clock_pub is not None and log_ns != last_clock:
                    clock = Clock()
                    ns_to_stamp(log_ns, clock.clock)
                    clock_pub.publish(clock)
                    last_clock = log_ns
                publishers[topic].publish(data)
                sent += 1
                if i % 200 == 0 or i == len(rows) - 1:
                    bar.update(i + 1, f"replayed {i + 1}/{len(rows)} messages, t = {(log_ns - start_log) * 1e-9:.1f} s")
            if not spec.loop:
                break
        # Reliable delivery: wait until every subscriber has what was sent.
        from rclpy.duration import Duration

        for pub in publishers.values():
            pub.wait_for_all_acked(Duration(seconds=5))
    finally:
        bar.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return sent
