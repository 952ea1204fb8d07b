"""The sim node with plant:=rotorpy: odometry through the real graph equals the plant stepped in process, and
bad plant, vehicle or wind parameters stop it at start-up naming the parameter (exit status 2)."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from quad_common.conversions import command_to_msg, odometry_to_state, stamp_to_ns
from quad_common.errors import StartupError
from quad_common.ros_support import graph_qos
from quad_common.vehicle import load_vehicle
from quad_sim.node import QuadSimNode
from quad_sim.rotorpy_plant import RotorPyPlant
from quad_sim.simulator import SimConfig

START = [0.0, 0.0, 1.0] + [0.0] * 9
TICKS = 30
PERIOD_NS = 10_000_000  # 100 Hz


def _command(k: int, hover: tuple[float, ...]) -> list[float]:
    """Tick k's command: hover with a different small perturbation on every rotor."""
    return [h * (1.0 + 0.05 * math.sin(0.7 * k + i)) for i, h in enumerate(hover)]


def _run_sim(
    driver, params: list[str], *, until=lambda: True, each_spin=lambda proc: None, limit_s: float = 60.0
) -> str:
    """Run quad_sim with ``-p`` ``params`` while spinning ``driver`` until the sim has exited and ``until()``
    holds (``limit_s`` at most), calling ``each_spin(proc)`` (the sim's process) after every spin; the sim's
    stderr, once it exited 0."""
    args = [a for p in params for a in ("-p", p)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "quad_sim.node", "--ros-args", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    try:
        deadline = time.monotonic() + limit_s
        while (proc.poll() is None or not until()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            each_spin(proc)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        driver.destroy_node()
    assert proc.returncode == 0, stderr[-3000:]
    return stderr


@pytest.mark.graph
def test_plant_rotorpy_publishes_the_odometry_of_rotorpy_s_flight_through_the_graph(rclpy_context):
    hover = load_vehicle("hummingbird").to_quad_params().hover_u
    driver = rclpy_context.create_node("rotorpy_driver")
    odometry: dict[int, Odometry] = {}

    def on_odom(msg: Odometry) -> None:  # lockstep: answer each tick with its own command, tagged with its stamp
        t_ns = stamp_to_ns(msg.header.stamp)
        odometry[t_ns] = msg
        commands.publish(command_to_msg(_command(t_ns // PERIOD_NS, hover), t_ns))

    commands = driver.create_publisher(Float64MultiArray, "/quad/rotor_cmd", graph_qos())
    driver.create_subscription(Odometry, "/quad/odom", on_odom, graph_qos())
    _run_sim(
        driver,
        [
            "plant:=rotorpy",
            "vehicle:=hummingbird",
            "rate_hz:=100.0",
            f"duration_s:={TICKS / 100}",
            f"initial_state:={START}",
            "start_when_subscribed:=['/quad/odom@rotorpy_driver']",
        ],
        limit_s=120.0,
    )
    assert sorted(odometry) == [k * PERIOD_NS for k in range(TICKS)]
    params = load_vehicle("hummingbird").to_quad_params()
    plant = RotorPyPlant.from_vehicle("hummingbird", params, SimConfig(), START)
    for k in range(TICKS):
        np.testing.assert_allclose(odometry_to_state(odometry[k * PERIOD_NS]), plant.state, atol=1e-9)
        plant.step(_command(k, hover), PERIOD_NS * 1e-9)
    assert np.abs(plant.state[0:3] - START[0:3]).max() > 1e-3  # the commands moved it


@pytest.mark.parametrize(
    "overrides, parameter",
    [
        ({"plant": "nope"}, "'plant'"),
        ({"plant": "rotorpy", "rotorpy.wind": "gale"}, "'rotorpy.wind'"),
        (
            {"plant": "rotorpy", "rotorpy.wind": "constant", "rotorpy.wind_velocity": [500.0, 0.0, 0.0]},
            "'rotorpy.wind_velocity'",
        ),
        ({"plant": "rotorpy", "rotorpy.wind": "dryden", "rotorpy.aero": False}, "'rotorpy.wind'"),
        ({"plant": "rotorpy", "rotorpy.dryden_altitude": 10.0}, "'rotorpy.dryden_altitude'"),  # wind is none
        ({"rotorpy.motor_lag": False}, "'rotorpy.motor_lag'"),  # plant builtin reads no rotorpy.* option
        ({"plant": "rotorpy", "vehicle": "hummingbird", "m": 0.6}, "'m'"),
        ({"plant": "rotorpy", "vehicle": "hummingbird", "A_k": 0.1}, "'A_k'"),
        ({"plant": "rotorpy"}, "'motor_time_constant'"),  # the paper's vehicle has no motor lag to model
    ],
)
def test_bad_plant_and_wind_parameters_stop_the_node_naming_the_parameter(rclpy_context, overrides, parameter):
    with pytest.raises(StartupError, match=parameter):
        QuadSimNode(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_the_rotorpy_plant_refuses_a_physical_change_while_flying(rclpy_context):
    node = QuadSimNode(
        parameter_overrides=[Parameter("plant", value="rotorpy"), Parameter("vehicle", value="hummingbird")]
    )
    try:
        assert isinstance(node.sim, RotorPyPlant)
        result = node.set_parameters([Parameter("m", value=0.6)])[0]
        assert not result.successful and "'m'" in result.reason
        assert node.sim.params.m == 0.5
        assert node.set_parameters([Parameter("noise_std_position", value=0.01)])[0].successful
        assert node.sim.config.noise_std_position == 0.01
    finally:
        node.destroy_node()


def test_a_bad_wind_gives_exit_status_2_naming_it():
    out = subprocess.run(
        [sys.executable, "-m", "quad_sim.node", "--ros-args", "-p", "plant:=rotorpy", "-p", "rotorpy.wind:=gale"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "'rotorpy.wind'" in out.stderr, out.stderr


@pytest.mark.graph
def test_realtime_counts_late_and_missed_ticks_on_its_status_topic(rclpy_context):
    """5 Hz realtime, 20 ticks: tick 5 answered 0.3 s late (after tick 6's odometry), tick 9 never."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from quad_sim.node import STATUS_TOPIC

    period_ns, ticks = 200_000_000, 20
    hover = load_vehicle("paper").to_quad_params().hover_u
    driver = rclpy_context.create_node("late_driver")
    due: list[tuple[float, int]] = []  # (wall time to answer, tick stamp)
    statuses: list[DiagnosticStatus] = []

    def on_odom(msg: Odometry) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        k = t_ns // period_ns
        if k != 9:
            due.append((time.monotonic() + (0.3 if k == 5 else 0.0), t_ns))

    commands = driver.create_publisher(Float64MultiArray, "/quad/rotor_cmd", graph_qos())
    driver.create_subscription(Odometry, "/quad/odom", on_odom, graph_qos())
    driver.create_subscription(DiagnosticArray, STATUS_TOPIC, lambda m: statuses.extend(m.status), graph_qos())

    def answer_due() -> None:
        while due and due[0][0] <= time.monotonic():
            commands.publish(command_to_msg(list(hover), due.pop(0)[1]))

    stderr = _run_sim(
        driver,
        [
            "mode:=realtime",
            "rate_hz:=5.0",
            f"duration_s:={ticks / 5}",
            f"initial_state:={START}",
            f"start_when_subscribed:=['/quad/odom@late_driver', '{STATUS_TOPIC}@late_driver']",
        ],
        until=lambda: len(statuses) >= 4,
        each_spin=lambda proc: answer_due(),
    )
    # one status per simulated second (every 5 ticks) and the last at the end: 4 in all
    values = [{kv.key: kv.value for kv in s.values} for s in statuses]
    assert [v["ticks"] for v in values] == ["5", "10", "15", "20"], values
    last = values[-1]
    assert (last["late_ticks"], last["missed_ticks"]) == ("2", "1"), last  # ticks 5 and 9 late; 9 missed
    assert statuses[-1].level == DiagnosticStatus.WARN and "2 late and 1 missed of 20 ticks" in statuses[-1].message
    assert values[0]["late_ticks"] == "0" and values[1]["late_ticks"] == "2"  # by t = 2 s both had happened
    assert "late=2" in stderr and "missed=1" in stderr  # the stop summary says it too


@pytest.mark.graph
@pytest.mark.parametrize("mode, how", [("realtime", "SIGINT"), ("lockstep", "SIGTERM")])
def test_a_stop_signal_ends_the_sim_s_own_process_between_ticks(rclpy_context, mode, how):
    """The sim's process spins rclpy's EventsExecutor: a stop signal mid-flight (the odometry and the commands
    going both ways) ends its loop at the next spin: exit 0 with its stop summary, no FATAL line or traceback,
    and every tick it counted published, in order. An end-to-end check of the stop path, which the Python
    executor passed too; a signal inside a callback, which the EventsExecutor would log as FATAL without
    ``stop_on_signal``, is timed on purpose in tests/quad_common/test_run_node.py."""
    import os
    import re
    import signal

    hover = load_vehicle("paper").to_quad_params().hover_u
    driver = rclpy_context.create_node("stop_driver")
    gate = "start_when_subscribed:=['/quad/odom@stop_driver']"
    stamps: list[int] = []
    commands = driver.create_publisher(Float64MultiArray, "/quad/rotor_cmd", graph_qos())

    def on_odom(msg: Odometry) -> None:
        stamps.append(stamp_to_ns(msg.header.stamp))
        commands.publish(command_to_msg(list(hover), stamps[-1]))

    driver.create_subscription(Odometry, "/quad/odom", on_odom, graph_qos())
    signalled: list[float] = []  # when the stop signal went

    def stop_mid_flight(proc: subprocess.Popen) -> None:
        if not signalled and len(stamps) >= 50:
            os.kill(proc.pid, getattr(signal, how))
            signalled.append(time.monotonic())

    stderr = _run_sim(
        driver,
        [f"mode:={mode}", "rate_hz:=100.0", f"initial_state:={START}", gate],
        until=lambda: bool(signalled) and time.monotonic() - signalled[0] > 1.0,  # then what was on its way
        each_spin=stop_mid_flight,
    )
    assert signalled, "the flight did not start"
    assert "FATAL" not in stderr and "Traceback" not in stderr, stderr[-3000:]
    ticks = re.search(r"stopped at t=\S+ s: ticks=(\d+)", stderr)
    assert ticks is not None, stderr[-3000:]
    assert stamps == [k * PERIOD_NS for k in range(len(stamps))]  # every tick, in order
    assert int(ticks.group(1)) in (len(stamps), len(stamps) - 1), (ticks.group(0), len(stamps))


@pytest.mark.graph
def test_realtime_in_a_shared_executor_answers_every_tick_behind_a_busy_node(rclpy_context):
    """The composed process's case: the sim's realtime loop spins an executor in which a node added before the
    one that answers the odometry always has a message ready (it republishes each one it takes). Every tick
    is still answered. rclpy's executor serves every callback one wait found ready only while spin_once's
    timeout stays the same; with a timeout shortened to each deadline, it served the busy node alone."""
    from std_msgs.msg import Empty

    ticks = 25
    hover = load_vehicle("paper").to_quad_params().hover_u
    busy = rclpy_context.create_node("busy_node")
    echo = busy.create_publisher(Empty, "/busy", graph_qos())
    busy.create_subscription(Empty, "/busy", lambda msg: echo.publish(msg), graph_qos())
    responder = rclpy_context.create_node("responder")
    answered: list[int] = []

    def on_odom(msg: Odometry) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        answered.append(t_ns)
        commands.publish(command_to_msg(list(hover), t_ns))

    commands = responder.create_publisher(Float64MultiArray, "/quad/rotor_cmd", graph_qos())
    responder.create_subscription(Odometry, "/quad/odom", on_odom, graph_qos())
    sim = QuadSimNode(
        parameter_overrides=[
            Parameter("mode", value="realtime"),
            Parameter("rate_hz", value=25.0),
            Parameter("duration_s", value=ticks / 25.0),
            Parameter("initial_state", value=START),
            Parameter("start_when_subscribed", value=["/quad/odom@responder", "/busy@busy_node"]),
        ]
    )
    executor = SingleThreadedExecutor()
    executor.add_node(busy)  # ahead of the responder in the executor's order
    executor.add_node(responder)
    try:
        deadline = time.monotonic() + 30.0
        while echo.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(3):  # more than one in flight: the busy node's reader is never empty
            echo.publish(Empty())
        sim.run(executor)
        assert len(answered) == ticks, f"{len(answered)} of {ticks} odometry messages reached the responder"
        # Every tick answered; a loaded CI machine may still miss a deadline or two (the code before: 0 of 25).
        assert sim.counts["commands"] >= ticks - 2 and sim.account.missed <= 2, (sim.counts, sim.account.as_dict())
    finally:
        executor.shutdown()
        for node in (sim, busy, responder):
            node.destroy_node()
