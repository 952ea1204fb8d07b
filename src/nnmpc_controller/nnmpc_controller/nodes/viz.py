"""ROS 2 node "viz": the live view, a Foxglove WebSocket server fed by the graph's topics.

Foxglove's official SDK (``foxglove-sdk``) serves the Foxglove WebSocket protocol (subprotocol
``foxglove.sdk.v1``) on ``host:port``, 127.0.0.1:8765 by default. Open it in Foxglove ("Open connection",
Foxglove WebSocket, ``ws://127.0.0.1:8765``) with the shipped layout ``docs/foxglove/nnmpc.json``.

Every topic of :data:`FORWARDED` goes out as the ROS 2 message it is (schema ``ros2msg``, the definition text
the bags carry; message ``cdr``, the bytes DDS delivered, never decoded here), plus what the recorder
derives for the bags: ``/tf`` (``world`` -> ``base_link`` from odometry) and ``/nnmpc/scene``
(:mod:`nnmpc_controller.viz.scene`). A live flight and its bag therefore carry the same topics in the
same types, and one layout serves both. Each message is logged at its simulated time (its header stamp;
``/clock``'s clock; the rotor command, which has no header, at the latest stamp seen), as in the bags.

It must never slow the loop:
- it is its own process (``nnmpc fly --viz`` starts it beside the graph, outside the start gate, so a
  lockstep flight never waits for it), at niceness :data:`NICE` once it has started (every thread), so that
  the loop's processes get the CPU first on a busy machine;
- it holds a tick's messages until its command (``/quad/rotor_cmd``, the end of the tick's critical path)
  has come, and only then builds the scene and sends: its work and the viewer's fall after the controller's
  compute, not during it (a few ms of latency, invisible to a viewer). What a tick publishes after its
  command (its diagnostics) goes out with the next odometry, a copy and nothing to build; a graph without a
  controller is flushed every :data:`HOLD_S` (a timer that wakes the process no more often: measured, a
  5 ms timer alone cost the controller's tick p99 more than the whole bridge);
- it subscribes best effort, so DDS keeps no sample and waits for no acknowledgement on its account;
- with no viewer connected it only copies bytes, and builds no scene and no ``/tf``;
- the SDK queues at most ``backlog`` messages per viewer and drops the oldest for a slow one (a viewer
  that cannot even take control messages is disconnected); nothing here waits for a viewer.

A port in use exits 2 naming it (:func:`quad_common.ros_support.run_node`, as every node). SIGINT/SIGTERM
stop the server and exit 0.
"""

from __future__ import annotations

import ipaddress
import os
import struct
import time
from functools import partial
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from nnmpc_controller.bags.recorder import message_definition
from nnmpc_controller.nodes.recorder import TfFromOdometry, _import_message, _leading_stamp_ns
from nnmpc_controller.viz.scene import ODOMETRY_TOPIC, SCENE_INPUTS, SCENE_TOPIC, SCENE_TYPE, ScenePainter
from quad_common.errors import StartupError, VehicleError
from quad_common.ros_support import LogThrottle, exit_now, run_node, spin_node
from quad_common.vehicle import DEFAULT_VEHICLE, load_vehicle

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "FORWARDED", "VizError", "VizNode", "lower_priority", "main"]

_NODE_NAME = "viz"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
SUBPROTOCOL = "foxglove.sdk.v1"
COMMAND_TOPIC = "/quad/rotor_cmd"  # the last message of a tick: the bridge sends the tick's messages after it
HOLD_S = 0.1  # s: the longest a message waits for a command (a graph without a controller); one wake-up per HOLD_S
NICE = 19  # the bridge's scheduling niceness (the lowest priority): on a busy machine the loop gets the CPU first
# topic -> type: what the graph publishes and the viewer gets as it is
FORWARDED: dict[str, str] = {
    "/clock": "rosgraph_msgs/msg/Clock",
    ODOMETRY_TOPIC: "nav_msgs/msg/Odometry",
    "/quad/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    COMMAND_TOPIC: "std_msgs/msg/Float64MultiArray",
    "/nnmpc/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/nnmpc/predicted_path": "nav_msgs/msg/Path",
}
_STAMPED = frozenset(FORWARDED) - {"/clock", COMMAND_TOPIC}
_CLOCK = struct.Struct("<iI")
_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


