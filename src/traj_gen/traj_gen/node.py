"""traj_gen node: publishes the N+1-point reference horizon on every tick of /clock."""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_common.errors import HorizonError
from quad_common.horizon_cdr import horizon_to_cdr
from quad_common.params import HORIZON_STEPS, TICK_S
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
)
from traj_gen.trajectories import TRAJECTORIES, TrajectoryError, make_trajectory, sample_horizon

SWEEP_PARAMETERS = {
    "radius": "circle radius [m]",
    "size": "lemniscate half-width [m]",
    "height": "flight height [m]",
    "speed": "peak speed [m/s]",
    "ramp_s": "speed ramp from rest [s]",
}

__all__ = ["TrajGenNode", "main"]


class TrajGenNode(Node):
    """Samples a registry trajectory at the simulated time of each /clock message."""

    def __init__(self, **node_kwargs: Any) -> None:  # rclpy Node options (tests: parameter_overrides)
        super().__init__("traj_gen", **node_kwargs)
        self._throttle = LogThrottle()
        ro = {"read_only": True}
        name = declare(self, "trajectory", "rd1", f"trajectory name: {', '.join(TRAJECTORIES)}", **ro)
        if name not in TRAJECTORIES:
            raise StartupError(f"parameter 'trajectory' = {name!r}: unknown; known: {', '.join(TRAJECTORIES)}")
        self.horizon = declare(
            self, "horizon", HORIZON_STEPS, "N: the horizon has N + 1 points", low=1, high=1000, **ro
        )
        self.dt = declare(
            self, "dt", TICK_S, "spacing of horizon points [s] (the controller's Ts)", low=1e-3, high=10.0, **ro
        )
        default_offset = [float(v) for v in TRAJECTORIES[name][1]]
        offset = declare(self, "offset", default_offset, "world-frame offset [m] added to the shape", **ro)
        options = {
            "offset": tuple(offset),
            "scale": declare(self, "scale", 1.0, "spatial scale of the shape", low=1e-3, high=1e3, **ro),
            "time_scale": declare(self, "time_scale", 1.0, "t -> time_scale * t", low=1e-3, high=1e3, **ro),
            "seed": declare(self, "seed", 0, "seed of the random excitation", low=0, high=2**62, **ro),
            "v_max": declare(self, "v_max", 4.0, "random: speed bound [m/s]", low=1e-3, high=100.0, **ro),
            "a_max": declare(self, "a_max", 4.0, "random: acceleration bound [m/s^2]", low=1e-3, high=100.0, **ro),
            "yaw_amplitude": declare(
                self, "yaw_amplitude", 1.0, "random: yaw bound [rad]", low=0.0, high=3.14159, **ro
            ),
            "f_max": declare(self, "f_max", 0.3, "random: highest harmonic [Hz]", low=0.031, high=10.0, **ro),
            "xy_span": declare(
                self, "xy_span", 8.0, "random: horizontal amplitude bound [m]", low=0.01, high=1000.0, **ro
            ),
            "z_center": declare(self, "z_center", 6.0, "random: centre height [m]", low=0.5, high=1000.0, **ro),
            "z_amplitude": declare(
                self, "z_amplitude", 4.0, "random: height amplitude bound [m]", low=0.01, high=1000.0, **ro
            ),
            "step_time": declare(self, "step_time", 1.0, "step: time of the step [s]", low=0.0, high=1e6, **ro),
            "step_size": tuple(declare(self, "step_size", [1.0, 0.0, 0.0], "step: jump [m]", **ro)),
        }
        # The speed-sweep shapes' options: 0 keeps the shape's default (SWEEP_DEFAULTS; ramp_s from the speed),
        # and a value given to a trajectory that does not take it is refused by name at start.
        for key, what in SWEEP_PARAMETERS.items():
            value = declare(self, key, 0.0, f"circle/lemniscate: {what} (0 = the default)", low=0.0, high=1e4, **ro)
            if value > 0.0:
                options[key] = value
        try:
            self.trajectory = make_trajectory(name, **options)
        except TrajectoryError as exc:
            raise StartupError(f"parameter {exc}") from exc
        self.frame_id = declare(self, "frame_id", "world", "frame of the reference", **ro)
        topic = declare(self, "reference_topic", "/quad/reference", "output topic", **ro)
        # No QoS event handlers (no_qos_events): composed, each is visited at every wait of the shared executor
        self._pub = self.create_publisher(
            MultiDOFJointTrajectory, topic, graph_qos(latched=True), event_callbacks=no_qos_events(publisher=True)
        )
        self.create_subscription(  # the newest tick only
            Clock, "/clock", self._on_clock, latest_qos(), event_callbacks=no_qos_events(publisher=False)
        )
        self._last_ns: int | None = None
        self._prepared: tuple[int, bytes] | None = None
        self.published = 0

    def _build(self, t_ns: int) -> bytes:
        """The horizon at ``t_ns`` as the message's CDR bytes (``horizon_to_cdr``: what ``serialize_message``
        of ``horizon_to_msg`` gives, without a Python object per point); published as they are."""
        points = sample_horizon(self.trajectory, t_ns * 1e-9, self.horizon + 1, self.dt)
        return horizon_to_cdr(points, t_ns, self.dt, self.frame_id)

    def _on_clock(self, msg: Clock) -> None:
        t_ns = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        if t_ns == self._last_ns:
            return
        self._last_ns = t_ns
        prepared = self._prepared
        try:
            self._pub.publish(prepared[1] if prepared is not None and prepared[0] == t_ns else self._build(t_ns))
            self.published += 1
            # Ticks are regular: build the next horizon now, off the lockstep critical path.
            next_ns = t_ns + round(self.dt * 1e9)
            self._prepared = (next_ns, self._build(next_ns))
        except HorizonError as exc:  # a clock no stamp can carry: nothing to publish
            self._prepared = None
            if self._throttle("no_reference", 1.0):
                self.get_logger().error(f"no reference for /clock t = {t_ns * 1e-9:.3f} s: {exc}")

    def close(self) -> None:
        self.get_logger().info(f"published {self.published} reference horizons of '{self.trajectory.name}'")


def main(args: list[str] | None = None) -> None:
    exit_now(run_node(TrajGenNode, args=args, spin=lambda node: spin_node(node, events=True)))


if __name__ == "__main__":
    main()
