"""The traj_gen node passes the speed-sweep options to the shape, and refuses them for a shape without them."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from capture import Capture
from quad_common.errors import StartupError
from quad_common.horizon_cdr import cdr_to_horizon
from traj_gen import make_trajectory
from traj_gen.node import TrajGenNode


def _horizon_at(node: TrajGenNode, sec: int):
    node._pub.publish = capture = Capture()
    clock = Clock()
    clock.clock.sec = sec
    node._on_clock(clock)
    return cdr_to_horizon(capture.messages[0])  # the CDR bytes traj_gen publishes


def test_a_circle_is_flown_with_the_given_radius_height_and_speed(rclpy_context):
    overrides = [
        Parameter("trajectory", value="circle"),
        Parameter("radius", value=4.0),
        Parameter("height", value=6.0),
        Parameter("speed", value=6.0),
    ]
    node = TrajGenNode(parameter_overrides=overrides)
    try:
        h = _horizon_at(node, 10)  # past the ramp (4.5 s at 6 m/s): constant speed
        want = make_trajectory("circle", radius=4.0, height=6.0, speed=6.0)
        np.testing.assert_allclose(h.position[5], want(10.5).position, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(h.velocity[0]), 6.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(h.position[:, :2], axis=1), 4.0, atol=1e-9)
        np.testing.assert_allclose(h.position[:, 2], 6.0, atol=1e-12)
    finally:
        node.destroy_node()


def test_zero_keeps_the_shape_default(rclpy_context):
    node = TrajGenNode(parameter_overrides=[Parameter("trajectory", value="lemniscate")])
    try:
        h = _horizon_at(node, 20)
        np.testing.assert_allclose(h.position[0], make_trajectory("lemniscate")(20.0).position, atol=1e-12)
    finally:
        node.destroy_node()


def test_a_sweep_option_on_a_shape_without_it_is_refused_by_name(rclpy_context):
    with pytest.raises(StartupError, match="speed"):
        TrajGenNode(parameter_overrides=[Parameter("trajectory", value="rd1"), Parameter("speed", value=3.0)])
