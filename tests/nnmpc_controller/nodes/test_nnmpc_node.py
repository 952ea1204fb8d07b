"""The controller node running the NNMPC: diagnostics, parameters, and the odometry/reference watchdogs.

Callbacks are called directly where only the node's logic is under test; the
watchdog runs through real DDS and a simulated /clock, since it lives on the
node's sim-time timer.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from capture import Capture
from nnmpc_controller.learning.artifact import load_artifact
from nnmpc_controller.nodes.controller import ControllerNode
from quad_common import QuadParams, horizon_to_msg, hover_state
from quad_common.conversions import command_stamp_ns, ns_to_stamp, state_to_odometry
from quad_common.ros_support import StartupError, graph_qos
from traj_gen import make_trajectory, sample_horizon

P = QuadParams()
HOVER = P.hover_input
ERROR, WARN = b"\x02", b"\x01"


@pytest.fixture
def nnmpc_node(rclpy_context):
    node = ControllerNode()  # the default controller: the NNMPC with the shipped model
    node._cmd_pub.publish = Capture()
    node._diag_pub.publish = Capture()
    node._path_pub.publish = Capture()
    yield node
    node.destroy_node()


def _hold_reference(t: float, position=(0.0, 0.0, 3.0)):
    traj = make_trajectory("hover", offset=(position[0], position[1], position[2] - 3.0))
    return horizon_to_msg(sample_horizon(traj, t, 21, 0.1), round(t * 1e9), 0.1)


def _values(diag) -> dict[str, str]:
    return {kv.key: kv.value for kv in diag.status[0].values}


def test_nnmpc_tick_publishes_every_diagnostic_and_the_predicted_path(nnmpc_node):
    node = nnmpc_node
    assert node.controller.name == "nnmpc"
    node._on_reference(_hold_reference(0.0))
    node._on_odom(state_to_odometry(hover_state((0, 0, 3.0)), 0))
    cmd = node._cmd_pub.publish.messages[-1]
    assert all(math.isfinite(v) and P.u_min <= v <= P.u_max for v in cmd.data)
    values = _values(node._diag_pub.publish.messages[-1])
    for key in (
        "lin_ms",
        "qp_ms",
        "total_ms",
        "qp_status",
        "qp_iterations",
        "fallback_level",
        "model_id",
        "compute_ms",
    ):
        assert key in values, key
    assert values["qp_status"] == "solved" and float(values["fallback_level"]) == 0.0
    assert values["model_id"] == load_artifact().model_id
    assert float(values["lin_ms"]) + float(values["qp_ms"]) <= float(values["total_ms"]) + 1e-6
    path = deserialize_message(node._path_pub.publish.messages[-1], Path)  # published as its CDR bytes
    assert len(path.poses) == node.controller.config.horizon + 1


def test_with_rti_the_node_prepares_the_next_tick_after_the_command_and_commands_what_the_harness_does(nnmpc_node):
    """mpc.linearisation = rti: after each command the node runs the controller's preparation (the next
    diagnostics say it was done before their tick, and how long it took); the commands are bit for bit those
    of the same controller in process, which prepares inside compute()."""
    from nnmpc_controller.controllers.cascade_mpc import CascadeMPC, MPCConfig

    node = nnmpc_node
    # No time budget: under load, a tick over it would fall back in the node and not in process, or the other way.
    settings = [Parameter("mpc.linearisation", value="rti"), Parameter("mpc.time_budget_ms", value=1e5)]
    assert node.set_parameters_atomically(settings).successful
    given = []  # what the node hands its controller (the odometry and horizon as it decoded them)
    compute = node.controller.compute
    node.controller.compute = lambda state, ref: given.append((state, ref)) or compute(state, ref)
    in_process = CascadeMPC(load_artifact().model, P, MPCConfig(linearisation="rti", time_budget_ms=1e5))
    traj = make_trajectory("rd1")
    state = traj.start_state()
    for k in range(4):
        t = 0.1 * k
        node._on_reference(horizon_to_msg(sample_horizon(traj, t, 21, 0.1), round(t * 1e9), 0.1))
        node._on_odom(state_to_odometry(state, round(t * 1e9)))
        values = _values(node._diag_pub.publish.messages[-1])
        sent = np.array(node._cmd_pub.publish.messages[-1].data)
        np.testing.assert_array_equal(sent, in_process.compute(*given[-1]).u)
        assert node.controller._prepared is not None  # prepared for the next tick, before it came
        if k == 0:
            assert "prepare_ms" not in values
        else:
            assert float(values["prepared_early"]) == 1.0 and float(values["prepare_ms"]) > 0.0
        state = state + 0.01 * k * np.r_[np.zeros(6), 1.0, -1.0, 0.5, np.zeros(3)]  # not the predicted state


@pytest.mark.parametrize(
    "name,value,word",
    [
        ("mpc.horizon", 0, "mpc.horizon"),  # below the declared range
        ("mpc.control_horizon", 30, "control_horizon"),  # in range, but more than the horizon
        ("mpc.horizon", 10, "attitude_horizon"),  # in range, but shorter than the attitude stage's 20
        ("mpc.q_position", [1.0, 2.0], "q_position"),  # wrong length
        ("mpc.du_max", math.nan, "du_max"),
        ("mpc.linearisation", "exact", "linearisation"),
        ("model_path", "/nonexistent/model", "model_path"),
        ("controller", "geometric", "read-only"),
    ],
)
def test_invalid_parameter_updates_are_rejected_with_a_reason_and_the_old_value_kept(nnmpc_node, name, value, word):
    node = nnmpc_node
    before_value, before_controller = node.get_parameter(name).value, node.controller
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert word in result.reason or (word == "read-only" and "read" in result.reason.lower()), result.reason
    after = node.get_parameter(name).value
    assert (after == before_value) or (
        isinstance(before_value, float) and math.isnan(before_value) and math.isnan(after)
    )
    assert node.controller is before_controller


def test_a_valid_parameter_update_rebuilds_the_controller(nnmpc_node):
    node = nnmpc_node
    # Both horizons at once (one after the other, the horizon would first undercut the attitude horizon and be refused).
    assert node.set_parameters_atomically(
        [Parameter("mpc.horizon", value=15), Parameter("mpc.attitude_horizon", value=15)]
    ).successful
    assert node.controller.config.horizon == 15 and node.controller.config.attitude_horizon == 15
    assert node.set_parameters([Parameter("mpc.horizon", value=25)])[
        0
    ].successful  # longer than the attitude stage: fine
    assert node.controller.config.horizon == 25
    assert node.set_parameters([Parameter("mpc.q_position", value=[1.0, 1.0, 1.0])])[0].successful
    assert node.controller.config.q_position == (1.0, 1.0, 1.0)


@pytest.mark.parametrize(
    "name,value",
    [
        ("mpc.control_horizon", 50),
        ("model_path", "/nonexistent/model"),
        ("mpc.linearisation", "exact"),
        ("mpc.horizon", 1),
    ],
)
def test_bad_values_at_start_up_stop_the_node_naming_the_parameter(rclpy_context, name, value):
    with pytest.raises(StartupError, match=name.replace(".", r"\.")):
        ControllerNode(parameter_overrides=[Parameter(name, value=value)])


def test_a_stale_reference_holds_the_position_where_it_went_stale(nnmpc_node):
    node = nnmpc_node
    node._on_reference(_hold_reference(0.0, (5.0, 5.0, 5.0)))
    state = hover_state((1.0, 2.0, 3.0))
    node._on_odom(state_to_odometry(state, 1_500_000_000))  # the last reference is 1.5 s old (> 1 s)
    assert node.counts["stale_reference"] == 1
    diag = node._diag_pub.publish.messages[-1]
    assert diag.status[0].level == WARN and "stale" in diag.status[0].message
    node._on_odom(state_to_odometry(hover_state((1.2, 2.0, 3.0)), 1_600_000_000))
    np.testing.assert_allclose(node._hold_state[0:3], [1.0, 2.0, 3.0])  # latched, not following the vehicle
    path = deserialize_message(node._path_pub.publish.messages[-1], Path)
    end = path.poses[-1].pose.position
    assert math.dist((end.x, end.y, end.z), (1.0, 2.0, 3.0)) < 0.2  # the plan goes back to the hold point
    node._on_reference(_hold_reference(1.7, (5.0, 5.0, 5.0)))
    node._on_odom(state_to_odometry(hover_state((1.2, 2.0, 3.0)), 1_700_000_000))
    assert node._hold_state is None  # a fresh reference ends the hold


class Driver:
    """Plays the simulator and traj_gen on DDS: publishes /clock, odometry and references; records commands."""

    def __init__(self, rclpy) -> None:
        self.node = rclpy.create_node("watchdog_driver")
        qos = graph_qos()
        self.clock = self.node.create_publisher(Clock, "/clock", qos)
        self.odom = self.node.create_publisher(Odometry, "/quad/odom", qos)
        self.ref = self.node.create_publisher(MultiDOFJointTrajectory, "/quad/reference", graph_qos(latched=True))
        self.commands: list[tuple[int | None, list[float]]] = []
        self.diags: list[tuple[int, bytes, str]] = []
        self.node.create_subscription(
            Float64MultiArray,
            "/quad/rotor_cmd",
            lambda m: self.commands.append((command_stamp_ns(m), list(m.data))),
            qos,
        )
        self.node.create_subscription(
            DiagnosticArray,
            "/nnmpc/diagnostics",
            lambda m: self.diags.append(
                (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.status[0].level, m.status[0].message)
            ),
            qos,
        )

    def publish_clock(self, t_ns: int) -> None:
        msg = Clock()
        ns_to_stamp(t_ns, msg.clock)
        self.clock.publish(msg)


def _spin_until(executor, condition, timeout=20.0) -> bool:
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return condition()


@contextmanager
def _controller_on_dds(rclpy_context):
    """A controller on simulated time and a driver node, spun by one executor, matched both ways."""
    controller = ControllerNode(parameter_overrides=[Parameter("use_sim_time", value=True)])
    driver = Driver(rclpy_context)
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(driver.node)
    try:
        assert _spin_until(
            executor,
            lambda: controller.count_publishers("/quad/odom") and driver.node.count_subscribers("/quad/rotor_cmd"),
        )
        yield controller, driver, executor
    finally:
        executor.shutdown()
        controller.destroy_node()
        driver.node.destroy_node()


@pytest.mark.graph
def test_a_controller_that_fell_behind_ticks_on_the_newest_odometry_only(rclpy_context):
    """Five ticks' references and odometry queue up while the controller is busy (not spun): it then ticks
    once, on the newest odometry with its own reference, and never on the four stale ones (its readers keep
    the last sample only). Keeping every sample, it ticked on all five, each already overtaken."""
    with _controller_on_dds(rclpy_context) as (controller, driver, executor):
        state = hover_state((0.0, 0.0, 3.0))
        driver.publish_clock(0)  # simulated time stays at 0: no odometry watchdog while the queue is built
        driver.ref.publish(_hold_reference(0.0))
        driver.odom.publish(state_to_odometry(state, 0))
        assert _spin_until(executor, lambda: any(s == 0 for s, _ in driver.commands)), "no command for tick 0"
        ticks_before = controller.counts["ticks"]
        stamps = [k * 100_000_000 for k in range(1, 6)]
        for t_ns in stamps:  # all sent, none taken: the controller is not spun meanwhile
            driver.ref.publish(_hold_reference(t_ns * 1e-9))
            driver.odom.publish(state_to_odometry(state, t_ns))
        time.sleep(0.5)  # delivered to the controller's readers
        assert _spin_until(executor, lambda: any(s == stamps[-1] for s, _ in driver.commands)), "no command"
        for _ in range(20):  # anything else that was still queued would be handled here
            executor.spin_once(timeout_sec=0.01)
        answered = sorted({s for s, _ in driver.commands if s is not None and s > 0})
        assert answered == [stamps[-1]], f"commands for the ticks at {answered} (ns); only the newest was due"
        assert controller.counts["ticks"] - ticks_before == 1
        counts = controller.counts
        assert counts["safe_commands"] == 0  # a controlled tick, not a fault
        assert counts["late_reference"] == counts["stale_reference"] == 0  # flown on its own reference
        assert counts["period_mismatch"] == 1  # the skipped ticks are told: 0.5 s since the last odometry


@pytest.mark.graph
def test_odometry_loss_and_bad_odometry_give_the_safe_command_through_dds(rclpy_context):
    with _controller_on_dds(rclpy_context) as (controller, driver, executor):
        state = hover_state((0.0, 0.0, 3.0))

        def tick(k: int, odom: Odometry | None = None) -> None:
            t_ns = k * 100_000_000
            driver.publish_clock(t_ns)
            driver.ref.publish(_hold_reference(k * 0.1))
            driver.odom.publish(odom or state_to_odometry(state, t_ns))
            assert _spin_until(executor, lambda: any(s == t_ns for s, _ in driver.commands)), f"no command for tick {k}"

        for k in range(5):
            tick(k)
        assert controller.counts["safe_commands"] == 0
        # Odometry stops; simulated time goes on in 10 ms steps.
        last_odom_ns = 4 * 100_000_000
        n_before = len(driver.commands)
        safe_at = None
        for step in range(1, 41):
            now = last_odom_ns + step * 10_000_000
            driver.publish_clock(now)
            _spin_until(executor, lambda now=now: controller.get_clock().now().nanoseconds >= now, timeout=2.0)
            executor.spin_once(timeout_sec=0.01)
            safe = [(s, u) for s, u in driver.commands[n_before:] if u == [HOVER] * 4]
            if safe:
                safe_at = safe[0][0]
                break
        assert safe_at is not None, "no safe command after 0.4 s without odometry"
        assert safe_at - last_odom_ns <= 250_000_000, (
            f"safe command {1e-9 * (safe_at - last_odom_ns):.3f} s after the last odometry"
        )
        assert _spin_until(
            executor, lambda: any(level == ERROR and "odometry timeout" in msg for _, level, msg in driver.diags)
        )

        # Odometry back, but non-finite: the safe command at once; then 3 good ones before control resumes.
        bad = state_to_odometry(state, 10 * 100_000_000)
        bad.pose.pose.position.x = math.nan
        tick(10, bad)
        assert [u for s, u in driver.commands if s == 10 * 100_000_000][-1] == [HOVER] * 4
        for k in (11, 12):
            tick(k)
            assert [u for s, u in driver.commands if s == k * 100_000_000][-1] == [HOVER] * 4  # still recovering
        tick(13)
        _spin_until(executor, lambda: any(s == 13 * 100_000_000 for s, _, _ in driver.diags))
        level13 = [(lvl, msg) for s, lvl, msg in driver.diags if s == 13 * 100_000_000][-1]
        assert level13[0] != ERROR and "recovering" not in level13[1], level13
        assert all(math.isfinite(v) and P.u_min <= v <= P.u_max for _, u in driver.commands for v in u)


def test_watchdog_settings_can_be_changed_while_running(nnmpc_node):
    node = nnmpc_node
    assert (
        node.set_parameters([Parameter("odom_timeout_s", value=0.5)])[0].successful
        and node.config.odom_timeout_s == 0.5
    )
    assert (
        not node.set_parameters([Parameter("odom_timeout_s", value=-1.0)])[0].successful
        and node.config.odom_timeout_s == 0.5
    )
    assert node.set_parameters([Parameter("recover_ticks", value=5)])[0].successful and node.config.recover_ticks == 5


@pytest.mark.graph
def test_a_reference_sent_before_the_controller_matched_still_reaches_tick_0(rclpy_context):
    """The start-up race: traj_gen's tick-0 reference goes out before the controller's subscription
    has matched. The reference topic is latched, so the controller still tracks it at tick 0
    instead of holding position (which is what a volatile topic gave under CPU load)."""
    driver = Driver(rclpy_context)
    driver.ref.publish(_hold_reference(0.0, position=(1.0, -2.0, 4.0)))  # nobody is subscribed yet
    # Simulated time (held at 0): on the wall clock the odometry watchdog would see odometry stamped 0 as stale.
    controller = ControllerNode(
        parameter_overrides=[Parameter("controller", value="geometric"), Parameter("use_sim_time", value=True)]
    )
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(driver.node)
    try:
        # Matched (not just seen in the graph): odometry and commands must not be lost themselves.
        assert _spin_until(
            executor,
            lambda: (
                driver.odom.get_subscription_count()
                and controller._cmd_pub.get_subscription_count()
                and controller._diag_pub.get_subscription_count()
            ),
        )
        # Tick 0's odometry, sent again each second until answered: on a busy CI machine the first one
        # could still be lost to a match the counts above did not show (1 clean-clone run in 3). What is
        # under test is the reference, sent once, before the controller existed.
        answered = lambda: any(s == 0 for s, _ in driver.commands) and driver.diags  # noqa: E731
        for _ in range(20):
            driver.publish_clock(0)
            driver.odom.publish(state_to_odometry(hover_state((0.0, 0.0, 3.0)), 0))
            if _spin_until(executor, answered, timeout=1.0):
                break
        assert answered()
        assert controller.counts["no_reference"] == 0
        assert controller._reference is not None and list(controller._reference.position[0]) == pytest.approx(
            [1.0, -2.0, 4.0]
        )
        assert (
            next(u for s, u in driver.commands if s == 0) != [HOVER] * 4
        )  # flying towards (1, -2, 4), not holding (0, 0, 3)
    finally:
        executor.shutdown()
        controller.destroy_node()
        driver.node.destroy_node()


@pytest.mark.parametrize("controller", ["geometric", "nmpc-nominal"])
def test_mpc_settings_are_refused_on_a_controller_that_does_not_read_them(rclpy_context, controller):
    """They were accepted and logged "rebuilt" before, with no effect. Declared they still are, at their defaults
    (a parameter file with every default works for every controller); a value other than the default is refused,
    at start-up as at runtime."""
    with pytest.raises(StartupError, match=f"'mpc.horizon': controller '{controller}' has no MPC settings"):
        ControllerNode(
            parameter_overrides=[Parameter("controller", value=controller), Parameter("mpc.horizon", value=25)]
        )
    node = ControllerNode(
        parameter_overrides=[Parameter("controller", value=controller), Parameter("mpc.horizon", value=20)]
    )
    try:
        before = node.controller
        assert node.get_parameter("mpc.horizon").value == 20
        result = node.set_parameters([Parameter("mpc.q_velocity", value=1.0)])[0]
        assert not result.successful
        assert result.reason == f"parameter 'mpc.q_velocity': controller '{controller}' has no MPC settings"
        assert node.get_parameter("mpc.q_velocity").value == 3.0 and node.controller is before
        assert node.set_parameters([Parameter("odom_timeout_s", value=0.5)])[
            0
        ].successful  # what it does read still changes
    finally:
        node.destroy_node()


def test_a_failing_batch_names_the_parameter_that_failed_not_the_first(nnmpc_node):
    node = nnmpc_node
    before = node.controller
    result = node.set_parameters_atomically(
        [
            Parameter("mpc.q_velocity", value=1.0),
            Parameter("mpc.r_input", value=0.2),
            Parameter("mpc.linearisation", value="exact"),
        ]
    )
    assert not result.successful and result.reason.startswith("parameter 'mpc.linearisation': "), result.reason
    result = node.set_parameters_atomically(
        [Parameter("mpc.q_velocity", value=1.0), Parameter("mpc.horizon", value=10)]
    )
    assert not result.successful and result.reason.startswith("parameter 'mpc.horizon': "), result.reason
    assert node.controller is before and node.get_parameter("mpc.q_velocity").value == 3.0
