"""The recorder's /nnmpc/scene: one per scene_period_s of simulated time, none for a non-finite pose, none with
``scene:=false``, and a bad vehicle refused before the bag is opened (an existing bag is left as it was)."""

from __future__ import annotations

import math

import pytest
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from nnmpc_controller.bags.recorder import RecorderError
from nnmpc_controller.nodes.recorder import RecorderNode


def _odom(t_ns: int, x: float) -> bytes:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x = x
    msg.pose.pose.orientation.w = 1.0
    return serialize_message(msg)


def _record(path, odometry: list[bytes], **params) -> dict[str, list[int]]:
    overrides = [Parameter("bag_path", value=str(path)), *(Parameter(k, value=v) for k, v in params.items())]
    node = RecorderNode(parameter_overrides=overrides)
    node._recorder.add_topic("/quad/odom", "nav_msgs/msg/Odometry")
    node._recorded["/quad/odom"] = None  # as if discovered (stamped: no clock mapping involved)
    for data in odometry:
        node._on_message("/quad/odom", True, data, {"source_timestamp": 0})
    node.close()
    times: dict[str, list[int]] = {}
    with AnyReader([path]) as reader:
        for conn, t_ns, _ in reader.messages():
            times.setdefault(conn.topic, []).append(t_ns)
    return times


def test_at_100_hz_a_scene_every_tenth_odometry(rclpy_context, tmp_path):
    times = _record(tmp_path / "a.mcap", [_odom(k * 10_000_000, 0.01 * k) for k in range(100)])
    assert len(times["/quad/odom"]) == 100 and len(times["/tf"]) == 100
    assert times["/nnmpc/scene"] == [k * 100_000_000 for k in range(10)]


def test_scene_period_zero_draws_one_per_odometry_and_none_for_a_nan_pose(rclpy_context, tmp_path):
    odometry = [_odom(k * 10_000_000, math.nan if k == 3 else 0.0) for k in range(6)]
    times = _record(tmp_path / "b.mcap", odometry, scene_period_s=0.0)
    assert times["/nnmpc/scene"] == [k * 10_000_000 for k in range(6) if k != 3]


def test_scene_false_records_no_scene(rclpy_context, tmp_path):
    times = _record(tmp_path / "c.mcap", [_odom(0, 0.0)], scene=False)
    assert "/nnmpc/scene" not in times and times["/quad/odom"] == [0]


def test_a_bad_vehicle_is_refused_before_the_bag_is_touched(rclpy_context, tmp_path):
    bag = tmp_path / "kept.mcap"
    bag.write_bytes(b"an earlier flight")
    overrides = [Parameter("bag_path", value=str(bag)), Parameter("vehicle", value="no_such_vehicle")]
    with pytest.raises(RecorderError, match=r"parameter 'vehicle'.*no_such_vehicle"):
        RecorderNode(parameter_overrides=overrides)
    assert bag.read_bytes() == b"an earlier flight"


def test_incompatible_policy_follows_dds_request_offer_rules():
    from rclpy.qos import DurabilityPolicy as D
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy as R

    from nnmpc_controller.nodes.recorder import incompatible_policy

    def qos(r: R, d: D) -> QoSProfile:
        return QoSProfile(depth=10, reliability=r, durability=d)

    assert incompatible_policy(qos(R.RELIABLE, D.VOLATILE), qos(R.BEST_EFFORT, D.VOLATILE)) == "RELIABILITY"
    assert incompatible_policy(qos(R.RELIABLE, D.TRANSIENT_LOCAL), qos(R.RELIABLE, D.VOLATILE)) == "DURABILITY"
    assert incompatible_policy(qos(R.BEST_EFFORT, D.VOLATILE), qos(R.RELIABLE, D.TRANSIENT_LOCAL)) is None
    assert incompatible_policy(qos(R.RELIABLE, D.VOLATILE), qos(R.RELIABLE, D.TRANSIENT_LOCAL)) is None


@pytest.mark.graph
def test_a_publisher_the_recorder_cannot_take_is_named_once_and_its_subscription_has_no_event_handlers(
    rclpy_context, tmp_path
):
    """The recorder's subscriptions carry no QoS event handlers (no waitables for its executor to visit); a
    best-effort publisher that joins a topic recorded as reliable is named in one warning all the same."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    probe = rclpy_context.create_node("incompatible_probe")
    reliable = probe.create_publisher(String, "/recorded_probe", QoSProfile(depth=10))
    node = RecorderNode(parameter_overrides=[Parameter("bag_path", value=str(tmp_path / "q.mcap"))])
    told: list[str] = []
    logger = node.get_logger()
    node.get_logger = lambda: type("L", (), {"warning": lambda _, m: told.append(m), "info": logger.info})()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(probe)

    def spin_until(condition, timeout=20.0) -> bool:
        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return condition()

    try:
        assert spin_until(lambda: "/recorded_probe" in node._recorded), "never subscribed"
        sub = node._recorded["/recorded_probe"]
        assert not sub.event_handlers and sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        reliable.publish(String(data="kept"))
        probe.create_publisher(
            String, "/recorded_probe", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        assert spin_until(lambda: told), "the best-effort publisher was not named"
        spin_until(lambda: False, timeout=1.0)  # more discovery passes: still one warning
        assert len(told) == 1, told
        assert "'/recorded_probe' (node incompatible_probe)" in told[0] and "RELIABILITY" in told[0]
    finally:
        executor.shutdown()
        node.close()
        node.destroy_node()
        probe.destroy_node()
