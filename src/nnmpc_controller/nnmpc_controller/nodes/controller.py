"""nnmpc_controller node: odometry + reference horizon -> rotor command, once per odometry tick.

The controller itself is chosen by name (parameter ``controller``, default
the NNMPC) from the registry in :mod:`nnmpc_controller.controllers`; this
node only adapts messages and keeps the vehicle safe around it:

- It computes when it has the odometry of tick k and a reference stamped at
  or after it; if the reference is late by more than ``reference_wait_s`` of
  wall time it uses the last one, shifted to now. A reference older than
  ``reference_timeout_s`` of simulated time (or none at all) means holding
  the position where the vehicle was when it went stale.
- Odometry watchdog: non-finite odometry, or none for ``odom_timeout_s`` of
  simulated time, gives the safe command (every rotor at hover input) and an
  ERROR diagnostic; the controller is used again only after
  ``recover_ticks`` consecutive good odometry messages.
- Every command passes :func:`guard_command`: never a NaN, never outside
  the input limits.
- The MPC's weights, horizons, limits and the model folder are parameters
  (``mpc.*``, ``model_path``) that can be changed while running; an invalid
  value is rejected with the reason and the old one kept.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from dataclasses import asdict, replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_common import QuadParams
from quad_common.conversions import command_to_msg, ns_to_stamp, odometry_to_state, stamp_to_ns
from quad_common.params import PHYSICAL_PARAM_SPECS
from quad_common.ros_support import StartupError, declare, graph_qos, run_node
from quad_common import Horizon, HorizonError, msg_to_horizon

from nnmpc_controller.learning.artifact import ModelArtifactError
from nnmpc_controller.controllers.fallback import HOLD_DECELERATION
from nnmpc_controller.controllers import (
    CONTROLLERS, DEFAULT_CONTROLLER, ControllerOptions, MPCConfig, dither, guard_command, braking_horizon, make_controller,
)

# mpc.<field>: (description, low, high); ranges are checked by rclpy, the rest by MPCConfig.
MPC_PARAMETERS: dict[str, tuple[str, float | None, float | None]] = {
    "horizon": ("prediction steps N of the position stage", 2, 200),
    "control_horizon": ("free input moves Nu (held afterwards)", 1, 50),
    "move_blocking": ("where the moves act: none (the first Nu steps), triangular (steps 0, 1, 3, 6, 10, ...) or quadratic (0, 1, 2, 5, 10, ...)", None, None),
    "attitude_horizon": ("prediction steps of the attitude stage", 2, 200),
    "q_position": ("Q on x, y, z (the paper's 1.5, 5, 5)", None, None),
    "q_attitude": ("Q on phi, theta, psi (the paper's 1, 1, 1)", None, None),
    "q_velocity": ("Q on the velocity error (the paper's 0)", 0.0, 1e6),
    "r_input": ("R on each rotor's input increment (the paper's 0.1)", 1e-9, 1e6),
    "q_attitude_track": ("attitude stage: weight on the position stage's attitude plan", 0.0, 1e6),
    "q_collective_track": ("attitude stage: weight on the planned collective", 0.0, 1e6),
    "q_rate_track": ("attitude stage: weight on the position stage's planned roll and pitch rates", 0.0, 1e6),
    "disturbance_gain": ("filter gain of the estimated model residual (0 = off)", 0.0, 1.0),
    "disturbance_tau_s": ("time constant over which the residual estimate fades along the horizon [s]", 1e-3, 1e3),
    "disturbance_max": ("bound on each estimated residual acceleration", 1e-6, 1e3),
    "du_max": ("limit on each rotor's input change per tick", 1e-3, 100.0),
    "max_tilt_rad": ("limit on the planned roll and pitch [rad]", 1e-3, 1.5),
    "linearisation": ("ltv (along the last prediction) or current (about the measured state)", None, None),
    "qp_max_iter": ("OSQP iteration limit per QP", 1, 1_000_000),
    "qp_eps": ("OSQP absolute and relative tolerance", 1e-10, 1.0),
    "time_budget_ms": ("a tick computing longer than this is a failure (fallback ladder)", 0.1, 1e5),
    "max_shift": ("ticks the last plan may be shifted before hover-hold", 0, 50),
}


HOLD_REST_SPEED = 0.1  # m/s: holding latches the position once the vehicle is this slow ...
HOLD_SETTLE_S = 10.0  # ... or this long after the hold began


class ControllerNode(Node):
    """Thin adapter around a registry controller."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("nnmpc_controller", **node_kwargs)
        ro = {"read_only": True}
        name = declare(self, "controller", DEFAULT_CONTROLLER, f"controller: {', '.join(CONTROLLERS)}", **ro)
        if name not in CONTROLLERS:
            raise StartupError(f"parameter 'controller' = {name!r}: unknown; known: {', '.join(CONTROLLERS)}")
        self.dt = declare(self, "dt", 0.1, "control period Ts [s]", low=1e-3, high=10.0, **ro)
        vehicle = asdict(QuadParams())
        physical = {
            s.name: declare(self, s.name, float(vehicle[s.name]), f"vehicle: {s.description}", low=s.low, high=s.high, **ro)
            for s in PHYSICAL_PARAM_SPECS
        }
        self.params = QuadParams.from_mapping(physical)
        self.reference_wait_s = declare(
            self, "reference_wait_s", 0.5, "wall s to wait for the tick's reference before using the last one",
            low=0.0, high=60.0, **ro,
        )
        self.first_reference_wait_s = declare(
            self, "first_reference_wait_s", 5.0,
            "wall s to wait for the very first reference (DDS matching under load) before holding position",
            low=0.0, high=600.0, **ro,
        )
        self.dither_std = declare(
            self, "input_dither_std", 0.0, "data collection: std of Gaussian dither added to each rotor input (0 = off)",
            low=0.0, high=3.0, **ro,
        )
        self.dither_seed = declare(self, "input_dither_seed", 0, "seed of the input dither", low=0, high=2**62, **ro)
        self.odom_timeout_s = declare(
            self, "odom_timeout_s", 0.2, "simulated s of odometry age that gives the safe command (0.2: two lost 10 Hz ticks; checked every 25 ms and on every /clock step)", low=0.01, high=60.0,
        )
        self.reference_timeout_s = declare(
            self, "reference_timeout_s", 1.0, "simulated s after which the last reference is stale: hold position",
            low=0.0, high=3600.0,
        )
        self.hold_deceleration = declare(
            self, "hold_deceleration", HOLD_DECELERATION, "m/s^2: without a usable reference, brake to rest at this rate, then hold there",
            low=0.1, high=20.0, **ro,
        )
        self.recover_ticks = declare(
            self, "recover_ticks", 3, "consecutive good odometry messages before leaving the safe command", low=1, high=1000,
        )
        self.controller_name = name
        self.options = ControllerOptions(model=self._declare_model_path(), mpc=self._declare_mpc())
        try:
            self.controller = make_controller(name, self.params, self.dt, self.options)
        except ModelArtifactError as exc:
            raise StartupError(f"parameter 'model_path': {exc}") from exc
        self.add_on_set_parameters_callback(self._on_set_parameters)
        reliable = graph_qos()
        topic = lambda key, default: declare(self, key, default, f"topic ({key})", **ro)  # noqa: E731
        self._cmd_pub = self.create_publisher(Float64MultiArray, topic("cmd_topic", "/quad/rotor_cmd"), reliable)
        self._diag_pub = self.create_publisher(DiagnosticArray, topic("diagnostics_topic", "/nnmpc/diagnostics"), reliable)
        self._path_pub = self.create_publisher(Path, topic("predicted_path_topic", "/nnmpc/predicted_path"), reliable)
        self.create_subscription(Odometry, topic("odom_topic", "/quad/odom"), self._on_odom, reliable)
        self.create_subscription(MultiDOFJointTrajectory, topic("reference_topic", "/quad/reference"), self._on_reference, graph_qos(latched=True))
        self.create_timer(0.02, self._on_wall_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(0.025, self._on_watchdog)  # on the node's clock: simulated time under use_sim_time
        self._reference: Horizon | None = None
        self._pending: tuple[int, np.ndarray, float] | None = None  # (stamp ns, state, wall time received)
        self._last_odom_ns: int | None = None
        self._recovering = 0  # good odometry messages still needed after a fault
        self._hold_state: np.ndarray | None = None  # the vehicle's state when the reference went stale (or never came)
        self._hold_ns = 0  # ... and when
        self._hold_began_ns, self._hold_latched = 0, False
        self.counts = {
            "ticks": 0, "bad_odometry": 0, "bad_reference": 0, "late_reference": 0, "no_reference": 0,
            "stale_reference": 0, "odom_timeout": 0, "safe_commands": 0, "fallbacks": 0,
            "guarded": 0, "period_mismatch": 0,
        }

    # -- parameters ----------------------------------------------------------
    def _declare_model_path(self) -> str | None:
        path = declare(self, "model_path", "", "model artifact folder ('' = the shipped default model)")
        return path or None

    def _declare_mpc(self) -> MPCConfig:
        defaults = MPCConfig()
        values: dict[str, Any] = {}
        for key, (description, low, high) in MPC_PARAMETERS.items():
            default = getattr(defaults, key)
            default = [float(v) for v in default] if isinstance(default, tuple) else default
            values[key] = _mpc_value(key, declare(self, f"mpc.{key}", default, f"MPC: {description}", low=low, high=high))
        try:
            return MPCConfig(**{**values, "dt": self.dt})
        except ValueError as exc:
            raise StartupError(f"parameter 'mpc.{_named(exc)}': {exc}") from exc

    def _on_set_parameters(self, changes: list) -> SetParametersResult:
        """Validate every change against the whole configuration; rebuild the controller once if all pass."""
        mpc, model = self.options.mpc, self.options.model
        touched = False
        watchdog = {c.name: c.value for c in changes if c.name in ("odom_timeout_s", "reference_timeout_s", "recover_ticks")}
        try:
            updates = {}  # applied together, so related settings (both horizons) can change in one atomic set
            for change in changes:
                if change.name.startswith("mpc.") and change.name[4:] in MPC_PARAMETERS:
                    key = change.name[4:]
                    updates[key] = _mpc_value(key, change.value)
                    touched = True
                elif change.name == "model_path":
                    model = change.value or None
                    touched = True
            if updates:
                mpc = replace(mpc, **updates)
            if touched:
                options = ControllerOptions(model=model, mpc=mpc)
                controller = make_controller(self.controller_name, self.params, self.dt, options)
        except (ValueError, TypeError, ModelArtifactError) as exc:
            name = next((c.name for c in changes if c.name.startswith("mpc.") or c.name == "model_path"), "?")
            return SetParametersResult(successful=False, reason=f"parameter '{name}': {exc}")
        if touched:
            self.options, self.controller = options, controller
            self.get_logger().info(f"controller '{self.controller_name}' rebuilt with the new parameters")
        for name, value in watchdog.items():  # ranges already checked by rclpy
            setattr(self, name, value)
        return SetParametersResult(successful=True)

    # -- callbacks -----------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        try:
            state = odometry_to_state(msg)
        except ValueError as exc:
            self.counts["bad_odometry"] += 1
            self.get_logger().error(f"rejected odometry ({exc}); commanding hover", throttle_duration_sec=1.0)
            self._safe_command(t_ns, f"bad odometry: {exc}")
            return
        if self._recovering > 0:
            self._recovering -= 1
            self._last_odom_ns = t_ns
            if self._recovering > 0:
                self._safe_command(t_ns, f"recovering: {self._recovering} more good odometry messages before control")
                return
            self.controller.reset()  # its warm starts and last input are from before the fault
            self.get_logger().info("odometry healthy again: control resumed")
        if self._last_odom_ns is not None and t_ns - self._last_odom_ns != round(self.dt * 1e9):
            self.counts["period_mismatch"] += 1
            self.get_logger().warning(
                f"odometry {1e-9 * (t_ns - self._last_odom_ns):.3f} s after the last one, but dt = {self.dt} s: "
                "the sim's rate_hz and this node's dt disagree (or ticks were lost)",
                throttle_duration_sec=5.0,
            )
        self._last_odom_ns = t_ns
        self._pending = (t_ns, state, time.monotonic())
        self._maybe_tick()

    def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        try:
            self._reference = msg_to_horizon(msg)
        except HorizonError as exc:
            self.counts["bad_reference"] += 1
            self.get_logger().warning(f"rejected reference ({exc})", throttle_duration_sec=1.0)
            return
        self._maybe_tick()

    def _on_watchdog(self) -> None:
        """No odometry for ``odom_timeout_s`` of the node's (simulated) clock: the safe command."""
        if self._last_odom_ns is None:
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns - self._last_odom_ns >= round(self.odom_timeout_s * 1e9):
            self.counts["odom_timeout"] += 1
            self.get_logger().error(
                f"no odometry for {1e-9 * (now_ns - self._last_odom_ns):.2f} s (>= odom_timeout_s = {self.odom_timeout_s} s): "
                "commanding hover", throttle_duration_sec=1.0,
            )
            self._safe_command(now_ns, "odometry timeout")
            self._pending = None

    def _safe_command(self, t_ns: int, message: str) -> None:
        """Every rotor at hover input, an ERROR diagnostic, and recovery needed before control resumes."""
        self.counts["safe_commands"] += 1
        if not message.startswith("recovering"):
            self._recovering = self.recover_ticks
        self._publish(t_ns, np.full(4, self.params.hover_input), {"safe_command": 1.0}, DiagnosticStatus.ERROR, message)

    def _on_wall_timer(self) -> None:
        # Before the first reference there is none to use: wait longer. The reference topic is
        # latched, so one that went out before this subscription matched traj_gen still arrives.
        wait = self.reference_wait_s if self._reference is not None else max(self.reference_wait_s, self.first_reference_wait_s)
        if self._pending is not None and time.monotonic() - self._pending[2] > wait:
            self._maybe_tick(force=True)

    def _maybe_tick(self, force: bool = False) -> None:
        if self._pending is None:
            return
        t_ns, state, _ = self._pending
        ref = self._reference
        if ref is not None and t_ns - ref.stamp_ns > self.reference_timeout_s * 1e9:
            self.counts["stale_reference"] += 1
            if self._hold_state is None:
                self.get_logger().warning(
                    f"reference {1e-9 * (t_ns - ref.stamp_ns):.2f} s old (> reference_timeout_s = {self.reference_timeout_s} s): "
                    f"braking to rest from {np.round(state[0:3], 2).tolist()} at {self.hold_deceleration} m/s^2 and holding there"
                )
            self._tick(t_ns, state, self._hold_horizon(state, t_ns, len(ref)), DiagnosticStatus.WARN,
                       "reference stale: holding position")
            return
        if ref is not None and ref.stamp_ns >= t_ns:
            self._hold_state = None
            self._tick(t_ns, state, ref, DiagnosticStatus.OK, "ok")
        elif force and ref is not None:
            self.counts["late_reference"] += 1
            self._tick(t_ns, state, ref.shifted(t_ns), DiagnosticStatus.WARN, "reference late: using the last one")
        elif force:
            self.counts["no_reference"] += 1
            self._tick(t_ns, state, self._hold_horizon(state, t_ns, 21), DiagnosticStatus.WARN,
                       "no reference: holding position")

    def _hold_horizon(self, state: np.ndarray, t_ns: int, n_points: int) -> Horizon:
        """Without a usable reference: brake to rest, then hold where the vehicle came to rest.

        While the vehicle is faster than HOLD_REST_SPEED the braking profile
        starts afresh from its current state every tick (so it never has to
        come back to a stopping point it overshot); once it is that slow, or
        HOLD_SETTLE_S after the hold began, the state is latched and held.
        """
        if self._hold_state is None:
            self._hold_began_ns, self._hold_latched = t_ns, False
        if not self._hold_latched:
            self._hold_state, self._hold_ns = state.copy(), t_ns
            slow = np.linalg.norm(state[6:9]) <= HOLD_REST_SPEED
            self._hold_latched = bool(slow or t_ns - self._hold_began_ns >= HOLD_SETTLE_S * 1e9)
        return braking_horizon(self._hold_state, self._hold_ns, t_ns, self.dt, n_points, self.hold_deceleration)

    def _tick(self, t_ns: int, state: np.ndarray, ref: Horizon, level: bytes, message: str) -> None:
        self._pending = None
        start = time.perf_counter()
        try:
            out = self.controller.compute(state, ref)
            u_raw, info = out.u, dict(out.info)
            if out.status:
                info["qp_status"] = out.status
            if info.get("fallback_level", 0.0) > 0:
                self.counts["fallbacks"] += 1
                level = max(level, DiagnosticStatus.WARN)
                message = f"fallback level {int(info['fallback_level'])}: {out.status}"
            if out.predicted_positions is not None:
                self._publish_path(t_ns, out.predicted_positions, ref.dt or self.dt)
        except Exception as exc:  # noqa: BLE001 - a controller bug must cost one tick, not the node
            u_raw, info = np.full(4, np.nan), {}
            level, message = DiagnosticStatus.ERROR, f"controller failed: {exc}"
        info["compute_ms"] = (time.perf_counter() - start) * 1e3
        if self.dither_std > 0.0:
            u_raw = dither(u_raw, self.dither_std, self.dither_seed, round(t_ns / (self.dt * 1e9)))
        self.counts["ticks"] += 1
        self._publish(t_ns, u_raw, info, level, message)

    def _publish_path(self, t_ns: int, positions: np.ndarray, dt: float) -> None:
        """The controller's predicted positions, point j at t + j dt, for viewers."""
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 3 or not np.all(np.isfinite(positions)):
            return
        path = Path()
        ns_to_stamp(t_ns, path.header.stamp)
        path.header.frame_id = "world"
        for j, p in enumerate(positions):
            pose = PoseStamped()
            ns_to_stamp(t_ns + round(j * dt * 1e9), pose.header.stamp)
            pose.header.frame_id = "world"
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in p)
            pose.pose.orientation.w = 1.0
            path.poses.append(pose)
        self._path_pub.publish(path)

    def _publish(self, t_ns: int, u_raw: np.ndarray, info: dict[str, Any], level: bytes, message: str) -> None:
        u, guard = guard_command(u_raw, self.params)
        if guard:
            self.counts["guarded"] += 1
            if guard == "non-finite":
                level, message = DiagnosticStatus.ERROR, f"{message}; non-finite command replaced by hover"
        self._cmd_pub.publish(command_to_msg(u, t_ns))

        diag = DiagnosticArray()
        ns_to_stamp(t_ns, diag.header.stamp)
        status = DiagnosticStatus(level=level, name="nnmpc_controller", message=message, hardware_id=self.controller.name)
        model_id = getattr(self.controller, "model_id", "")
        values = {
            "tick_stamp_ns": t_ns, "guard": guard or "none", **({"model_id": model_id} if model_id else {}),
            **info, **{f"u{i + 1}": v for i, v in enumerate(u)},
        }
        status.values = [KeyValue(key=k, value=f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        diag.status = [status]
        self._diag_pub.publish(diag)

    def close(self) -> None:
        summary = ", ".join(f"{k}={v}" for k, v in self.counts.items())
        self.get_logger().info(f"controller '{self.controller.name}' stopped: {summary}")


def _mpc_value(key: str, value: Any) -> Any:
    """A ROS parameter value as MPCConfig wants it (arrays as tuples of floats)."""
    if key in ("q_position", "q_attitude"):
        return tuple(float(v) for v in value)
    return value


def _named(exc: ValueError) -> str:
    """The MPCConfig field an error message names ('MPC parameter 'x' = ...')."""
    text = str(exc)
    return text.split("'")[1] if text.count("'") >= 2 else "?"


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode, args=args))


if __name__ == "__main__":
    main()
