"""The flight graph in one process, through real DDS, with faults that a test can inject.

The real ``ControllerNode`` and ``TrajGenNode`` run in one executor; a
``Plant`` node plays the lockstep simulator with the project's own
``quad_sim.Simulator`` (the dynamics every other test uses): per tick it
publishes ``/clock`` and ``/quad/odom``, waits for the command of that tick
on ``/quad/rotor_cmd`` and steps the vehicle. A test can stop the odometry
(the simulated clock keeps running), kill traj_gen (the node is destroyed,
its publisher gone, as when the process dies) and read every command and
diagnostic the controller published.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from nnmpc_controller.nodes.controller import ControllerNode
from quad_common import QuadParams
from quad_common.conversions import command_stamp_ns, ns_to_stamp, state_to_odometry
from quad_common.ros_support import graph_qos
from quad_sim import SimConfig, Simulator
from traj_gen import make_trajectory
from traj_gen.node import TrajGenNode

TICK_NS = 100_000_000


@dataclass
class Diagnostic:
    stamp_ns: int
    level: bytes
    message: str
    values: dict[str, str]


@dataclass
class Tick:
    t_ns: int
    state: np.ndarray  # the true state at the tick, before the command
    command: list[float] | None  # None: no command arrived within the wait


@dataclass
class Plant:
    node: Node
    sim: Simulator
    commands: dict[int, list[float]] = field(default_factory=dict)
    diagnostics: list[Diagnostic] = field(default_factory=list)


class LockstepGraph:
    """Controller + traj_gen + a lockstep plant, spun by one executor in this thread."""

    def __init__(
        self,
        rclpy,
        *,
        controller: str = "nnmpc",
        trajectory: str = "hover",
        initial_state=None,
        controller_params: dict | None = None,
        seed: int = 0,
    ) -> None:
        params = QuadParams()
        traj = make_trajectory(trajectory)
        start = np.array(initial_state if initial_state is not None else traj.start_state(), dtype=float)
        overrides = [Parameter("use_sim_time", value=True), Parameter("controller", value=controller)]
        overrides += [Parameter(k, value=v) for k, v in (controller_params or {}).items()]
        self.controller = ControllerNode(parameter_overrides=overrides)
        self.traj_gen: TrajGenNode | None = TrajGenNode(parameter_overrides=[Parameter("trajectory", value=trajectory)])
        node = rclpy.create_node("robustness_plant")
        self.plant = Plant(node, Simulator(params, SimConfig(seed=seed), state=start))
        qos = graph_qos()
        self._clock_pub = node.create_publisher(Clock, "/clock", qos)
        self._odom_pub = node.create_publisher(Odometry, "/quad/odom", qos)
        node.create_subscription(Float64MultiArray, "/quad/rotor_cmd", self._on_command, qos)
        node.create_subscription(DiagnosticArray, "/nnmpc/diagnostics", self._on_diagnostics, qos)
        self.executor = SingleThreadedExecutor()
        for n in (self.controller, self.traj_gen, node):
            self.executor.add_node(n)
        self.params = params
        self.trajectory = trajectory
        self.u = np.full(4, params.hover_input)
        self.tick_index = 0
        self.odometry_on = True
        self.corrupt_next_odometry = None  # a callable that edits the next odometry message in place
        self.ticks: list[Tick] = []
        self._wait_until_matched()

    # -- wiring ----------------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray) -> None:
        stamp = command_stamp_ns(msg)
        if stamp is not None:
            self.plant.commands[stamp] = list(msg.data)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        s = msg.status[0]
        self.plant.diagnostics.append(
            Diagnostic(
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                s.level,
                s.message,
                {kv.key: kv.value for kv in s.values},
            )
        )

    def spin_until(self, condition, timeout: float = 20.0) -> bool:
        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)
        return condition()

    def _wait_until_matched(self) -> None:
        """Every writer matched to its readers, so no tick-0 message is lost (not just seen in the graph)."""
        c, t = self.controller, self.traj_gen
        ok = self.spin_until(
            lambda: (
                self._odom_pub.get_subscription_count() >= 1
                and self._clock_pub.get_subscription_count() >= 2
                and c._cmd_pub.get_subscription_count() >= 1
                and c._diag_pub.get_subscription_count() >= 1
                and t._pub.get_subscription_count() >= 1
            )
        )
        assert ok, "the in-process graph did not connect"

    # -- faults ----------------------------------------------------------------
    def kill_traj_gen(self) -> None:
        """As if the process died: the node and its publisher are gone."""
        assert self.traj_gen is not None
        self.executor.remove_node(self.traj_gen)
        self.traj_gen.destroy_node()
        self.traj_gen = None

    def restart_traj_gen(self) -> None:
        """A fresh traj_gen process, as a supervisor would start one."""
        assert self.traj_gen is None
        self.traj_gen = TrajGenNode(parameter_overrides=[Parameter("trajectory", value=self.trajectory)])
        self.executor.add_node(self.traj_gen)
        assert self.spin_until(lambda: self.traj_gen._pub.get_subscription_count() >= 1), "traj_gen did not reconnect"

    # -- running ---------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.tick_index * TICK_NS

    def publish_clock(self, t_ns: int) -> None:
        msg = Clock()
        ns_to_stamp(t_ns, msg.clock)
        self._clock_pub.publish(msg)

    def step(self, command_timeout: float = 10.0, lost_odometry_wait: float = 1.0) -> Tick:
        """One tick as the lockstep sim does it: /clock and (unless stopped) odometry out, wait for the
        command stamped with this tick, apply it or hold the last one, step the vehicle."""
        t_ns = self.t_ns
        self.publish_clock(t_ns)
        state = self.plant.sim.state.copy()
        if self.odometry_on:
            odom = state_to_odometry(self.plant.sim.measure(), t_ns)
            if self.corrupt_next_odometry is not None:  # a fault: this tick's odometry, edited
                self.corrupt_next_odometry(odom)
                self.corrupt_next_odometry = None
            self._odom_pub.publish(odom)
        wait = command_timeout if self.odometry_on else lost_odometry_wait
        command = (
            self.plant.commands[t_ns] if self.spin_until(lambda: t_ns in self.plant.commands, timeout=wait) else None
        )
        if command is not None:
            self.u = np.array(command)
        self.plant.sim.step(self.u, TICK_NS * 1e-9)
        tick = Tick(t_ns, state, command)
        self.ticks.append(tick)
        self.tick_index += 1
        return tick

    def run(self, seconds: float) -> list[Tick]:
        return [self.step() for _ in range(round(seconds * 1e9 / TICK_NS))]

    def diagnostics_between(self, t0_ns: int, t1_ns: int) -> list[Diagnostic]:
        return [d for d in self.plant.diagnostics if t0_ns <= d.stamp_ns <= t1_ns]

    def close(self) -> None:
        self.executor.shutdown()
        for n in (self.controller, self.traj_gen, self.plant.node):
            if n is not None:
                n.destroy_node()
