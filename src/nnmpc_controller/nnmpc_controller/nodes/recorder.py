"""ROS 2 node "recorder": records every topic of the graph to one MCAP file.

Thin adapter around :class:`nnmpc_controller.bags.recorder.McapRecorder`. Messages
are taken serialized (``raw=True``). Log time is simulated time: ``/clock``
messages and messages stamped by a ``std_msgs/Header`` are logged at their
stamp; the others (the rotor command) at the simulated time at which they were
*published*, from their DDS source timestamp (see
:class:`~nnmpc_controller.bags.recorder.SimTimeMapper`), so the command of tick k
carries the time of odometry k whatever order the recorder takes topics in.
Without ``/clock`` in the graph, the latest header stamp seen stands in.
Publish time is the DDS source timestamp (wall clock), as rosbag2 keeps it.
SIGINT and SIGTERM stop the spin, drain what DDS still holds, finish the file
and exit 0; start-up errors exit 2.
"""

from __future__ import annotations

import importlib
import signal
import struct
import sys
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import rclpy
import rclpy.logging
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo

from nnmpc_controller.bags.recorder import (
    McapRecorder,
    OfferedQos,
    RecorderError,
    SimTimeMapper,
    message_definition,
    offered_qos_yaml,
)
from nnmpc_controller.viz.scene import SCENE_INPUTS, SCENE_TOPIC, SCENE_TYPE, ScenePainter
from quad_common.errors import VehicleError
from quad_common.ros_support import (
    ACK_WAIT_S,
    TEARDOWN_LIMIT_S,
    LogThrottle,
    apply_ros_env_defaults,
    arm_teardown_backstop,
    exit_now,
    no_qos_events,
    spin_node,
    with_message_info,
)
from quad_common.vehicle import DEFAULT_VEHICLE, load_vehicle

if TYPE_CHECKING:
    from rosbags.typesys.stores.ros2_jazzy import nav_msgs__msg__Odometry as Odometry

__all__ = ["RecorderNode", "TfFromOdometry", "main", "parse_metadata"]

_NODE_NAME = "recorder"
_SUBSCRIPTION_DEPTH = 1000
_CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
_HEADER_TYPE = "std_msgs/Header"
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec.
_STAMP_BE = struct.Struct(">iI")
_CDR_HEADER_SIZE = 4


def _float_parameter(description: str, low: float, high: float) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=description,
        floating_point_range=[FloatingPointRange(from_value=low, to_value=high)],
    )


def _import_message(msg_type: str) -> type:
    """Import the Python class of ``pkg/msg/Type`` (rclpy needs it for type support)."""
    module_name, _, class_name = msg_type.rpartition("/")
    return getattr(importlib.import_module(module_name.replace("/", ".")), class_name)


def _starts_with_stamp(msg_type: str, msg_class: type) -> bool:
    """Whether the CDR body starts with a builtin_interfaces/Time worth tracking.

    That is /clock's Clock and any type whose first field is a std_msgs/Header.
    Other types starting with a bare Time (rcl_interfaces/Log on /rosout) are
    left out: their stamps are wall-clock time, not simulated time.
    """
    if msg_type == _CLOCK_TYPE:
        return True
    fields = msg_class.get_fields_and_field_types()  # type: ignore[attr-defined]
    return next(iter(fields.values()), None) == _HEADER_TYPE


def _leading_stamp_ns(data: bytes) -> int | None:
    """Read the Time at the start of a CDR body (after the 4-byte encapsulation header)."""
    if len(data) < _CDR_HEADER_SIZE + _STAMP.size:
        return None
    # Encapsulation id 0x0001 (CDR_LE) or 0x0003 (PL_CDR_LE): the low bit says little endian.
    layout = _STAMP if data[1] & 1 else _STAMP_BE
    sec, nanosec = layout.unpack_from(data, _CDR_HEADER_SIZE)
    return sec * 1_000_000_000 + nanosec


