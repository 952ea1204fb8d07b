"""Graph flights side by side on one machine: each on its own DDS domain, each bag exactly its own flight.

Two graphs on one domain mix their messages (DESIGN.md §9: one bag of a 300-tick flight held 320 odometry
messages). Here ``nnmpc collect --workers 2`` flies two excitation flights at once on a local Ray instance,
and the same two serially, and serially with a process per node (``--separate-processes``; the default
composes each flight's nodes in one process): every bag holds exactly its own ticks, the three runs' bags
hold the same flights, bit for bit, and so do their summaries. A publisher of another graph on a flight's domain stops the flight
with an error naming it; a domain the user fixed that another flight holds is refused before anything
starts; Ctrl-C leaves no Ray process and no node behind, and bags that read back.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from bagtopics import flight_topics
from marked import ctrl_c_when, left_running, marked_pids
from nnmpc_controller.bags.reader import read_flight
from quad_common.domains import claim_domain

pytestmark = pytest.mark.graph

NNMPC = str(Path(sys.executable).parent / "nnmpc")
DURATION = 4.0
TICKS = 40
TEST_DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the suite's (conftest)
POOL = f"{TEST_DOMAIN + 1}-{TEST_DOMAIN + 6}"  # the domains this module's flights may take


def _env(**extra: str) -> dict[str, str]:
    """The suite's environment without its fixed domain: each flight claims one of POOL."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    return {**env, "NNMPC_DOMAIN_POOL": POOL, **extra}


def _collect(
    out: Path, workers: int = 1, *extra: str, duration: float = DURATION, mark: str = ""
) -> subprocess.CompletedProcess:
    args = [NNMPC, "collect", "--out", str(out), "--flights", "2", "--seed", "3", "--duration", str(duration)]
    args += ["--workers", str(workers), *extra, "--quiet"]
    env = _env(NNMPC_TEST_MARK=mark) if mark else _env()
    return subprocess.run(args, capture_output=True, text=True, timeout=400, env=env)


RUNS = {"w2": (2,), "w1": (1,), "separate": (1, "--separate-processes")}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for name, extra in RUNS.items():
        folder = tmp_path_factory.mktemp(f"collect_{name}")
        mark = uuid.uuid4().hex
        proc = _collect(folder, *extra, mark=mark)
        assert proc.returncode == 0, proc.stderr[-3000:]
        (folder / "left_running.json").write_text(json.dumps(left_running(mark)))
        out[name] = folder
    return out


@pytest.mark.timeout(600)
def test_a_finished_run_leaves_no_ray_process_or_node(runs: dict[str, Path]) -> None:
    """Ray's own shutdown, its autoscaler monitor killed first (execution._stop_monitor), included."""
    for name, folder in runs.items():
        assert json.loads((folder / "left_running.json").read_text()) == [], name


def _topic_stamps(bag: Path) -> dict[str, list[int]]:
    """Per topic, the header stamps (ns) of its messages, read by rosbags (an independent reader)."""
    stamps: dict[str, list[int]] = {}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/quad/odom", "/quad/rotor_cmd", "/quad/reference")]
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            header = getattr(msg, "header", None)
            stamp = header.stamp.sec * 10**9 + header.stamp.nanosec if header is not None else t_ns
            stamps.setdefault(conn.topic, []).append(stamp)
    return stamps


@pytest.mark.timeout(600)
def test_two_flights_at_once_each_bag_holds_exactly_its_own_ticks(runs: dict[str, Path]) -> None:
    for seed in (3, 4):
        stamps = _topic_stamps(runs["w2"] / f"excite_{seed:04d}.mcap")
        ticks = [round(k * 0.1 * 1e9) for k in range(TICKS)]
        assert stamps["/quad/odom"] == ticks  # each tick once, none of the other flight's
        assert len(stamps["/quad/rotor_cmd"]) == TICKS
        assert len(stamps["/quad/reference"]) == TICKS


@pytest.mark.timeout(600)
def test_flights_on_two_workers_and_with_a_process_per_node_equal_the_serial_ones(runs: dict[str, Path]) -> None:
    for seed in (3, 4):
        ser = read_flight(runs["w1"] / f"excite_{seed:04d}.mcap")
        for other in ("w2", "separate"):
            flight = read_flight(runs[other] / f"excite_{seed:04d}.mcap")
            np.testing.assert_array_equal(flight.t, ser.t)
            np.testing.assert_array_equal(flight.states, ser.states)
            np.testing.assert_array_equal(flight.commands, ser.commands)
            # every topic of the flight, the bag's own ones (/tf, /nnmpc/scene) too
            assert flight_topics(flight.counts) == flight_topics(ser.counts)
    summaries = {name: json.loads((runs[name] / "collect.json").read_text()) for name in RUNS}
    for summary in summaries.values():
        for flight in summary["flights"]:
            flight.pop("bag")
    assert summaries["w2"]["flights"] == summaries["w1"]["flights"] == summaries["separate"]["flights"]
    where = {name: {k: summaries[name]["execution"][k] for k in ("engine", "workers", "cpus")} for name in RUNS}
    assert where["w2"] == {"engine": "ray", "workers": 2, "cpus": 2}
    assert where["w1"] == where["separate"] == {"engine": "serial", "workers": 1, "cpus": 1}
    assert summaries["w2"]["execution"]["engine_start_s"] > 0 == summaries["w1"]["execution"]["engine_start_s"]
    assert (summaries["w1"]["spec"]["compose"], summaries["separate"]["spec"]["compose"]) == (True, False)
    assert sorted(p.name for p in (runs["w1"] / "excite_0003.logs").iterdir()) == ["composed.log"]
    assert "recorder.log" in {p.name for p in (runs["separate"] / "excite_0003.logs").iterdir()}


