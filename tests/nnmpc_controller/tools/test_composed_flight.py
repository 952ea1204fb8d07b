"""``nnmpc fly --compose``: the four nodes in one process, the same flight as a process per node.

The NNMPC's lockstep flight is run both ways; the bags (read back by rosbags) hold the same
messages on every topic, and the same states and commands bit for bit. A composed flight that is
stopped keeps a finished bag; a node that cannot start is named; a killed graph is reported and its
bag recovered.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from bagtopics import flight_topics
from nnmpc_controller.bags.reader import read_flight, read_messages

pytestmark = pytest.mark.graph

NNMPC = str(Path(sys.executable).parent / "nnmpc")
DURATION = 8.0
TICKS = 80


def _fly(bag: Path, *extra: str, duration: float = DURATION, timeout: float = 180) -> subprocess.CompletedProcess:
    args = [NNMPC, "fly", "--trajectory", "rd1", "--controller", "nnmpc", "--duration", str(duration)]
    return subprocess.run(
        [*args, "--bag", str(bag), "--quiet", *extra], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("composed")
    found = {}
    for name, extra in (("composed", ("--compose",)), ("separate", ())):
        bag = out / f"{name}.mcap"
        proc = _fly(bag, *extra)
        assert proc.returncode == 0, proc.stderr[-3000:]
        found[name] = bag
    return found


def _topics(bag: Path) -> dict[str, int]:
    with AnyReader([bag]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def test_a_composed_flight_is_the_separate_flight_message_for_message(bags: dict[str, Path]) -> None:
    composed, separate = read_flight(bags["composed"]), read_flight(bags["separate"])
    assert len(composed.t) == TICKS
    np.testing.assert_array_equal(composed.t, separate.t)
    np.testing.assert_array_equal(composed.states, separate.states)
    np.testing.assert_array_equal(composed.commands, separate.commands)
    counts = _topics(bags["composed"])
    assert flight_topics(counts) == flight_topics(_topics(bags["separate"]))
    for topic in ("/clock", "/quad/odom", "/quad/reference", "/quad/rotor_cmd", "/nnmpc/diagnostics", "/tf"):
        assert counts[topic] == TICKS, counts
    assert counts["/quad/sim_status"] == DURATION  # one a simulated second


def test_a_composed_flight_runs_one_process_for_the_four_nodes(bags: dict[str, Path]) -> None:
    logs = bags["composed"].with_suffix(".logs")
    assert sorted(p.name for p in logs.iterdir()) == ["composed.log"]
    text = (logs / "composed.log").read_text()
    for node in ("recorder", "traj_gen", "nnmpc_controller", "quad_sim"):
        assert f"[{node}]" in text, text[-2000:]  # each node logged, under its own name, in the one process


def test_a_node_that_cannot_start_in_the_composed_process_is_named(tmp_path: Path) -> None:
    proc = _fly(tmp_path / "bad.mcap", "--compose", "--param", "quad_sim:lockstep_timeout_s:=-1", duration=2.0)
    assert proc.returncode == 1
    assert "the composed nodes' process" in proc.stderr and "status 2" in proc.stderr
    assert "cannot start node 'quad_sim': parameter 'lockstep_timeout_s'" in proc.stderr
    assert "last complete chunk" not in proc.stderr  # the process closed its bag itself
    assert proc.stderr.rstrip().endswith(
        "[ERROR] cannot start node 'quad_sim': parameter 'lockstep_timeout_s' must be of type float "
        "(Trying to set parameter 'lockstep_timeout_s' to '-1' of type 'INTEGER', expecting type 'DOUBLE': "
        "lockstep_timeout_s)"
    ), proc.stderr[-1500:]  # the cause last, where the launcher's tail of the log shows it
    with AnyReader([tmp_path / "bad.mcap"]) as reader:  # finished, so rosbags reads it
        assert not any(c.topic == "/quad/odom" for c in reader.connections)


def _start_realtime(bag: Path, min_ticks: int = 20) -> tuple[subprocess.Popen, int]:
    """A long composed realtime flight and its graph's pid, once ``min_ticks`` of odometry are in the bag."""
    args = [NNMPC, "fly", "--compose", "--mode", "realtime", "--duration", "60", "--bag", str(bag), "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline, flown = time.monotonic() + 90, 0
    while flown < min_ticks and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.5)
        if bag.exists() and bag.stat().st_size > 0:
            flown = sum(1 for _ in read_messages(bag, topics={"/quad/odom"}))
    assert flown >= min_ticks, "the flight did not start"
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert len(children) == 1, children  # the four nodes, one process
    return proc, int(children[0])


def _signal_and_wait(proc: subprocess.Popen, pid: int, sig: int) -> str:
    """Send ``sig`` to ``pid`` (the launcher or its graph), wait for the launcher to end; its stderr."""
    try:
        os.kill(pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return err


def _gone(pid: int, within: float = 30.0) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except OSError:
            return True
        time.sleep(0.2)
    return False


def _odometry(bag: Path) -> int:
    with AnyReader([bag]) as reader:  # finished or recovered: rosbags needs the summary
        return sum(1 for c, _, _ in reader.messages() if c.topic == "/quad/odom")


@pytest.mark.timeout(200)
def test_stopping_a_composed_flight_finishes_its_bag(tmp_path: Path) -> None:
    bag = tmp_path / "stopped.mcap"
    proc, graph = _start_realtime(bag)
    err = _signal_and_wait(proc, proc.pid, signal.SIGTERM)
    assert proc.returncode == 130, err[-2000:]
    assert _gone(graph), "the composed process outlived the launcher"
    assert _odometry(bag) >= 20
    assert "last complete chunk" not in err  # its recorder finished the file; nothing had to be recovered
    assert "[recorder]: wrote" in (tmp_path / "stopped.logs" / "composed.log").read_text()


@pytest.mark.timeout(200)
def test_a_stop_signal_to_the_composed_process_ends_the_flight_between_callbacks(tmp_path: Path) -> None:
    """SIGINT to the graph's process itself (not the launcher): the flight ends at the sim's next spin, the
    recorder finishes the bag, and the launcher reports the early end (status 130), not a flown flight."""
    bag = tmp_path / "interrupted.mcap"
    proc, graph = _start_realtime(bag)
    err = _signal_and_wait(proc, graph, signal.SIGINT)
    assert proc.returncode == 1
    assert "the composed nodes' process" in err and "status 130" in err, err[-2000:]
    assert "last complete chunk" not in err  # finished by its recorder: nothing to recover
    assert _odometry(bag) >= 20
    log = (tmp_path / "interrupted.logs" / "composed.log").read_text()
    assert "[recorder]: wrote" in log and "Traceback" not in log


@pytest.mark.timeout(200)
def test_a_killed_composed_process_is_reported_and_its_bag_recovered(tmp_path: Path) -> None:
    bag = tmp_path / "killed.mcap"
    proc, graph = _start_realtime(bag)
    err = _signal_and_wait(proc, graph, signal.SIGKILL)
    assert proc.returncode == 1
    assert "the composed nodes' process" in err and "-9" in err, err[-2000:]
    assert "finalised from its last complete chunk" in err
    assert _odometry(bag) >= 10  # what was written before the last complete chunk
