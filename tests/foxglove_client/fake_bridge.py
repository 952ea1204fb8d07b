"""A stand-in for the live bridge, for the Foxglove client's own self-check (no ROS graph).

It runs the real Foxglove WebSocket server of the Python SDK (``foxglove.start_server``) and logs, at
``--rate`` Hz, ROS 2 messages with schema encoding ``ros2msg`` (the project's own rosbag2 definition text,
``nnmpc_controller.bags.recorder.message_definition``) and message encoding ``cdr`` (``rclpy`` bytes):

* ``/quad/odom`` (nav_msgs/msg/Odometry): message ``k`` has position ``(k * 0.1, -k * 0.01, 1.0)``;
* ``/nnmpc/scene`` (visualization_msgs/msg/MarkerArray): one LINE_STRIP marker ``ns="path"``, ``id=7``,
  frame ``world``, ``frame_locked`` true, ``k + 1`` points, the last one ``(k * 0.1, -k * 0.01, 1.0)``;
* ``/fake/status`` (JSON): ``{"k": k}``;
* ``/fake/opaque``: message encoding ``x-opaque`` (bytes ``k`` as uint32 LE), which the client leaves undecoded.

Every message of tick ``k`` has header stamp and log time ``STAMP0_NS + k * period`` (period 1e9 / rate ns),
so a receiver can recover ``k`` from the log time and check every value exactly (see :func:`expected`).

Prints one JSON line ``{"ready": true, "port": ...}`` once serving, then runs until ``--duration`` or SIGTERM.
Needs ``PYTHONPATH`` with the project's packages and ``AMENT_PREFIX_PATH`` with the venv (for the .msg files).
"""

from __future__ import annotations

import argparse
import json
import signal
import struct
import sys
import threading
import time

STAMP0_NS = 1_700_000_000_000_000_000
TOPICS = ("/quad/odom", "/nnmpc/scene", "/fake/status", "/fake/opaque")


def tick_of(log_time_ns: int, rate_hz: float = 10.0) -> int:
    """The tick ``k`` of a message logged at ``log_time_ns``."""
    return round((log_time_ns - STAMP0_NS) * rate_hz / 1e9)


def stamp_ns(k: int, rate_hz: float = 10.0) -> int:
    """The stamp (and log time) of tick ``k``, in ns."""
    return STAMP0_NS + k * round(1e9 / rate_hz)


def expected(k: int, rate_hz: float = 10.0) -> dict[str, object]:
    """What the client must decode for tick ``k``: stamp ``{sec, nanosec}`` and position ``{x, y, z}``."""
    ns = stamp_ns(k, rate_hz)
    return {
        "stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
        "position": {"x": k * 0.1, "y": -k * 0.01, "z": 1.0},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=18765)
    parser.add_argument("--rate", type=float, default=10.0, help="ticks per second")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds to serve, then exit")
    parser.add_argument("--log-level", default=None, help="the SDK's log level on stderr (e.g. INFO, DEBUG)")
    parser.add_argument("--delay", type=float, default=0.0, help="seconds to wait before starting the server")
    args = parser.parse_args(argv)

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if args.delay > 0 and stop.wait(args.delay):
        return 0

    import foxglove
    from geometry_msgs.msg import Point
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from nnmpc_controller.bags.recorder import message_definition

    def ros2_channel(topic: str, msg_type: str) -> foxglove.Channel:
        schema = foxglove.Schema(name=msg_type, encoding="ros2msg", data=message_definition(msg_type).encode())
        return foxglove.Channel(topic, schema=schema, message_encoding="cdr")

    if args.log_level:
        foxglove.set_log_level(args.log_level)
    server = foxglove.start_server(name="nnmpc-fake-bridge", host="127.0.0.1", port=args.port)
    odom_ch = ros2_channel("/quad/odom", "nav_msgs/msg/Odometry")
    scene_ch = ros2_channel("/nnmpc/scene", "visualization_msgs/msg/MarkerArray")
    status_ch = foxglove.Channel("/fake/status", message_encoding="json")
    opaque_schema = foxglove.Schema(name="fake/Opaque", encoding="x-opaque-schema", data=b"uint32 k (little endian)")
    opaque_ch = foxglove.Channel("/fake/opaque", schema=opaque_schema, message_encoding="x-opaque")
    print(json.dumps({"ready": True, "port": server.port, "topics": list(TOPICS)}), flush=True)

    period = 1.0 / args.rate
    t_end = time.monotonic() + args.duration
    next_tick = time.monotonic()
    k = 0
    path: list[Point] = []
    try:
        while not stop.is_set() and time.monotonic() < t_end:
            ns = stamp_ns(k, args.rate)
            want = expected(k, args.rate)
            stamp, pos = want["stamp"], want["position"]
            assert isinstance(stamp, dict) and isinstance(pos, dict)

            odom = Odometry()
            odom.header.stamp.sec, odom.header.stamp.nanosec = stamp["sec"], stamp["nanosec"]
            odom.header.frame_id = "world"
            odom.child_frame_id = "base_link"
            odom.pose.pose.position.x, odom.pose.pose.position.y = pos["x"], pos["y"]
            odom.pose.pose.position.z = pos["z"]
            odom.pose.pose.orientation.w = 1.0
            odom_ch.log(serialize_message(odom), log_time=ns)

            path.append(Point(x=pos["x"], y=pos["y"], z=pos["z"]))
            marker = Marker()
            marker.header = odom.header
            marker.ns, marker.id, marker.type = "path", 7, Marker.LINE_STRIP
            marker.frame_locked = True
            marker.scale.x = 0.02
            marker.color.r, marker.color.a = 1.0, 1.0
            marker.pose.orientation.w = 1.0
            marker.points = list(path)
            scene_ch.log(serialize_message(MarkerArray(markers=[marker])), log_time=ns)

            status_ch.log({"k": k}, log_time=ns)
            opaque_ch.log(struct.pack("<I", k), log_time=ns)

            k += 1
            next_tick += period
            stop.wait(max(0.0, next_tick - time.monotonic()))
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
