"""Every ``ros2`` verb against one live realtime flight (real processes, real DDS, this suite's domain).

One module fixture flies ``nnmpc fly --mode realtime`` and runs the commands in phases: the read-only
verbs at once (they do not disturb each other: ``topic info`` asks about /quad/rotor_cmd, which no
command here subscribes to), then ``param set`` and what must follow it, then the flight is stopped
(SIGINT: the bag is finalised), a controller is started from the dumped parameters (the values it
refuses are tried on it) and a latched topic is echoed; the bag is described in the test process (no graph needed).
The tests check the outputs against exact answers: the graph's real names and types, the installed
type hashes, the node's declared parameters, the bag as rosbags reads it.
"""

from __future__ import annotations

import dataclasses
import json
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from nnmpc_controller.nodes.controller_config import NODE_PARAMETERS, config_from_values, config_id
from nnmpc_controller.tools.cli import main as nnmpc_main
from nnmpc_controller.tools.ros2cli_compat import main as ros2_main
from nnmpc_controller.tools.ros2cli_compat.bag import format_size, format_time_point

pytestmark = pytest.mark.graph

BIN = Path(sys.executable).parent
SHARE = Path(sys.prefix) / "share"
SPIN = ["--spin-time", "20"]  # the longest wait for discovery; each command returns once it has its answer
NODES = ["/nnmpc_controller", "/nnmpc_fly", "/quad_sim", "/recorder", "/traj_gen"]
TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/nnmpc/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/nnmpc/predicted_path": "nav_msgs/msg/Path",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
    "/quad/odom": "nav_msgs/msg/Odometry",
    "/quad/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/quad/rotor_cmd": "std_msgs/msg/Float64MultiArray",
    "/quad/sim_status": "diagnostic_msgs/msg/DiagnosticArray",
    "/rosout": "rcl_interfaces/msg/Log",
}
CONTROLLER = "/nnmpc_controller"
WAIT = ["--spin-time", "60"]  # for the controller started from the dump: it loads its model first


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([str(BIN / args[0]), *args[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen[str], timeout: float = 90) -> subprocess.CompletedProcess[str]:
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _run_all(commands: dict[str, list[str]]) -> dict[str, subprocess.CompletedProcess[str]]:
    """Start every command, then collect them: the wait for discovery overlaps."""
    procs = {name: _start(*args) for name, args in commands.items()}
    return {name: _finish(proc) for name, proc in procs.items()}


def _stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT) -> subprocess.CompletedProcess[str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return _finish(proc, timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        return _finish(proc, timeout=10)


def _diagnostic_values(echo_text: str) -> dict[str, str]:
    msg = yaml.safe_load(echo_text.split("---\n")[0])
    return {kv["key"]: kv["value"] for kv in msg["status"][0]["values"]}


def _live_phase(out: dict[str, Any]) -> None:
    """Against the flying graph: everything read-only at once, then the parameter changes."""
    c = CONTROLLER
    out.update(
        _run_all(
            {
                "topic_list": ["ros2", "topic", "list", "-t", *SPIN],
                "node_list": ["ros2", "node", "list", *SPIN],
                "node_info": ["ros2", "node", "info", c, *SPIN],
                "topic_info": ["ros2", "topic", "info", "/quad/rotor_cmd", "-v", *SPIN],
                # the last 100 intervals of 12 s: the first receipts, which the CPU may delay while a dozen
                # commands start, are out of the window; a message received late by a tick at the window's edge
                # moves the mean by 1 % (a CI run saw 138 ms late, 2.8 % of a 50-interval window)
                "hz": ["ros2", "topic", "hz", "/quad/odom", "--window", "100", "--duration", "12", *SPIN],
                "diag_before": ["ros2", "topic", "echo", "/nnmpc/diagnostics", "--once", "--timeout", "30", *SPIN],
                "param_list": ["ros2", "param", "list", c, *SPIN],
                "get_before": ["ros2", "param", "get", c, "mpc.q_velocity", *SPIN],
            }
        )
    )
    out["set"] = _finish(_start("ros2", "param", "set", c, "mpc.q_velocity", "1.0", *SPIN))
    out.update(
        _run_all(
            {
                "get_after": ["ros2", "param", "get", c, "mpc.q_velocity", *SPIN],
                "diag_after": ["ros2", "topic", "echo", "/nnmpc/diagnostics", "--once", "--timeout", "30", *SPIN],
                "dump": ["ros2", "param", "dump", c, *SPIN],
            }
        )
    )


def _after_phase(out: dict[str, Any], tmp: Path) -> None:
    """With the flight stopped: a controller started from the dump (read back, described, refusing bad values),
    a latched topic echoed, and what is not in the graph asked for."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    dump = tmp / "controller.yaml"
    dump.write_text(out["dump"].stdout)
    node = _start("ros2", "run", "nnmpc_controller", "node", "--ros-args", "--params-file", str(dump))
    # A latched topic: one message published before the echo starts; only a transient-local echo gets it.
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        publisher_node = rclpy.create_node("_latched_publisher", context=context)
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher_node.create_publisher(String, "/ros2_verbs/latched", qos).publish(String(data="published once"))
        out.update(
            _run_all(
                {
                    "restarted_get": ["ros2", "param", "get", CONTROLLER, "mpc.q_velocity", *WAIT],
                    "describe": ["ros2", "param", "describe", CONTROLLER, "mpc.q_velocity", *WAIT],
                    "set_out_of_range": ["ros2", "param", "set", CONTROLLER, "mpc.q_velocity", "-1.0", *WAIT],
                    "set_wrong_type": ["ros2", "param", "set", CONTROLLER, "mpc.q_velocity", "-1", *WAIT],
                    "no_node": ["ros2", "param", "get", "/no_such_node", "mpc.q_velocity", "--spin-time", "1"],
                    "no_topic_info": ["ros2", "topic", "info", "/no/such/topic", "--spin-time", "1"],
                    "no_topic_echo": ["ros2", "topic", "echo", "/no/such/topic", "--spin-time", "1"],
                    "latched": ["ros2", "topic", "echo", "/ros2_verbs/latched", "--once", "--timeout", "30", *SPIN],
                }
            )
        )
        publisher_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        out["restarted"] = _stop(node)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros2_verbs")
    bag = tmp / "live.mcap"
    flight = _start("nnmpc", "fly", "--mode", "realtime", "--duration", "600", "--bag", str(bag), "--quiet")
    out: dict[str, Any] = {"bag": bag}
    try:
        # The first odometry a fresh subscriber gets: the graph is flying.
        out["odom"] = _finish(
            _start("ros2", "topic", "echo", "/quad/odom", "--once", "--timeout", "120", "--spin-time", "120")
        )
        assert out["odom"].returncode == 0, (out["odom"].stderr, flight.poll())
        _live_phase(out)
    finally:
        out["flight"] = _stop(flight)
    assert out["flight"].returncode == 130, out["flight"].stderr[-2000:]  # interrupted; nodes stopped, bag finalised
    _after_phase(out, tmp)
    return out


def _ok(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 0, (result.args, result.returncode, result.stderr[-2000:])
    return result.stdout


def test_topic_list_shows_the_graphs_topics_and_types(live):
    assert _ok(live["topic_list"]).splitlines() == [f"{name} [{kind}]" for name, kind in sorted(TOPICS.items())]


def test_node_list_shows_the_graphs_nodes(live):
    assert _ok(live["node_list"]).splitlines() == NODES


def test_node_info_lists_the_controllers_endpoints_as_ros2cli(live):
    services = ["describe_parameters", "get_parameter_types", "get_parameters", "get_type_description"]
    services += ["list_parameters", "set_parameters", "set_parameters_atomically"]
    types = ["DescribeParameters", "GetParameterTypes", "GetParameters", "GetTypeDescription"]
    types += ["ListParameters", "SetParameters", "SetParametersAtomically"]
    expected = [
        "/nnmpc_controller",
        "  Subscribers:",
        "    /clock: rosgraph_msgs/msg/Clock",
        "    /quad/odom: nav_msgs/msg/Odometry",
        "    /quad/reference: trajectory_msgs/msg/MultiDOFJointTrajectory",
        "  Publishers:",
        *(f"    {t}: {TOPICS[t]}" for t in ("/nnmpc/diagnostics", "/nnmpc/predicted_path", "/parameter_events")),
        *(f"    {t}: {TOPICS[t]}" for t in ("/quad/rotor_cmd", "/rosout")),
        "  Service Servers:",
        *(
            f"    /nnmpc_controller/{s}: {'type_description_interfaces' if t == 'GetTypeDescription' else 'rcl_interfaces'}/srv/{t}"
            for s, t in zip(services, types)
        ),
        "  Service Clients:",
        "",
        "  Action Servers:",
        "",
        "  Action Clients:",
        "",
    ]
    assert _ok(live["node_info"]).splitlines() == expected


def test_topic_info_verbose_gives_each_endpoint_with_its_qos(live):
    text = _ok(live["topic_info"])
    type_hash = json.loads((SHARE / "std_msgs" / "msg" / "Float64MultiArray.json").read_text())["type_hashes"][0]
    blocks = text.split("\n\n")
    assert blocks[:2] == ["Type: std_msgs/msg/Float64MultiArray", "Publisher count: 1"]
    assert blocks[3] == "Subscription count: 2"
    endpoints = {}
    for block in (blocks[2], *blocks[4:6]):
        fields = dict(line.strip().split(": ", 1) for line in block.splitlines() if ": " in line)
        endpoints[fields["Node name"]] = fields
        assert fields["Topic type"] == "std_msgs/msg/Float64MultiArray"
        assert fields["Topic type hash"] == type_hash["hash_string"]
        assert re.fullmatch(r"([0-9a-f]{2}\.){15}[0-9a-f]{2}", fields["GID"])
        assert (fields["Reliability"], fields["Durability"]) == ("RELIABLE", "VOLATILE")  # the graph's QoS
        assert "History (Depth)" in fields and "Liveliness" in fields
    assert {n: f["Endpoint type"] for n, f in endpoints.items()} == {
        "nnmpc_controller": "PUBLISHER",
        "quad_sim": "SUBSCRIPTION",
        "recorder": "SUBSCRIPTION",
    }
    assert blocks[6:] == [""]


def test_topic_hz_reports_the_10_hz_odometry(live):
    last = _ok(live["hz"]).strip().split("\n")[-2:]
    rate = float(last[0].removeprefix("average rate: "))
    assert abs(rate - 10.0) < 0.2, last  # within 2 %: two ticks of lateness at the window's edge
    assert re.fullmatch(r"\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: 100", last[1]), last


def _plain(value: Any) -> Any:
    """A rosbags message as nested dicts and lists, as the echo's YAML reads back."""
    if dataclasses.is_dataclass(value):  # without rosbags' own __msgtype__
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.name != "__msgtype__"}
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def test_topic_echo_prints_the_published_odometry_as_yaml(live):
    text = _ok(live["odom"])
    assert text.endswith("---\n") and text.count("---\n") == 1
    echoed = yaml.safe_load(text[: -len("---\n")])
    stamp = echoed["header"]["stamp"]["sec"] * 10**9 + echoed["header"]["stamp"]["nanosec"]
    with AnyReader([live["bag"]]) as reader:
        conn = [c for c in reader.connections if c.topic == "/quad/odom"]
        recorded = [reader.deserialize(raw, c.msgtype) for c, t, raw in reader.messages(connections=conn)]
    same = [m for m in recorded if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp]
    assert len(same) == 1
    assert echoed == _plain(same[0])  # every field, floats to the last bit


def test_param_list_shows_every_declared_parameter(live):
    declared = {spec.name for spec in NODE_PARAMETERS} | {"use_sim_time", "start_type_description_service"}
    assert _ok(live["param_list"]).splitlines() == [f"  {name}" for name in sorted(declared)]


def test_param_get_and_describe_as_ros2cli(live):
    assert _ok(live["get_before"]) == "Double value is: 3.0\n"
    assert _ok(live["describe"]).splitlines() == [
        "Parameter name: mpc.q_velocity",
        "  Type: double",
        "  Description: MPC: Q on the velocity error (the paper's 0)",
        "  Constraints:",
        "    Min value: 0.0",
        "    Max value: 1000000.0",
    ]


def test_param_set_changes_the_live_controller_and_its_diagnostics_show_the_rebuild(live):
    assert _ok(live["set"]) == "Set parameter successful\n"
    assert _ok(live["get_after"]) == "Double value is: 1.0\n"
    dumped = yaml.safe_load(_ok(live["dump"]))["/nnmpc_controller"]["ros__parameters"]
    flat = {f"mpc.{k}": v for k, v in dumped.pop("mpc").items()} | dumped
    before, after = (_diagnostic_values(_ok(live[k]))["config_id"] for k in ("diag_before", "diag_after"))
    assert after == config_id(config_from_values(flat))  # the controller now flying is built from q_velocity 1.0
    assert before == config_id(config_from_values(flat | {"mpc.q_velocity": 3.0})) != after


@pytest.mark.parametrize(
    "key, reason",
    [
        ("set_out_of_range", "Parameter mpc.q_velocity out of range Min: 0.0, Max: 1000000.0, value: -1.0"),
        ("set_wrong_type", "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'"),  # YAML: -1 is an int
    ],
)
def test_param_set_refused_by_the_node_says_why_and_exits_1(live, key, reason):
    result = live[key]
    assert (result.returncode, result.stdout, result.stderr) == (1, "", f"Setting parameter failed: {reason}\n")


def test_param_dump_is_a_params_file_a_new_node_starts_from(live):
    dumped = yaml.safe_load(live["dump"].stdout)
    assert list(dumped) == ["/nnmpc_controller"] and list(dumped["/nnmpc_controller"]) == ["ros__parameters"]
    params = dumped["/nnmpc_controller"]["ros__parameters"]
    assert params["mpc"]["q_velocity"] == 1.0 and params["mpc"]["q_position"] == [1.5, 5.0, 5.0]
    assert _ok(live["restarted_get"]) == "Double value is: 1.0\n"  # read back from a controller started from it
    assert live["restarted"].returncode == 0, live["restarted"].stderr[-2000:]


@pytest.mark.parametrize(
    "key, stdout, stderr",
    [
        ("no_node", "", "Node not found\n"),
        ("no_topic_info", "", "Unknown topic '/no/such/topic'\n"),
        (
            "no_topic_echo",
            "WARNING: topic [/no/such/topic] does not appear to be published yet\n",
            "Could not determine the type for the passed topic\n",
        ),
    ],
)
def test_what_the_graph_does_not_have_is_named_with_exit_1(live, key, stdout, stderr):
    result = live[key]
    assert (result.returncode, result.stdout, result.stderr) == (1, stdout, stderr)


def _rosbags_view(bag: Path) -> dict[str, Any]:
    with AnyReader([bag]) as reader:
        times: dict[str, list[int]] = {c.topic: [] for c in reader.connections}
        for conn, t_ns, _raw in reader.messages():
            times[conn.topic].append(t_ns)
        return {
            "types": {c.topic: c.msgtype for c in reader.connections},
            "counts": {c.topic: c.msgcount for c in reader.connections},
            "qos": {c.topic: c.ext.offered_qos_profiles for c in reader.connections},
            "times": times,
            "start": reader.start_time,
            "end": reader.end_time - 1,  # rosbags' end is one past the last message
            "total": reader.message_count,
        }


def test_ros2_bag_info_counts_are_those_rosbags_reads(live, capsys):
    view = _rosbags_view(live["bag"])
    assert ros2_main(["bag", "info", str(live["bag"])]) == 0  # in this process: it reads a file, no graph
    lines = capsys.readouterr().out.split("\n")
    duration = view["end"] - view["start"]
    topics = [
        f"Topic: {t} | Type: {view['types'][t]} | Count: {view['counts'][t]} | Serialization Format: cdr"
        for t in sorted(view["types"])
    ]
    assert lines == [
        "",
        "Files:             live.mcap",
        f"Bag size:          {format_size(live['bag'].stat().st_size)}",
        "Storage id:        mcap",
        "ROS Distro:        unknown",
        f"Duration:          {duration // 10**9}.{duration % 10**9:09d}s",
        f"Start:             {format_time_point(view['start'])}",
        f"End:               {format_time_point(view['end'])}",
        f"Messages:          {view['total']}",
        f"Topic information: {topics[0]}",
        *(" " * 19 + t for t in topics[1:]),
        "Service:           0",
        "Service information: ",
        "",
        "",
    ]
    assert set(TOPICS) | {"/tf", "/nnmpc/scene"} == set(view["types"])  # every topic (and /tf, the scene)


def test_nnmpc_bag_info_gives_rates_qos_and_the_flight(live, capsys):
    view = _rosbags_view(live["bag"])
    assert nnmpc_main(["bag", "info", str(live["bag"]), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["finished"] and info["message_count"] == view["total"]
    assert (info["start_ns"], info["end_ns"]) == (view["start"], view["end"])
    assert {k: info["flight"][k] for k in ("controller", "trajectory", "vehicle", "plant", "rate_hz")} == {
        "controller": "nnmpc",
        "trajectory": "rd1",
        "vehicle": "paper",
        "plant": "builtin",
        "rate_hz": "10.0",
    }
    for topic in info["topics"]:
        name, times = topic["name"], view["times"][topic["name"]]
        assert (topic["type"], topic["count"]) == (view["types"][name], view["counts"][name])
        if times[-1] > times[0]:
            assert topic["rate_hz"] == pytest.approx((len(times) - 1) / ((times[-1] - times[0]) * 1e-9), rel=1e-12)
        else:  # one message (the parameter event of the `param set`, when the start-up ones came before the
            assert topic["rate_hz"] is None  # recorder subscribed): no rate
        offered = [(q.reliability.name.lower(), q.durability.name.lower()) for q in view["qos"][name]]
        assert [(q["reliability"], q["durability"]) for q in topic["offered_qos"]] == offered
    by_name = {t["name"]: t for t in info["topics"]}
    assert by_name["/quad/odom"]["rate_hz"] == pytest.approx(10.0, rel=1e-9)  # one per 100 ms of simulated time
    assert by_name["/quad/reference"]["offered_qos"][0]["durability"] == "transient_local"


def test_a_latched_topic_echoes_the_sample_sent_before_the_echo_started(live):
    assert _ok(live["latched"]) == "data: published once\n---\n"
