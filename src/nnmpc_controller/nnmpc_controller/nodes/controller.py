"""nnmpc_controller node: odometry + reference horizon -> rotor command, once per odometry tick.

The controller is chosen by name (parameter ``controller``) from :mod:`nnmpc_controller.controllers`. This node only
adapts messages and keeps the vehicle safe around it; what it decides is rclpy-free: :mod:`.controller_config` (the
parameters and their update rules) and :mod:`.controller_policy` (which reference a tick flies, the hold, the odometry
watchdog, the diagnostics). Bad or missing odometry gives the safe command (every rotor at hover input) and an ERROR
until ``recover_ticks`` good messages; every command passes :func:`guard_command`.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockChange, JumpThreshold, ROSClock, TimeJump
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from nnmpc_controller.controllers import guard_command
from nnmpc_controller.nodes import controller_config as rules
from nnmpc_controller.nodes import controller_policy as policy
from nnmpc_controller.nodes.controller_messages import diagnostic_msg, path_cdr
from quad_common import Horizon, HorizonError, msg_to_horizon
from quad_common.conversions import command_to_msg, odometry_to_state, stamp_to_ns
from quad_common.horizon_cdr import cdr_to_horizon
from quad_common.params import TICK_S
from quad_common.ros_support import (
    LogThrottle,
    StartupError,
    declare,
    exit_now,
    graph_qos,
    latest_qos,
    no_qos_events,
    run_node,
    spin_node,
    subscribed_by,
)
from quad_common.vehicle import DEFAULT_VEHICLE

__all__ = ["ControllerNode", "main"]

REFERENCE_POLL_S = 0.02  # wall s between checks for a reference that is late
WATCHDOG_PERIOD_S = 0.025  # s between odometry-age checks on system time (under use_sim_time: every /clock update)
OUTPUT_MATCH_WAIT_S = 2.0  # wall s the first command waits for its subscribers to match (then it goes anyway)


class ControllerNode(Node):
    """Thin adapter around a registry controller."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("nnmpc_controller", **node_kwargs)
        specs = {s.name: s for s in rules.NODE_PARAMETERS}
        # The vehicle first: the physical parameters' defaults are its numbers.
        # The vehicle and the tick first: the physical and MPC parameters' defaults are theirs.
        first = {
            name: declare(self, name, default, specs[name].description, **specs[name].limits)
            for name, default in (("dt", TICK_S), ("vehicle", DEFAULT_VEHICLE))
        }
        try:
            defaults = rules.parameter_defaults(first["vehicle"], first["dt"])
            values = {
                name: declare(self, name, defaults[name], s.description, **s.limits)
                for name, s in specs.items()
                if name not in first
            }
            self.config = rules.config_from_values({**first, **values})
            self.controller = rules.build_controller(self.config)
            self._config_id = rules.config_id(self.config)
        except rules.ParameterRejected as exc:
            raise StartupError(str(exc)) from exc
        self.params, self.dt = self.config.vehicle, self.config.dt  # read-only: fixed for the node's life
        self.add_on_set_parameters_callback(self._on_set_parameters)  # after declaring: declaration goes through it
        cfg, reliable = self.config, graph_qos()
        # No QoS event handlers (no_qos_events): composed, each is visited at every wait of the shared executor
        quiet_pub = {"event_callbacks": no_qos_events(publisher=True)}
        quiet_sub = {"event_callbacks": no_qos_events(publisher=False)}
        self._cmd_pub = self.create_publisher(Float64MultiArray, cfg.cmd_topic, reliable, **quiet_pub)
        self._diag_pub = self.create_publisher(DiagnosticArray, cfg.diagnostics_topic, reliable, **quiet_pub)
        self._path_pub = self.create_publisher(Path, cfg.predicted_path_topic, reliable, **quiet_pub)
        # The newest odometry and reference only (keep last 1): in realtime a tick that fell behind skips to
        # the newest state instead of working through stale ones; in lockstep no message is ever skipped.
        self.create_subscription(Odometry, cfg.odom_topic, self._on_odom, latest_qos(), **quiet_sub)
        # Taken as CDR bytes and decoded by quad_common.horizon_cdr: rclpy's per-point message objects cost
        # about 1.5 ms a tick, on the lockstep loop's critical path.
        self.create_subscription(
            MultiDOFJointTrajectory,
            cfg.reference_topic,
            self._on_reference,
            latest_qos(latched=True),
            raw=True,
            **quiet_sub,
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(REFERENCE_POLL_S, self._on_wall_timer, clock=steady)
        # The odometry watchdog: on system time a timer; under use_sim_time every /clock update, in the clock's
        # own callback (a timer on simulated time cost a second executor pass every tick, just as the odometry
        # it watches for arrived: issue "Speed"). The jump callback also switches between the two.
        self._watchdog_timer = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=steady)
        if self._on_simulated_time():
            self._watchdog_timer.cancel()
        self._clock_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None, on_clock_change=True),
            post_callback=self._on_clock_jump,
        )
        self._reference: Horizon | None = None
        self._pending: tuple[int, np.ndarray, float] | None = None  # (stamp ns, state, wall time received)
        self._throttle = LogThrottle()  # the repeated warnings, decided before rclpy's costly logger call
        self._odom = policy.OdometryWatch(cfg.dt)
        self._hold = policy.PositionHold(cfg.dt, cfg.hold_deceleration)
        self.counts = dict.fromkeys(policy.COUNTERS, 0)
        self._outputs_ready = False  # every subscriber of the outputs matched, checked until the first command
        self._outputs_deadline: float | None = None

    # For the fault tests, which read and reset these by their names of before the split.
    hold_deceleration = property(lambda self: self.config.hold_deceleration)
    _hold_state = property(lambda self: self._hold.state, lambda self, value: setattr(self._hold, "state", value))
    _recovering = property(lambda self: self._odom.recovering, lambda self, n: setattr(self._odom, "recovering", n))

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        """Apply the batch to the whole configuration; rebuild the controller once if what it reads changed."""
        try:
            config, controller = rules.reconfigure(self.config, self.controller, {c.name: c.value for c in changes})
        except rules.ParameterRejected as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if controller is not self.controller:
            self.get_logger().info(f"controller '{config.controller}' rebuilt with the new parameters")
            self._config_id = rules.config_id(config)
        self.config, self.controller = config, controller
        return SetParametersResult(successful=True)

    def _on_odom(self, msg: Odometry) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        try:
            state = odometry_to_state(msg)
        except ValueError as exc:
            self.counts["bad_odometry"] += 1
            if self._throttle("bad_odometry", 1.0):
                self.get_logger().error(f"rejected odometry ({exc}); commanding hover")
            self._safe_command(t_ns, f"bad odometry: {exc}")
            return
        verdict, gap_ns = self._odom.good(t_ns)
        if verdict == "recovering":
            message = f"recovering: {self._odom.recovering} more good odometry messages before control"
            self._safe_command(t_ns, message, fault=False)
            return
        if verdict == "resumed":
            self.controller.reset()  # its warm starts and last input are from before the fault
            self.get_logger().info("odometry healthy again: control resumed")
        elif verdict == "period_mismatch":
            self.counts["period_mismatch"] += 1
            why = f"but dt = {self.dt} s: the sim's rate_hz and this node's dt disagree (or ticks were lost)"
            if self._throttle("period_mismatch", 5.0):
                self.get_logger().warning(f"odometry {1e-9 * (gap_ns or 0):.3f} s after the last one, {why}")
        self._pending = (t_ns, state, time.monotonic())
        self._maybe_tick()

    def _on_reference(self, msg: bytes | MultiDOFJointTrajectory) -> None:
        """The subscription's CDR bytes, or a message object (a caller of this callback's own)."""
        try:
            self._reference = cdr_to_horizon(msg) if isinstance(msg, bytes) else msg_to_horizon(msg)
        except HorizonError as exc:
            self.counts["bad_reference"] += 1
            if self._throttle("bad_reference", 1.0):
                self.get_logger().warning(f"rejected reference ({exc})")
            return
        self._maybe_tick()

    def _on_clock_jump(self, jump: TimeJump) -> None:
        """Simulated time moved on: the watchdog; or it was switched on or off: the timer off or on."""
        if jump.clock_change == ClockChange.ROS_TIME_ACTIVATED:
            self._watchdog_timer.cancel()
        elif jump.clock_change == ClockChange.ROS_TIME_DEACTIVATED:
            self._watchdog_timer.reset()
        elif self._on_simulated_time():
            self._on_watchdog()

    def _on_simulated_time(self) -> bool:
        clock = self.get_clock()
        return isinstance(clock, ROSClock) and clock.ros_time_is_active

    def _on_watchdog(self) -> None:
        """No odometry for ``odom_timeout_s`` of the node's (simulated) clock: the safe command."""
        now_ns, timeout_s = self.get_clock().now().nanoseconds, self.config.odom_timeout_s
        age_ns = self._odom.age_ns(now_ns)
        if age_ns is None or age_ns < round(timeout_s * 1e9):
            return
        self.counts["odom_timeout"] += 1
        why = f"no odometry for {1e-9 * age_ns:.2f} s (>= odom_timeout_s = {timeout_s} s)"
        if self._throttle("odom_timeout", 1.0):
            self.get_logger().error(f"{why}: commanding hover")
        self._safe_command(now_ns, "odometry timeout")
        self._pending = None

    def _safe_command(self, t_ns: int, message: str, *, fault: bool = True) -> None:
        """Every rotor at hover input, an ERROR diagnostic; a new ``fault`` needs recovery before control resumes."""
        self.counts["safe_commands"] += 1
        if fault:
            self._odom.fault(self.config.recover_ticks)
        self._publish(t_ns, np.full(4, self.params.hover_input), {"safe_command": 1.0}, DiagnosticStatus.ERROR, message)

    def _outputs_matched(self) -> bool:
        """Whether the first command may go: every subscriber the graph shows on the outputs is matched.

        The graph (what the sim's start gate reads) learns of the recorder's subscriptions before DDS has
        matched them to this node's writers; a command sent in between is lost to the bag. So tick 0 waits
        here (its odometry pending, retried by the wall timer) for the match itself, at most
        ``OUTPUT_MATCH_WAIT_S``, instead of the graph waiting a fixed settle time before tick 0.
        """
        if self._outputs_ready:
            return True
        now = time.monotonic()
        if self._outputs_deadline is None:
            self._outputs_deadline = now + OUTPUT_MATCH_WAIT_S
        pubs = (self._cmd_pub, self._diag_pub, self._path_pub)
        unmatched = [p.topic_name for p in pubs if p.get_subscription_count() < self.count_subscribers(p.topic_name)]
        # The graph this node sees can learn of a subscriber after the sim's did (the sim's start gate saw the
        # recorder): the ones named must show here too, so that the match above includes them.
        unmatched += [
            f"{topic}@{node}"
            for topic, node in self.config.first_command_waits_for
            if not subscribed_by(self, topic, node)
        ]
        if unmatched and now >= self._outputs_deadline:
            self.get_logger().warning(
                f"subscribers of {', '.join(unmatched)} not matched after {OUTPUT_MATCH_WAIT_S} s: publishing anyway"
            )
        self._outputs_ready = not unmatched or now >= self._outputs_deadline
        return self._outputs_ready

    def _on_wall_timer(self) -> None:
        if self._pending is not None and not self._outputs_ready:
            self._maybe_tick()
            return
        # The reference topic is latched: one sent before this subscription matched traj_gen still arrives.
        wait = self.config.reference_wait(have_reference=self._reference is not None)
        if self._pending is not None and time.monotonic() - self._pending[2] > wait:
            self._maybe_tick(force=True)

    def _maybe_tick(self, force: bool = False) -> None:
        if self._pending is None or not self._outputs_matched():
            return
        (t_ns, state, _), ref, cfg = self._pending, self._reference, self.config
        case = policy.reference_case(t_ns, ref, cfg.reference_timeout_s, force)
        if case is None:
            return
        counter, level, message = policy.REFERENCE_CASES[case]
        if counter is not None:
            self.counts[counter] += 1
        if ref is not None and case == "stale" and self._hold.state is None:
            age = f"reference {1e-9 * (t_ns - ref.stamp_ns):.2f} s old (> reference_timeout_s = {cfg.reference_timeout_s} s)"
            where = f"from {np.round(state[0:3], 2).tolist()} at {cfg.hold_deceleration} m/s^2"
            self.get_logger().warning(f"{age}: braking to rest {where} and holding there")
        horizon = policy.tick_horizon(case, ref, t_ns, state, self._hold, cfg.reference_points)
        self._tick(t_ns, state, horizon, getattr(DiagnosticStatus, level), message)

    def _tick(self, t_ns: int, state: np.ndarray, ref: Horizon, level: bytes, message: str) -> None:
        self._pending = None
        cfg, tick = self.config, round(t_ns / (self.dt * 1e9))
        out = policy.run_controller(
            self.controller, state, ref, tick=tick, dither_std=cfg.input_dither_std, dither_seed=cfg.input_dither_seed
        )
        if out.info.get("fallback_level", 0.0) > 0:
            self.counts["fallbacks"] += 1
        # the distance from the reference now (the horizon's first point), for viewers: plotted by the layout
        out.info["tracking_error_m"] = float(np.linalg.norm(state[0:3] - ref.position[0]))
        if out.level is not None:
            level, message = max(level, getattr(DiagnosticStatus, out.level)), out.message or message
        self.counts["ticks"] += 1
        self._publish(t_ns, out.u, out.info, level, message, out.predicted_positions)
        prepare = getattr(self.controller, "prepare", None)  # the next tick's work that needs no measurement
        if prepare is not None:
            try:
                prepare()  # while the plant steps on the command just sent
            except Exception as exc:  # prepare() records its failures: this is the belt to its braces
                if self._throttle("prepare_raised", 1.0):
                    self.get_logger().error(f"preparing the next tick failed: {exc}")
            failed = getattr(self.controller, "last_prepare_error", "")
            if failed and self._throttle("prepare_failed", 5.0):  # that tick is linearised at the measured state
                self.get_logger().warning(f"preparing the next tick failed: {failed}")

    def _publish(
        self,
        t_ns: int,
        u_raw: np.ndarray,
        info: dict[str, Any],
        level: bytes,
        message: str,
        predicted: np.ndarray | None = None,
    ) -> None:
        """The command first (the sim steps on it meanwhile, in lockstep), then the predicted path and the
        diagnostics, whose building is then off the loop's critical path."""
        u, guard = guard_command(u_raw, self.params)
        if guard:
            self.counts["guarded"] += 1
            if guard == "non-finite":
                level, message = DiagnosticStatus.ERROR, f"{message}; non-finite command replaced by hover"
        self._cmd_pub.publish(command_to_msg(u, t_ns, self.params.input_quantity))
        path = None if predicted is None else path_cdr(t_ns, predicted, self.dt)
        if path is not None:  # None: no prediction, or a non-finite one (no path drawn from it)
            self._path_pub.publish(path)
        model_id = getattr(self.controller, "model_id", "")
        values = policy.diagnostic_values(t_ns, guard, model_id, {"config_id": self._config_id, **info}, u)
        self._diag_pub.publish(diagnostic_msg(t_ns, level, message, self.controller.name, values))

    def close(self) -> None:
        summary = ", ".join(f"{k}={v}" for k, v in self.counts.items())
        self.get_logger().info(f"controller '{self.controller.name}' stopped: {summary}")


def main(args: list[str] | None = None) -> None:
    """Run the node; ``-h``/``--help`` (before any ``--ros-args``) lists its parameters and exits 0."""
    if rules.help_requested(sys.argv[1:] if args is None else args):
        print(rules.help_text(), end="")
        sys.exit(0)
    exit_now(run_node(ControllerNode, args=args, spin=lambda node: spin_node(node, events=True)))


if __name__ == "__main__":
    main()
