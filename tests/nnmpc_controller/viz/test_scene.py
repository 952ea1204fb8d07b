"""The scene (visualization_msgs/MarkerArray) against exact answers, decoded by rclpy's own C type support."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Transform
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from nnmpc_controller.viz.scene import ScenePainter, arm_pose
from quad_common import load_vehicle


def _odom(t_ns: int, x: float, y: float, z: float) -> bytes:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, z
    msg.pose.pose.orientation.w = 1.0
    return serialize_message(msg)


def _scene(data: bytes) -> dict[str, list[Marker]]:
    out: dict[str, list[Marker]] = {}
    for marker in deserialize_message(data, MarkerArray).markers:
        out.setdefault(marker.ns, []).append(marker)
    return out


def _quat_rotate(q, v):
    x, y, z, w = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ np.asarray(v)


@pytest.mark.parametrize("name", ["paper", "hummingbird", "crazyflie"])
def test_each_arm_reaches_its_rotor_and_each_disc_sits_on_it(name):
    vehicle = load_vehicle(name)
    scene = _scene(ScenePainter(vehicle).on_odometry(_odom(0, 0.0, 0.0, 0.0)))
    markers = {m.id: m for m in scene["vehicle"]}
    n = len(vehicle.rotors)
    assert sorted(markers) == list(range(1 + 2 * n))
    assert all(m.header.frame_id == "base_link" and m.frame_locked for m in markers.values())
    for i, rotor in enumerate(vehicle.rotors):
        arm, disc = markers[1 + i], markers[1 + n + i]
        assert (arm.type, disc.type) == (Marker.CUBE, Marker.CYLINDER)
        centre = np.array([arm.pose.position.x, arm.pose.position.y, arm.pose.position.z])
        q = (arm.pose.orientation.x, arm.pose.orientation.y, arm.pose.orientation.z, arm.pose.orientation.w)
        tip = centre + _quat_rotate(q, [arm.scale.x / 2.0, 0.0, 0.0])  # the arm's long axis is its x
        np.testing.assert_allclose(tip, [rotor.position[0], rotor.position[1], 0.0], atol=1e-12)
        assert (disc.pose.position.x, disc.pose.position.y) == (rotor.position[0], rotor.position[1])
    assert arm_pose(3.0, 4.0)[2] == 5.0 and arm_pose(0.0, 1.0)[1][2] == pytest.approx(math.sin(math.pi / 4))


def test_the_flown_line_keeps_one_point_per_period_and_ends_at_the_vehicle():
    painter = ScenePainter(load_vehicle("paper"), history_s=1.0, history_period_s=0.1)
    for k in range(250):  # 100 Hz for 2.5 s
        scene = _scene(painter.on_odometry(_odom(k * 10_000_000, 0.01 * k, 0.0, 1.0)))
    points = [(p.x, p.y, p.z) for p in scene["flown_path"][0].points]
    # ten history points (1 s at 0.1 s: ticks 150, 160, ..., 240) and the vehicle now (tick 249)
    assert points == [(0.01 * k, 0.0, 1.0) for k in range(150, 250, 10)] + [(0.01 * 249, 0.0, 1.0)]
    assert scene["flown_path"][0].header.stamp.sec == 2 and scene["flown_path"][0].header.stamp.nanosec == 490_000_000
    # time going back (a new flight): the history starts again
    again = _scene(painter.on_odometry(_odom(0, 5.0, 5.0, 5.0)))
    assert [(p.x, p.y, p.z) for p in again["flown_path"][0].points] == [(5.0, 5.0, 5.0)]


def test_reference_and_prediction_lines_are_the_messages_positions():
    painter = ScenePainter(load_vehicle("paper"))
    reference = MultiDOFJointTrajectory()
    for j in range(3):
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = [Transform()]
        point.transforms[0].translation.x, point.transforms[0].translation.z = 1.0 + j, 0.5 * j
        reference.points.append(point)
    path = Path()
    for j in range(4):
        pose = PoseStamped()
        pose.pose.position.y = -0.25 * j
        path.poses.append(pose)
    painter.on_reference(serialize_message(reference))
    painter.on_predicted_path(serialize_message(path))
    scene = _scene(painter.on_odometry(_odom(100_000_000, 0.0, 0.0, 0.0)))
    assert [(p.x, p.y, p.z) for p in scene["reference"][0].points] == [
        (1.0, 0.0, 0.0),
        (2.0, 0.0, 0.5),
        (3.0, 0.0, 1.0),
    ]
    assert [(p.x, p.y, p.z) for p in scene["predicted"][0].points] == [(0.0, -0.25 * j, 0.0) for j in range(4)]
    assert {m.header.frame_id for ns in ("flown_path", "reference", "predicted") for m in scene[ns]} == {"world"}
    assert all(m.type == Marker.LINE_STRIP and m.scale.x > 0 for ns in ("reference", "predicted") for m in scene[ns])


def test_a_horizon_of_the_stack_is_drawn_from_its_bytes_as_the_type_store_reads_it():
    """traj_gen's horizon goes through cdr_to_horizon (the fast path); the points are the message's."""
    from quad_common.horizon_cdr import horizon_to_cdr
    from traj_gen import make_trajectory
    from traj_gen.trajectories import sample_horizon

    points = sample_horizon(make_trajectory("rd2"), 3.0, 21, 0.1)
    data = horizon_to_cdr(points, 3_000_000_000, 0.1)
    painter = ScenePainter(load_vehicle("paper"))
    store_read = painter._store.deserialize_cdr

    def odometry_only(raw: bytes, typename: str) -> object:
        assert typename == "nav_msgs/msg/Odometry", f"the type store read a {typename}"  # the fast path did
        return store_read(raw, typename)

    painter._store.deserialize_cdr = odometry_only  # type: ignore[method-assign]
    painter.on_reference(data)
    drawn = [
        (p.x, p.y, p.z) for p in _scene(painter.on_odometry(_odom(3_000_000_000, 0.0, 0.0, 0.0)))["reference"][0].points
    ]
    msg = deserialize_message(data, MultiDOFJointTrajectory)  # rclpy's own reading of the same bytes
    assert drawn == [
        (p.transforms[0].translation.x, p.transforms[0].translation.y, p.transforms[0].translation.z)
        for p in msg.points
    ]
    assert len(drawn) == 21


def test_a_bad_history_is_refused():
    with pytest.raises(ValueError, match="history_s"):
        ScenePainter(load_vehicle("paper"), history_s=0.0)