class VizError(StartupError):
    """The bridge cannot start (a port in use, a bad host, a bad vehicle): exit status 2 (run_node)."""


def _channel(topic: str, msg_type: str, definition: str | None = None) -> Any:
    import foxglove

    schema = foxglove.Schema(
        name=msg_type, encoding="ros2msg", data=(definition or message_definition(msg_type)).encode()
    )
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr")


class VizNode(Node):
    """Subscribes to :data:`FORWARDED` and logs each message to a Foxglove channel of the same name."""

    def __init__(self, **node_kwargs: Any) -> None:
        """Declare parameters and start the server.

        Raises:
            VizError: the server cannot listen on ``host:port``, the vehicle cannot be read, or a parameter
                override has a wrong type or range.
        """
        import foxglove

        super().__init__(_NODE_NAME, **node_kwargs)
        self._throttle = LogThrottle()
        try:
            host, port, backlog, vehicle = self._declare()
        except ParameterException as exc:
            raise VizError(str(exc)) from exc
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError as exc:
            raise VizError(f"parameter 'host': {host!r} is not an IP address") from exc
        if not loopback:
            raise VizError(
                f"parameter 'host': {host} is not a loopback address; the live view serves this machine only "
                "(reach it from elsewhere through an SSH tunnel: ssh -L 8765:127.0.0.1:8765 HOST)"
            )
        try:
            self.painter = ScenePainter(load_vehicle(vehicle))
        except VehicleError as exc:
            raise VizError(f"parameter 'vehicle': {exc}") from exc
        try:
            self.server = foxglove.start_server(name="nnmpc", host=host, port=port, message_backlog_size=backlog)
        except RuntimeError as exc:
            raise VizError(
                f"cannot serve on {host}:{port}: {exc} (is another bridge running? choose a port with "
                "-p port:=N, or nnmpc fly --viz-port N)"
            ) from exc
        self.port = int(self.server.port)
        try:
            self.channels = {topic: _channel(topic, msg_type) for topic, msg_type in FORWARDED.items()}
            self._tf = TfFromOdometry()
            self.tf_channel = _channel("/tf", TfFromOdometry.MSG_TYPE, self._tf.definition)
            self.scene_channel = _channel(SCENE_TOPIC, SCENE_TYPE)
            self._latest_ns = 0
            self._held: list[tuple[str, bytes, int, float]] = []  # this tick's (topic, data, stamp ns, wall s received)
            self.counts: dict[str, int] = dict.fromkeys(FORWARDED, 0)
            self.counts["unreadable"] = 0
            for topic, msg_type in FORWARDED.items():
                self.create_subscription(
                    _import_message(msg_type), topic, partial(self._on_message, topic), _QOS, raw=True
                )
            self.create_timer(HOLD_S, self._flush_stale, clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.port} ({SUBPROTOCOL})")
        except BaseException:
            self.server.stop()  # nothing may keep the port once the node is not there
            raise

    def _declare(self) -> tuple[str, int, int, str]:
        """Declare the parameters; their values (ParameterException: an override of a wrong type or range)."""
        host = self.declare_parameter(
            "host", DEFAULT_HOST, ParameterDescriptor(description="Address the WebSocket server binds to.")
        ).value
        port = self.declare_parameter(
            "port",
            DEFAULT_PORT,
            ParameterDescriptor(
                description="TCP port of the WebSocket server (0: any free port, logged).",
                integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)],
            ),
        ).value
        backlog = self.declare_parameter(
            "backlog",
            256,
            ParameterDescriptor(
                description="Messages queued per viewer; a slow viewer loses the oldest.",
                integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)],
            ),
        ).value
        vehicle = self.declare_parameter(
            "vehicle",
            DEFAULT_VEHICLE,
            ParameterDescriptor(description="Vehicle whose body the scene draws: a shipped name or a vehicle file."),
        ).value
        return host, port, backlog, vehicle

    def _on_message(self, topic: str, data: bytes) -> None:
        """Hold the tick's messages until its command has gone out (see the module's docstring), then send."""
        self.counts[topic] += 1
        if topic == ODOMETRY_TOPIC and self._held:
            self._flush()  # what came after the last command (its diagnostics): nothing to build, only copies
        self._held.append((topic, data, self._stamp_ns(topic, data), time.monotonic()))
        if topic == COMMAND_TOPIC:
            self._flush()

    def _flush_stale(self) -> None:
        """Send what was held for longer than :data:`HOLD_S` (a graph without a controller, or a stalled one)."""
        if self._held and time.monotonic() - self._held[0][3] > HOLD_S:
            self._flush()

    def _flush(self) -> None:
        held, self._held = self._held, []
        for topic, data, stamp, _ in held:
            try:
                self.channels[topic].log(data, log_time=stamp)
            except Exception as exc:  # the SDK refused it: the viewer misses one message, the bridge goes on
                self.counts["unreadable"] += 1
                if self._throttle("not_sent", 5.0):
                    self.get_logger().warning(f"{topic}: not sent ({exc})")
            if topic in SCENE_INPUTS:
                self.painter.hold(topic, data)  # decoded only when a viewer wants a scene
            elif topic == ODOMETRY_TOPIC:
                self._derive(data, stamp)

    def _stamp_ns(self, topic: str, data: bytes) -> int:
        """The message's simulated time (the latest seen for a message without one)."""
        stamp: int | None = None
        if topic in _STAMPED:
            stamp = _leading_stamp_ns(data)
        elif topic == "/clock" and len(data) >= 12:
            sec, nanosec = _CLOCK.unpack_from(data, 4)
            stamp = sec * 1_000_000_000 + nanosec
        if stamp is not None and stamp >= 0:
            self._latest_ns = stamp
        return self._latest_ns

    def _derive(self, odometry: bytes, stamp: int) -> None:
        """/tf and the scene of this odometry, for the viewers that want them (none: nothing is built)."""
        try:
            if self.tf_channel.has_sinks():
                self.tf_channel.log(self._tf.from_odometry(odometry), log_time=stamp)
            if self.scene_channel.has_sinks():
                scene = self.painter.scene(odometry)
                if scene is not None:  # None: a non-finite pose, no scene drawn from it
                    self.scene_channel.log(scene, log_time=stamp)
        except Exception as exc:  # a message that does not decode: forwarded as it is, nothing derived
            self.counts["unreadable"] += 1
            if self._throttle("no_scene", 5.0):
                self.get_logger().warning(f"no /tf or scene from this odometry ({exc})")

    def close(self) -> None:
        """Stop the server (run_node destroys the node after)."""
        self.server.stop()

    def serve(self) -> None:
        """Started at full speed; from here on the loop's processes get the CPU first. Spin until stopped."""
        lower_priority(NICE)
        spin_node(self, events=True)  # the C++ executor, as every node of the flight (README, Results, Speed)


def lower_priority(nice: int) -> None:
    """Every thread of this process (DDS, the server's, this one) at niceness ``nice``; threads they start later
    inherit it. Linux sets niceness per thread, so each is set by its id (``/proc/self/task``)."""
    tasks = Path("/proc/self/task")
    ids = [int(t.name) for t in tasks.iterdir()] if tasks.is_dir() else [0]
    for tid in ids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError:  # the thread ended meanwhile
            pass


def main(args: list[str] | None = None) -> None:
    """Serve until SIGINT/SIGTERM (exit 0, also when stopped while starting); exit 2 when it cannot start."""
    exit_now(run_node(VizNode, args=args, spin=lambda node: node.serve()))


if __name__ == "__main__":
    main()
