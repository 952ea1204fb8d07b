"""Faults injected into a flying graph (real nodes, real DDS, the shipped model): what the controller promises.

- odometry loss: the safe command within 0.25 s of simulated time, an ERROR
  diagnostic, control back only after 3 consecutive fresh messages;
- reference loss (traj_gen killed): a warning within 1 s; after
  reference_timeout_s (1 s) the vehicle brakes to rest at 2 m/s^2 and holds
  there (drift < 0.2 m over 5 s, no overshoot of the stopping point);
- solver failure (a really infeasible QP, OSQP's iteration limit, the time
  budget): every status but 'solved' goes down the fallback ladder and the
  published command is never the raw solver vector.
"""

from __future__ import annotations

import numpy as np
import pytest
from lockstep_graph import TICK_NS, LockstepGraph
from rclpy.parameter import Parameter

from capture import Capture
from nnmpc_controller.controllers import MPCConfig
from nnmpc_controller.controllers.cascade_mpc import CascadeMPC
from nnmpc_controller.nodes.controller import ControllerNode
from quad_common import QuadParams, horizon_to_msg, hover_state
from quad_common.conversions import state_to_odometry
from traj_gen import make_trajectory, sample_horizon

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

P = QuadParams()
HOVER = [P.hover_input] * 4
ERROR, WARN, OK = b"\x02", b"\x01", b"\x00"


@pytest.fixture
def graph(rclpy_context):
    graphs = []

    def make(**kwargs) -> LockstepGraph:
        graphs.append(LockstepGraph(rclpy_context, **kwargs))
        return graphs[-1]

    yield make
    for g in graphs:
        g.close()


def test_odometry_loss_mid_flight_gives_the_safe_command_and_control_returns_after_3_messages(graph):
    g = graph(trajectory="rd1")
    g.run(3.0)
    last_odom_ns = g.ticks[-1].t_ns
    g.odometry_on = False
    lost = g.run(0.5)
    safe = [t for t in lost if t.command == HOVER]
    assert safe, [t.command for t in lost]
    assert safe[0].t_ns - last_odom_ns <= 250_000_000, (
        f"safe command {1e-9 * (safe[0].t_ns - last_odom_ns):.2f} s after the last odometry"
    )
    errors = [d for d in g.diagnostics_between(last_odom_ns + 1, g.t_ns) if d.level == ERROR]
    assert errors and "odometry timeout" in errors[0].message
    g.odometry_on = True
    back = g.run(0.5)
    assert [t.command == HOVER for t in back[:2]] == [True, True]  # 1st and 2nd fresh message: still the safe command
    assert back[2].command != HOVER  # the 3rd: control again
    third = [d for d in g.plant.diagnostics if d.stamp_ns == back[2].t_ns][-1]
    assert third.level != ERROR and "recovering" not in third.message
    assert g.controller.counts["odom_timeout"] >= 1
    g.run(3.0)  # and it tracks again
    assert np.linalg.norm(g.ticks[-1].state[0:3] - make_trajectory("rd1")(g.ticks[-1].t_ns * 1e-9).position) < 0.3


def test_killing_traj_gen_warns_within_1_s_then_holds_position(graph):
    g = graph(trajectory="rd1")
    g.run(5.0)
    last_ref_ns = g.controller._reference.stamp_ns
    g.kill_traj_gen()
    g.run(8.0)
    after = g.diagnostics_between(last_ref_ns + 1, g.t_ns)
    first_warn = next(d for d in after if d.level in (WARN, ERROR))
    assert first_warn.stamp_ns - last_ref_ns <= 1_000_000_000, first_warn
    assert "reference" in first_warn.message
    stale = [d for d in after if "reference stale: holding position" in d.message]
    assert stale and stale[0].stamp_ns - last_ref_ns <= 1_100_000_000  # reference_timeout_s = 1 s: hold from then on
    latched = g.controller._hold_state
    v0 = latched[6:9]
    stop = latched[0:3] + v0 * np.linalg.norm(v0) / (2 * g.controller.hold_deceleration)  # where braking ends
    positions = np.array([t.state[0:3] for t in g.ticks if t.t_ns >= stale[0].stamp_ns])
    stopped = positions[-50:]  # the last 5 s
    drift = np.linalg.norm(stopped - stopped[0], axis=1).max()
    assert drift < 0.2, f"drift {drift:.3f} m over the last 5 s"
    assert np.linalg.norm(stopped[-1] - stop) < 0.2, (stopped[-1], stop)
    overshoot = np.linalg.norm(positions - stop, axis=1).max() - np.linalg.norm(positions[0] - stop)
    assert overshoot < 0.2, f"went {overshoot:.2f} m further from the stopping point than where braking began"
    assert all(d.level != ERROR for d in after)  # a lost reference is a warning, not a failure


