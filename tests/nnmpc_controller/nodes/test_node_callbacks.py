"""Node callbacks called directly, in process, with real rclpy nodes (no spinning)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Path
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from capture import Capture
from nnmpc_controller.nodes.controller import ControllerNode
from quad_common import horizon_to_msg, msg_to_horizon
from quad_common.conversions import command_stamp_ns, command_to_msg, state_to_odometry
from quad_common.ros_support import StartupError
from quad_sim.node import QuadSimNode, parse_subscriber_gate
from traj_gen import make_trajectory, sample_horizon
from traj_gen.node import TrajGenNode


@pytest.fixture
def sim_node(rclpy_context):
    node = QuadSimNode()
    yield node
    node.destroy_node()


@pytest.fixture
def controller_node(rclpy_context):
    node = ControllerNode(parameter_overrides=[Parameter("controller", value="geometric")])
    node._cmd_pub.publish = Capture()
    node._diag_pub.publish = Capture()
    yield node
    node.destroy_node()


def _cmd(values, stamp_ns: int | None = None) -> Float64MultiArray:
    if stamp_ns is not None:
        return command_to_msg(values, stamp_ns)
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    return msg


def test_sim_rejects_bad_commands_and_holds_the_last_valid_one(sim_node):
    sim_node._on_command(_cmd([5.0, 5.0, 5.0, 5.0]))
    assert sim_node.u.tolist() == [5.0] * 4
    for bad in ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0, 5.0], [math.nan, 1.0, 1.0, 1.0], [math.inf, 1.0, 1.0, 1.0], []):
        sim_node._on_command(_cmd(bad))
        assert sim_node.u.tolist() == [5.0] * 4
    assert sim_node.counts["rejected"] == 5


def test_lockstep_sim_applies_only_the_command_of_its_tick(sim_node):
    sim_node._tick_stamp = 500_000_000
    sim_node._on_command(_cmd([6.0] * 4, stamp_ns=400_000_000))  # a late answer to the previous tick
    assert not sim_node._fresh_command and sim_node.u.tolist() == [4.905] * 4
    assert sim_node.counts["stale"] == 1
    sim_node._on_command(_cmd([5.0] * 4, stamp_ns=500_000_000))
    assert sim_node._fresh_command and sim_node.u.tolist() == [5.0] * 4
    sim_node._fresh_command = False
    sim_node._on_command(_cmd([5.5] * 4))  # untagged (a hand-typed command) counts for the current tick
    assert sim_node._fresh_command and sim_node.u.tolist() == [5.5] * 4


def test_command_tick_tag_round_trip():
    msg = command_to_msg([1, 2, 3, 4], 1_234_000_000)
    assert command_stamp_ns(msg) == 1_234_000_000 and list(msg.data) == [1.0, 2.0, 3.0, 4.0]
    assert command_stamp_ns(_cmd([1, 2, 3, 4])) is None


def test_sim_clips_out_of_range_commands_and_counts_them(sim_node):
    sim_node._on_command(_cmd([-1.0, 12.0, 3.0, 9.0]))
    assert sim_node.u.tolist() == [0.0, 9.0, 3.0, 9.0]
    assert sim_node.counts["clipped"] == 1 and sim_node.counts["rejected"] == 0


def test_sim_seed_is_read_only(sim_node):
    result = sim_node.set_parameters([Parameter("seed", value=7)])[0]
    assert not result.successful


def test_sim_rejects_an_invalid_mass_update_and_keeps_the_old_value(sim_node):
    result = sim_node.set_parameters([Parameter("m", value=-2.0)])[0]
    assert not result.successful
    result = sim_node.set_parameters([Parameter("m", value=20.0)])[0]  # hover would need u > 9
    assert not result.successful and "'m'" in result.reason
    assert sim_node.sim.params.m == 2.0
    assert sim_node.set_parameters([Parameter("m", value=2.5)])[0].successful
    assert sim_node.sim.params.m == 2.5


def test_subscriber_gate_parsing():
    assert parse_subscriber_gate(["/a:2", "", "/b/c@recorder"]) == (("/a", "2"), ("/b/c", "@recorder"))
    for bad in ("a:2", "/a:x", "/a@"):
        with pytest.raises(StartupError, match="start_when_subscribed"):
            parse_subscriber_gate([bad])


def test_traj_gen_publishes_the_horizon_for_each_new_clock(rclpy_context):
    node = TrajGenNode()
    try:
        node._pub.publish = capture = Capture()
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = 1, 500_000_000
        node._on_clock(clock)
        node._on_clock(clock)  # the same time again: nothing new
        assert len(capture.messages) == 1
        sent = capture.messages[0]  # the message's CDR bytes (quad_common.horizon_cdr), as rclpy would send them
        h = msg_to_horizon(deserialize_message(sent, MultiDOFJointTrajectory))
        assert len(h) == 21 and h.stamp_ns == 1_500_000_000
        np.testing.assert_allclose(h.position[3], make_trajectory("rd1")(1.8).position, atol=1e-12)
    finally:
        node.destroy_node()


def _reference(t: float):
    return horizon_to_msg(sample_horizon(make_trajectory("hover"), t, 21, 0.1), round(t * 1e9), 0.1)


def test_controller_ticks_when_odometry_and_reference_of_the_tick_are_in(controller_node):
    node = controller_node
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0))
    assert not node._cmd_pub.publish.messages  # waits for the reference of tick 0
    node._on_reference(_reference(0.0))
    cmd = node._cmd_pub.publish.messages[-1]
    np.testing.assert_allclose(cmd.data, [4.905] * 4, atol=1e-12)
    diag = node._diag_pub.publish.messages[-1]
    assert diag.status[0].level == b"\x00" and diag.header.stamp.sec == 0
    keys = {kv.key for kv in diag.status[0].values}
    assert {"compute_ms", "tick_stamp_ns", "u1", "guard"} <= keys


def test_controller_counts_an_odometry_period_that_disagrees_with_dt(controller_node):
    node = controller_node
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0))
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 100_000_000))
    assert node.counts["period_mismatch"] == 0
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 150_000_000))
    assert node.counts["period_mismatch"] == 1


def test_controller_answers_bad_odometry_with_hover_and_an_error(controller_node):
    node = controller_node
    odom = state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0)
    odom.pose.pose.position.z = math.nan
    node._on_odom(odom)
    cmd = node._cmd_pub.publish.messages[-1]
    assert all(math.isfinite(v) for v in cmd.data)
    np.testing.assert_allclose(cmd.data, [4.905] * 4)
    assert node._diag_pub.publish.messages[-1].status[0].level == b"\x02"
    assert node.counts["bad_odometry"] == 1


def test_controller_without_reference_holds_position(controller_node):
    node = controller_node
    state = np.r_[1.0, 2.0, 3.0, np.zeros(9)]
    node._on_odom(state_to_odometry(state, 0))
    node._maybe_tick(force=True)
    np.testing.assert_allclose(node._cmd_pub.publish.messages[-1].data, [4.905] * 4, atol=1e-12)
    assert node.counts["no_reference"] == 1
    assert node._diag_pub.publish.messages[-1].status[0].level == b"\x01"


def test_controller_uses_a_late_reference_shifted_to_now(controller_node):
    node = controller_node
    traj = make_trajectory("rd1")
    node._on_reference(horizon_to_msg(sample_horizon(traj, 0.0, 21, 0.1), 0, 0.1))
    state = np.r_[traj(0.3).position, np.zeros(9)]
    node._on_odom(state_to_odometry(state, 300_000_000))
    assert not node._cmd_pub.publish.messages  # still hoping for the tick's own reference
    node._maybe_tick(force=True)
    assert node.counts["late_reference"] == 1 and len(node._cmd_pub.publish.messages) == 1
    # The command equals what the controller gives for the reference sampled at 0.3 s itself.
    from nnmpc_controller.analysis.harness import horizon_from_trajectory
    from nnmpc_controller.controllers import make_controller

    expected = make_controller("geometric", node.params).compute(state, horizon_from_trajectory(traj, 0.3, 21, 0.1)).u
    np.testing.assert_allclose(node._cmd_pub.publish.messages[0].data, expected, atol=1e-9)


def test_controller_publishes_the_predicted_path_when_it_has_one(controller_node):
    from nnmpc_controller.controllers import ControlOutput

    node = controller_node
    node._path_pub.publish = capture = Capture()
    predicted = np.array([[0.0, 0.0, 3.0], [0.1, 0.0, 3.0], [0.2, 0.1, 3.1]])
    node.controller.compute = lambda state, ref: ControlOutput(u=np.full(4, 4.905), predicted_positions=predicted)
    node._on_reference(_reference(0.0))
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0))
    path = deserialize_message(capture.messages[-1], Path)  # published as its CDR bytes
    assert path.header.frame_id == "world" and len(path.poses) == 3
    np.testing.assert_allclose(
        [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses], predicted
    )
    assert [p.header.stamp.nanosec for p in path.poses] == [0, 100_000_000, 200_000_000]


def test_a_non_finite_prediction_publishes_the_command_and_no_path(controller_node):
    from nnmpc_controller.controllers import ControlOutput

    node = controller_node
    node._path_pub.publish = paths = Capture()
    predicted = np.array([[0.0, 0.0, 3.0], [np.nan, 0.0, 3.0]])
    node.controller.compute = lambda state, ref: ControlOutput(u=np.full(4, 4.905), predicted_positions=predicted)
    node._on_reference(_reference(0.0))
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0))
    assert not paths.messages
    np.testing.assert_allclose(node._cmd_pub.publish.messages[-1].data, [4.905] * 4)


def test_controller_survives_a_controller_bug(controller_node):
    node = controller_node

    def broken(state, reference):
        raise KeyError("bug")

    node.controller.compute = broken
    node._on_reference(_reference(0.0))
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 0))
    np.testing.assert_allclose(node._cmd_pub.publish.messages[-1].data, [4.905] * 4)
    status = node._diag_pub.publish.messages[-1].status[0]
    assert status.level == b"\x02" and "controller failed" in status.message


def test_controller_waits_longer_for_the_first_reference_than_for_later_ones(controller_node):
    import time as _time

    node = controller_node
    state = np.r_[1.0, 2.0, 3.0, np.zeros(9)]
    node._on_odom(state_to_odometry(state, 0))
    node._pending = (0, state, _time.monotonic() - 1.0)  # 1 s waited: more than reference_wait_s (0.5 s)
    node._on_wall_timer()
    assert not node._cmd_pub.publish.messages  # but no reference ever came: keep waiting (first_reference_wait_s = 5 s)
    node._pending = (0, state, _time.monotonic() - 6.0)
    node._on_wall_timer()
    assert node.counts["no_reference"] == 1 and len(node._cmd_pub.publish.messages) == 1
    node._on_reference(_reference(0.0))
    node._on_odom(state_to_odometry(state, 500_000_000))
    node._pending = (500_000_000, state, _time.monotonic() - 1.0)  # with a reference in hand, 0.5 s is the limit
    node._on_wall_timer()
    assert node.counts["late_reference"] == 1


def test_controller_watchdog_runs_on_every_simulated_clock_update_and_its_timer_only_on_system_time(controller_node):
    """Under use_sim_time the odometry watchdog runs in the clock's own update (no timer pass each tick): a
    /clock that moves past odom_timeout_s with no odometry gives the safe command then and there."""
    from rclpy.time import Time

    node, clock = controller_node, controller_node.get_clock()
    assert not node._watchdog_timer.is_canceled()  # system time: the timer watches
    node.set_parameters([Parameter("use_sim_time", value=True)])
    assert clock.ros_time_is_active and node._watchdog_timer.is_canceled()
    timeout_ns = round(node.config.odom_timeout_s * 1e9)
    clock.set_ros_time_override(Time(nanoseconds=1_000_000_000))
    node._on_odom(state_to_odometry(np.r_[0, 0, 3.0, np.zeros(9)], 1_000_000_000))
    sent = len(node._cmd_pub.publish.messages)
    clock.set_ros_time_override(Time(nanoseconds=1_000_000_000 + timeout_ns - 1))  # not yet
    assert node.counts["odom_timeout"] == 0 and len(node._cmd_pub.publish.messages) == sent
    clock.set_ros_time_override(Time(nanoseconds=1_000_000_000 + timeout_ns))
    assert node.counts["odom_timeout"] == 1
    np.testing.assert_allclose(node._cmd_pub.publish.messages[-1].data, [4.905] * 4)
    node.set_parameters([Parameter("use_sim_time", value=False)])
    assert not clock.ros_time_is_active and not node._watchdog_timer.is_canceled()


def test_a_physical_parameter_change_builds_the_sim_s_compiled_loop_then_not_in_a_tick(sim_node, monkeypatch):
    """The builtin plant's compiled RK4 is built when the constants change (and before tick 0), not in the next
    tick's step, where its 30-60 ms would make a realtime tick late."""
    import quad_common.symbolic as symbolic

    built: list[float] = []
    real = symbolic.CompiledRK4

    class Counted(real):  # type: ignore[misc, valid-type]
        def __init__(self, params, *args):
            built.append(params.A_k)
            super().__init__(params, *args)

    monkeypatch.setattr(symbolic, "CompiledRK4", Counted)
    assert sim_node.set_parameters([Parameter("A_k", value=0.123)])[0].successful
    assert built == [0.123]
    sim_node.sim.step(sim_node.u, sim_node.config.period_ns * 1e-9)  # asks for that loop: built already
    assert built == [0.123]
