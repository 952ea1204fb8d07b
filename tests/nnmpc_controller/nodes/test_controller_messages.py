"""The controller's predicted path as CDR bytes: rclpy's serialisation of the same nav_msgs/Path, to the byte but
for the alignment padding (zeros here; rclpy's serialiser leaves whatever its buffer held)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message

from nnmpc_controller.nodes.controller_messages import FRAME_ID, path_cdr


def _path(t_ns: int, positions: np.ndarray, dt: float) -> Path:
    """The message built field by field, as the node built it before (a PoseStamped per point)."""
    path = Path()
    path.header.stamp.sec, path.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    path.header.frame_id = FRAME_ID
    for j, (x, y, z) in enumerate(positions):
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(t_ns + round(j * dt * 1e9), 1_000_000_000)
        pose.header.frame_id = FRAME_ID
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = float(x), float(y), float(z)
        pose.pose.orientation.w = 1.0
        path.poses.append(pose)
    return path


@pytest.mark.parametrize(
    ("n", "t_ns", "dt"), [(1, 0, 0.1), (3, 1_950_000_000, 0.1), (21, 7_300_000_000, 0.1), (51, 12_340_000_000, 0.01)]
)
def test_the_path_s_bytes_are_rclpy_s_serialisation_of_the_same_message(n, t_ns, dt) -> None:
    positions = np.random.default_rng(n).normal(size=(n, 3)) * 10.0
    data, expected = path_cdr(t_ns, positions, dt), _path(t_ns, positions, dt)
    assert data is not None and len(data) == len(serialize_message(expected))
    back = deserialize_message(data, Path)
    assert back == expected  # every field
    np.testing.assert_array_equal(
        [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in back.poses], positions
    )
    assert back.poses[-1].header.stamp.nanosec == (t_ns + round((n - 1) * dt * 1e9)) % 1_000_000_000


@pytest.mark.parametrize("positions", [np.array([[0.0, np.nan, 1.0]]), np.zeros((3, 2)), np.zeros(3)])
def test_no_path_from_a_prediction_that_is_not_finite_n_by_3(positions) -> None:
    assert path_cdr(0, positions, 0.1) is None


def test_no_path_whose_stamps_a_ros_time_cannot_carry() -> None:
    """The fuzzed odometry at 2^31 - 2 s: its 21-point path at 0.1 s would end past int32 seconds."""
    end_ns = 2**31 * 1_000_000_000
    assert path_cdr(end_ns - 2_000_000_001, np.zeros((21, 3)), 0.1) is not None  # its last point: 1 ns before
    assert path_cdr(end_ns - 2_000_000_000, np.zeros((21, 3)), 0.1) is None
    assert path_cdr(-1, np.zeros((1, 3)), 0.1) is None