def test_all_solver_failures_go_down_the_ladder_and_never_publish_the_solver_vector(rclpy_context):
    node = ControllerNode(parameter_overrides=[Parameter("controller", value="nnmpc")])
    node._cmd_pub.publish, node._diag_pub.publish = Capture(), Capture()
    traj = make_trajectory("rd1")
    state = traj.start_state()
    k = 0

    def tick() -> tuple[list[float], dict[str, str]]:
        nonlocal k
        t = k * 0.1
        node._on_reference(horizon_to_msg(sample_horizon(traj, t, 21, 0.1), k * TICK_NS, 0.1))
        node._on_odom(state_to_odometry(state, k * TICK_NS))
        k += 1
        diag = node._diag_pub.publish.messages[-1].status[0]
        return list(node._cmd_pub.publish.messages[-1].data), {kv.key: kv.value for kv in diag.values} | {
            "_msg": diag.message
        }

    try:
        mpc: CascadeMPC = node.controller
        for _ in range(3):
            _, info = tick()
            assert info["qp_status"] == "solved"
        # 1. Infeasible: a last input of 13 cannot reach [0, 9] with |du| <= 3, so OSQP proves the attitude QP infeasible.
        plan = mpc._ladder._plan.copy()
        mpc._u_prev = np.full(4, 13.0)
        u, info = tick()
        assert "infeasible" in info["qp_status"] and info["fallback_level"] == "1"
        np.testing.assert_array_equal(u, plan[1])
        # 2. Maximum iterations: the same QPs with one OSQP iteration.
        weak = CascadeMPC(mpc.model, mpc.params, MPCConfig(qp_max_iter=1, qp_eps=1e-12))
        good_qps = mpc._pos_qp, mpc._att_qp
        mpc._pos_qp, mpc._att_qp = weak._pos_qp, weak._att_qp
        u, info = tick()
        assert "maximum iterations" in info["qp_status"] and info["fallback_level"] == "2"
        np.testing.assert_array_equal(u, plan[2])
        # 3. Over the time budget: solved, but too late to use.
        mpc._pos_qp, mpc._att_qp = good_qps
        mpc.config = MPCConfig(time_budget_ms=1e-3)
        u, info = tick()
        assert info["qp_status"].startswith("over time budget") and info["fallback_level"] == "3"
        np.testing.assert_array_equal(u, plan[3])
        u, info = tick()
        assert info["fallback_level"] == "4" and "fallback level 4" in info["_msg"]  # then hover-hold
        for msg in node._cmd_pub.publish.messages:
            assert np.all(np.isfinite(msg.data)) and min(msg.data) >= P.u_min and max(msg.data) <= P.u_max
        assert node.counts["fallbacks"] == 4
    finally:
        node.destroy_node()


def test_hover_hold_is_stable_under_sustained_solver_failure(graph):
    """Every QP failing for 5 s: the ladder's hover-hold keeps the vehicle where it was."""
    g = graph(trajectory="hover", initial_state=hover_state((0.0, 0.0, 3.0)))
    g.run(1.0)
    mpc: CascadeMPC = g.controller.controller
    weak = CascadeMPC(mpc.model, mpc.params, MPCConfig(qp_max_iter=1, qp_eps=1e-12))
    mpc._pos_qp, mpc._att_qp = weak._pos_qp, weak._att_qp
    g.run(5.0)
    levels = [d.values.get("fallback_level") for d in g.plant.diagnostics[-50:]]
    assert levels.count("4") >= 45
    drift = max(np.linalg.norm(t.state[0:3] - np.array([0.0, 0.0, 3.0])) for t in g.ticks)
    assert drift < 0.2, drift
