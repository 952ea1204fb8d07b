"""State <-> odometry: REP 103/105 frames, exact round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common.conversions import euler_from_quaternion, odometry_to_state, quaternion_from_euler, state_to_odometry


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for phi, theta, psi in zip(rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)):
        q = quaternion_from_euler(phi, theta, psi)
        assert math.fsum(c * c for c in q) == pytest.approx(1.0)
        np.testing.assert_allclose(euler_from_quaternion(*q), (phi, theta, psi), atol=1e-9)


def test_odometry_round_trip_and_body_frame_twist():
    rng = np.random.default_rng(1)
    s = np.r_[rng.normal(0, 3, 3), 0.2, -0.3, 2.5, rng.normal(0, 2, 3), rng.normal(0, 1, 3)]
    msg = state_to_odometry(s, 1_234_567_890)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 234_567_890)
    assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
    np.testing.assert_allclose(odometry_to_state(msg), s, atol=1e-12)


def test_twist_is_in_the_body_frame():
    s = np.zeros(12)
    s[5] = math.pi / 2  # nose along world +y
    s[6] = 1.0  # moving along world +x = the body's right = -y_body (FLU)
    msg = state_to_odometry(s, 0)
    v = msg.twist.twist.linear
    np.testing.assert_allclose([v.x, v.y, v.z], [0.0, -1.0, 0.0], atol=1e-12)


def test_non_finite_odometry_is_rejected():
    msg = state_to_odometry(np.zeros(12), 0)
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        odometry_to_state(msg)
    msg = state_to_odometry(np.zeros(12), 0)
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(ValueError, match="orientation"):
        odometry_to_state(msg)


@pytest.mark.parametrize(
    "field, value, word",
    [
        ("position", 2e6, "position 2e\\+06 m is beyond"),
        ("velocity", -5e3, "velocity 5e\\+03 m/s is beyond"),
        ("rate", 1e154, "body rate 1e\\+154 rad/s is beyond"),
    ],
)
def test_odometry_beyond_any_flight_is_rejected_naming_the_field(field, value, word):
    msg = state_to_odometry(np.r_[0.0, 0.0, 3.0, np.zeros(9)], 0)
    target = {"position": msg.pose.pose.position, "velocity": msg.twist.twist.linear, "rate": msg.twist.twist.angular}[
        field
    ]
    target.y = value
    with pytest.raises(ValueError, match=word):
        odometry_to_state(msg)
