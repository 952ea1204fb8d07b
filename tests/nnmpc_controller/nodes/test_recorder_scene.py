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
