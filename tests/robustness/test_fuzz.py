"""Property-based fuzzing of every subscribed topic of every node (hypothesis), callbacks called in process.

Messages carry NaN, +-inf, huge values, wrong array lengths, empty or ragged
horizons, odd stamps. For every case: no exception escapes the callback,
nothing non-finite or out of limits is published, and a rejected message is
counted. ``NNMPC_FUZZ_EXAMPLES`` sets the cases per property (default 1000;
``make soak`` runs more).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Transform, Twist
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from capture import Capture
from nnmpc_controller.analysis.harness import horizon_from_trajectory
from nnmpc_controller.nodes.controller import ControllerNode
from nnmpc_controller.nodes.recorder import RecorderNode
from quad_common import QuadParams, horizon_to_msg, hover_state, msg_to_horizon
from quad_common.conversions import state_to_odometry
from quad_common.errors import HorizonError
from quad_common.horizon import Horizon
from quad_common.horizon_cdr import cdr_to_horizon, horizon_to_cdr
from quad_sim.node import QuadSimNode
from traj_gen import make_trajectory, sample_horizon
from traj_gen.node import TrajGenNode

P = QuadParams()
EXAMPLES = int(os.environ.get("NNMPC_FUZZ_EXAMPLES", "1000"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large],
)

HOSTILE = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e154, 3e38, -0.0, 5e-324])
# Mostly plausible numbers (so the controller's solve path is reached), with hostile ones mixed in.
NUMBER = st.one_of(st.floats(-20.0, 20.0), HOSTILE, st.floats(allow_nan=True, allow_infinity=True))
STAMP_SEC = st.integers(-(2**31), 2**31 - 1)
STAMP_NSEC = st.integers(0, 2**32 - 1)


def _assert_commands_safe(messages) -> None:
    for msg in messages:
        u = np.asarray(msg.data, dtype=float)
        assert u.shape == (4,), u
        assert np.all(np.isfinite(u)) and np.all(u >= P.u_min) and np.all(u <= P.u_max), u


# -- the controller: /quad/odom and /quad/reference ------------------------------------------------
@pytest.fixture(scope="module")
def controller(rclpy_context):
    node = ControllerNode(parameter_overrides=[Parameter("controller", value="nnmpc")])
    node._cmd_pub.publish, node._diag_pub.publish, node._path_pub.publish = Capture(), Capture(), Capture()
    yield node
    node.destroy_node()


@st.composite
def odometry(draw) -> tuple[Odometry, bool]:
    """An odometry message near hover with some fields hostile; returns it and whether it is plausible."""
    state = hover_state((0.0, 0.0, 3.0)) + np.array(draw(st.lists(st.floats(-0.5, 0.5), min_size=12, max_size=12)))
    msg = state_to_odometry(state, draw(st.integers(0, 10**12)))
    fields = [
        (msg.pose.pose.position, "x"),
        (msg.pose.pose.position, "y"),
        (msg.pose.pose.position, "z"),
        (msg.pose.pose.orientation, "x"),
        (msg.pose.pose.orientation, "y"),
        (msg.pose.pose.orientation, "z"),
        (msg.pose.pose.orientation, "w"),
        (msg.twist.twist.linear, "x"),
        (msg.twist.twist.linear, "y"),
        (msg.twist.twist.linear, "z"),
        (msg.twist.twist.angular, "x"),
        (msg.twist.twist.angular, "y"),
        (msg.twist.twist.angular, "z"),
    ]
    for i in draw(st.lists(st.integers(0, len(fields) - 1), max_size=4, unique=True)):
        obj, name = fields[i]
        setattr(obj, name, draw(NUMBER))
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw(STAMP_SEC), draw(STAMP_NSEC)
    values = [getattr(o, n) for o, n in fields]
    # Surely rejected: anything non-finite, a position beyond 1e6 m, or a twist component beyond 2e3 (whose
    # world-frame rotation then exceeds the 1e3 bound of odometry_to_state). A finite quaternion is normalised.
    bad = (
        not all(math.isfinite(v) for v in values)
        or max(abs(v) for v in values[0:3]) > 1e6
        or max(abs(v) for v in values[7:]) > 2e3
    )
    return msg, not bad


@st.composite
def reference(draw) -> MultiDOFJointTrajectory:
    """A reference horizon: the real one with hostile edits, or a malformed one from scratch."""
    if draw(st.booleans()):
        t = draw(st.floats(0.0, 100.0))
        msg = horizon_to_msg(sample_horizon(make_trajectory("rd1"), t, 21, 0.1), round(t * 1e9), 0.1)
        for _ in range(draw(st.integers(0, 3))):
            if not msg.points:
                break
            j = draw(st.integers(0, len(msg.points) - 1))
            point = msg.points[j]
            edit = draw(st.sampled_from(["pos", "quat", "vel", "acc", "time", "drop", "transforms", "empty"]))
            if edit == "pos" and point.transforms:
                setattr(point.transforms[0].translation, draw(st.sampled_from("xyz")), draw(NUMBER))
            elif edit == "quat" and point.transforms:
                setattr(point.transforms[0].rotation, draw(st.sampled_from("xyzw")), draw(NUMBER))
            elif edit == "vel" and point.velocities:
                setattr(point.velocities[0].linear, draw(st.sampled_from("xyz")), draw(NUMBER))
            elif edit == "acc" and point.accelerations:
                setattr(point.accelerations[0].linear, draw(st.sampled_from("xyz")), draw(NUMBER))
            elif edit == "time":
                point.time_from_start.sec = draw(st.integers(-(2**31), 2**31 - 1))
            elif edit == "drop":
                msg.points = msg.points[: draw(st.integers(0, len(msg.points)))]
            elif edit == "transforms":
                point.transforms = [Transform()] * draw(st.integers(0, 3))
            else:
                msg.points = []
        msg.header.stamp.sec = draw(st.sampled_from([msg.header.stamp.sec, 0, 2**31 - 1, -(2**31)]))
        return msg
    msg = MultiDOFJointTrajectory()
    for _k in range(draw(st.integers(0, 25))):
        p = MultiDOFJointTrajectoryPoint()
        p.transforms = [Transform() for _ in range(draw(st.integers(0, 2)))]
        for tf in p.transforms:
            tf.translation.x, tf.translation.y, tf.translation.z = draw(NUMBER), draw(NUMBER), draw(NUMBER)
            tf.rotation.w = draw(NUMBER)
        p.velocities = [Twist() for _ in range(draw(st.integers(0, 2)))]
        p.time_from_start.sec, p.time_from_start.nanosec = draw(st.integers(-5, 5)), draw(st.integers(0, 10**9 - 1))
        msg.points.append(p)
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw(STAMP_SEC), draw(STAMP_NSEC)
    return msg


@FUZZ
@given(odometry())
def test_fuzzed_odometry_never_escapes_and_never_yields_a_bad_command(controller, case):
    msg, plausible = case
    node = controller
    node._pending, node._recovering = None, 0
    node._on_reference(horizon_to_msg(sample_horizon(make_trajectory("hover"), 0.0, 21, 0.1), 0, 0.1))
    ref = node._reference  # restamped: fresh whatever the odometry's stamp
    node._reference = Horizon(2**63 - 1, ref.dt, ref.position, ref.velocity, ref.acceleration, ref.yaw)
    published = len(node._cmd_pub.publish.messages)
    rejected = node.counts["bad_odometry"]
    node._on_odom(msg)
    node._maybe_tick(force=True)
    new = node._cmd_pub.publish.messages[published:]
    assert len(new) == 1  # every odometry message gets exactly one command: control or the safe command
    _assert_commands_safe(new)
    if not plausible:
        assert node.counts["bad_odometry"] == rejected + 1
        np.testing.assert_array_equal(new[0].data, [P.hover_input] * 4)


@FUZZ
@given(reference())
def test_fuzzed_references_are_rejected_or_tracked_never_a_bad_command(controller, msg):
    node = controller
    node._pending, node._recovering, node._reference, node._hold_state = None, 0, None, None
    try:
        expect_valid = True
        horizon = msg_to_horizon(msg)
    except ValueError:
        expect_valid = False
    rejected = node.counts["bad_reference"]
    node._on_reference(msg)
    published = len(node._cmd_pub.publish.messages)
    stamp = 0 if node._reference is None else node._reference.stamp_ns
    node._on_odom(state_to_odometry(hover_state((0.0, 0.0, 3.0)), stamp))
    node._maybe_tick(force=True)
    new = node._cmd_pub.publish.messages[published:]
    assert len(new) == 1
    _assert_commands_safe(new)
    assert node.counts["bad_reference"] == rejected + (0 if expect_valid and node._reference is not None else 1)
    if expect_valid:
        assert np.all(np.isfinite(horizon.position))


# -- the simulator: /quad/rotor_cmd ----------------------------------------------------------------
@pytest.fixture(scope="module")
def sim(rclpy_context):
    node = QuadSimNode()
    yield node
    node.destroy_node()


@st.composite
def rotor_command(draw) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.data = draw(st.lists(NUMBER, max_size=8))
    for _ in range(draw(st.integers(0, 2))):
        dim = MultiArrayDimension()
        dim.label = draw(
            st.one_of(
                st.text(max_size=30),
                st.sampled_from(["stamp_ns=0", "stamp_ns=-5", "stamp_ns=99999999999999999999", "stamp_ns="]),
            )
        )
        msg.layout.dim.append(dim)
    return msg


@FUZZ
@given(rotor_command())
def test_fuzzed_rotor_commands_leave_the_sim_with_a_valid_input(sim, msg):
    before = sum(sim.counts[k] for k in ("rejected", "stale", "clipped"))
    accepted = sim.counts["commands"]
    sim._on_command(msg)
    assert sim.counts["commands"] == accepted + 1
    assert np.all(np.isfinite(sim.u)) and np.all(sim.u >= P.u_min) and np.all(sim.u <= P.u_max)
    values = np.asarray(msg.data, dtype=float)
    clean = values.shape == (4,) and np.all(np.isfinite(values)) and np.all((values >= P.u_min) & (values <= P.u_max))
    if not clean:  # anything but 4 finite in-limit numbers is rejected, clipped or stale: counted either way
        assert sum(sim.counts[k] for k in ("rejected", "stale", "clipped")) == before + 1


# -- traj_gen: /clock ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def traj_gen(rclpy_context):
    node = TrajGenNode()
    node._pub.publish = Capture()
    yield node
    node.destroy_node()


@FUZZ
@given(STAMP_SEC, st.integers(0, 2**32 - 1))
def test_fuzzed_clock_gives_a_finite_horizon_or_nothing(traj_gen, sec, nanosec):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nanosec
    before = len(traj_gen._pub.publish.messages)
    traj_gen._on_clock(msg)
    for out in traj_gen._pub.publish.messages[before:]:  # the CDR bytes it publishes
        horizon = cdr_to_horizon(out)  # decodes, so it is finite and evenly spaced
        assert len(horizon) == 21
        message = msg_to_horizon(deserialize_message(out, MultiDOFJointTrajectory))  # as rclpy reads them
        assert horizon.stamp_ns == message.stamp_ns and np.array_equal(horizon.position, message.position)


@FUZZ
@given(st.binary(max_size=600), st.integers(0, 599), st.binary(min_size=1, max_size=8))
def test_fuzzed_reference_bytes_decode_or_give_a_horizon_error(garbage, at, patch):
    """The controller's reference decoder on any bytes: a horizon, or a HorizonError, never another error."""
    good = bytearray(horizon_to_cdr(sample_horizon(make_trajectory("rd1"), 0.0, 21, 0.1), 0, 0.1))
    good[at : at + len(patch)] = patch  # a corrupted real message
    for data in (garbage, bytes(good), b"\x00\x01\x00\x00" + garbage):
        try:
            horizon = cdr_to_horizon(data)
        except HorizonError:
            continue
        assert len(horizon) >= 1 and np.all(np.isfinite(horizon.position))