def _offered_qos(profile: QoSProfile) -> OfferedQos:
    return OfferedQos(
        history=profile.history.name.lower(),
        depth=profile.depth,
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


def parse_metadata(entries: Sequence[str]) -> dict[str, str]:
    """["key=value", ...] -> {key: value}; an entry without '=' or with an empty key is refused by name."""
    out: dict[str, str] = {}
    for entry in entries:
        key, sep, value = entry.partition("=")
        if not sep or not key.strip():
            raise RecorderError(f"parameter 'metadata': entry {entry!r} is not 'key=value'")
        out[key.strip()] = value
    return out


class RecorderNode(Node):
    """Subscribes to every topic as it appears and writes its messages to ``bag_path``."""

    def __init__(self, **node_kwargs: Any) -> None:
        """Declare parameters, create the file and start topic discovery.

        Raises:
            RecorderError: ``bag_path`` is empty or cannot be recorded to.
            ParameterException: A parameter override has a wrong type or range.
        """
        super().__init__(_NODE_NAME, **node_kwargs)
        self._throttle = LogThrottle()
        bag_path = self.declare_parameter(
            "bag_path", "", ParameterDescriptor(description="MCAP file to write (required).")
        ).value
        discovery_period_s = self.declare_parameter(
            "discovery_period_s",
            0.2,
            _float_parameter("Wall-clock seconds between topic discovery passes.", 0.01, 10.0),
        ).value
        chunk_flush_period_s = self.declare_parameter(
            "chunk_flush_period_s",
            1.0,
            _float_parameter(
                "Simulated seconds between chunk flushes: at most this much is lost on a crash.",
                0.05,
                10.0,
            ),
        ).value
        self._tf_source = self.declare_parameter(
            "tf_from_odometry",
            "/quad/odom",
            ParameterDescriptor(
                description="Odometry topic to derive a /tf stream from (frame_id -> child_frame_id), "
                "so viewers show the vehicle; empty: none."
            ),
        ).value
        # Declared by type: rclpy would infer BYTE_ARRAY from an empty default list.
        excluded = self.declare_parameter(
            "exclude_topics",
            Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="Topics not to record (default: none)."),
        ).value
        metadata_entries = self.declare_parameter(
            "metadata",
            Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="'key=value' entries written to the bag's nnmpc_flight metadata record."),
        ).value
        if not bag_path:
            raise RecorderError("parameter 'bag_path' is required (the MCAP file to write)")
        self._scene = self._scene_painter()  # before the file is opened: a bad vehicle must not clobber a bag
        self._recorder = McapRecorder(
            Path(bag_path),
            chunk_flush_period_ns=round(chunk_flush_period_s * 1e9),
            metadata=parse_metadata(metadata_entries or ()),
        )
        self._excluded = frozenset(excluded or ())
        self._recorded: dict[str, Subscription] = {}
        self._unrecordable: set[str] = set()
        self._tf = TfFromOdometry() if self._tf_source else None
        if self._tf is not None:
            self._recorder.add_topic("/tf", TfFromOdometry.MSG_TYPE, definition=self._tf.definition)
            # One /tf stream in the bag: a graph that publishes /tf itself would interleave a second one.
            self._excluded = self._excluded | {"/tf"}
        if self._scene is not None:
            self._recorder.add_topic(SCENE_TOPIC, SCENE_TYPE)
            self._excluded = self._excluded | {SCENE_TOPIC}
        self._last_scene_ns: int | None = None
        self._mapper: SimTimeMapper[tuple[str, bytes, int]] = SimTimeMapper()  # waiting: (topic, data, source_ns)
        self._latest_stamp_ns = 0
        self._publisher_counts: dict[str, int] = {}  # each recorded topic's publishers at the last check
        self._told_incompatible: set[tuple[str, bytes]] = set()
        self.taken = 0
        self.counts = {"unreadable": 0}  # odometry whose /tf could not be derived (the message itself is kept)
        # Steady clock: with use_sim_time the default timer clock stops while /clock is paused.
        self._discovery_timer = self.create_timer(
            discovery_period_s, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(f"recording to {self._recorder.path}")

    def _scene_painter(self) -> ScenePainter | None:
        """Declare ``scene``, ``scene_period_s`` and ``vehicle``; the painter of /nnmpc/scene (None: no scene)."""
        scene = self.declare_parameter(
            "scene",
            True,
            ParameterDescriptor(
                description=f"Derive {SCENE_TOPIC} ({SCENE_TYPE}: the vehicle, its flown path, the reference "
                "and the predicted path) from the messages of tf_from_odometry, for viewers."
            ),
        ).value
        self._scene_period_ns = round(
            1e9
            * self.declare_parameter(
                "scene_period_s",
                0.1,
                _float_parameter(
                    "Simulated seconds between two scenes (at most one per odometry; 0: one per odometry).", 0.0, 10.0
                ),
            ).value
        )
        vehicle = self.declare_parameter(
            "vehicle",
            DEFAULT_VEHICLE,
            ParameterDescriptor(description="Vehicle whose body the scene draws: a shipped name or a vehicle file."),
        ).value
        if not (scene and self._tf_source):
            return None
        try:
            return ScenePainter(load_vehicle(vehicle))
        except VehicleError as exc:
            raise RecorderError(f"parameter 'vehicle': {exc}") from exc

    def close(self) -> None:
        """Finish the file, destroy the node and log a one-line summary.

        Raises:
            RecorderError: The file could not be finished.
        """
        try:
            self._recorder.close()
        finally:
            counts = self._recorder.counts
            self.destroy_node()
            # Logged after destroy_node so that rcl does not try to publish it on /rosout,
            # whose context is usually shut down by now.
            rclpy.logging.get_logger(_NODE_NAME).info(
                f"wrote {sum(counts.values())} messages to {self._recorder.path}: "
                + (", ".join(f"{topic}={n}" for topic, n in sorted(counts.items())) or "no topics")
            )

    def _discover(self) -> None:
        """Subscribe to topics that appeared since the last pass."""
        added = False
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded:
                self._check_new_publishers(topic)
                continue
            if topic in self._excluded or topic in self._unrecordable:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                # Wait for a publisher: its offered QoS decides what we can request.
                continue
            if len(types) > 1:
                self.get_logger().warning(f"topic {topic} has several types {types}; recording it as {types[0]}")
            msg_type = types[0]
            try:
                msg_class = _import_message(msg_type)
                self._recorder.add_topic(
                    topic,
                    msg_type,
                    offered_qos_yaml([_offered_qos(p.qos_profile) for p in publishers]),
                )
            except (ImportError, AttributeError, RecorderError) as exc:
                self.get_logger().warning(f"not recording {topic} ({msg_type}): {exc}")
                self._unrecordable.add(topic)
                continue
            self._recorded[topic] = self.create_subscription(
                msg_class,
                topic,
                with_message_info(partial(self._on_message, topic, _starts_with_stamp(msg_type, msg_class))),
                self._request_qos(publishers),
                raw=True,
                event_callbacks=no_qos_events(publisher=False),  # each new publisher is checked here instead
            )
            self._publisher_counts[topic] = len(publishers)  # these offer what was requested
            added = True
        if added:
            topics = sorted(self._recorded)
            print(f"recorder: subscribed to {len(topics)} topics: {' '.join(topics)}", flush=True)

    def _check_new_publishers(self, topic: str) -> None:
        """Say once for each publisher that appeared on a recorded topic whether its offer is one this
        subscription cannot take (rclpy's default QoS event handler said so, at a cost at every wait)."""
        count = self.count_publishers(topic)
        if count == self._publisher_counts.get(topic):
            return
        self._publisher_counts[topic] = count
        requested = self._recorded[topic].qos_profile
        for info in self.get_publishers_info_by_topic(topic):
            key = (topic, bytes(info.endpoint_gid))
            policy = incompatible_policy(requested, info.qos_profile)
            if policy is not None and key not in self._told_incompatible:
                self._told_incompatible.add(key)
                self.get_logger().warning(
                    f"New publisher discovered on topic '{topic}' (node {info.node_name}), offering incompatible "
                    f"QoS. No messages will be recorded from it. Last incompatible policy: {policy}"
                )

    @staticmethod
    def _request_qos(publishers: list[TopicEndpointInfo]) -> QoSProfile:
        """Pick a QoS every current publisher is compatible with, as rosbag2 does.

        Reliable unless some publisher is best effort; transient local (to get
        latched messages such as /rosout history or /tf_static) only if all are.
        """
        offers = [p.qos_profile for p in publishers]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
        transient_local = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=_SUBSCRIPTION_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE),
        )

    def _on_message(self, topic: str, has_stamp: bool, data: bytes, info: dict[str, Any]) -> None:
        self.taken += 1
        source_ns = int(info.get("source_timestamp") or 0)
        stamp_ns = _leading_stamp_ns(data) if has_stamp else None
        if stamp_ns is not None:
            stamp_ns = max(stamp_ns, 0)
            self._latest_stamp_ns = max(self._latest_stamp_ns, stamp_ns)
            self._write(topic, stamp_ns, data, source_ns)
            if topic == "/clock":
                for sim_ns, (waiting_topic, waiting_data, waiting_source) in self._mapper.mark(source_ns, stamp_ns):
                    self._write(waiting_topic, sim_ns, waiting_data, waiting_source)
            return
        if "/clock" not in self._recorded or not source_ns:
            # Nothing to map with: the latest simulated stamp seen stands in.
            self._write(topic, self._latest_stamp_ns, data, source_ns)
            return
        placed_ns = self._mapper.place(source_ns, (topic, data, source_ns))
        if placed_ns is not None:
            self._write(topic, placed_ns, data, source_ns)

    def _write(self, topic: str, sim_ns: int, data: bytes, source_ns: int) -> None:
        # log time: simulated; publish time: when it was sent (wall clock), as rosbag2 keeps it.
        self._recorder.write(topic, sim_ns, data, publish_time_ns=source_ns or sim_ns)
        if self._scene is not None and topic in SCENE_INPUTS:
            self._scene.hold(topic, data)
        elif self._scene is not None and topic == self._tf_source and self._scene_due(sim_ns):
            self._write_scene(sim_ns, data, source_ns)
        if self._tf is not None and topic == self._tf_source:
            try:
                tf = self._tf.from_odometry(data)
            except Exception as exc:
                self.counts["unreadable"] += 1
                if self._throttle("no_tf", 5.0):
                    self.get_logger().warning(f"{topic}: no /tf from a message that does not decode ({exc})")
                return
            self._recorder.write("/tf", sim_ns, tf, publish_time_ns=source_ns or sim_ns)

    def _scene_due(self, sim_ns: int) -> bool:
        last = self._last_scene_ns
        return last is None or sim_ns < last or sim_ns - last >= self._scene_period_ns

    def _write_scene(self, sim_ns: int, odometry: bytes, source_ns: int) -> None:
        """The scene at this odometry, from the latest reference and prediction (a bad message: none, counted)."""
        assert self._scene is not None
        try:
            scene = self._scene.scene(odometry)
        except Exception as exc:
            self.counts["unreadable"] += 1
            if self._throttle("no_scene", 5.0):
                self.get_logger().warning(f"no scene from a message that does not decode ({exc})")
            return
        self._last_scene_ns = sim_ns
        if scene is not None:  # None: a non-finite pose, no scene drawn from it
            self._recorder.write(SCENE_TOPIC, sim_ns, scene, publish_time_ns=source_ns or sim_ns)

    def drain(self, quiet_s: float = 0.1, limit_s: float = 3.0) -> None:
        """Take what DDS still holds for us (publishers may be gone already), then place the rest.

        Done once nothing has come for ``quiet_s``: what is queued is taken without waiting, so the quiet
        time only has to outlast a message still on its way from a publisher that has just stopped.
        """
        deadline, quiet_since = time.monotonic() + limit_s, time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < quiet_s:
            before = self.taken
            rclpy.spin_once(self, timeout_sec=0.05)
            if self.taken != before:
                quiet_since = time.monotonic()
        for sim_ns, (topic, data, source_ns) in self._mapper.flush():
            self._write(topic, sim_ns, data, source_ns)