def _fly(bag: Path, env: dict[str, str], duration: float = 3.0) -> subprocess.CompletedProcess:
    args = [NNMPC, "fly", "--trajectory", "rd1", "--controller", "geometric", "--duration", str(duration)]
    return subprocess.run([*args, "--bag", str(bag), "--quiet"], capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.timeout(300)
def test_a_foreign_publisher_on_the_flights_domain_stops_it_with_an_error(rclpy_context, tmp_path: Path) -> None:
    from std_msgs.msg import Float64MultiArray

    node = rclpy_context.create_node("intruder")  # on the suite's domain, publishing a graph topic
    node.create_publisher(Float64MultiArray, "/quad/rotor_cmd", 10)
    try:
        bag = tmp_path / "mixed.mcap"
        proc = _fly(bag, {**os.environ, "ROS_DOMAIN_ID": str(TEST_DOMAIN)}, duration=30.0)
    finally:
        node.destroy_node()
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"another graph is on this flight's ROS_DOMAIN_ID={TEST_DOMAIN}" in proc.stderr
    assert "/quad/rotor_cmd has 2 publishers" in proc.stderr and "/intruder" in proc.stderr
    with AnyReader([bag]) as reader:  # what was recorded reads back
        assert reader.message_count < 300 * 6


@pytest.mark.timeout(120)
def test_a_fixed_domain_held_by_another_flight_is_refused_before_anything_starts(tmp_path: Path) -> None:
    domain = TEST_DOMAIN + 7
    with claim_domain("nnmpc fly -> /elsewhere/first.mcap", {"ROS_DOMAIN_ID": str(domain)}):
        t0 = time.monotonic()
        proc = _fly(tmp_path / "second.mcap", {**os.environ, "ROS_DOMAIN_ID": str(domain)})
    assert proc.returncode == 1
    assert f"ROS_DOMAIN_ID={domain} is in use by another flight on this machine" in proc.stderr
    assert "/elsewhere/first.mcap" in proc.stderr and "Unset ROS_DOMAIN_ID" in proc.stderr
    assert not (tmp_path / "second.logs").exists() or not any((tmp_path / "second.logs").iterdir())
    assert time.monotonic() - t0 < 60  # refused, not flown


@pytest.mark.timeout(300)
@pytest.mark.parametrize("separate", [False, True], ids=["composed", "separate-processes"])
def test_ctrl_c_stops_a_parallel_run_and_leaves_no_ray_process_or_node(tmp_path: Path, separate: bool) -> None:
    """Also with a process per node: those are the nodes that inherited the Ray worker's blocked SIGINT."""
    mark = uuid.uuid4().hex
    args = [NNMPC, "collect", "--out", str(tmp_path), "--flights", "2", "--duration", "120", "--workers", "2"]
    args += ["--separate-processes"] if separate else []
    proc = subprocess.Popen(
        [*args, "--quiet"], env=_env(NNMPC_TEST_MARK=mark), stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    graph_log, graph_module = ("recorder.log", "nodes.recorder") if separate else ("composed.log", "nodes.composed")
    logs = [tmp_path / f"excite_{s:04d}.logs" / graph_log for s in (0, 1)]

    def graphs_up() -> bool:
        return all(p.exists() and "subscribed to 9 topics" in p.read_text() for p in logs)

    def both_graphs_run() -> None:
        marked = marked_pids(mark)  # the driver, Ray's processes, two launchers and their graphs
        graphs = [p for p in marked if graph_module.encode() in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert len(graphs) == 2 and len(marked) > 5, marked  # a composed process, or a recorder, per flight

    err = ctrl_c_when(proc, graphs_up, "two flights", settle_s=2.0, check=both_graphs_run)  # both flights ticking
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err
    left = left_running(mark, wait_s=20.0)
    assert not left, f"left running after Ctrl-C: {left}"
    for seed in (0, 1):
        flight = read_flight(tmp_path / f"excite_{seed:04d}.mcap")  # finished by its recorder, and readable
        assert 0 < len(flight.t) < 1200