# -- the recorder: any topic, as serialized bytes -----------------------------------------------------
@pytest.fixture(scope="module")
def recorder(rclpy_context, tmp_path_factory):
    path: Path = tmp_path_factory.mktemp("fuzz") / "fuzz.mcap"
    node = RecorderNode(parameter_overrides=[Parameter("bag_path", value=str(path))])
    node._recorder.add_topic("/quad/odom", "nav_msgs/msg/Odometry")
    node._recorded["/quad/odom"] = None  # as if discovered: the clock mapper is not involved for stamped topics
    yield node
    node.close()


@FUZZ
@given(st.one_of(odometry().map(lambda c: serialize_message(c[0])), st.binary(max_size=400)), st.integers(0, 2**63 - 1))
def test_fuzzed_bytes_on_a_recorded_topic_are_written_or_counted(recorder, data, source_ns):
    written = recorder._recorder.counts.get("/quad/odom", 0)
    bad = recorder.counts["unreadable"]
    recorder._on_message("/quad/odom", True, data, {"source_timestamp": source_ns})
    assert recorder._recorder.counts.get("/quad/odom", 0) + (recorder.counts["unreadable"] - bad) >= written + 1


# -- output invariant: every controller, random finite states across the flight envelope ---------------
ENVELOPE_STATE = st.tuples(
    *[st.floats(-50, 50)] * 2,
    st.floats(0.0, 60.0),  # position
    *[st.floats(-1.2, 1.2)] * 2,
    st.floats(-math.pi, math.pi),  # roll, pitch, yaw
    *[st.floats(-10, 10)] * 3,
    *[st.floats(-5, 5)] * 3,  # velocity, body rates
)


@pytest.fixture(scope="module")
def controllers():
    from nnmpc_controller.controllers import make_controller

    return {name: make_controller(name, P) for name in ("nnmpc", "mpc-oracle", "geometric")}


@settings(
    max_examples=max(50, EXAMPLES // 5),
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(ENVELOPE_STATE, st.sampled_from(["rd1", "rd2", "rd3", "hover"]), st.floats(0.0, 60.0), st.booleans())
def test_every_controller_commands_finite_in_limit_inputs_anywhere_in_the_envelope(controllers, state, name, t, reset):
    x = np.array(state)
    ref = horizon_from_trajectory(make_trajectory(name), t, 21, 0.1)
    for ctrl in controllers.values():
        if reset:
            ctrl.reset()
        u = ctrl.compute(x, ref).u
        assert u.shape == (4,) and np.all(np.isfinite(u)), (ctrl.name, u)
        assert np.all(u >= P.u_min) and np.all(u <= P.u_max), (ctrl.name, u)
