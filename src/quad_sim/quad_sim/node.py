"""quad_sim node: the plant on the ROS graph.

Publishes ``/clock`` and ``/quad/odom`` once per tick of simulated time and
applies the rotor command on ``/quad/rotor_cmd`` (zero-order hold). In
``lockstep`` mode the simulation waits for each tick's command, so a flight
is deterministic and runs as fast as the controller thinks; in ``realtime``
mode it is paced by the wall clock and a late command means the previous one
is held.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from quad_common.conversions import command_stamp_ns, ns_to_stamp, state_to_odometry
from quad_common.dynamics import N_STATE
from quad_common.errors import NnmpcError, VehicleError
from quad_common.params import PHYSICAL_PARAM_SPECS, TICK_S, InvalidParameterError, check_rate
from quad_common.ros_support import (
    LogThrottle,
    StartupError,
    declare,
    exit_now,
    freeze_heap,
    graph_qos,
    no_qos_events,
    run_node,
    stop_on_signal,
    subscribed_by,
)
from quad_common.vehicle import DEFAULT_VEHICLE, VEHICLES, vehicle_params
from quad_sim.rotorpy_plant import WIND_KINDS, RotorPyConfig
from quad_sim.simulator import DEFAULT_PLANT, NOISE_FIELDS, PLANTS, SimConfig, check_command, make_plant
from quad_sim.tick_account import TickAccount

__all__ = ["STATUS_TOPIC", "QuadSimNode", "SimNodeConfig", "main", "parse_subscriber_gate"]

SPIN_TIMEOUT_S = 0.05  # the tick loop's spin_once: one value, so the Python executor keeps its ready callbacks

STATUS_TOPIC = (
    "/quad/sim_status"  # diagnostic_msgs/DiagnosticArray: the tick account, each simulated second and at the end
)


@dataclass(frozen=True)
class SimNodeConfig:
    """Timing and wiring of the node (validated once at start-up). The field defaults are the node's parameter
    defaults; ``config/quad_sim.yaml`` is a parameter file tested to carry the same values."""

    mode: str = "lockstep"
    rate_hz: float = 1.0 / TICK_S  # 10 Hz, the paper's Ts
    duration_s: float = 0.0
    lockstep_timeout_s: float = 5.0
    max_missed_ticks: int = 3
    start_timeout_s: float = 60.0
    start_when_subscribed: tuple[tuple[str, str], ...] = ()
    odom_topic: str = "/quad/odom"
    cmd_topic: str = "/quad/rotor_cmd"
    frame_id: str = "world"
    child_frame_id: str = "base_link"
    initial_state: tuple[float, ...] = (0.0,) * N_STATE

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)


def parse_subscriber_gate(entries: list[str]) -> tuple[tuple[str, str], ...]:
    """["/topic:2", "/topic@node", ...] -> (("/topic", "2"), ("/topic", "@node"), ...); "" is ignored.

    "/topic:N" waits for N subscriptions of the topic in the graph; "/topic@node"
    for one made by the node of that name (the recorder, say).
    """
    gate = []
    for entry in (e.strip() for e in entries):
        if not entry:
            continue
        if "@" in entry:
            topic, _, node = entry.partition("@")
            ok, want = bool(node), "@" + node
        else:
            topic, _, count = entry.rpartition(":")
            ok, want = count.isdigit(), count
        if not ok or not topic.startswith("/"):
            raise StartupError(
                f"parameter 'start_when_subscribed': entry {entry!r} is not '/topic:count' or '/topic@node'"
            )
        gate.append((topic, want))
    return tuple(gate)


class QuadSimNode(Node):
    """Thin adapter between the plant (:class:`quad_sim.Simulator` or the RotorPy one) and the ROS graph."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_sim", **kwargs)
        sim, node = SimConfig(), SimNodeConfig()
        vehicle_name = declare(
            self, "vehicle", DEFAULT_VEHICLE, f"vehicle: {', '.join(VEHICLES)} or a vehicle file path", read_only=True
        )
        plant = declare(self, "plant", DEFAULT_PLANT, f"plant: {', '.join(PLANTS)}", read_only=True)
        try:
            base = vehicle_params(vehicle_name)
        except VehicleError as err:
            raise StartupError(f"parameter 'vehicle': {err}") from None
        if plant not in PLANTS:
            raise StartupError(f"parameter 'plant' = {plant!r}: unknown plant; known: {', '.join(PLANTS)}")
        self.plant = plant
        rotorpy_options = self._declare_rotorpy(plant)
        physical = {
            spec.name: declare(
                self, spec.name, float(getattr(base, spec.name)), spec.description, low=spec.low, high=spec.high
            )
            for spec in PHYSICAL_PARAM_SPECS
        }
        if plant == "rotorpy":
            for name, value in physical.items():
                if value != getattr(base, name):
                    raise StartupError(
                        f"parameter '{name}' = {value!r}: the rotorpy plant takes every physical constant from "
                        f"vehicle {vehicle_name!r} ({name} = {getattr(base, name)!r}; RotorPy's Multirotor is built "
                        "from the vehicle file): edit the vehicle file instead"
                    )
        try:
            params = base.with_overrides(physical)
        except InvalidParameterError as err:
            raise StartupError(str(err)) from None
        noise = {
            name: declare(
                self, name, float(getattr(sim, name)), f"{name.replace('_', ' ')} (0 = off)", low=0.0, high=100.0
            )
            for name in NOISE_FIELDS
        }
        seed = declare(self, "seed", sim.seed, "seed of disturbance and noise", low=0, high=2**62, read_only=True)
        dt_internal = declare(self, "dt_internal", sim.dt_internal, "RK4 step [s]", low=1e-5, high=0.1, read_only=True)
        sim_config = SimConfig(dt_internal=dt_internal, seed=seed, **noise)
        self.config = self._declare_node_config(node)
        try:
            check_rate(self.config.rate_hz, dt_internal)
        except InvalidParameterError as err:
            raise StartupError(str(err)) from None
        initial = list(self.config.initial_state)
        if len(initial) != N_STATE or not all(math.isfinite(v) for v in initial):
            raise StartupError(f"parameter 'initial_state': needs {N_STATE} finite numbers, got {initial}")
        if initial[2] < 0.0:
            raise StartupError(f"parameter 'initial_state': z = {initial[2]} is below the ground plane")

        try:
            self.sim = make_plant(plant, vehicle_name, params, sim_config, np.array(initial), rotorpy_options)
        except NnmpcError as err:
            raise StartupError(f"parameter 'plant' = {plant!r}: {err}") from None
        self.u: NDArray[np.float64] = np.array(params.hover_u)
        self.counts = {"commands": 0, "rejected": 0, "clipped": 0, "stale": 0}  # ticks, late, missed: the account
        self.account = TickAccount()
        self._fresh_command = False
        self._tick_stamp = 0
        self._last_applied_stamp = 0
        self._throttle = LogThrottle()  # each kind of bad command, and a missed tick, said at most once a second
        reliable = graph_qos()
        # No QoS event handlers: each would be visited at every wait of the loop's executor (no_qos_events)
        quiet = {"event_callbacks": no_qos_events(publisher=True)}
        self._clock_pub = self.create_publisher(Clock, "/clock", reliable, **quiet)
        self._odom_pub = self.create_publisher(Odometry, self.config.odom_topic, reliable, **quiet)
        self._status_pub = self.create_publisher(DiagnosticArray, STATUS_TOPIC, reliable, **quiet)
        self._cmd_sub = self.create_subscription(
            Float64MultiArray,
            self.config.cmd_topic,
            self._on_command,
            reliable,
            event_callbacks=no_qos_events(publisher=False),
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _declare_rotorpy(self, plant: str) -> RotorPyConfig:
        """Declare the read-only ``rotorpy.*`` options, defaults from ``RotorPyConfig``; refused on another plant."""
        d = RotorPyConfig()
        only = " (plant rotorpy only: another plant refuses a non-default value)"

        def vector(name: str, text: str) -> tuple[float, ...]:
            value = declare(self, f"rotorpy.{name}", list(getattr(d, name)), text + only, read_only=True)
            return tuple(float(v) for v in value)

        values: dict[str, Any] = {
            "aero": declare(
                self,
                "rotorpy.aero",
                d.aero,
                "RotorPy's aerodynamics: parasitic drag, rotor drag, induced inflow, translational lift" + only,
                read_only=True,
            ),
            "motor_lag": declare(
                self,
                "rotorpy.motor_lag",
                d.motor_lag,
                "RotorPy's motor dynamics (the vehicle's tau_m); false: rotor speeds follow the command at once" + only,
                read_only=True,
            ),
            "wind": declare(
                self, "rotorpy.wind", d.wind, f"RotorPy wind: {' | '.join(WIND_KINDS)}" + only, read_only=True
            ),
            "wind_velocity": vector("wind_velocity", "constant wind [m/s, world]"),
            "wind_amplitude": vector("wind_amplitude", "sinusoid wind: amplitude per axis [m/s]"),
            "wind_frequency": vector("wind_frequency", "sinusoid wind: frequency per axis [Hz]"),
            "wind_phase": vector("wind_phase", "sinusoid wind: phase offset per axis [s]"),
            "dryden_avg_wind": vector("dryden_avg_wind", "Dryden gusts: mean wind [m/s, world]"),
            "dryden_sig_wind": vector("dryden_sig_wind", "Dryden gusts: turbulence intensity per axis [m/s]"),
            "dryden_altitude": declare(
                self,
                "rotorpy.dryden_altitude",
                d.dryden_altitude,
                "Dryden gusts: altitude of the turbulence length scales [m]" + only,
                low=1e-3,
                high=1e4,
                read_only=True,
            ),
        }
        try:
            options = RotorPyConfig(**values)
        except InvalidParameterError as err:
            raise StartupError(str(err)) from None
        if plant != "rotorpy" and options.changed_fields():
            name = options.changed_fields()[0]
            raise StartupError(
                f"parameter 'rotorpy.{name}' = {getattr(options, name)!r}: read by plant 'rotorpy' only; "
                f"plant is {plant!r}"
            )
        return options

    def _declare_node_config(self, d: SimNodeConfig) -> SimNodeConfig:
        """Declare the read-only timing and wiring parameters, defaults from ``SimNodeConfig``."""
        ro = {"read_only": True}
        mode = declare(self, "mode", d.mode, "lockstep | realtime", **ro)
        if mode not in ("lockstep", "realtime"):
            raise StartupError(f"parameter 'mode' = {mode!r}: must be 'lockstep' or 'realtime'")
        gate = declare(self, "start_when_subscribed", [""], "'/topic:count' to wait for before tick 0", **ro)
        return SimNodeConfig(
            mode=mode,
            rate_hz=declare(self, "rate_hz", d.rate_hz, "tick rate, simulated Hz", low=1.0, high=1000.0, **ro),
            duration_s=declare(
                self, "duration_s", d.duration_s, "simulated s to run, 0 = until stopped", low=0.0, high=1e7, **ro
            ),
            lockstep_timeout_s=declare(
                self,
                "lockstep_timeout_s",
                d.lockstep_timeout_s,
                "wall s to wait for a command",
                low=0.001,
                high=3600.0,
                **ro,
            ),
            max_missed_ticks=declare(
                self,
                "max_missed_ticks",
                d.max_missed_ticks,
                "lockstep: consecutive ticks without a command before the sim gives up",
                low=0,
                high=1_000_000,
                **ro,
            ),
            start_timeout_s=declare(
                self,
                "start_timeout_s",
                d.start_timeout_s,
                "wall s to wait for the start gate",
                low=0.0,
                high=3600.0,
                **ro,
            ),
            start_when_subscribed=parse_subscriber_gate(gate),
            odom_topic=declare(self, "odom_topic", d.odom_topic, "odometry topic", **ro),
            cmd_topic=declare(self, "cmd_topic", d.cmd_topic, "rotor command topic", **ro),
            frame_id=declare(self, "frame_id", d.frame_id, "world frame", **ro),
            child_frame_id=declare(self, "child_frame_id", d.child_frame_id, "body frame", **ro),
            initial_state=tuple(
                declare(self, "initial_state", list(d.initial_state), "[x y z phi theta psi vx vy vz p q r]", **ro)
            ),
        )

    # -- callbacks ---------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray) -> None:
        self.counts["commands"] += 1
        stamp = command_stamp_ns(msg)
        self.account.command(stamp)
        # A tagged command answers one tick: in lockstep only the current tick's
        # counts (a late answer to an earlier tick must not be applied to this one);
        # in realtime the newest wins. Untagged commands count for the current tick.
        if stamp is not None and (
            stamp < self._last_applied_stamp or (self.config.mode == "lockstep" and stamp != self._tick_stamp)
        ):
            self._count_and_warn(
                "stale", f"ignored a rotor command for t={stamp * 1e-9:.2f} s at t={self._tick_stamp * 1e-9:.2f} s"
            )
            return
        self._fresh_command = True
        check = check_command(msg.data, self.sim.params)
        if not check.accepted or check.u is None:  # an accepted command always carries u
            self._count_and_warn("rejected", f"rejected rotor command ({check.reason}); holding the last valid one")
            return
        if check.clipped:
            self._count_and_warn(
                "clipped", f"rotor command outside [{self.sim.params.u_min}, {self.sim.params.u_max}] clipped"
            )
        self.u = check.u
        if stamp is not None:
            self._last_applied_stamp = stamp

    def _count_and_warn(self, key: str, text: str) -> None:
        """Count a bad command; say so at most once a second per kind (wall clock)."""
        self.counts[key] += 1
        if self._throttle(key, 1.0):
            self.get_logger().warning(f"{text} [{self.counts[key]} {key} so far]")

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        physical = {spec.name for spec in PHYSICAL_PARAM_SPECS}
        new_params, new_config = self.sim.params, self.sim.config
        try:
            for change in changes:
                if change.name in physical and self.plant == "rotorpy":
                    if float(change.value) != getattr(new_params, change.name):
                        return SetParametersResult(
                            successful=False,
                            reason=f"parameter '{change.name}': the rotorpy plant takes its physics from vehicle "
                            f"{new_params.vehicle!r} (RotorPy's Multirotor is built from the vehicle file); "
                            "it cannot change while flying",
                        )
                elif change.name in physical:
                    new_params = new_params.with_overrides({change.name: float(change.value)})
                elif change.name in NOISE_FIELDS:
                    new_config = replace(new_config, **{change.name: change.value})
        except (InvalidParameterError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.sim.params, self.sim.config = new_params, new_config
        self._prepare_plant()  # new constants: their compiled loop built here, not in the next tick's step
        return SetParametersResult(successful=True)

    # -- main loop -----------------------------------------------------------
    def run(self, executor: Executor | None = None, stop: Callable[[], bool] = lambda: False) -> None:
        """Tick until ``duration_s`` of simulated time (or forever) in the configured mode.

        ``executor``: the one to spin (the composed process's, which holds the other nodes too); ``stop``:
        asked between spins, and True ends the flight there, at a point where no callback is running (the
        composed process's stop signals set it instead of interrupting whatever callback is running).
        """
        executor = executor or SingleThreadedExecutor()
        executor.add_node(self)
        self._before_tick_0(executor, stop)
        cfg = self.config
        period_ns = cfg.period_ns
        n_ticks = round(cfg.duration_s * cfg.rate_hz) if cfg.duration_s > 0 else sys.maxsize
        # The Python executor needs a timer to wake it at each deadline (below); the EventsExecutor's wait ends
        # at its timeout itself, and a timer there could fire a period late (a dispatch queued behind a message).
        timed = cfg.mode != "lockstep" and isinstance(executor, Executor)
        wake = self._deadline_timer() if timed else None
        wall_start = time.monotonic()
        missed_in_a_row = 0
        status_every = max(1, round(cfg.rate_hz))  # one status per simulated second
        for tick in range(n_ticks):
            if stop():
                break
            t_ns = tick * period_ns
            self._fresh_command = False
            self._tick_stamp = t_ns
            self.account.start(t_ns)
            if tick == 0:
                self._publish_clock(t_ns)
            self._publish_odometry(t_ns)
            if cfg.mode == "lockstep":
                deadline = time.monotonic() + cfg.lockstep_timeout_s
                while not self._fresh_command and time.monotonic() < deadline and not stop():
                    executor.spin_once(timeout_sec=min(SPIN_TIMEOUT_S, cfg.lockstep_timeout_s))
                if stop():
                    continue  # ends the flight at the loop's top
                if self._fresh_command:
                    missed_in_a_row = 0
                else:
                    self.account.timed_out()
                    missed_in_a_row += 1
                    if self._throttle("no_command", 1.0):
                        self.get_logger().warning(
                            f"no command for tick {tick} within {cfg.lockstep_timeout_s} s; holding the last one"
                        )
                    if missed_in_a_row > cfg.max_missed_ticks:
                        raise RuntimeError(
                            f"no rotor command for {missed_in_a_row} ticks in a row (lockstep, "
                            f"max_missed_ticks = {cfg.max_missed_ticks}): is the controller running?"
                        )
            else:
                next_wall = wall_start + (tick + 1) * period_ns * 1e-9
                remaining = next_wall - time.monotonic()
                if remaining > 0 and wake is not None:
                    # The Python executor: the steady timer wakes it at the deadline, and spin_once keeps its
                    # constant timeout, because that executor drops what its last wait found ready whenever the timeout
                    # changes, and then serves only the first ready callback in node order per wait (the
                    # composed process's recorder, ahead of the controller, starved it: issue "Speed").
                    wake.timer_period_ns = max(1, math.ceil(remaining * 1e9))
                    wake.reset()  # from now: it fires at or after next_wall
                while (left := next_wall - time.monotonic()) > 0 and not stop():
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S if wake is not None else min(SPIN_TIMEOUT_S, left))
            if tick + 1 < n_ticks:
                # The next tick's time before stepping to it: traj_gen builds that tick's reference while the
                # sim steps (0.8 ms a 0.1 s tick), so the controller has it when the odometry comes (issue "Speed").
                self._publish_clock(t_ns + period_ns)
            self.sim.step(self.u, period_ns * 1e-9)
            self.account.stepped()
            if (tick + 1) % status_every == 0:
                self._publish_status(t_ns)
        else:
            if n_ticks % status_every:  # the end of the flight, unless a second's status just said it
                self._publish_status((n_ticks - 1) * period_ns)
        if wake is not None:
            self.destroy_timer(wake)
        executor.remove_node(self)

    def _before_tick_0(self, executor: Executor, stop: Callable[[], bool]) -> None:
        """The plant's compiled loop built, the start gate met, the heap frozen: every node of the process is built
        and matched, so no full collection over it in the flight, and tick 0 pays for nothing of the start."""
        self._prepare_plant()
        self._wait_for_gate(executor, stop)
        freeze_heap()

    def _prepare_plant(self) -> None:
        """What the plant's steps of this node's tick need built (the builtin's compiled loop: 30-60 ms, CasADi's
        import the first time), built now rather than in a tick's step: before tick 0, and when a parameter
        changes its constants."""
        self.sim.prepare(self.config.period_ns * 1e-9)

    def _deadline_timer(self) -> Any:
        """A steady-clock timer whose callback does nothing: the realtime loop sets it to fire at each tick's
        deadline, which wakes the executor's wait there."""
        return self.create_timer(1.0, lambda: None, clock=RclClock(clock_type=ClockType.STEADY_TIME))

    def _publish_status(self, t_ns: int) -> None:
        """The tick account on :data:`STATUS_TOPIC`, stamped ``t_ns``: the tick just stepped (so a bag's span
        stays its ticks'); the time flown is ``ticks`` / ``rate_hz``. WARN once a tick was late or missed."""
        acc = self.account
        msg = DiagnosticArray()
        ns_to_stamp(t_ns, msg.header.stamp)
        bad = acc.late + acc.missed
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if bad else DiagnosticStatus.OK,
            name="quad_sim",
            message=f"{acc.late} late and {acc.missed} missed of {acc.ticks} ticks" if bad else "every tick in time",
            hardware_id=self.config.mode,
        )
        values = {**acc.as_dict(), "rate_hz": self.config.rate_hz, "commands": self.counts["commands"]}
        values.update({k: self.counts[k] for k in ("rejected", "clipped", "stale")})
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg.status = [status]
        self._status_pub.publish(msg)

    def _publish_clock(self, t_ns: int) -> None:
        clock = Clock()
        ns_to_stamp(t_ns, clock.clock)
        self._clock_pub.publish(clock)

    def _publish_odometry(self, t_ns: int) -> None:
        odom = state_to_odometry(
            self.sim.measure(), t_ns, frame_id=self.config.frame_id, child_frame_id=self.config.child_frame_id
        )
        c = self.sim.config
        for i, std in enumerate((c.noise_std_position,) * 3 + (c.noise_std_attitude,) * 3):
            odom.pose.covariance[7 * i] = std * std
        for i, std in enumerate((c.noise_std_velocity,) * 3 + (c.noise_std_rates,) * 3):
            odom.twist.covariance[7 * i] = std * std
        self._odom_pub.publish(odom)

    def _wait_for_gate(self, executor: Executor, stop: Callable[[], bool]) -> None:
        """Hold tick 0 until every 'topic:count' of the gate is met, so no subscriber misses it."""
        gate = self.config.start_when_subscribed
        if not gate:
            return
        deadline = time.monotonic() + self.config.start_timeout_s
        while True:
            missing = [f"{t}{w if w.startswith('@') else ':' + w}" for t, w in gate if not self._gate_met(t, w)]
            missing += self._unmatched_endpoints()
            if not missing:
                break
            if time.monotonic() > deadline:
                raise StartupError(
                    f"parameter 'start_when_subscribed': not met after {self.config.start_timeout_s} s: {', '.join(missing)}"
                )
            if stop():
                return
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        # The other nodes' writers and readers match each other on their own schedule, with no settle
        # time here: the reference topic is latched, and the controller holds its first command until its
        # outputs are matched to every subscriber the graph shows (the recorder's).

    def _unmatched_endpoints(self) -> list[str]:
        """This node's endpoints not yet matched to every peer the graph already shows.

        The graph (what the gate reads) learns of a subscription before DDS has
        matched it to this node's writer; a message published in between is
        lost to that subscriber, so tick 0 waits for the match itself.
        """
        out = []
        for pub in (self._clock_pub, self._odom_pub, self._status_pub):
            if pub.get_subscription_count() < self.count_subscribers(pub.topic_name):
                out.append(f"{pub.topic_name} (subscriptions not yet matched)")
        if self._cmd_sub.get_publisher_count() < self.count_publishers(self._cmd_sub.topic_name):
            out.append(f"{self._cmd_sub.topic_name} (publishers not yet matched)")
        return out

    def _gate_met(self, topic: str, want: str) -> bool:
        if want.startswith("@"):
            return subscribed_by(self, topic, want[1:])
        return self.count_subscribers(topic) >= int(want)

    def close(self) -> None:
        acc = self.account
        counts = {"ticks": acc.ticks, **self.counts, "late": acc.late, "missed": acc.missed}
        summary = ", ".join(f"{k}={v}" for k, v in counts.items())
        self.get_logger().info(f"stopped at t={self.sim.time:.2f} s: {summary}")


def _fly(node: QuadSimNode) -> None:
    """The sim's own process: its loop on rclpy's EventsExecutor (C++), not the Python executor, which
    rebuilt the wait set at every wait: in realtime at 100 Hz the sim's process used 1.9-2.3 ms of CPU a tick
    instead of 2.7-3.0, and late ticks fell from 697, 342, 200 to 263, 58, 79 of 3000 in three alternating
    pairs; lockstep was within noise, and bit for bit the same flight (README, Results, Speed). A stop
    signal ends the loop at its next spin (:func:`stop_on_signal`)."""
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor(context=node.context)
    with stop_on_signal(executor) as stop:
        try:
            node.run(executor, stop=lambda: bool(stop))
        finally:
            executor.shutdown(timeout_sec=0)  # its callbacks on the node's entities go before destroy_node


def main(args: list[str] | None = None) -> None:
    exit_now(run_node(QuadSimNode, args=args, spin=_fly))


if __name__ == "__main__":
    main()
