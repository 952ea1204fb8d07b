"""The reference horizon's CDR codec (quad_common.horizon_cdr) against rclpy's serializer and msg_to_horizon."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_common.errors import HorizonError
from quad_common.horizon import horizon_to_msg, msg_to_horizon
from quad_common.horizon_cdr import cdr_to_horizon, horizon_to_cdr
from traj_gen import make_trajectory, sample_horizon


def _same(a, b) -> bool:
    return a.stamp_ns == b.stamp_ns and a.dt == b.dt and all(np.array_equal(x, y) for x, y in zip(a[2:], b[2:]))


@pytest.mark.parametrize("name, t, n, dt", [("rd1", 0.0, 21, 0.1), ("rd2", 7.3, 21, 0.1), ("rd3", 2.05, 51, 0.01)])
def test_encoding_is_the_message_and_decoding_is_msg_to_horizon_to_the_bit(name, t, n, dt):
    points = sample_horizon(make_trajectory(name), t, n, dt)
    t_ns = round(t * 1e9)
    data = horizon_to_cdr(points, t_ns, dt, "odom")
    msg = horizon_to_msg(points, t_ns, dt, "odom")
    assert deserialize_message(data, MultiDOFJointTrajectory) == msg  # every field, as rclpy reads the bytes
    assert len(data) == len(serialize_message(msg))  # (rclpy leaves its padding bytes unset: not compared)
    assert _same(cdr_to_horizon(data), msg_to_horizon(msg))
    assert _same(cdr_to_horizon(serialize_message(msg)), msg_to_horizon(msg))  # rclpy's own bytes


def test_any_publisher_s_layout_decodes_as_the_message_does():
    """Points without velocities, with two twists, several joints: the field-by-field walk."""
    msg = horizon_to_msg(sample_horizon(make_trajectory("rd2"), 1.0, 5, 0.1), 10**9, 0.1)
    msg.joint_names = ["base_link", "other"]
    msg.points[1].velocities = []
    msg.points[2].accelerations = [msg.points[2].accelerations[0]] * 2
    assert _same(cdr_to_horizon(serialize_message(msg)), msg_to_horizon(msg))


@pytest.mark.parametrize(
    "edit, why",
    [
        (lambda m: m.points.clear(), "reference horizon is empty"),
        (lambda m: m.points[3].transforms.append(m.points[3].transforms[0]), "reference point 3 has 2 transforms"),
        (lambda m: setattr(m.points[2].transforms[0].rotation, "w", 0.0), "reference point 2 has no orientation"),
        (lambda m: setattr(m.points[1].transforms[0].translation, "x", float("nan")), "non-finite"),
        (lambda m: setattr(m.points[4].time_from_start, "sec", 9), "not evenly spaced"),
    ],
)
def test_a_bad_horizon_is_refused_with_the_message_decoder_s_reason(edit, why):
    msg = horizon_to_msg(sample_horizon(make_trajectory("rd1"), 0.0, 6, 0.1), 0, 0.1)
    edit(msg)
    data = serialize_message(msg)
    with pytest.raises(HorizonError, match=why):
        cdr_to_horizon(data)
    with pytest.raises(HorizonError, match=why):
        msg_to_horizon(msg)


def test_bytes_that_are_not_a_whole_message_are_a_horizon_error_at_every_cut():
    data = horizon_to_cdr(sample_horizon(make_trajectory("rd1"), 0.0, 4, 0.1), 0, 0.1)
    for cut in range(len(data)):
        with pytest.raises(HorizonError):
            cdr_to_horizon(data[:cut])
    with pytest.raises(HorizonError, match="not little-endian CDR"):
        cdr_to_horizon(b"\x00\x00\x00\x00" + data[4:])
    corrupt = bytearray(data)
    corrupt[44:48] = (2**31).to_bytes(4, "little")  # the number of points
    with pytest.raises(HorizonError, match="a sequence of 2147483648 elements"):
        cdr_to_horizon(bytes(corrupt))