class TfFromOdometry:
    """tf2_msgs/TFMessage (frame_id -> child_frame_id) from serialized nav_msgs/Odometry.

    tf2_msgs is not installable from PyPI, so nothing in the graph can publish
    /tf; the bag gets it derived from odometry, serialized with rosbags'
    Jazzy type store, so that viewers (Foxglove's 3D panel) show the vehicle.
    """

    MSG_TYPE = "tf2_msgs/msg/TFMessage"

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self._store = get_typestore(Stores.ROS2_JAZZY)
        # tf2_msgs/msg/TFMessage.msg, verbatim; its dependencies are installed.
        self.definition = message_definition(self.MSG_TYPE, root_text="geometry_msgs/TransformStamped[] transforms\n")

    def from_odometry(self, data: bytes) -> bytes:
        # The store types its result as object; the type name fixes the class.
        odom = cast("Odometry", self._store.deserialize_cdr(data, "nav_msgs/msg/Odometry"))
        types = self._store.types
        pose = odom.pose.pose
        transform = types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=pose.position.x, y=pose.position.y, z=pose.position.z),
            rotation=pose.orientation,
        )
        stamped = types["geometry_msgs/msg/TransformStamped"](
            header=odom.header, child_frame_id=odom.child_frame_id, transform=transform
        )
        return bytes(self._store.serialize_cdr(types[self.MSG_TYPE](transforms=[stamped]), self.MSG_TYPE))


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def incompatible_policy(requested: QoSProfile, offered: QoSProfile) -> str | None:
    """The policy that keeps a subscription requesting ``requested`` from a publisher offering ``offered``
    (DDS's request-offer rules for what the recorder requests: reliability and durability), or None."""
    if requested.reliability == ReliabilityPolicy.RELIABLE and offered.reliability == ReliabilityPolicy.BEST_EFFORT:
        return "RELIABILITY"
    if requested.durability == DurabilityPolicy.TRANSIENT_LOCAL and offered.durability == DurabilityPolicy.VOLATILE:
        return "DURABILITY"
    return None


