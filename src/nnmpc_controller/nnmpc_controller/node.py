"""nnmpc_controller node: odometry + reference horizon -> rotor command, once per odometry tick.

The controller itself is chosen by name (parameter ``controller``) from the
registry in :mod:`nnmpc_controller.controllers`; this node only adapts
messages. It computes when it has the odometry of tick k and a reference
stamped at or after it; if the reference is late by more than
``reference_wait_s`` of wall time it uses the last one, shifted to now, and
with none at all it holds the position where the vehicle is. Every command
passes :func:`guard_command`: never a NaN, never outside the input limits.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_sim import QuadParams
from quad_sim.conversions import command_to_msg, ns_to_stamp, odometry_to_state, stamp_to_ns
from quad_sim.params import PHYSICAL_PARAM_SPECS, load_default_yaml
from quad_sim.ros_support import StartupError, declare, graph_qos, run_node
from traj_gen import Horizon, HorizonError, msg_to_horizon

from .controllers import CONTROLLERS, dither, guard_command, make_controller


def hold_position_horizon(state: np.ndarray, t_ns: int, dt: float, n_points: int = 2) -> Horizon:
    """A horizon that holds ``state``'s position and yaw at rest."""
    zeros = np.zeros((n_points, 3))
    return Horizon(t_ns, dt, np.repeat(state[None, 0:3], n_points, 0), zeros, zeros, np.full(n_points, state[5]))


class ControllerNode(Node):
    """Thin adapter around a registry controller."""

    def __init__(self) -> None:
        super().__init__("nnmpc_controller")
        ro = {"read_only": True}
        name = declare(self, "controller", "geometric", f"controller: {', '.join(CONTROLLERS)}", **ro)
        if name not in CONTROLLERS:
            raise StartupError(f"parameter 'controller' = {name!r}: unknown; known: {', '.join(CONTROLLERS)}")
        self.dt = declare(self, "dt", 0.1, "control period Ts [s]", low=1e-3, high=10.0, **ro)
        defaults = load_default_yaml()
        physical = {
            s.name: declare(self, s.name, float(defaults[s.name]), f"vehicle: {s.description}", low=s.low, high=s.high, **ro)
            for s in PHYSICAL_PARAM_SPECS
        }
        self.params = QuadParams.from_mapping(physical)
        self.reference_wait_s = declare(
            self, "reference_wait_s", 0.5, "wall s to wait for the tick's reference before using the last one",
            low=0.0, high=60.0, **ro,
        )
        self.dither_std = declare(
            self, "input_dither_std", 0.0, "data collection: std of Gaussian dither added to each rotor input (0 = off)",
            low=0.0, high=3.0, **ro,
        )
        self.dither_seed = declare(self, "input_dither_seed", 0, "seed of the input dither", low=0, high=2**62, **ro)
        self.controller = make_controller(name, self.params, self.dt)
        reliable = graph_qos()
        topic = lambda key, default: declare(self, key, default, f"topic ({key})", **ro)  # noqa: E731
        self._cmd_pub = self.create_publisher(Float64MultiArray, topic("cmd_topic", "/quad/rotor_cmd"), reliable)
        self._diag_pub = self.create_publisher(DiagnosticArray, topic("diagnostics_topic", "/nnmpc/diagnostics"), reliable)
        self._path_pub = self.create_publisher(Path, topic("predicted_path_topic", "/nnmpc/predicted_path"), reliable)
        self.create_subscription(Odometry, topic("odom_topic", "/quad/odom"), self._on_odom, reliable)
        self.create_subscription(MultiDOFJointTrajectory, topic("reference_topic", "/quad/reference"), self._on_reference, reliable)
        self.create_timer(0.02, self._on_wall_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._reference: Horizon | None = None
        self._pending: tuple[int, np.ndarray, float] | None = None  # (stamp ns, state, wall time received)
        self._last_odom_ns: int | None = None
        self.counts = {
            "ticks": 0, "bad_odometry": 0, "bad_reference": 0, "late_reference": 0, "no_reference": 0,
            "guarded": 0, "period_mismatch": 0,
        }

    def _on_odom(self, msg: Odometry) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        try:
            state = odometry_to_state(msg)
        except ValueError as exc:
            self.counts["bad_odometry"] += 1
            self.get_logger().error(f"rejected odometry ({exc}); commanding hover", throttle_duration_sec=1.0)
            self._publish(t_ns, np.full(4, self.params.hover_input), {}, DiagnosticStatus.ERROR, f"bad odometry: {exc}")
            return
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

    def _on_wall_timer(self) -> None:
        if self._pending is not None and time.monotonic() - self._pending[2] > self.reference_wait_s:
            self._maybe_tick(force=True)

    def _maybe_tick(self, force: bool = False) -> None:
        if self._pending is None:
            return
        t_ns, state, _ = self._pending
        ref = self._reference
        if ref is not None and ref.stamp_ns >= t_ns:
            self._tick(t_ns, state, ref, DiagnosticStatus.OK, "ok")
        elif force and ref is not None:
            self.counts["late_reference"] += 1
            self._tick(t_ns, state, ref.shifted(t_ns), DiagnosticStatus.WARN, "reference late: using the last one")
        elif force:
            self.counts["no_reference"] += 1
            self._tick(t_ns, state, hold_position_horizon(state, t_ns, self.dt), DiagnosticStatus.WARN, "no reference: holding position")

    def _tick(self, t_ns: int, state: np.ndarray, ref: Horizon, level: bytes, message: str) -> None:
        self._pending = None
        start = time.perf_counter()
        try:
            out = self.controller.compute(state, ref)
            u_raw, info = out.u, dict(out.info)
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

    def _publish(self, t_ns: int, u_raw: np.ndarray, info: dict[str, float], level: bytes, message: str) -> None:
        u, guard = guard_command(u_raw, self.params)
        if guard:
            self.counts["guarded"] += 1
            if guard == "non-finite":
                level, message = DiagnosticStatus.ERROR, f"{message}; non-finite command replaced by hover"
        self._cmd_pub.publish(command_to_msg(u, t_ns))

        diag = DiagnosticArray()
        ns_to_stamp(t_ns, diag.header.stamp)
        status = DiagnosticStatus(level=level, name="nnmpc_controller", message=message, hardware_id=self.controller.name)
        values = {"tick_stamp_ns": t_ns, "guard": guard or "none", **info, **{f"u{i + 1}": v for i, v in enumerate(u)}}
        status.values = [KeyValue(key=k, value=f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        diag.status = [status]
        self._diag_pub.publish(diag)

    def close(self) -> None:
        summary = ", ".join(f"{k}={v}" for k, v in self.counts.items())
        self.get_logger().info(f"controller '{self.controller.name}' stopped: {summary}")


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode, args=args))


if __name__ == "__main__":
    main()