def main(args: list[str] | None = None) -> None:
    """Run the recorder until SIGINT/SIGTERM; exit 2 on start-up errors, 1 on write errors."""
    apply_ros_env_defaults()
    # Our handlers, not rclpy's: rclpy's would shut the context down at once and
    # drop what DDS still queues for us; ours stop the spin and let drain() take it.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    logger = rclpy.logging.get_logger(_NODE_NAME)
    try:
        node = RecorderNode()
    except (RecorderError, ParameterException) as exc:
        logger.error(f"cannot start: {exc}")
        rclpy.try_shutdown()
        sys.exit(2)
    status = 0
    try:
        try:
            spin_node(node, events=True)
        except KeyboardInterrupt:
            # Ignore further signals: finishing the file matters more than stopping fast.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            node.drain()
    except ExternalShutdownException:
        pass
    except RecorderError as exc:
        logger.error(f"recording failed: {exc}")
        status = 1
    finally:
        try:
            node.close()
        except RecorderError as exc:
            logger.error(str(exc))
            status = 1
        arm_teardown_backstop(ACK_WAIT_S + TEARDOWN_LIMIT_S)  # the bag is closed: a hung shutdown loses nothing
        rclpy.try_shutdown()
    exit_now(status)  # the bag is closed: no interpreter teardown to wait for


if __name__ == "__main__":
    main()
